//! The pipeline's stage graph, laid out in layers and drawn as SVG (no script, no library from
//! the network), with its Mermaid text for copying.
//!
//! ## Design
//! A small Sugiyama layout: stages are put in layers by their longest path from a source; an
//! edge that skips layers runs through one *lane* per source stage in each layer it crosses
//! (edges from one stage share their lane until they leave it, so a stage read by many later
//! stages draws one line down the page, not many); the order within each layer is improved by
//! barycentre sweeps; x positions are pulled towards their neighbours' mean while keeping the
//! order and a minimum gap.

use std::fmt::Write as _;

use super::html::esc;
use super::{Context, Section};
use crate::Error;
use crate::plan::Plan;

/// How an edge binds its upstream stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Binding {
    /// One upstream node per node (`"stage"`).
    Mapped,
    /// Every upstream node (`"stage[*]"`).
    Gathered,
    /// The sweep a stage fans out over (`foreach`).
    Foreach,
}

/// The stages and the edges between them.
#[derive(Debug, Clone)]
pub struct StageGraph {
    /// Per stage: name, kind, number of nodes.
    pub stages: Vec<(String, String, usize)>,
    /// `(from, to, slot labels, binding)`, stage indices into `stages`.
    pub edges: Vec<(usize, usize, String, Binding)>,
}

impl StageGraph {
    /// The stage graph of a plan (stages in the plan's topological order).
    pub fn of(plan: &Plan) -> Self {
        let stages: Vec<(String, String, usize)> = plan
            .stages
            .iter()
            .map(|s| (s.name.clone(), s.kind.kind().to_string(), s.count))
            .collect();
        let index = |name: &str| plan.stages.iter().position(|s| s.name == name);
        let mut edges: Vec<(usize, usize, String, Binding)> = Vec::new();
        let mut add = |from: usize, to: usize, label: String, b: Binding| match edges
            .iter_mut()
            .find(|e| e.0 == from && e.1 == to && e.3 == b)
        {
            Some(e) => {
                e.2.push_str(", ");
                e.2.push_str(&label);
            }
            None => edges.push((from, to, label, b)),
        };
        for st in &plan.spec.stages {
            let Some(to) = index(&st.name.value) else {
                continue;
            };
            for inp in &st.inputs {
                if let Some(from) = index(&inp.stage.value) {
                    let b = if inp.gather {
                        Binding::Gathered
                    } else {
                        Binding::Mapped
                    };
                    add(from, to, inp.slot.value.clone(), b);
                }
            }
            for f in &st.foreach {
                if let Some(from) = index(&f.value) {
                    add(from, to, "foreach".into(), Binding::Foreach);
                }
            }
        }
        Self { stages, edges }
    }

    /// The graph as Mermaid flowchart text.
    pub fn mermaid(&self) -> String {
        let mut s = String::from("flowchart TD\n");
        for (i, (name, kind, count)) in self.stages.iter().enumerate() {
            let count = if *count > 1 {
                format!(" ×{count}")
            } else {
                String::new()
            };
            let _ = writeln!(s, "  s{i}[\"{name}<br/><small>{kind}{count}</small>\"]");
        }
        for (a, b, label, binding) in &self.edges {
            let arrow = match binding {
                Binding::Mapped => "-->",
                Binding::Gathered => "==>",
                Binding::Foreach => "-.->",
            };
            let _ = writeln!(s, "  s{a} {arrow}|{label}| s{b}");
        }
        s
    }
}

/// One item of a layer: a stage, or the lane of a source stage's long edges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Item {
    Stage(usize),
    Lane(usize),
}

const BOX_H: f64 = 44.0;
const LAYER_GAP: f64 = 40.0;
const GAP: f64 = 26.0;
const LANE_W: f64 = 10.0;
const MARGIN: f64 = 16.0;

/// The layout: per layer its items in order, and every item's centre x.
struct Layout {
    layers: Vec<Vec<Item>>,
    x: std::collections::HashMap<(usize, Item), f64>,
    widths: Vec<f64>,
    layer_of: Vec<usize>,
    width: f64,
}

fn text_width(s: &str, px: f64) -> f64 {
    s.chars().count() as f64 * px * 0.6
}

