//! The reconstruction section's figures: slices against the ground truth, the fine-tuning
//! progression, the view-sparsity curve and the interface fronts over time.

use ndarray::{Array2, Axis};
use sdt_plot::{Extent, Figure, ImagePanels, LineChart, Rgb, Series};

use super::{EvalNode, Group, fitted_views, mean, method_scores};
use crate::report::Context;
use crate::report::html::{Cell, Table, esc, num, sig};
use crate::schema::evaluation::{CaseEntry, Evaluation};
use crate::schema::projections::Projections;
use crate::schema::truth::Truth;

/// Most held-out and training cases drawn as slices.
const SLICE_CASES: (usize, usize) = (6, 2);
/// Most sequences drawn in one line chart.
const MAX_SERIES: usize = 8;

/// Truth | reconstruction | error slices of the last fitted frame of some cases.
pub fn slices(cx: &mut Context<'_>, ev: &EvalNode) -> String {
    let mut picked: Vec<(usize, &CaseEntry, Group)> = Vec::new();
    for (g, most) in [
        (Group::HeldOut, SLICE_CASES.0),
        (Group::Training, SLICE_CASES.1),
    ] {
        picked.extend(
            ev.cases(g)
                .into_iter()
                .take(most)
                .map(|(k, e, _)| (k, e, g)),
        );
    }
    let mut h = String::new();
    for (k, e, g) in picked {
        match slice_figure(cx, ev, k, e, g) {
            Ok(f) => h.push_str(&f),
            Err(msg) => h.push_str(&cx.warn(format!("{}: slices of `{}`: {msg}", ev.id, e.id))),
        }
    }
    if h.is_empty() {
        h
    } else {
        format!("<div class=\"figure-grid\">{h}</div>\n")
    }
}

fn slice_figure(
    cx: &mut Context<'_>,
    ev: &EvalNode,
    k: usize,
    e: &CaseEntry,
    g: Group,
) -> Result<String, String> {
    let m = &ev.metrics.cases[k];
    let eval_artifact = cx.artifacts[ev.node]
        .as_ref()
        .ok_or("the evaluation is not cached")?;
    let evaluation = Evaluation::open(eval_artifact).map_err(|x| x.to_string())?;
    let [_, nt, ..] = evaluation.shape().map_err(|x| x.to_string())?;
    // The last frame with fitted views: later frames are the field's forecast, which the
    // sequence tables score separately (held-out time).
    let t = (0..nt)
        .rev()
        .find(|&t| m.fitted_views.get(t).is_some_and(|v| !v.is_empty()))
        .or_else(|| nt.checked_sub(1))
        .ok_or("no frames")?;
    let recon = evaluation.reconstruction(k, t).map_err(|x| x.to_string())?;
    let (_, pa) = cx
        .by_id(&e.node, Some(e.digest))
        .ok_or_else(|| format!("its projections {} are not cached", e.node))?;
    let proj = Projections::open(pa).map_err(|x| x.to_string())?;
    let time = proj.time().map_err(|x| x.to_string())?;
    let regions = proj.attrs.regions.clone();
    let (_, va) = cx
        .by_id(&e.truth.node, Some(e.truth.digest))
        .ok_or_else(|| format!("its ground truth {} is not cached", e.truth.node))?;
    let truth = Truth::open(va).map_err(|x| x.to_string())?;
    let grid = truth.attrs.grid;
    // The truth artifact holds attenuation already (density × κ).
    let truth = truth
        .volume()
        .map_err(|x| x.to_string())?
        .index_axis(Axis(0), t)
        .to_owned();
    if truth.dim() != recon.dim() {
        return Err(format!(
            "ground truth {:?} and reconstruction {:?} differ in shape",
            truth.shape(),
            recon.shape()
        ));
    }
    // Through the first sphere if there is one, else through the axis.
    let (lo, hi) = (grid.lower(), grid.upper());
    let (j, through) = match regions.first() {
        Some(r) => {
            let j = ((r.centre[1] - lo[1]) / grid.dy).floor().max(0.0) as usize;
            (j.min(grid.ny - 1), "through the sphere")
        }
        None => (grid.ny / 2, "through the axis"),
    };
    let y = grid.y_centre(j);
    let slice = |a: &ndarray::Array3<f32>| -> Array2<f32> { a.index_axis(Axis(1), j).to_owned() };
    let (ts, rs) = (slice(&truth), slice(&recon));
    let fig = ImagePanels::comparison(
        ts.view(),
        rs.view(),
        "attenuation μ (per domain unit)",
        ("x (domain units)", "z (domain units)"),
        Extent::new((lo[0], hi[0]), (lo[2], hi[2])),
    )
    .map(|f| {
        f.title(format!("{}, frame {t}: x–z slice at y = {}", e.id, sig(y)))
            .panel_height(220)
    });
    let views = m.fitted_views.get(t).map_or(0, Vec::len);
    let caption = format!(
        "<b>{}</b> ({}), last frame with fitted views t = {t} (time {}): the x–z slice at y = {} ({through}) of \
         the ground truth, the field's reconstruction ({} fitted view{} in this frame) and their \
         difference, truth and reconstruction on one colour scale. Volume PSNR of this frame \
         inside the support: {} dB.",
        esc(&e.id),
        g.name().trim_end_matches(" sequences"),
        time.get(t).map_or("?".into(), |&x| sig(x)),
        sig(y),
        views,
        if views == 1 { "" } else { "s" },
        num(
            m.volume.psnr_per_frame.get(t).copied().unwrap_or(f64::NAN),
            1
        ),
    );
    let name = format!("{}-slices-case{k}", ev.id);
    Ok(cx.figure(
        &name,
        fig.and_then(|f| f.to_svg()),
        &format!("ground truth, reconstruction and error of {}", e.id),
        &caption,
    ))
}

