//! Pass 2, order: the stage graph, rejected with the cycle named if it is not a DAG, in a
//! topological order that keeps file order wherever dependencies allow.

use petgraph::graph::DiGraph;

use super::err;
use crate::spec::{PipelineSpec, SpecError};

/// Stage indices in topological order: the output of [`order`].
pub(super) struct Ordered {
    /// Stage indices (into the spec's stages), dependencies first.
    pub order: Vec<usize>,
}

/// Orders the stages, or names a cycle.
pub(super) fn order(s: &PipelineSpec) -> Result<Ordered, SpecError> {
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
    Ok(Ordered { order })
}

/// The index of stage `name` (which validation has checked exists).
pub(super) fn position(s: &PipelineSpec, name: &str) -> usize {
    s.stages
        .iter()
        .position(|st| st.name.value == name)
        .expect("stage names are validated")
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
