//! From a [`PipelineSpec`] to a [`Plan`]: every stage checked against its kind, sweeps expanded,
//! one node per point, edges between nodes, parameters canonicalised.
//!
//! ## Fan-out
//! Every fan-out source defines one *axis*: a `sweep` stage named in `foreach` (one node per
//! sweep point), or a stage's own inline `sweep`. A stage's axes are the axes of the inputs it maps
//! (plain `"stage"` references), plus its own; its nodes are the cartesian product of its axes, and
//! each node binds the one upstream node whose coordinates match its own. A gathered input
//! (`"stage[*]"`) binds every node of the upstream stage and adds no axis (fan-in).
//!
//! Node ids are `stage` for a stage without axes and `stage[axis=i,...]` otherwise, with point
//! indices, so that editing a sweep value keeps the node's id and `sdt plan` can say which
//! parameter changed.

mod axes;
mod bind;
mod expand;
mod order;
mod validate;

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use serde_json::Value as Json;

use crate::key::{Digest, Key, KeyInputs};
use crate::registry::Registry;
use crate::spec::sweep::Points;
use crate::spec::value::Span;
use crate::spec::{PipelineSpec, Resources, SpecError};
use crate::stage::{ArtifactType, DynStage};

/// Index of a node in [`Plan::nodes`].
pub type NodeIdx = usize;

/// A fan-out axis.
#[derive(Debug, Clone)]
pub struct Axis {
    /// The name: the defining stage's name.
    pub name: String,
    /// The points.
    pub points: Arc<Points>,
    /// Whether it is an inline sweep (values go to the defining stage only).
    pub inline: bool,
}

/// A stage with its kind resolved.
#[derive(Clone)]
pub struct PlannedStage {
    /// Name.
    pub name: String,
    /// Kind.
    pub kind: Arc<dyn DynStage>,
    /// Axes (indices into [`Plan::axes`]).
    pub axes: Vec<usize>,
    /// Nodes of this stage: `nodes[first..first + count]`.
    pub first: NodeIdx,
    /// How many nodes.
    pub count: usize,
    /// Resources (defaults applied).
    pub resources: Resources,
    /// Retries.
    pub retries: u32,
}

impl std::fmt::Debug for PlannedStage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlannedStage")
            .field("name", &self.name)
            .field("kind", &self.kind.kind())
            .field("count", &self.count)
            .finish()
    }
}

/// One node: a stage at one point.
#[derive(Debug, Clone)]
pub struct Node {
    /// `stage[axis=i,...]`.
    pub id: String,
    /// Index into [`Plan::stages`].
    pub stage: usize,
    /// Axis index → point index.
    pub coords: Vec<(usize, usize)>,
    /// Canonical parameters.
    pub params: Json,
    /// The type of artifact it makes.
    pub output: ArtifactType,
    /// The node's seed (derived from the pipeline seed, the stage and its point values).
    pub seed: u64,
    /// Input slots (sorted by name) → upstream nodes.
    pub inputs: Vec<(String, Vec<NodeIdx>)>,
}

/// A validated pipeline: the only thing that can be run.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The spec it came from.
    pub spec: Arc<PipelineSpec>,
    /// Axes.
    pub axes: Vec<Axis>,
    /// Stages in topological order.
    pub stages: Vec<PlannedStage>,
    /// Nodes, grouped by stage, stages in topological order (so index order is topological).
    pub nodes: Vec<Node>,
    /// Node → nodes that consume it.
    pub dependents: Vec<Vec<NodeIdx>>,
    by_id: HashMap<String, NodeIdx>,
}

pub(crate) fn err(spec: &PipelineSpec, span: Span, msg: impl Into<String>) -> SpecError {
    SpecError::new(&spec.source, Some(span), msg)
}

