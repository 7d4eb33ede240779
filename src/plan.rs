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

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use petgraph::graph::DiGraph;
use rayon::prelude::*;
use serde_json::Value as Json;

use crate::key::{Digest, Key, KeyInputs};
use crate::registry::Registry;
use crate::spec::error::allowed_help;
use crate::spec::sweep::Points;
use crate::spec::value::{PathSegment, Span, Value};
use crate::spec::{PipelineSpec, Resources, SpecError};
use crate::stage::{Arity, DynStage};

/// The kind name of sweep stages.
pub const SWEEP_KIND: &str = "sweep";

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

fn err(spec: &PipelineSpec, span: Span, msg: impl Into<String>) -> SpecError {
    SpecError::new(&spec.source, Some(span), msg)
}

impl Plan {
    /// Checks a spec against the registry and expands it.
    pub fn build(spec: PipelineSpec, registry: &Registry) -> Result<Self, SpecError> {
        let spec = Arc::new(spec);
        let s = &*spec;
        let names: Vec<&str> = s.stages.iter().map(|st| st.name.value.as_str()).collect();
        let kind_names = registry.names();

        // Kinds, inputs, foreach references.
        let mut kinds = Vec::with_capacity(s.stages.len());
        for st in &s.stages {
            let kind = registry.get(&st.kind.value).ok_or_else(|| {
                err(
                    s,
                    st.kind.span.clone(),
                    format!("unknown stage kind `{}`", st.kind.value),
                )
                .label("not a registered kind")
                .help(allowed_help(&st.kind.value, &kind_names))
            })?;
            let is_sweep = kind.kind() == SWEEP_KIND;
            if is_sweep && st.sweep.is_none() {
                return Err(err(
                    s,
                    st.name.span.clone(),
                    format!("sweep stage `{}` has no `sweep` table", st.name.value),
                )
                .help("declare its points, e.g. `sweep.grid.atwood = [0.1, 0.5]`"));
            }
            if is_sweep && !st.params.value.entries.is_empty() {
                return Err(err(
                    s,
                    st.params.span.clone(),
                    format!("sweep stage `{}` takes no `params`", st.name.value),
                )
                .help("a sweep's points go in its `sweep` table"));
            }
            if is_sweep && (!st.inputs.is_empty() || !st.foreach.is_empty()) {
                return Err(err(
                    s,
                    st.name.span.clone(),
                    format!(
                        "sweep stage `{}` takes no inputs and no `foreach`",
                        st.name.value
                    ),
                ));
            }
            let slots = kind.inputs();
            for inp in &st.inputs {
                let Some(slot) = slots.iter().find(|sl| sl.name == inp.slot.value) else {
                    let allowed: Vec<&str> = slots.iter().map(|sl| sl.name).collect();
                    let help = if allowed.is_empty() {
                        format!("kind `{}` takes no inputs", kind.kind())
                    } else {
                        allowed_help(&inp.slot.value, &allowed)
                    };
                    return Err(err(
                        s,
                        inp.slot.span.clone(),
                        format!("kind `{}` has no input `{}`", kind.kind(), inp.slot.value),
                    )
                    .label("unknown input")
                    .help(help));
                };
                let Some(target) = s.stage(&inp.stage.value) else {
                    return Err(err(
                        s,
                        inp.stage.span.clone(),
                        format!(
                            "input `{}` refers to `{}`, which is not a stage of this pipeline",
                            inp.slot.value, inp.stage.value
                        ),
                    )
                    .label("no such stage")
                    .help(allowed_help(&inp.stage.value, &names)));
                };
                if target.name.value == st.name.value {
                    return Err(err(
                        s,
                        inp.stage.span.clone(),
                        format!(
                            "stage `{}` takes its own output as input `{}`",
                            st.name.value, inp.slot.value
                        ),
                    )
                    .label("a stage cannot depend on itself"));
                }
                match (slot.arity, inp.gather) {
                    (Arity::One, true) => {
                        return Err(err(s, inp.stage.span.clone(), format!("input `{}` of kind `{}` takes one artifact, but `{}[*]` gathers all nodes", slot.name, kind.kind(), inp.stage.value))
                            .help(format!("write `\"{}\"` to bind the matching node", inp.stage.value)));
                    }
                    (Arity::Many, false) => {
                        return Err(err(
                            s,
                            inp.stage.span.clone(),
                            format!(
                                "input `{}` of kind `{}` gathers many artifacts",
                                slot.name,
                                kind.kind()
                            ),
                        )
                        .help(format!(
                            "write `\"{}[*]\"` to bind every node of `{}`",
                            inp.stage.value, inp.stage.value
                        )));
                    }
                    _ => {}
                }
                if !slot.accepts.is_empty() && !slot.accepts.contains(&target.kind.value.as_str()) {
                    return Err(err(
                        s,
                        inp.stage.span.clone(),
                        format!(
                            "input `{}` of kind `{}` does not accept a `{}` artifact",
                            slot.name,
                            kind.kind(),
                            target.kind.value
                        ),
                    )
                    .help(format!(
                        "it accepts: {}",
                        slot.accepts
                            .iter()
                            .map(|a| format!("`{a}`"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    )));
                }
            }
            for slot in slots.iter().filter(|sl| sl.required) {
                if !st.inputs.iter().any(|i| i.slot.value == slot.name) {
                    let form = if slot.arity == Arity::Many {
                        "\"STAGE[*]\""
                    } else {
                        "\"STAGE\""
                    };
                    return Err(err(
                        s,
                        st.name.span.clone(),
                        format!(
                            "stage `{}` (kind `{}`) needs input `{}`",
                            st.name.value,
                            kind.kind(),
                            slot.name
                        ),
                    )
                    .help(format!("add `inputs.{} = {form}`: {}", slot.name, slot.doc)));
                }
            }
            for f in &st.foreach {
                match s.stage(&f.value) {
                    None => {
                        return Err(err(
                            s,
                            f.span.clone(),
                            format!(
                                "`foreach` refers to `{}`, which is not a stage of this pipeline",
                                f.value
                            ),
                        )
                        .help(allowed_help(&f.value, &names)));
                    }
                    Some(t) if t.kind.value != SWEEP_KIND => {
                        return Err(err(
                            s,
                            f.span.clone(),
                            format!(
                                "`foreach` needs a sweep stage, but `{}` is of kind `{}`",
                                f.value, t.kind.value
                            ),
                        )
                        .help("declare the points in a stage of kind `sweep`"));
                    }
                    Some(_) => {}
                }
            }
            kinds.push(kind.clone());
        }

        // Stage graph and cycle check.
        let mut g = DiGraph::<usize, ()>::new();
        let idx: Vec<_> = (0..s.stages.len()).map(|i| g.add_node(i)).collect();
        let pos = |name: &str| {
            s.stages
                .iter()
                .position(|st| st.name.value == name)
                .expect("checked above")
        };
        for (i, st) in s.stages.iter().enumerate() {
            for inp in &st.inputs {
                g.update_edge(idx[pos(&inp.stage.value)], idx[i], ());
            }
        }
        let order: Vec<usize> = match petgraph::algo::toposort(&g, None) {
            Ok(_) => stable_order(&g, s.stages.len()),
            Err(cycle) => {
                let start = g[cycle.node_id()];
                let path = find_cycle(s, start);
                let st = &s.stages[path[0]];
                let next = &s.stages[path[1 % path.len()]].name.value;
                let span = st
                    .inputs
                    .iter()
                    .find(|i| &i.stage.value == next)
                    .map_or(st.name.span.clone(), |i| i.stage.span.clone());
                let names: Vec<&str> = path
                    .iter()
                    .chain(std::iter::once(&path[0]))
                    .map(|&i| s.stages[i].name.value.as_str())
                    .collect();
                return Err(err(
                    s,
                    span,
                    format!("the stages form a cycle: {}", names.join(" → ")),
                )
                .label("this input closes the cycle")
                .help("a pipeline must be a DAG: remove one of these inputs"));
            }
        };

        // Axes, stage by stage in topological order.
        let mut axes: Vec<Axis> = Vec::new();
        let mut sweep_axis: HashMap<usize, usize> = HashMap::new(); // sweep stage → axis
        for (i, st) in s.stages.iter().enumerate() {
            if kinds[i].kind() == SWEEP_KIND {
                let points = st.sweep.as_ref().expect("checked").expand();
                sweep_axis.insert(i, axes.len());
                axes.push(Axis {
                    name: st.name.value.clone(),
                    points: Arc::new(points),
                    inline: false,
                });
            }
        }
        let mut stage_axes: Vec<Vec<usize>> = vec![Vec::new(); s.stages.len()];
        let mut inline_axis: HashMap<usize, usize> = HashMap::new();
        for &i in &order {
            let st = &s.stages[i];
            let mut ax: Vec<usize> = Vec::new();
            for inp in st.inputs.iter().filter(|i| !i.gather) {
                for &a in &stage_axes[pos(&inp.stage.value)] {
                    if !ax.contains(&a) {
                        ax.push(a);
                    }
                }
            }
            for f in &st.foreach {
                let a = sweep_axis[&pos(&f.value)];
                if !ax.contains(&a) {
                    ax.push(a);
                }
            }
            if kinds[i].kind() != SWEEP_KIND
                && let Some(sw) = &st.sweep
            {
                inline_axis.insert(i, axes.len());
                ax.push(axes.len());
                axes.push(Axis {
                    name: st.name.value.clone(),
                    points: Arc::new(sw.expand()),
                    inline: true,
                });
            }
            stage_axes[i] = ax;
        }

        // Parameters set both in `params` and by a sweep are ambiguous.
        for &i in &order {
            let st = &s.stages[i];
            for &a in &stage_axes[i] {
                let axis = &axes[a];
                let own = inline_axis.get(&i) == Some(&a)
                    || st.foreach.iter().any(|f| f.value == axis.name);
                if !own {
                    continue;
                }
                for (c, col) in axis.points.columns.iter().enumerate() {
                    let path = crate::stage::dotted_path(col);
                    if let Some((_, Some(span))) = Value::Table(st.params.value.clone()).find(&path)
                    {
                        let (line, _) = s.source.line_col(axis.points.column_spans[c].start);
                        return Err(err(
                            s,
                            span,
                            format!(
                                "parameter `{col}` of stage `{}` is set here and by sweep `{}`",
                                st.name.value, axis.name
                            ),
                        )
                        .help(format!(
                            "the sweep sets it on line {line}; remove one of the two"
                        )));
                    }
                }
            }
        }

        // Nodes.
        let mut stages = Vec::with_capacity(order.len());
        let mut nodes: Vec<Node> = Vec::new();
        let mut first_of: HashMap<usize, usize> = HashMap::new();
        let mut stage_pos: HashMap<usize, usize> = HashMap::new();
        for &i in &order {
            let st = &s.stages[i];
            let kind = kinds[i].clone();
            let ax = stage_axes[i].clone();
            let lens: Vec<usize> = ax.iter().map(|&a| axes[a].points.len()).collect();
            let count: usize = lens.iter().product();
            let first = nodes.len();
            first_of.insert(i, first);
            stage_pos.insert(i, stages.len());
            let base_params = if kind.kind() == SWEEP_KIND {
                axes[sweep_axis[&i]].points.to_json()
            } else {
                Value::Table(st.params.value.clone()).to_json()
            };
            // Which axes feed parameters of this stage: its foreach sweeps and its inline sweep.
            let param_axes: Vec<usize> = ax
                .iter()
                .copied()
                .filter(|&a| {
                    inline_axis.get(&i) == Some(&a)
                        || st.foreach.iter().any(|f| f.value == axes[a].name)
                })
                .collect();
            let stage_name = st.name.value.clone();
            let pipeline_seed = s.seed;
            let results: Vec<Result<Node, (usize, crate::stage::ConfigError)>> = (0..count)
                .into_par_iter()
                .map(|n| {
                    let coords = unravel(n, &ax, &lens);
                    let mut params = base_params.clone();
                    for &a in &param_axes {
                        let p = coords.iter().find(|(x, _)| *x == a).expect("own axis").1;
                        let points = &axes[a].points;
                        for (col, v) in points.columns.iter().zip(&points.rows[p]) {
                            set_dotted(&mut params, col, v.clone());
                        }
                    }
                    let params = kind.canonicalize(params).map_err(|e| (n, e))?;
                    let seed = node_seed(pipeline_seed, &stage_name, &coords, &axes);
                    Ok(Node {
                        id: node_id(&stage_name, &coords, &axes),
                        stage: 0,
                        coords,
                        params,
                        seed,
                        inputs: Vec::new(),
                    })
                })
                .collect();
            let mut failures = results.iter().filter_map(|r| r.as_ref().err());
            if let Some((n, e)) = failures.next() {
                let more = failures.count();
                let coords = unravel(*n, &ax, &lens);
                return Err(param_error(s, st, &axes, &param_axes, &coords, e, more));
            }
            let pidx = stages.len();
            for r in results {
                let mut node = r.expect("no failures");
                node.stage = pidx;
                nodes.push(node);
            }
            stages.push(PlannedStage {
                name: stage_name,
                kind,
                axes: ax,
                first,
                count,
                resources: st.resources.over(&s.resources),
                retries: st.retries,
            });
        }

        // Edges.
        let mut dependents = vec![Vec::new(); nodes.len()];
        for &i in &order {
            let st = &s.stages[i];
            let ps = &stages[stage_pos[&i]];
            let mut slots: Vec<&crate::spec::InputRef> = st.inputs.iter().collect();
            slots.sort_by(|a, b| a.slot.value.cmp(&b.slot.value));
            // `n` is also the node index pushed into `dependents`.
            #[allow(clippy::needless_range_loop)]
            for n in ps.first..ps.first + ps.count {
                let mut inputs = Vec::with_capacity(slots.len());
                for inp in &slots {
                    let up = pos(&inp.stage.value);
                    let ups = &stages[stage_pos[&up]];
                    let bound: Vec<NodeIdx> = if inp.gather {
                        (ups.first..ups.first + ups.count).collect()
                    } else {
                        let coords = &nodes[n].coords;
                        let ulens: Vec<usize> =
                            ups.axes.iter().map(|&a| axes[a].points.len()).collect();
                        let mut flat = 0;
                        for (k, &a) in ups.axes.iter().enumerate() {
                            let c = coords
                                .iter()
                                .find(|(x, _)| *x == a)
                                .expect("mapped axes are inherited")
                                .1;
                            flat = flat * ulens[k] + c;
                        }
                        vec![ups.first + flat]
                    };
                    for &b in &bound {
                        dependents[b].push(n);
                    }
                    inputs.push((inp.slot.value.clone(), bound));
                }
                nodes[n].inputs = inputs;
            }
        }
        for d in &mut dependents {
            d.sort_unstable();
            d.dedup();
        }
        let by_id = nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (n.id.clone(), i))
            .collect();
        let _ = first_of;
        Ok(Self {
            spec,
            axes,
            stages,
            nodes,
            dependents,
            by_id,
        })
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
            version: kind.version(),
            schema: kind.schema(),
            params: &node.params,
            seed: kind.seeded().then_some(node.seed),
            inputs: input_digests,
        }
        .key()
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

/// A topological order that keeps file order wherever dependencies allow (Kahn's algorithm,
/// always taking the earliest-declared ready stage).
fn stable_order(g: &DiGraph<usize, ()>, n: usize) -> Vec<usize> {
    use std::cmp::Reverse;
    let mut indeg = vec![0usize; n];
    for e in g.edge_indices() {
        let (_, b) = g.edge_endpoints(e).expect("edge");
        indeg[g[b]] += 1;
    }
    let mut heap: std::collections::BinaryHeap<Reverse<usize>> =
        (0..n).filter(|&i| indeg[i] == 0).map(Reverse).collect();
    let mut order = Vec::with_capacity(n);
    while let Some(Reverse(i)) = heap.pop() {
        order.push(i);
        for nb in g.neighbors(petgraph::graph::NodeIndex::new(i)) {
            let j = g[nb];
            indeg[j] -= 1;
            if indeg[j] == 0 {
                heap.push(Reverse(j));
            }
        }
    }
    order
}

fn unravel(mut n: usize, axes: &[usize], lens: &[usize]) -> Vec<(usize, usize)> {
    let mut out = vec![(0, 0); axes.len()];
    for k in (0..axes.len()).rev() {
        out[k] = (axes[k], n % lens[k]);
        n /= lens[k];
    }
    out
}

fn node_id(stage: &str, coords: &[(usize, usize)], axes: &[Axis]) -> String {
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
fn node_seed(pipeline_seed: u64, stage: &str, coords: &[(usize, usize)], axes: &[Axis]) -> u64 {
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

fn set_dotted(params: &mut Json, dotted: &str, v: Json) {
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

fn find_cycle(s: &PipelineSpec, start: usize) -> Vec<usize> {
    // Depth-first search from `start` along input edges back to it.
    let pos = |name: &str| s.stages.iter().position(|st| st.name.value == name);
    fn dfs(
        s: &PipelineSpec,
        pos: &dyn Fn(&str) -> Option<usize>,
        cur: usize,
        start: usize,
        path: &mut Vec<usize>,
        seen: &mut Vec<bool>,
    ) -> bool {
        for inp in &s.stages[cur].inputs {
            let Some(up) = pos(&inp.stage.value) else {
                continue;
            };
            if up == start {
                return true;
            }
            if !seen[up] {
                seen[up] = true;
                path.push(up);
                if dfs(s, pos, up, start, path, seen) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    let mut path = vec![start];
    let mut seen = vec![false; s.stages.len()];
    seen[start] = true;
    dfs(s, &pos, start, start, &mut path, &mut seen);
    path
}

fn param_error(
    s: &PipelineSpec,
    st: &crate::spec::StageSpec,
    axes: &[Axis],
    param_axes: &[usize],
    coords: &[(usize, usize)],
    e: &crate::stage::ConfigError,
    more: usize,
) -> SpecError {
    let dotted: String = e
        .path
        .iter()
        .map(|p| match p {
            PathSegment::Key(k) => k.clone(),
            PathSegment::Index(i) => i.to_string(),
        })
        .collect::<Vec<_>>()
        .join(".");
    let id = node_id(&st.name.value, coords, axes);
    let in_node = if coords.is_empty() {
        String::new()
    } else {
        format!(" (node `{id}`)")
    };
    let more = if more > 0 {
        format!("; {more} more node(s) of this stage fail too")
    } else {
        String::new()
    };
    let params_tree = Value::Table(st.params.value.clone());
    // An unknown field: point at its key, in `params` or in the sweep that sets it.
    if e.message.starts_with("unknown field") {
        let key = e.message.split('`').nth(1).unwrap_or_default();
        let mut path = e.path.clone();
        if path.last() != Some(&PathSegment::Key(key.to_string())) {
            path.push(PathSegment::Key(key.to_string()));
        }
        let key_span = match path.as_slice() {
            [PathSegment::Key(k)] => st.params.value.key_span(k),
            [parents @ .., PathSegment::Key(k)] => match params_tree.find(parents) {
                Some((Value::Table(t), _)) => t.key_span(k),
                _ => None,
            },
            _ => None,
        };
        if let Some(span) = key_span {
            return err(
                s,
                span,
                format!(
                    "stage `{}`: unknown parameter `{dotted}` for kind `{}`",
                    st.name.value, st.kind.value
                ),
            )
            .label("not a parameter of this kind")
            .help(e.message.clone());
        }
        for &a in param_axes {
            if let Some(span) = axes[a].points.column_span(&dotted) {
                return err(s, span, format!("stage `{}`: sweep `{}` sets `{dotted}`, which is not a parameter of kind `{}`", st.name.value, axes[a].name, st.kind.value)).label("not a parameter of this kind").help(e.message.clone());
            }
        }
    }
    // Where to point: the parameter in `params`, else the sweep value that set it.
    if let Some((_, Some(span))) = params_tree.find(&e.path) {
        return err(
            s,
            span,
            format!(
                "stage `{}`{in_node}: parameter `{dotted}`: {}",
                st.name.value, e.message
            ),
        )
        .label("invalid value")
        .help(format!(
            "see `sdt kinds {}` for its parameters{more}",
            st.kind.value
        ));
    }
    for &a in param_axes {
        let points = &axes[a].points;
        for (c, col) in points.columns.iter().enumerate() {
            if !dotted.is_empty() && (dotted == *col || dotted.starts_with(&format!("{col}."))) {
                let p = coords.iter().find(|(x, _)| *x == a).map_or(0, |x| x.1);
                let value = &points.rows[p][c];
                let span = value_span(s, &points.column_spans[c], value)
                    .unwrap_or_else(|| points.column_spans[c].clone());
                return err(
                    s,
                    span,
                    format!(
                        "stage `{}`{in_node}: parameter `{dotted}` = {value}: {}",
                        st.name.value, e.message
                    ),
                )
                .label(format!("set by sweep `{}` (point {p})", axes[a].name))
                .help(format!(
                    "see `sdt kinds {}` for its parameters{more}",
                    st.kind.value
                ));
            }
        }
    }
    let what = if dotted.is_empty() {
        String::new()
    } else {
        format!("parameter `{dotted}`: ")
    };
    err(
        s,
        st.params.span.clone(),
        format!("stage `{}`{in_node}: {what}{}", st.name.value, e.message),
    )
    .help(format!(
        "see `sdt kinds {}` for its parameters{more}",
        st.kind.value
    ))
}

/// The span of `value` inside the sweep column declared at `key_span`, when the column is a
/// list that contains it (else `None`: point at the column).
fn value_span(s: &PipelineSpec, key_span: &Span, value: &Json) -> Option<Span> {
    fn find<'a>(
        t: &'a crate::spec::value::Table,
        key_span: &Span,
    ) -> Option<&'a crate::spec::value::Spanned<Value>> {
        for (k, v) in t.iter() {
            if k.span == *key_span {
                return Some(v);
            }
            if let Value::Table(inner) = &v.value
                && let Some(found) = find(inner, key_span)
            {
                return Some(found);
            }
        }
        None
    }
    let doc = crate::spec::value::parse_document(&s.source.text).ok()?;
    let v = find(&doc.value, key_span)?;
    match &v.value {
        Value::Array(items) => items
            .iter()
            .find(|x| x.value.to_json() == *value)
            .map(|x| x.span.clone()),
        _ => Some(v.span.clone()),
    }
}