fn box_width(stage: &(String, String, usize)) -> f64 {
    let sub = subtitle(stage);
    (text_width(&stage.0, 13.0) * 1.08)
        .max(text_width(&sub, 11.0))
        .max(70.0)
        + 22.0
}

fn subtitle((_, kind, count): &(String, String, usize)) -> String {
    if *count > 1 {
        format!("{kind} · {count} nodes")
    } else {
        kind.clone()
    }
}

fn layout(g: &StageGraph) -> Layout {
    let n = g.stages.len();
    let mut layer_of = vec![0usize; n];
    // Stages are in topological order: one pass gives the longest path.
    for to in 0..n {
        for e in g.edges.iter().filter(|e| e.1 == to) {
            layer_of[to] = layer_of[to].max(layer_of[e.0] + 1);
        }
    }
    let depth = layer_of.iter().copied().max().map_or(0, |d| d + 1);
    let mut layers: Vec<Vec<Item>> = vec![Vec::new(); depth];
    for (s, &l) in layer_of.iter().enumerate() {
        layers[l].push(Item::Stage(s));
    }
    // A source's lane runs from the layer after it to the layer before its farthest long edge.
    for s in 0..n {
        let reach = g
            .edges
            .iter()
            .filter(|e| e.0 == s && layer_of[e.1] > layer_of[s] + 1)
            .map(|e| layer_of[e.1] - 1)
            .max();
        if let Some(last) = reach {
            for layer in layers.iter_mut().take(last + 1).skip(layer_of[s] + 1) {
                layer.push(Item::Lane(s));
            }
        }
    }
    // Neighbours of an item in the layer above (`up`) or below.
    let neighbours = |layers: &Vec<Vec<Item>>, l: usize, it: Item, up: bool| -> Vec<Item> {
        let other = if up { l.checked_sub(1) } else { Some(l + 1) };
        let Some(o) = other.filter(|&o| o < layers.len()) else {
            return Vec::new();
        };
        layers[o]
            .iter()
            .copied()
            .filter(|&x| {
                let (a, b) = if up { (x, it) } else { (it, x) };
                connected(g, &layer_of, a, b, if up { o } else { l })
            })
            .collect()
    };
    for sweep in 0..8 {
        let up = sweep % 2 == 0;
        let order: Vec<usize> = if up {
            (1..depth).collect()
        } else {
            (0..depth.saturating_sub(1)).rev().collect()
        };
        for l in order {
            let other = if up { l - 1 } else { l + 1 };
            let pos = |it: Item| layers[other].iter().position(|&x| x == it).unwrap_or(0) as f64;
            let mut keyed: Vec<(f64, usize, Item)> = layers[l]
                .iter()
                .enumerate()
                .map(|(i, &it)| {
                    let nb = neighbours(&layers, l, it, up);
                    let bary = if nb.is_empty() {
                        i as f64
                    } else {
                        nb.iter().map(|&x| pos(x)).sum::<f64>() / nb.len() as f64
                    };
                    (bary, i, it)
                })
                .collect();
            keyed.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            layers[l] = keyed.into_iter().map(|k| k.2).collect();
        }
    }
    let widths: Vec<f64> = g.stages.iter().map(box_width).collect();
    let w_of = |it: Item| match it {
        Item::Stage(s) => widths[s],
        Item::Lane(_) => LANE_W,
    };
    // Packed, then pulled towards the neighbours' mean with the order and gaps kept.
    let mut x: std::collections::HashMap<(usize, Item), f64> = std::collections::HashMap::new();
    for (l, items) in layers.iter().enumerate() {
        let mut at = 0.0;
        for &it in items {
            x.insert((l, it), at + w_of(it) / 2.0);
            at += w_of(it) + GAP;
        }
    }
    for _ in 0..12 {
        for l in 0..depth {
            let items = layers[l].clone();
            let want: Vec<f64> = items
                .iter()
                .map(|&it| {
                    let mut nb: Vec<f64> = Vec::new();
                    for (up, o) in [(true, l.wrapping_sub(1)), (false, l + 1)] {
                        if o < depth {
                            nb.extend(neighbours(&layers, l, it, up).iter().map(|&y| x[&(o, y)]));
                        }
                    }
                    if nb.is_empty() {
                        x[&(l, it)]
                    } else {
                        nb.iter().sum::<f64>() / nb.len() as f64
                    }
                })
                .collect();
            let sep = |a: Item, b: Item| (w_of(a) + w_of(b)) / 2.0 + GAP;
            let mut fwd = want.clone();
            for i in 1..items.len() {
                fwd[i] = fwd[i].max(fwd[i - 1] + sep(items[i - 1], items[i]));
            }
            let mut back = want.clone();
            for i in (0..items.len().saturating_sub(1)).rev() {
                back[i] = back[i].min(back[i + 1] - sep(items[i], items[i + 1]));
            }
            let mut placed: Vec<f64> = fwd.iter().zip(&back).map(|(a, b)| (a + b) / 2.0).collect();
            for i in 1..items.len() {
                placed[i] = placed[i].max(placed[i - 1] + sep(items[i - 1], items[i]));
            }
            for (i, &it) in items.iter().enumerate() {
                x.insert((l, it), placed[i]);
            }
        }
    }
    let lo = layers
        .iter()
        .enumerate()
        .flat_map(|(l, items)| items.iter().map(move |&it| (l, it)))
        .map(|(l, it)| x[&(l, it)] - w_of(it) / 2.0)
        .fold(f64::INFINITY, f64::min);
    let hi = layers
        .iter()
        .enumerate()
        .flat_map(|(l, items)| items.iter().map(move |&it| (l, it)))
        .map(|(l, it)| x[&(l, it)] + w_of(it) / 2.0)
        .fold(f64::NEG_INFINITY, f64::max);
    let shift = MARGIN - if lo.is_finite() { lo } else { 0.0 };
    x.values_mut().for_each(|v| *v += shift);
    Layout {
        layers,
        x,
        widths,
        layer_of,
        width: if hi.is_finite() { hi - lo } else { 0.0 } + 2.0 * MARGIN,
    }
}