/// The fine-tuning progression of the held-out sequences: a chart and the paper's table.
pub fn progression(cx: &mut Context<'_>, ev: &EvalNode) -> String {
    let cases = ev.cases(Group::HeldOut);
    let with: Vec<_> = cases
        .iter()
        .filter(|(_, _, m)| m.finetune.len() > 1)
        .collect();
    if with.is_empty() {
        return String::new();
    }
    let mut chart = LineChart::new("fine-tuning iteration", "PSNR of the fitted views (dB)")
        .title("Test-time fine-tuning of the held-out sequences' latent codes");
    for (_, e, m) in with.iter().take(MAX_SERIES) {
        chart = chart.series(Series::new(
            e.id.clone(),
            m.finetune.iter().map(|r| (r.iteration as f64, r.psnr)),
        ));
    }
    let fig = cx.figure(
        &format!("{}-finetune", ev.id),
        chart.to_svg(),
        "fine-tuning progression",
        "<b>Fine-tuning progression.</b> The network is frozen; only each held-out sequence's \
         latent code is fitted to its fine-tuning views. Iteration 0 is the mean of the training \
         codes. PSNR is on the fitted views (peak: max − min of their recorded projections), so \
         it measures the fit, not held-out accuracy.",
    );
    // The paper's table: PSNR/SSIM at a few points of the progression (mean over sequences).
    let records = &with[0].2.finetune;
    let last = records.len() - 1;
    let mut picks: Vec<usize> = vec![0, last / 10, last / 2, last];
    picks.dedup();
    let mut t = Table::new()
        .class("compact")
        .caption("<b>Fine-tuning progression</b>, mean over the held-out sequences.")
        .labels(["iteration", "PSNR (dB)", "SSIM"]);
    for i in picks {
        let at: Vec<&sdt_field::FinetuneRecord> =
            with.iter().filter_map(|c| c.2.finetune.get(i)).collect();
        t.row([
            Cell::right(records[i].iteration.to_string()),
            Cell::num(mean(at.iter().map(|r| r.psnr)), 1),
            Cell::num(mean(at.iter().map(|r| r.ssim)), 3),
        ]);
    }
    format!("<div class=\"side-by-side\">{fig}{}</div>\n", t.render())
}