impl Plan {
    /// Checks a spec against the registry and expands it, in five passes over typed
    /// intermediates: *validate* (kinds, inputs, `foreach`) → *order* (the stage DAG) → *axes*
    /// (fan-out) → *expand* (one node per point, parameters canonicalised) → *bind* (edges).
    pub fn build(spec: PipelineSpec, registry: &Registry) -> Result<Self, SpecError> {
        let spec = Arc::new(spec);
        let s = &*spec;
        let validated = validate::validate(s, registry)?;
        let ordered = order::order(s)?;
        let axis_map = axes::assign(s, &validated, &ordered)?;
        let mut expanded = expand::expand(s, &validated, &ordered, &axis_map)?;
        let dependents = bind::bind(s, &ordered, &axis_map.axes, &mut expanded)?;
        let by_id = expanded
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (n.id.clone(), i))
            .collect();
        Ok(Self {
            spec,
            axes: axis_map.axes,
            stages: expanded.stages,
            nodes: expanded.nodes,
            dependents,
            by_id,
        })
    }
    /// A diagnostic that points at parameter `parameter` (dotted) of node `n` in the pipeline
    /// file — in `params`, or at the sweep value that set it — for a parameter that a stage
    /// rejected while running ([`crate::exec::NodeError::BadParameter`]).
    pub fn parameter_diagnostic(&self, n: NodeIdx, parameter: &str, message: &str) -> SpecError {
        let s = &*self.spec;
        let ps = self.stage_of(n);
        let st = s
            .stages
            .iter()
            .find(|st| st.name.value == ps.name)
            .expect("planned stages come from the spec");
        let param_axes: Vec<usize> = ps
            .axes
            .iter()
            .copied()
            .filter(|&a| {
                let axis = &self.axes[a];
                (axis.inline && axis.name == ps.name)
                    || st.foreach.iter().any(|f| f.value == axis.name)
            })
            .collect();
        let e = crate::stage::ConfigError {
            path: crate::stage::dotted_path(parameter),
            message: message.to_string(),
        };
        expand::param_error(s, st, &self.axes, &param_axes, &self.nodes[n].coords, &e, 0)
    }

    /// A diagnostic that points at input slot `slot` of node `n`'s stage in the pipeline file,
    /// for an input a stage rejected while running (a failure whose message names
    /// ``input `SLOT` ``); `None` when the stage binds no such slot.
    pub fn input_diagnostic(&self, n: NodeIdx, slot: &str, message: &str) -> Option<SpecError> {
        let s = &*self.spec;
        let ps = self.stage_of(n);
        let st = s.stages.iter().find(|st| st.name.value == ps.name)?;
        let input = st.inputs.iter().find(|i| i.slot.value == slot)?;
        Some(
            SpecError::new(
                &s.source,
                Some(input.stage.span.clone()),
                format!(
                    "stage `{}` (node `{}`): {message}",
                    ps.name, self.nodes[n].id
                ),
            )
            .label("this input"),
        )
    }

    /// The node with this id.
    pub fn node_by_id(&self, id: &str) -> Option<NodeIdx> {
        self.by_id.get(id).copied()
    }

    /// The stage of a node.
    pub fn stage_of(&self, n: NodeIdx) -> &PlannedStage {
        &self.stages[self.nodes[n].stage]
    }

    /// The nodes a target names: a stage name (all its nodes) or a node id.
    pub fn target_nodes(&self, target: &str) -> Option<Vec<NodeIdx>> {
        if let Some(n) = self.node_by_id(target) {
            return Some(vec![n]);
        }
        self.stages
            .iter()
            .find(|s| s.name == target)
            .map(|s| (s.first..s.first + s.count).collect())
    }

    /// `targets` and everything they depend on, as a mask over nodes.
    pub fn closure(&self, targets: &[NodeIdx]) -> Vec<bool> {
        let mut need = vec![false; self.nodes.len()];
        let mut stack: Vec<NodeIdx> = targets.to_vec();
        while let Some(n) = stack.pop() {
            if std::mem::replace(&mut need[n], true) {
                continue;
            }
            for (_, ups) in &self.nodes[n].inputs {
                stack.extend(ups.iter().copied().filter(|&u| !need[u]));
            }
        }
        need
    }

    /// The key of node `n` given the digests of its inputs (in slot order).
    pub fn key(&self, n: NodeIdx, input_digests: &[(String, Vec<Digest>)]) -> Key {
        let node = &self.nodes[n];
        let kind = &self.stage_of(n).kind;
        KeyInputs {
            kind: kind.kind(),
            version: kind.version_for(&node.params),
            schema: kind.schema(),
            params: &node.params,
            seed: kind.seeded().then_some(node.seed),
            inputs: input_digests,
        }
        .key()
    }

    /// The recorded form of node `n`'s key ingredients (its node-index entry and its
    /// artifact's provenance), given the artifacts bound to its inputs; its
    /// [`KeyRecipe::key`](crate::artifact::KeyRecipe::key) is [`Plan::key`] of their digests.
    pub fn recipe(
        &self,
        n: NodeIdx,
        inputs: BTreeMap<String, Vec<crate::artifact::InputRecord>>,
    ) -> crate::artifact::KeyRecipe {
        let node = &self.nodes[n];
        let kind = &self.stage_of(n).kind;
        crate::artifact::KeyRecipe {
            kind: kind.kind().to_string(),
            version: kind.version_for(&node.params),
            schema: kind.schema(),
            params: node.params.clone(),
            seed: kind.seeded().then_some(node.seed),
            inputs,
        }
    }

    /// Input digests of node `n`, if every input's digest is known.
    pub fn input_digests(
        &self,
        n: NodeIdx,
        digests: &[Option<Digest>],
    ) -> Option<Vec<(String, Vec<Digest>)>> {
        self.nodes[n]
            .inputs
            .iter()
            .map(|(slot, ups)| {
                ups.iter()
                    .map(|&u| digests[u])
                    .collect::<Option<Vec<_>>>()
                    .map(|d| (slot.clone(), d))
            })
            .collect()
    }

    /// The coordinates of a node with axis names.
    pub fn named_coords(&self, n: NodeIdx) -> Vec<(String, usize)> {
        self.nodes[n]
            .coords
            .iter()
            .map(|&(a, i)| (self.axes[a].name.clone(), i))
            .collect()
    }

    /// The sweep point values behind a node's coordinates: axis name → (column → value).
    pub fn point_values(&self, n: NodeIdx) -> BTreeMap<String, serde_json::Map<String, Json>> {
        self.nodes[n]
            .coords
            .iter()
            .map(|&(a, i)| (self.axes[a].name.clone(), self.axes[a].points.row_object(i)))
            .collect()
    }
}