/// Whether item `a` (layer `la`) connects to item `b` in the next layer.
fn connected(g: &StageGraph, layer_of: &[usize], a: Item, b: Item, la: usize) -> bool {
    match (a, b) {
        (Item::Stage(s), Item::Stage(t)) => g.edges.iter().any(|e| e.0 == s && e.1 == t),
        (Item::Stage(s), Item::Lane(u)) => s == u,
        (Item::Lane(u), Item::Lane(v)) => u == v,
        (Item::Lane(u), Item::Stage(t)) => g
            .edges
            .iter()
            .any(|e| e.0 == u && e.1 == t && layer_of[t] == la + 1),
    }
}

fn layer_y(l: usize) -> f64 {
    MARGIN + l as f64 * (BOX_H + LAYER_GAP)
}

/// The graph as an SVG document; `state[s]` is the CSS class of stage `s` (`cached`, `partial`,
/// `missing`).
pub fn svg(g: &StageGraph, state: &[&str]) -> String {
    let lay = layout(g);
    let depth = lay.layers.len();
    let legend_h = 34.0;
    let height = layer_y(depth) - LAYER_GAP + MARGIN + legend_h;
    let width = lay.width.max(520.0);
    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" font-family="DejaVu Sans, Arial, sans-serif">
<title>Pipeline stages</title>
<defs><marker id="arrow" viewBox="0 0 10 10" refX="9" refY="5" markerWidth="7" markerHeight="7" orient="auto-start-reverse"><path d="M0,0 L10,5 L0,10 z" fill="#5b6475"/></marker></defs>
<style>
.box {{ stroke: #5b6475; stroke-width: 1.2; }}
.cached {{ fill: #e3efe6; }} .partial {{ fill: #fff1d6; }} .missing {{ fill: #ffffff; stroke-dasharray: 4 3; }}
.edge {{ fill: none; stroke: #5b6475; stroke-width: 1.3; }}
.edge.gathered {{ stroke-width: 2.6; }} .edge.foreach {{ stroke-dasharray: 5 4; }}
.name {{ font-size: 13px; font-weight: bold; fill: #1d2330; }}
.sub {{ font-size: 11px; fill: #4a5365; }}
.slot {{ font-size: 10px; fill: #4a5365; paint-order: stroke; stroke: #ffffff; stroke-width: 3px; }}
.legend {{ font-size: 11px; fill: #4a5365; }}
</style>
"##,
        w = width,
        h = height
    );
    let centre = |l: usize, it: Item| lay.x[&(l, it)];
    // Edges first, under the boxes.
    for (a, b, label, binding) in &g.edges {
        let (la, lb) = (lay.layer_of[*a], lay.layer_of[*b]);
        let mut pts: Vec<(f64, f64)> = vec![(centre(la, Item::Stage(*a)), layer_y(la) + BOX_H)];
        for l in la + 1..lb {
            let x = centre(l, Item::Lane(*a));
            pts.push((x, layer_y(l)));
            pts.push((x, layer_y(l) + BOX_H));
        }
        let end = (centre(lb, Item::Stage(*b)), layer_y(lb) - 2.0);
        pts.push(end);
        let mut d = format!("M{:.1},{:.1}", pts[0].0, pts[0].1);
        for w in pts.windows(2) {
            let ((x0, y0), (x1, y1)) = (w[0], w[1]);
            if (x0 - x1).abs() < 0.5 {
                let _ = write!(d, " L{x1:.1},{y1:.1}");
            } else {
                let my = (y0 + y1) / 2.0;
                let _ = write!(d, " C{x0:.1},{my:.1} {x1:.1},{my:.1} {x1:.1},{y1:.1}");
            }
        }
        let class = match binding {
            Binding::Mapped => "edge",
            Binding::Gathered => "edge gathered",
            Binding::Foreach => "edge foreach",
        };
        let _ = writeln!(
            s,
            r#"<path class="{class}" d="{d}" marker-end="url(#arrow)"><title>{} → {} ({})</title></path>"#,
            esc(&g.stages[*a].0),
            esc(&g.stages[*b].0),
            esc(label)
        );
        let (px, py) = pts[pts.len() - 2];
        let lx = (px + end.0) / 2.0 + 4.0;
        let ly = (py + end.1) / 2.0 + 3.0;
        let shown = if *binding == Binding::Gathered {
            format!("{label} [*]")
        } else {
            label.clone()
        };
        let _ = writeln!(
            s,
            r#"<text class="slot" x="{lx:.1}" y="{ly:.1}">{}</text>"#,
            esc(&shown)
        );
    }
    for (l, items) in lay.layers.iter().enumerate() {
        for &it in items {
            let Item::Stage(st) = it else { continue };
            let w = lay.widths[st];
            let cx = centre(l, it);
            let (x, y) = (cx - w / 2.0, layer_y(l));
            let class = state.get(st).copied().unwrap_or("missing");
            let _ = writeln!(
                s,
                r#"<g class="stage"><rect class="box {class}" x="{x:.1}" y="{y:.1}" width="{w:.1}" height="{BOX_H}" rx="6"/><text class="name" x="{cx:.1}" y="{:.1}" text-anchor="middle">{}</text><text class="sub" x="{cx:.1}" y="{:.1}" text-anchor="middle">{}</text></g>"#,
                y + 19.0,
                esc(&g.stages[st].0),
                y + 35.0,
                esc(&subtitle(&g.stages[st]))
            );
        }
    }
    // Legend.
    let y = height - legend_h + 12.0;
    let mut x = MARGIN;
    for (class, label) in [
        ("cached", "all nodes cached"),
        ("partial", "some cached"),
        ("missing", "none cached"),
    ] {
        let _ = writeln!(
            s,
            r#"<rect class="box {class}" x="{x:.1}" y="{:.1}" width="18" height="12" rx="2"/><text class="legend" x="{:.1}" y="{:.1}">{label}</text>"#,
            y - 10.0,
            x + 24.0,
            y
        );
        x += 24.0 + text_width(label, 11.0) + 18.0;
    }
    for (class, label) in [
        ("edge", "one to one"),
        ("edge gathered", "gathers all [*]"),
        ("edge foreach", "foreach"),
    ] {
        let _ = writeln!(
            s,
            r#"<path class="{class}" d="M{x:.1},{:.1} h26"/><text class="legend" x="{:.1}" y="{:.1}">{label}</text>"#,
            y - 4.0,
            x + 32.0,
            y
        );
        x += 32.0 + text_width(label, 11.0) + 18.0;
    }
    s.push_str("</svg>\n");
    s
}

/// The section.
pub struct PipelineGraph;

impl Section for PipelineGraph {
    fn id(&self) -> &'static str {
        "pipeline"
    }

    fn title(&self) -> &'static str {
        "Pipeline"
    }

    fn render(&self, cx: &mut Context<'_>) -> Result<Option<String>, Error> {
        let g = StageGraph::of(cx.plan);
        let state: Vec<&str> = cx
            .plan
            .stages
            .iter()
            .map(|st| {
                let have = (st.first..st.first + st.count)
                    .filter(|&n| cx.artifacts[n].is_some())
                    .count();
                if have == st.count {
                    "cached"
                } else if have > 0 {
                    "partial"
                } else {
                    "missing"
                }
            })
            .collect();
        let svg = svg(&g, &state);
        let fig = cx.figure(
            "pipeline",
            Ok(svg),
            "the pipeline's stages and how they feed each other",
            &format!(
                "<b>The pipeline's {} stages</b> ({} nodes), each with its kind and node count, \
                 top to bottom in dependency order. A thin arrow binds one upstream node per node; \
                 a thick one gathers every node of its stage; a dashed one is the sweep a stage \
                 fans out over. Labels name the input slots. Fill: whether the stage's artifacts \
                 are in the cache.",
                g.stages.len(),
                cx.plan.nodes.len()
            ),
        );
        let mermaid = g.mermaid();
        Ok(Some(format!(
            "{fig}<details><summary>Mermaid text of this graph</summary><pre>{}</pre></details>\n\
             <details><summary>The pipeline file <code>{}</code></summary><pre>{}</pre></details>\n",
            esc(&mermaid),
            esc(&cx.plan.spec.source.name),
            esc(&cx.plan.spec.source.text)
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain() -> StageGraph {
        // a → b → c → d, a ⇒ d (skips two layers), b ⇒ d.
        let st = |n: &str| (n.to_string(), "k".to_string(), 1);
        StageGraph {
            stages: vec![st("a"), st("b"), st("c"), st("d")],
            edges: vec![
                (0, 1, "x".into(), Binding::Mapped),
                (1, 2, "x".into(), Binding::Mapped),
                (2, 3, "x".into(), Binding::Mapped),
                (0, 3, "y".into(), Binding::Gathered),
                (1, 3, "z".into(), Binding::Foreach),
            ],
        }
    }

    #[test]
    fn layers_follow_the_longest_path_and_long_edges_run_in_lanes() {
        let lay = layout(&chain());
        assert_eq!(lay.layer_of, vec![0, 1, 2, 3]);
        assert!(lay.layers[1].contains(&Item::Lane(0)));
        assert!(lay.layers[2].contains(&Item::Lane(0)));
        assert!(lay.layers[2].contains(&Item::Lane(1)));
        assert!(!lay.layers[3].iter().any(|i| matches!(i, Item::Lane(_))));
        // Items of a layer never overlap.
        for (l, items) in lay.layers.iter().enumerate() {
            for w in items.windows(2) {
                assert!(lay.x[&(l, w[1])] > lay.x[&(l, w[0])] + LANE_W, "layer {l}");
            }
        }
    }

    #[test]
    fn the_svg_is_well_formed_and_names_every_stage_and_slot() {
        let g = chain();
        let svg = svg(&g, &["cached", "partial", "missing", "cached"]);
        assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\""));
        for t in ["<title>a → d (y)</title>", ">y [*]<", ">z<", ">d<"] {
            assert!(svg.contains(t), "{t} missing");
        }
        assert_eq!(svg.matches("<g class=\"stage\">").count(), 4);
        assert_eq!(svg.matches("<path class=\"edge").count(), 5 + 3);
        let m = g.mermaid();
        assert!(
            m.contains("s0 ==>|y| s3") && m.contains("s1 -.->|z| s3"),
            "{m}"
        );
    }
}
