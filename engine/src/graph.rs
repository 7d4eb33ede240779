//! A plan's graph — one vertex per stage, or per node — as Graphviz DOT, Mermaid, or text.

use std::fmt::Write as _;

use crate::plan::Plan;

/// How [`render`] writes a graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraphFormat {
    /// Graphviz DOT (`dot -Tsvg`).
    Dot,
    /// A Mermaid flowchart.
    Mermaid,
    /// One line per vertex, then one indented line per input: `← FROM (SLOT)`.
    Text,
}

/// Which vertices a graph has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraphLevel {
    /// One per stage (`×N` for a stage of N nodes); edges are input slots and `foreach`.
    Stages,
    /// One per node; edges are input slots.
    Nodes,
}

struct Vertex {
    id: String,
    name: String,
    kind: String,
    count: usize,
}

struct Edge {
    from: usize,
    to: usize,
    label: String,
}

/// The graph of `plan` in `format`.
pub fn render(plan: &Plan, format: GraphFormat, level: GraphLevel) -> String {
    let (vertices, edges) = match level {
        GraphLevel::Nodes => nodes(plan),
        GraphLevel::Stages => stages(plan),
    };
    let label = |v: &Vertex| {
        let count = if v.count > 1 {
            format!(" ×{}", v.count)
        } else {
            String::new()
        };
        format!("{}\\n{}{count}", v.name, v.kind)
    };
    let mut s = String::new();
    match format {
        GraphFormat::Dot => {
            let _ = write!(
                s,
                "digraph \"{}\" {{\n  rankdir=LR;\n  node [shape=box];\n",
                plan.spec.name
            );
            for v in &vertices {
                let _ = writeln!(
                    s,
                    "  {} [label=\"{}\"];",
                    v.id,
                    label(v).replace('"', "\\\"")
                );
            }
            for e in &edges {
                let (a, b) = (&vertices[e.from].id, &vertices[e.to].id);
                let _ = writeln!(s, "  {a} -> {b} [label=\"{}\"];", e.label);
            }
            s.push_str("}\n");
        }
        GraphFormat::Mermaid => {
            s.push_str("flowchart LR\n");
            for v in &vertices {
                let l = label(v).replace("\\n", "<br/>").replace('"', "#quot;");
                let _ = writeln!(s, "  {}[\"{l}\"]", v.id);
            }
            for e in &edges {
                let (a, b) = (&vertices[e.from].id, &vertices[e.to].id);
                let _ = writeln!(s, "  {a} -->|{}| {b}", e.label);
            }
        }
        GraphFormat::Text => {
            let what = match level {
                GraphLevel::Stages => "stages",
                GraphLevel::Nodes => "nodes",
            };
            let _ = writeln!(s, "pipeline {} ({} {what})", plan.spec.name, vertices.len());
            for (i, v) in vertices.iter().enumerate() {
                let count = if v.count > 1 {
                    format!(" ×{}", v.count)
                } else {
                    String::new()
                };
                let _ = writeln!(s, "{}  {}{count}", v.name, v.kind);
                for e in edges.iter().filter(|e| e.to == i) {
                    let _ = writeln!(s, "  ← {} ({})", vertices[e.from].name, e.label);
                }
            }
        }
    }
    s
}

fn nodes(plan: &Plan) -> (Vec<Vertex>, Vec<Edge>) {
    let mut vertices = Vec::new();
    let mut edges = Vec::new();
    for (i, n) in plan.nodes.iter().enumerate() {
        vertices.push(Vertex {
            id: format!("n{i}"),
            name: n.id.clone(),
            kind: plan.stage_of(i).kind.kind().to_string(),
            count: 1,
        });
        for (slot, ups) in &n.inputs {
            for &u in ups {
                edges.push(Edge {
                    from: u,
                    to: i,
                    label: slot.clone(),
                });
            }
        }
    }
    (vertices, edges)
}

fn stages(plan: &Plan) -> (Vec<Vertex>, Vec<Edge>) {
    let vertices = plan
        .stages
        .iter()
        .enumerate()
        .map(|(i, s)| Vertex {
            id: format!("s{i}"),
            name: s.name.clone(),
            kind: s.kind.kind().to_string(),
            count: s.count,
        })
        .collect();
    let index = |name: &str| {
        plan.stages
            .iter()
            .position(|s| s.name == name)
            .expect("every spec stage is planned")
    };
    let mut edges = Vec::new();
    for st in &plan.spec.stages {
        let to = index(&st.name.value);
        for inp in &st.inputs {
            let label = if inp.gather {
                format!("{}[*]", inp.slot.value)
            } else {
                inp.slot.value.clone()
            };
            edges.push(Edge {
                from: index(&inp.stage.value),
                to,
                label,
            });
        }
        for f in &st.foreach {
            edges.push(Edge {
                from: index(&f.value),
                to,
                label: "foreach".into(),
            });
        }
    }
    (vertices, edges)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{plan_text, register};

    const TEXT: &str = r#"
[pipeline]
name = "g"
[stages.params]
kind = "sweep"
sweep.grid.value = [1, 2]
[stages.src]
kind = "test.source"
foreach = "params"
[stages.total]
kind = "test.sum"
inputs = { xs = "src[*]" }
"#;

    fn plan() -> Plan {
        let mut r = crate::Registry::new();
        register(&mut r);
        plan_text(TEXT, &r)
    }

    #[test]
    fn text_lists_each_vertex_with_its_inputs() {
        let p = plan();
        assert_eq!(
            render(&p, GraphFormat::Text, GraphLevel::Stages),
            "pipeline g (3 stages)\nparams  sweep\nsrc  test.source ×2\n  ← params (foreach)\n\
             total  test.sum\n  ← src (xs[*])\n"
        );
        let nodes = render(&p, GraphFormat::Text, GraphLevel::Nodes);
        assert!(nodes.starts_with("pipeline g (4 nodes)\n"), "{nodes}");
        assert!(
            nodes.ends_with("total  test.sum\n  ← src[params=0] (xs)\n  ← src[params=1] (xs)\n"),
            "{nodes}"
        );
    }

    #[test]
    fn dot_and_mermaid_have_every_edge() {
        let p = plan();
        let dot = render(&p, GraphFormat::Dot, GraphLevel::Stages);
        assert!(dot.starts_with("digraph \"g\""), "{dot}");
        assert_eq!(dot.matches(" -> ").count(), 2, "{dot}");
        assert!(
            dot.contains("s1 [label=\"src\\ntest.source ×2\"];"),
            "{dot}"
        );
        let m = render(&p, GraphFormat::Mermaid, GraphLevel::Nodes);
        // Node edges are input slots only (`foreach` binds no input): the two `xs`.
        assert_eq!(m.matches("-->|xs|").count(), 2, "{m}");
        assert_eq!(m.matches("-->|").count(), 2, "{m}");
        assert!(m.contains("n3[\"total<br/>test.sum\"]"), "{m}");
    }
}
