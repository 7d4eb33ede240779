//! What a release is made of, found in the plan by the type of artifact each node makes: 2D
//! frames, volumes, projections (one sequence each) and splits.

use std::collections::VecDeque;

use crate::Error;
use crate::artifact::ArtifactReader;
use crate::cache::Cache;
use crate::explain::resolve;
use crate::key::{Digest, Key};
use crate::plan::{NodeIdx, Plan};
use crate::schema;

/// What a node's artifact is to a release.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// 2D frames `[t, z, r]`.
    Frames,
    /// A lazy or voxel volume.
    Volume,
    /// Projections: one sequence.
    Projections,
    /// An evaluation split.
    Split,
}

/// The role of node `n`, from the type of artifact it makes.
pub fn role(plan: &Plan, n: NodeIdx) -> Option<Role> {
    let t = plan.nodes[n].output;
    [
        (schema::frames::TYPE, Role::Frames),
        (schema::volume::TYPE, Role::Volume),
        (schema::projections::TYPE, Role::Projections),
        (schema::split::TYPE, Role::Split),
    ]
    .into_iter()
    .find_map(|(ty, role)| (ty == t).then_some(role))
}

/// The stages whose nodes a release needs computed (running them runs everything upstream).
pub fn release_stages(plan: &Plan) -> Vec<String> {
    plan.stages
        .iter()
        .filter(|s| (s.first..s.first + s.count).any(|n| role(plan, n).is_some()))
        .map(|s| s.name.clone())
        .collect()
}

/// One node's artifact, with the name of the group it is released as.
#[derive(Debug, Clone)]
pub struct Source {
    /// The node.
    pub node: NodeIdx,
    /// Its id.
    pub id: String,
    /// Its stage kind.
    pub kind: String,
    /// The group name (`params0_variant1`).
    pub name: String,
    /// Its key.
    pub key: Key,
    /// Its artifact's content digest.
    pub digest: Digest,
    /// The artifact.
    pub artifact: ArtifactReader,
}

/// One released sequence: a projection node and what it was made from.
#[derive(Debug, Clone)]
pub struct Sequence {
    /// The projections.
    pub projections: Source,
    /// Index into [`Inputs::frames`] of the 2D frames it came from (`None` for imported volumes).
    pub frames: Option<usize>,
    /// Index into [`Inputs::volumes`] of the volume it projects.
    pub volume: Option<usize>,
}

/// Everything a release reads.
#[derive(Debug, Clone)]
pub struct Inputs {
    /// Frames artifacts, in plan order.
    pub frames: Vec<Source>,
    /// The volumes that were projected, in plan order.
    pub volumes: Vec<Source>,
    /// Sequences, in plan order.
    pub sequences: Vec<Sequence>,
    /// Splits, in plan order.
    pub splits: Vec<Source>,
}

/// Group names for `nodes`: the sweep coordinates (`params3_variant1`), prefixed with the stage
/// name when the nodes come from more than one stage; the stage name alone without coordinates.
pub fn group_names(plan: &Plan, nodes: &[NodeIdx]) -> Vec<String> {
    let mut stages: Vec<usize> = nodes.iter().map(|&n| plan.nodes[n].stage).collect();
    stages.sort_unstable();
    stages.dedup();
    let several = stages.len() > 1;
    nodes
        .iter()
        .map(|&n| {
            let coords: Vec<String> = plan
                .named_coords(n)
                .into_iter()
                .map(|(axis, i)| format!("{axis}{i}"))
                .collect();
            let stage = &plan.stage_of(n).name;
            match (coords.is_empty(), several) {
                (true, _) => stage.clone(),
                (false, false) => coords.join("_"),
                (false, true) => format!("{stage}_{}", coords.join("_")),
            }
        })
        .collect()
}

/// The nearest upstream node (breadth first, slots in name order) with role `want`.
fn nearest_upstream(plan: &Plan, from: NodeIdx, want: Role) -> Option<NodeIdx> {
    let mut seen = vec![false; plan.nodes.len()];
    let mut queue: VecDeque<NodeIdx> = VecDeque::new();
    queue.push_back(from);
    seen[from] = true;
    while let Some(n) = queue.pop_front() {
        if n != from && role(plan, n) == Some(want) {
            return Some(n);
        }
        for (_, ups) in &plan.nodes[n].inputs {
            for &u in ups {
                if !std::mem::replace(&mut seen[u], true) {
                    queue.push_back(u);
                }
            }
        }
    }
    None
}

