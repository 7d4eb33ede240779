//! The dataset: the sweep table, 2D frames over time and across the sweep, sample radiographs of
//! each family, and the split as a picture.

use std::fmt::Write as _;

use ndarray::{Array2, Array3, Axis};
use sdt_plot::{
    CategoricalMaps, Category, Colormap, ColourScale, Extent, Figure, ImagePanels, Panel, Rgb,
};
use sdt_xray::Output;

use super::html::{Cell, Table, esc, sig};
use super::{Context, Section};
use crate::Error;
use crate::artifact::ArtifactReader;
use crate::plan::NodeIdx;
use crate::schema;
use crate::schema::frames::Frames;
use crate::schema::projections::Projections;
use crate::schema::split::{Split, role};

/// Views shown per family, at these angles (degrees; each the nearest view).
const STRIP_ANGLES: [f64; 4] = [0.0, 45.0, 90.0, 135.0];
/// Frames of one sequence shown over time.
const TIME_FRAMES: usize = 5;
/// Sequences shown across the sweep.
const SWEEP_FRAMES: usize = 6;
/// Most distinct split patterns drawn.
const MAX_PATTERNS: usize = 12;

/// The dataset section.
pub struct Dataset;

impl Section for Dataset {
    fn id(&self) -> &'static str {
        "dataset"
    }

    fn title(&self) -> &'static str {
        "Dataset"
    }

    fn render(&self, cx: &mut Context<'_>) -> Result<Option<String>, Error> {
        // Readers of their own, so that the sections' context stays free to write figures.
        let readers: Vec<(NodeIdx, ArtifactReader)> = cx
            .of_type(schema::projections::TYPE)
            .into_iter()
            .map(|(n, a)| (n, a.clone()))
            .collect();
        let sequences: Vec<(NodeIdx, Projections<'_>)> = readers
            .iter()
            .map(|(n, a)| Ok((*n, Projections::open(a)?)))
            .collect::<Result<_, Error>>()?;
        let frame_nodes: Vec<NodeIdx> = cx
            .of_type(schema::frames::TYPE)
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        if sequences.is_empty() && frame_nodes.is_empty() {
            return Ok(None);
        }
        let held_out = held_out_ids(cx)?;
        let mut h = String::new();
        if let Some((_, p)) = sequences.first() {
            let [nt, nv, rows, cols] = p.shape()?;
            let g = p.attrs.grid;
            let mut variants: Vec<String> = Vec::new();
            for (_, q) in &sequences {
                let v = q.attrs.variant.clone().unwrap_or_default();
                if !variants.contains(&v) {
                    variants.push(v);
                }
            }
            let fact = format!(
                "{} sequences ({} famil{}: {}) × {nt} frames × {nv} views of {cols} × {rows} \
                 pixels, from volumes of {} × {} × {} voxels",
                sequences.len(),
                variants.len(),
                if variants.len() == 1 { "y" } else { "ies" },
                esc(&variants.join(", ")),
                g.nx,
                g.ny,
                g.nz
            );
            let _ = writeln!(h, "<p>{fact}.</p>");
            cx.facts.push(("Dataset".into(), fact));
        }
        h.push_str(&sweep_table(cx, &sequences, &held_out)?.render());
        // Only the frames shown are read: the first sequence's, and a few across the sweep.
        let read = |cx: &Context<'_>, n: NodeIdx| -> Result<(NodeIdx, Frames), Error> {
            let a = cx.artifacts[n]
                .as_ref()
                .expect("of_type lists cached nodes");
            Ok((n, Frames::read_density(a)?))
        };
        if let Some(&first) = frame_nodes.first() {
            let f = read(cx, first)?;
            h.push_str(&frames_over_time(cx, &f));
        }
        if frame_nodes.len() > 1 {
            let picked: Vec<(NodeIdx, Frames)> = spread(frame_nodes.len(), SWEEP_FRAMES)
                .into_iter()
                .map(|i| read(cx, frame_nodes[i]))
                .collect::<Result<_, Error>>()?;
            h.push_str(&frames_across_sweep(cx, &picked, frame_nodes.len()));
        }
        h.push_str(&radiographs(cx, &sequences)?);
        Ok(Some(h))
    }
}