pub(crate) fn unravel(mut n: usize, axes: &[usize], lens: &[usize]) -> Vec<(usize, usize)> {
    let mut out = vec![(0, 0); axes.len()];
    for k in (0..axes.len()).rev() {
        out[k] = (axes[k], n % lens[k]);
        n /= lens[k];
    }
    out
}

pub(crate) fn node_id(stage: &str, coords: &[(usize, usize)], axes: &[Axis]) -> String {
    if coords.is_empty() {
        return stage.to_string();
    }
    let parts: Vec<String> = coords
        .iter()
        .map(|&(a, i)| format!("{}={i}", axes[a].name))
        .collect();
    format!("{stage}[{}]", parts.join(","))
}

/// A node's seed: the pipeline seed, the stage name and the *values* of its sweep points, so that
/// inserting a sweep value does not reseed the other points.
pub(crate) fn node_seed(
    pipeline_seed: u64,
    stage: &str,
    coords: &[(usize, usize)],
    axes: &[Axis],
) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(b"sdt-seed\0");
    h.update(&pipeline_seed.to_le_bytes());
    h.update(&(stage.len() as u64).to_le_bytes());
    h.update(stage.as_bytes());
    for &(a, i) in coords {
        let axis = &axes[a];
        h.update(&(axis.name.len() as u64).to_le_bytes());
        h.update(axis.name.as_bytes());
        h.update(&crate::key::canonical_bytes(&Json::Object(
            axis.points.row_object(i),
        )));
    }
    let b = h.finalize();
    u64::from_le_bytes(b.as_bytes()[..8].try_into().expect("8 bytes"))
}

pub(crate) fn set_dotted(params: &mut Json, dotted: &str, v: Json) {
    let mut cur = params;
    let mut parts = dotted.split('.').peekable();
    while let Some(p) = parts.next() {
        if !cur.is_object() {
            *cur = Json::Object(serde_json::Map::new());
        }
        let obj = cur.as_object_mut().expect("made an object");
        if parts.peek().is_none() {
            obj.insert(p.to_string(), v);
            return;
        }
        cur = obj
            .entry(p.to_string())
            .or_insert_with(|| Json::Object(serde_json::Map::new()));
    }
}