/// Finds the release's nodes in `plan` and opens their artifacts in `cache`. Every one must be
/// computed (run the pipeline first).
pub fn gather(plan: &Plan, cache: &Cache) -> Result<Inputs, Error> {
    let of_role = |r: Role| -> Vec<NodeIdx> {
        (0..plan.nodes.len())
            .filter(|&n| role(plan, n) == Some(r))
            .collect()
    };
    let frame_nodes = of_role(Role::Frames);
    let project_nodes = of_role(Role::Projections);
    let split_nodes = of_role(Role::Split);
    if frame_nodes.is_empty() && project_nodes.is_empty() {
        let kinds: Vec<&str> = plan.stages.iter().map(|s| s.kind.kind()).collect();
        return Err(Error::User(format!(
            "pipeline `{}` has nothing to release: it has no `simulate`, `import` or `project` \
             stage (its kinds: {})",
            plan.spec.name,
            kinds.join(", ")
        )));
    }
    // The volume each sequence projects, once each.
    let mut volume_nodes: Vec<NodeIdx> = Vec::new();
    let mut links = Vec::new();
    for &p in &project_nodes {
        let v = nearest_upstream(plan, p, Role::Volume);
        // Imported voxel volumes have no 2D frames; every other volume does.
        let f = nearest_upstream(plan, p, Role::Frames);
        if f.is_none() && v.is_none_or(|v| plan.stage_of(v).kind.kind() != "import") {
            return Err(Error::User(format!(
                "node {} has no `simulate` or `import` node upstream: a release needs the 2D \
                 frames of every sequence",
                plan.nodes[p].id
            )));
        }
        if let Some(v) = v
            && !volume_nodes.contains(&v)
        {
            volume_nodes.push(v);
        }
        links.push((p, f, v));
    }
    volume_nodes.sort_unstable();

    let all: Vec<NodeIdx> = frame_nodes
        .iter()
        .chain(&volume_nodes)
        .chain(&project_nodes)
        .chain(&split_nodes)
        .copied()
        .collect();
    let resolved = resolve(plan, cache, &plan.closure(&all));
    let open = |nodes: &[NodeIdx]| -> Result<Vec<Source>, Error> {
        let names = group_names(plan, nodes);
        nodes
            .iter()
            .zip(names)
            .map(|(&n, name)| {
                let id = &plan.nodes[n].id;
                let (Some(key), Some(digest)) = (resolved.keys[n], resolved.digests[n]) else {
                    return Err(Error::User(format!(
                        "node {id} has no artifact in {}: run the pipeline first (`sdt release` \
                         does, unless it failed)",
                        cache.root().display()
                    )));
                };
                Ok(Source {
                    node: n,
                    id: id.clone(),
                    kind: plan.stage_of(n).kind.kind().to_string(),
                    name,
                    key,
                    digest,
                    artifact: cache.open_artifact(&key)?,
                })
            })
            .collect()
    };
    let frames = open(&frame_nodes)?;
    let volumes = open(&volume_nodes)?;
    let projections = open(&project_nodes)?;
    let mut splits = open(&split_nodes)?;
    // Splits are named by stage: `splits/split`, or `splits/split_seed1` under a sweep.
    for s in &mut splits {
        let stage = &plan.stage_of(s.node).name;
        let coords: Vec<String> = plan
            .named_coords(s.node)
            .into_iter()
            .map(|(axis, i)| format!("{axis}{i}"))
            .collect();
        s.name = if coords.is_empty() {
            stage.clone()
        } else {
            format!("{stage}_{}", coords.join("_"))
        };
    }
    let sequences = projections
        .into_iter()
        .zip(links)
        .map(|(projections, (_, f, v))| Sequence {
            projections,
            frames: f.map(|f| frame_nodes.iter().position(|&x| x == f).expect("listed")),
            volume: v.map(|v| volume_nodes.iter().position(|&x| x == v).expect("listed")),
        })
        .collect();
    Ok(Inputs {
        frames,
        volumes,
        sequences,
        splits,
    })
}
