//! Pass 2, order: the stage graph, rejected with the cycle named if it is not a DAG, in a
//! topological order that keeps file order wherever dependencies allow.

use super::err;
use crate::spec::{PipelineSpec, SpecError};

/// Stage indices in topological order: the output of [`order`].
pub(super) struct Ordered {
    /// Stage indices (into the spec's stages), dependencies first.
    pub order: Vec<usize>,
}

/// Orders the stages, or names a cycle.
pub(super) fn order(s: &PipelineSpec) -> Result<Ordered, SpecError> {
    let n = s.stages.len();
    // Stage → the stages that take its output, deduplicated.
    let mut out: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (i, st) in s.stages.iter().enumerate() {
        for inp in &st.inputs {
            let up = position(s, &inp.stage.value);
            if !out[up].contains(&i) {
                out[up].push(i);
            }
        }
    }
    let order = stable_order(&out);
    let order: Vec<usize> = match (order.len() == n).then_some(order) {
        Some(order) => order,
        None => {
            // Some stage is on a cycle: the last, in file order, from which one leads back.
            let start = (0..n)
                .rev()
                .find(|&i| find_cycle(s, i).len() > 1)
                .expect("a graph without a topological order has a cycle");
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
/// always taking the earliest-declared ready stage). Shorter than the graph when it has a cycle.
fn stable_order(out: &[Vec<usize>]) -> Vec<usize> {
    use std::cmp::Reverse;
    let n = out.len();
    let mut indeg = vec![0usize; n];
    for targets in out {
        for &b in targets {
            indeg[b] += 1;
        }
    }
    let mut heap: std::collections::BinaryHeap<Reverse<usize>> =
        (0..n).filter(|&i| indeg[i] == 0).map(Reverse).collect();
    let mut order = Vec::with_capacity(n);
    while let Some(Reverse(i)) = heap.pop() {
        order.push(i);
        for &j in &out[i] {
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