/// The ids of the sequences some split holds out.
fn held_out_ids(cx: &Context<'_>) -> Result<Vec<String>, Error> {
    let mut out = Vec::new();
    for (_, a) in cx.of_type(schema::split::TYPE) {
        let s = Split::read(a)?;
        out.extend(
            s.sequences()
                .iter()
                .filter(|q| q.held_out)
                .map(|q| q.id.clone()),
        );
    }
    Ok(out)
}

/// One row per sequence: its sweep coordinates and values, physics, acquisition and role.
fn sweep_table(
    cx: &Context<'_>,
    sequences: &[(NodeIdx, Projections<'_>)],
    held_out: &[String],
) -> Result<Table, Error> {
    // The sweep columns: every (axis, column) of the nodes' sweep points, in first-seen order.
    let mut columns: Vec<(String, String)> = Vec::new();
    for (n, _) in sequences {
        for (axis, row) in cx.plan.point_values(*n) {
            for c in row.keys() {
                let col = (axis.clone(), c.clone());
                if !columns.contains(&col) {
                    columns.push(col);
                }
            }
        }
    }
    let mut labels: Vec<Cell> = vec![Cell::text("sequence")];
    labels.extend(columns.iter().map(|(a, c)| {
        Cell::html(format!(
            "{} <span class=\"muted\">{}</span>",
            esc(c),
            esc(a)
        ))
    }));
    labels.extend(
        ["g", "A", "a₀", "frames", "time span", "noise", "split"]
            .into_iter()
            .map(Cell::right),
    );
    let mut t = Table::new()
        .class("compact")
        .caption(
            "<b>The sweep.</b> One row per sequence (a <code>project</code> node): its sweep \
             point's values as the pipeline file gives them (column, then its sweep), the \
             physical parameters the data were made with (gravity g, Atwood number A, initial \
             amplitude a₀), its frames and its detector noise.",
        )
        .head(labels);
    for (n, p) in sequences {
        let values = cx.plan.point_values(*n);
        let id = &p.attrs.sequence.id;
        let mut row = vec![Cell::html(cx.artifact_link(*n, id))];
        for (axis, c) in &columns {
            let v = values.get(axis).and_then(|r| r.get(c));
            row.push(match v {
                Some(serde_json::Value::Number(x)) => {
                    Cell::right(x.as_f64().map_or_else(|| x.to_string(), sig))
                }
                Some(serde_json::Value::String(s)) => Cell::text(s),
                Some(other) => Cell::text(other.to_string()),
                None => Cell::text(""),
            });
        }
        let phys = p.attrs.physical;
        let ph = |f: fn(&schema::PhysicalParams) -> f64| {
            phys.as_ref()
                .map_or(Cell::right("—"), |x| Cell::right(sig(f(x))))
        };
        row.push(ph(|x| x.gravity));
        row.push(ph(|x| x.atwood));
        row.push(ph(|x| x.amplitude));
        let time = p.time()?;
        row.push(Cell::right(time.len().to_string()));
        row.push(Cell::right(match (time.first(), time.last()) {
            (Some(a), Some(b)) => format!("{} – {}", sig(*a), sig(*b)),
            _ => "—".into(),
        }));
        row.push(Cell::right(noise_name(&p.attrs.project_params.noise)));
        row.push(if held_out.contains(id) {
            Cell::right("held out").class("bad")
        } else {
            Cell::right("training").class("dim")
        });
        t.row(row);
    }
    Ok(t)
}

fn noise_name(n: &sdt_xray::NoiseModel) -> String {
    match n {
        sdt_xray::NoiseModel::None => "none".into(),
        sdt_xray::NoiseModel::Poisson { i0 } => format!("Poisson, I₀ = {}", sig(*i0)),
        sdt_xray::NoiseModel::Gaussian { sigma } => format!("Gaussian, σ = {}", sig(*sigma)),
    }
}

/// `k` indices spread evenly over `0..n` (first and last included).
fn spread(n: usize, k: usize) -> Vec<usize> {
    if n <= k {
        return (0..n).collect();
    }
    let mut v: Vec<usize> = (0..k)
        .map(|i| ((i as f64) * (n - 1) as f64 / (k - 1).max(1) as f64).round() as usize)
        .collect();
    v.dedup();
    v
}

fn frame_extent(f: &Frames) -> Extent {
    let edge = |c: &[f64]| -> (f64, f64) {
        match (c.first(), c.last()) {
            (Some(&a), Some(&b)) if c.len() > 1 => {
                let d = (b - a) / (c.len() - 1) as f64;
                (a - d / 2.0, b + d / 2.0)
            }
            _ => (0.0, 1.0),
        }
    };
    Extent::new(edge(&f.r), edge(&f.z))
}

/// The density of one sequence's 2D frames at a few times.
fn frames_over_time(cx: &mut Context<'_>, (n, f): &(NodeIdx, Frames)) -> String {
    let nt = f.density.dim().0;
    let picks = spread(nt, TIME_FRAMES);
    let panels: Vec<Panel> = picks
        .iter()
        .map(|&t| {
            Panel::new(
                format!("t = {}", sig(f.time[t])),
                f.density.index_axis(Axis(0), t),
            )
        })
        .collect();
    let p = f.attrs.physical;
    let fig = ImagePanels::new("r (domain units)", "z (domain units)", frame_extent(f))
        .title(format!(
            "Density of {} over time (A = {}, g = {}, a₀ = {})",
            f.attrs.sequence.id,
            sig(p.atwood),
            sig(p.gravity),
            sig(p.amplitude)
        ))
        .panel_height(260)
        .group(
            ColourScale::sequential("density").colormap(Colormap::Magma),
            panels,
        );
    let id = cx.plan.nodes[*n].id.clone();
    let link = cx.artifact_link(*n, &id);
    cx.figure(
        "frames-over-time",
        fig.to_svg(),
        "density of one sequence over time",
        &format!(
            "<b>Rayleigh–Taylor growth</b> in the (r, z) half-plane of {link}: {} of its {nt} \
             frames, heavy fluid above light; the symmetry axis is r = 0. Each frame is revolved \
             about the axis into a 3D volume.",
            picks.len()
        ),
    )
}

/// The last frame of a few sequences spread over the sweep (`of` simulated in all).
fn frames_across_sweep(cx: &mut Context<'_>, frames: &[(NodeIdx, Frames)], of: usize) -> String {
    let panels: Vec<Panel> = frames
        .iter()
        .map(|(_, f)| {
            let p = f.attrs.physical;
            let last = f.density.dim().0 - 1;
            Panel::new(
                format!("A = {}, a₀ = {}", sig(p.atwood), sig(p.amplitude)),
                f.density.index_axis(Axis(0), last),
            )
        })
        .collect();
    let fig = ImagePanels::new(
        "r (domain units)",
        "z (domain units)",
        frame_extent(&frames[0].1),
    )
    .title("Last frame of sequences across the sweep")
    .panel_height(260)
    .group(
        ColourScale::sequential("density").colormap(Colormap::Magma),
        panels,
    );
    cx.figure(
        "frames-across-sweep",
        fig.to_svg(),
        "last frame of several sequences",
        &format!(
            "<b>Across the sweep</b>: the last frame of {} of the {of} simulated sequences, on one \
             colour scale.",
            frames.len()
        ),
    )
}

/// One strip of radiographs per family (variant): the first sequence of each, its last frame.
fn radiographs(
    cx: &mut Context<'_>,
    sequences: &[(NodeIdx, Projections<'_>)],
) -> Result<String, Error> {
    let mut seen: Vec<String> = Vec::new();
    let mut h = String::new();
    for (n, p) in sequences {
        let variant = p.attrs.variant.clone().unwrap_or_else(|| "—".into());
        if seen.contains(&variant) {
            continue;
        }
        seen.push(variant.clone());
        let angles = p.angles()?;
        let [nt, ..] = p.shape()?;
        let t = nt.saturating_sub(1);
        let frame: Array3<f32> = p.frame(t)?;
        let mut views: Vec<usize> = STRIP_ANGLES
            .iter()
            .filter_map(|&deg| nearest_view(&angles, deg.to_radians()))
            .collect();
        views.dedup();
        let det = p.attrs.geometry.detector();
        let u = (
            det.u_centre(0) - det.du / 2.0,
            det.u_centre(det.nu - 1) + det.du / 2.0,
        );
        let v = (
            det.v_pixel(0) - det.dv / 2.0,
            det.v_pixel(det.nv - 1) + det.dv / 2.0,
        );
        let label = match p.attrs.project_params.output {
            Output::LineIntegral => "line integral ∫μ dl",
            Output::Intensity => "detector intensity",
        };
        let panels: Vec<Panel> = views
            .iter()
            .map(|&k| {
                let img: Array2<f32> = frame.index_axis(Axis(0), k).to_owned();
                Panel::new(format!("θ = {}°", sig(angles[k].to_degrees())), img.view())
            })
            .collect();
        let fig = ImagePanels::new("u (domain units)", "v (domain units)", Extent::new(u, v))
            .title(format!(
                "Family “{variant}”: radiographs of {}",
                p.attrs.sequence.id
            ))
            .panel_height(200)
            .group(
                ColourScale::sequential(label).colormap(Colormap::Greys),
                panels,
            );
        let id = cx.plan.nodes[*n].id.clone();
        let link = cx.artifact_link(*n, &id);
        h.push_str(&cx.figure(
            &format!("radiographs-{variant}"),
            fig.to_svg(),
            &format!("radiographs of the {variant} family"),
            &format!(
                "<b>Family “{}”</b>: what the detector recorded for {link} in its last frame \
                 (t = {t}), at {} of its {} view angles. {}",
                esc(&variant),
                views.len(),
                angles.len(),
                family_note(&variant)
            ),
        ));
    }
    Ok(if h.is_empty() {
        h
    } else {
        format!("<h3>Radiographs by family</h3>\n<div class=\"figure-grid\">{h}</div>\n")
    })
}

fn family_note(variant: &str) -> &'static str {
    match variant {
        "identity" => {
            "The volume is axisymmetric, so every parallel-beam view is the same image: a \
             held-out view of it says nothing a fitted view did not."
        }
        "sphere" => {
            "A dense sphere breaks the symmetry: its shadow moves across the detector with the \
             angle."
        }
        "deformation" => "A smooth random deformation breaks the symmetry slightly.",
        "noise" => "Density noise breaks the symmetry at small scales.",
        _ => "",
    }
}

fn nearest_view(angles: &[f64], theta: f64) -> Option<usize> {
    let d = |a: f64| {
        let x = (a - theta).rem_euclid(std::f64::consts::TAU);
        x.min(std::f64::consts::TAU - x)
    };
    (0..angles.len()).min_by(|&a, &b| d(angles[a]).total_cmp(&d(angles[b])))
}

/// The split section.
pub struct SplitSection;

impl Section for SplitSection {
    fn id(&self) -> &'static str {
        "split"
    }

    fn title(&self) -> &'static str {
        "Split"
    }

    fn render(&self, cx: &mut Context<'_>) -> Result<Option<String>, Error> {
        let splits: Vec<(NodeIdx, Split)> = cx
            .of_type(schema::split::TYPE)
            .into_iter()
            .map(|(n, a)| Ok((n, Split::read(a)?)))
            .collect::<Result<_, Error>>()?;
        if splits.is_empty() {
            return Ok(None);
        }
        let mut h = String::new();
        for (n, s) in &splits {
            h.push_str(&split_figure(cx, *n, s));
        }
        Ok(Some(h))
    }
}

fn split_figure(cx: &mut Context<'_>, n: NodeIdx, s: &Split) -> String {
    // Sequences with the same [t, view] roles share one map.
    let mut patterns: Vec<(Array2<u8>, Vec<String>)> = Vec::new();
    for (k, q) in s.sequences().iter().enumerate() {
        let m = s.roles.index_axis(Axis(0), k).to_owned();
        match patterns.iter_mut().find(|(p, _)| *p == m) {
            Some((_, ids)) => ids.push(q.id.clone()),
            None => patterns.push((m, vec![q.id.clone()])),
        }
    }
    let shown = patterns.len().min(MAX_PATTERNS);
    let grey = Rgb(225, 225, 225);
    let categories = role::NAMES.iter().enumerate().map(|(code, name)| {
        let c = Category::new(*name);
        if code == usize::from(role::UNUSED) {
            c.colour(grey)
        } else {
            c
        }
    });
    let mut fig = CategoricalMaps::new(categories, "view", "frame")
        .title("Role of every (frame, view) sample")
        .legend_heading("role (samples, share)")
        .columns(2);
    for (m, ids) in patterns.iter().take(shown) {
        let title = match ids.as_slice() {
            [one] => one.clone(),
            [first, ..] => format!("{} sequences like {first}", ids.len()),
            [] => String::new(),
        };
        fig = fig.map(title, m.view());
    }
    let a = &s.attrs;
    let id = cx.plan.nodes[n].id.clone();
    let link = cx.artifact_link(n, &id);
    let held = s.indices(crate::schema::split::Group::HeldOut).len();
    let more = if patterns.len() > shown {
        format!(
            " ({shown} of its {} distinct patterns shown)",
            patterns.len()
        )
    } else {
        String::new()
    };
    let caption = format!(
        "<b>The split {link}</b> as a picture{more}: each map is one sequence's frames (down) by \
         views (across), coloured by the role of that sample; sequences with the same roles \
         share a map. {held} of {} sequences are held out; training uses the first {} frames \
         and views {} of each training sequence; a held-out sequence's fine-tuning may use views \
         {}.",
        s.sequences().len(),
        a.train_frames,
        view_list(&a.train_views),
        view_list(&a.finetune_views),
    );
    cx.facts.push((
        "Split".into(),
        format!(
            "{held} of {} sequences held out; {} training frames; {} training views per frame",
            s.sequences().len(),
            a.train_frames,
            a.train_views.len()
        ),
    ));
    cx.figure(
        &format!("split-{id}"),
        fig.to_svg(),
        "the split's roles",
        &caption,
    )
}

fn view_list(v: &[usize]) -> String {
    if v.is_empty() {
        return "none".into();
    }
    let s: Vec<String> = v.iter().map(ToString::to_string).collect();
    if s.len() > 12 {
        format!("{}, … ({} views)", s[..12].join(", "), s.len())
    } else {
        s.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_picks_first_and_last_and_nearest_view_wraps() {
        assert_eq!(spread(9, 5), vec![0, 2, 4, 6, 8]);
        assert_eq!(spread(3, 5), vec![0, 1, 2]);
        let angles: Vec<f64> = (0..8)
            .map(|k| k as f64 * std::f64::consts::TAU / 8.0)
            .collect();
        assert_eq!(nearest_view(&angles, 350f64.to_radians()), Some(0));
        assert_eq!(nearest_view(&angles, 95f64.to_radians()), Some(2));
    }
}