/// Volume PSNR against the number of fitted directions, over several evaluations (empty unless
/// they differ in it).
pub fn sparsity(cx: &mut Context<'_>, evals: &[EvalNode]) -> String {
    let mut points: Vec<(f64, String, Vec<super::MethodScores>)> = evals
        .iter()
        .filter_map(|ev| {
            let cases = ev.cases(Group::HeldOut);
            let (_, dirs) = fitted_views(&cases);
            let scores = method_scores(&ev.field_name(), &cases);
            (dirs.is_finite() && !scores.is_empty()).then(|| (dirs, ev.id.clone(), scores))
        })
        .collect();
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut xs: Vec<f64> = points.iter().map(|p| p.0).collect();
    xs.dedup();
    if xs.len() < 2 {
        return String::new();
    }
    let mut names: Vec<String> = Vec::new();
    for (_, _, s) in &points {
        for m in s {
            if !names.contains(&m.name) {
                names.push(m.name.clone());
            }
        }
    }
    let mut chart = LineChart::new(
        "distinct fitted view directions per frame",
        "held-out volume PSNR in support (dB)",
    )
    .title("View sparsity: volume PSNR against the number of views");
    for name in names.iter().take(MAX_SERIES) {
        chart = chart.series(
            Series::new(
                name.clone(),
                points.iter().filter_map(|(x, _, s)| {
                    s.iter()
                        .find(|m| &m.name == name)
                        .map(|m| (*x, m.volume_psnr))
                }),
            )
            .markers(true),
        );
    }
    let ids: Vec<String> = points
        .iter()
        .map(|p| format!("<code>{}</code>", esc(&p.1)))
        .collect();
    cx.figure(
        "view-sparsity",
        chart.to_svg(),
        "volume PSNR against the number of views",
        &format!(
            "<b>View sparsity.</b> Mean volume PSNR inside the support of the held-out \
             sequences, from evaluations {}, against the distinct view directions fitted per \
             frame (θ and θ + 180° count once).",
            ids.join(", ")
        ),
    )
}

/// Bubble and spike fronts of held-out sequences over time, truth against the field.
pub fn fronts(cx: &mut Context<'_>, ev: &EvalNode) -> String {
    let mut h = String::new();
    for (k, e, m) in ev.cases(Group::HeldOut).into_iter().take(2) {
        if m.descriptors.len() < 2 {
            continue;
        }
        let d = &m.descriptors;
        let series = |label: &str, c: Rgb, f: &dyn Fn(&sdt_field::DescriptorRow) -> f64| {
            Series::new(label, d.iter().map(|r| (r.time, f(r)))).colour(c)
        };
        let chart = LineChart::new(
            "time (simulation units)",
            "height from the initial interface (domain units)",
        )
        .title(format!("Mixing-zone fronts of {}", e.id))
        .series(series("bubble front, truth", Rgb(0, 114, 178), &|r| {
            r.truth.bubble_height
        }))
        .series(series("bubble front, field", Rgb(86, 180, 233), &|r| {
            r.reconstruction.bubble_height
        }))
        .series(series("spike front, truth", Rgb(213, 94, 0), &|r| {
            r.truth.spike_height
        }))
        .series(series("spike front, field", Rgb(230, 159, 0), &|r| {
            r.reconstruction.spike_height
        }));
        h.push_str(&cx.figure(
            &format!("{}-fronts-case{k}", ev.id),
            chart.to_svg(),
            &format!("mixing-zone fronts of {}", e.id),
            &format!(
                "<b>Mixing-zone fronts of {}</b>: how far the bubbles rise above and the spikes \
                 fall below the initial interface, from the azimuthally averaged heavy fraction \
                 (threshold ε as configured), ground truth against the field's volumes.",
                esc(&e.id)
            ),
        ));
    }
    if h.is_empty() {
        h
    } else {
        format!("<div class=\"figure-grid\">{h}</div>\n")
    }
}
