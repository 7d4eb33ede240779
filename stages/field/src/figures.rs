//! The figures of one evaluated case, as self-contained SVG documents drawn by `sdt-plot`:
//! central x–z slices (ground truth | field | error, on shared colour scales with colour bars),
//! every method's slice beside the truth, radiographs (recorded | rendered | error), the
//! fine-tuning progression, the angular table and the volume scores as bars. Axes carry their
//! units (lengths in domain units, attenuation μ per domain unit, line integrals dimensionless).

use ndarray::{Array2, ArrayView4, s};
use sdt_plot::{
    Colormap, ColourScale, Extent, Figure, GroupedBars, ImagePanels, LineChart, Panel, PlotError,
    RangeMode, Series,
};

use crate::baseline::BaselineVolumes;
use crate::evaluate::{AngleRow, BaselineMetrics, VolumeMetrics};
use crate::finetune::FinetuneRecord;
use crate::{FieldError, Sequence};

const MU: &str = "μ (1/domain unit)";
const LINE_INTEGRAL: &str = "line integral (dimensionless)";
const X: &str = "x (domain units)";
const Z: &str = "z (domain units)";

/// Everything the figures of one case show.
pub(crate) struct CaseFigures<'a> {
    pub seq: &'a Sequence,
    pub truth: ArrayView4<'a, f32>,
    pub field: ArrayView4<'a, f32>,
    /// Rendered held-out views `[t, k, v, u]` of `held[t][k]`.
    pub rendered: ArrayView4<'a, f32>,
    pub held: &'a [Vec<usize>],
    pub fitted: &'a [Vec<usize>],
    pub progression: &'a [FinetuneRecord],
    pub angular: &'a [AngleRow],
    pub baselines: &'a [BaselineVolumes],
    pub baseline_metrics: &'a [BaselineMetrics],
    pub volume: &'a VolumeMetrics,
}

fn plot_error(e: PlotError) -> FieldError {
    FieldError::Data(format!("figure: {e}"))
}

/// `(lo, hi)` of the finite values.
fn finite_range<'a>(it: impl Iterator<Item = &'a f32>) -> (f64, f64) {
    let (lo, hi) = it
        .filter(|v| v.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    if lo > hi {
        (0.0, 1.0)
    } else {
        (f64::from(lo), f64::from(hi))
    }
}

/// Finite values as they are, the rest as NaN ("not measured" for bars).
fn finite(v: f64) -> f64 {
    if v.is_finite() { v } else { f64::NAN }
}

/// The frames shown: the first and last frames and one between, or fewer.
fn shown_frames(nt: usize) -> Vec<usize> {
    let mut f = vec![0, nt / 2, nt - 1];
    f.dedup();
    f
}

/// The case's figures, named `"<id>_<what>.svg"`.
pub(crate) fn case_figures(c: &CaseFigures) -> Result<Vec<(String, Vec<u8>)>, FieldError> {
    let seq = c.seq;
    let id = &seq.id;
    let mut out: Vec<(String, String)> = Vec::new();
    let g = seq.grid;
    let (lower, upper) = (g.lower(), g.upper());
    let xz = Extent::new((lower[0], upper[0]), (lower[2], upper[2]));
    let j = g.ny / 2;
    let y = g.y_centre(j);
    let mu = finite_range(c.truth.iter());
    let slice =
        |v: ArrayView4<f32>, t: usize| -> Array2<f32> { v.slice(s![t, .., j, ..]).to_owned() };

    // Truth | field | error at a few frames, on one scale for every frame.
    let frames = shown_frames(seq.num_frames());
    let errors: Vec<Array2<f32>> = frames
        .iter()
        .map(|&t| &slice(c.field, t) - &slice(c.truth, t))
        .collect();
    let emax = errors
        .iter()
        .flat_map(|e| e.iter())
        .filter(|v| v.is_finite())
        .fold(0.0f32, |m, &v| m.max(v.abs()))
        .max(f32::MIN_POSITIVE);
    for (&t, err) in frames.iter().zip(&errors) {
        let fig = ImagePanels::new(X, Z, xz)
            .title(format!(
                "{id}: central x–z slice (y = {y:.3}), t = {:.3} (frame {t})",
                seq.times[t]
            ))
            .group(
                ColourScale::sequential(MU).range(RangeMode::Fixed(mu.0, mu.1)),
                [
                    Panel::new("ground truth", slice(c.truth, t).view()),
                    Panel::new("field", slice(c.field, t).view()),
                ],
            )
            .group(
                ColourScale::diverging(format!("field − truth: {MU}"))
                    .range(RangeMode::Fixed(-f64::from(emax), f64::from(emax))),
                [Panel::new("field − truth", err.view())],
            );
        out.push((
            format!("{id}_slices_t{t}.svg"),
            fig.to_svg().map_err(plot_error)?,
        ));
    }

    // Every method at one frame with fitted views, on the truth's scale.
    let with_views: Vec<usize> = (0..seq.num_frames())
        .filter(|&t| !c.fitted[t].is_empty())
        .collect();
    if let (Some(&t), false) = (with_views.get(with_views.len() / 2), c.baselines.is_empty()) {
        let mut panels = vec![
            Panel::new("ground truth", slice(c.truth, t).view()),
            Panel::new("field", slice(c.field, t).view()),
        ];
        panels.extend(
            c.baselines
                .iter()
                .map(|b| Panel::new(b.method.name(), slice(b.volumes.view(), t).view())),
        );
        let fig = ImagePanels::new(X, Z, xz)
            .title(format!(
                "{id}: every method from the {} fitted view(s) of frame {t} (t = {:.3}), central x–z slice",
                c.fitted[t].len(),
                seq.times[t]
            ))
            .panel_height(200)
            .group(
                ColourScale::sequential(MU).range(RangeMode::Fixed(mu.0, mu.1)),
                panels,
            );
        out.push((
            format!("{id}_methods.svg"),
            fig.to_svg().map_err(plot_error)?,
        ));
    }

    // Radiographs: a fitted view, a held-out view, the field's rendering of it, the error.
    if let Some(t) = (0..seq.num_frames()).find(|&t| !c.held[t].is_empty()) {
        let det = seq.geometry.detector();
        let uv = Extent::new(
            (
                det.u_centre(0) - det.du / 2.0,
                det.u_centre(det.nu - 1) + det.du / 2.0,
            ),
            (
                det.v_pixel(0) - det.dv / 2.0,
                det.v_pixel(det.nv - 1) + det.dv / 2.0,
            ),
        );
        let deg = |v: usize| seq.geometry.angles()[v].to_degrees();
        let hv = c.held[t][0];
        let recorded = seq.image(t, hv).to_owned();
        let rendered = c.rendered.slice(s![t, 0, .., ..]).to_owned();
        let err = &rendered - &recorded;
        let mut panels = Vec::new();
        if let Some(&fv) = c.fitted[t].first() {
            panels.push(Panel::new(
                format!("recorded, fitted θ = {:.0}°", deg(fv)),
                seq.image(t, fv),
            ));
        }
        panels.push(Panel::new(
            format!("recorded, held-out θ = {:.0}°", deg(hv)),
            recorded.view(),
        ));
        panels.push(Panel::new(
            format!("field, θ = {:.0}°", deg(hv)),
            rendered.view(),
        ));
        let fig = ImagePanels::new("u (domain units)", "v (domain units)", uv)
            .title(format!(
                "{id}: radiographs of frame {t} (t = {:.3})",
                seq.times[t]
            ))
            .group(
                ColourScale::sequential(LINE_INTEGRAL).colormap(Colormap::Greys),
                panels,
            )
            .group(
                ColourScale::diverging(format!("field − recorded: {LINE_INTEGRAL}")),
                [Panel::new("field − recorded", err.view())],
            );
        out.push((
            format!("{id}_radiographs.svg"),
            fig.to_svg().map_err(plot_error)?,
        ));
    }

    // Fine-tuning progression.
    if c.progression.len() > 1 {
        let psnr = LineChart::new("iteration", "PSNR of the fitted views (dB)")
            .title(format!(
                "{id}: fine-tuning (network frozen; iteration 0 = mean training code)"
            ))
            .series(
                Series::new(
                    "PSNR",
                    c.progression.iter().map(|r| (r.iteration as f64, r.psnr)),
                )
                .markers(true),
            );
        out.push((
            format!("{id}_finetune_psnr.svg"),
            psnr.to_svg().map_err(plot_error)?,
        ));
        let ssim = LineChart::new("iteration", "SSIM of the fitted views")
            .title(format!("{id}: fine-tuning, SSIM"))
            .series(
                Series::new(
                    "SSIM",
                    c.progression.iter().map(|r| (r.iteration as f64, r.ssim)),
                )
                .markers(true),
            );
        out.push((
            format!("{id}_finetune_ssim.svg"),
            ssim.to_svg().map_err(plot_error)?,
        ));
    }

    // The angular table.
    if !c.angular.is_empty() {
        let groups = c.angular.iter().map(|r| {
            let mark = if r.fitted {
                " (fitted)"
            } else if r.fitted_direction {
                " (mirror of fitted)"
            } else {
                ""
            };
            format!("{:.0}°{mark}", r.angle_deg)
        });
        let fig = GroupedBars::new("PSNR (dB), mean over frames", groups)
            .title(format!("{id}: projection PSNR at each angle of the table"))
            .series("field", c.angular.iter().map(|r| finite(r.scores.psnr)));
        out.push((
            format!("{id}_angular.svg"),
            fig.to_svg().map_err(plot_error)?,
        ));
    }

    // Volume scores of the field and the baselines over the frames every method reconstructs.
    if !c.baseline_metrics.is_empty() {
        let mut names = vec!["field".to_string()];
        names.extend(
            c.baseline_metrics
                .iter()
                .map(|b| b.method.name().to_string()),
        );
        let inside = std::iter::once(c.volume.fitted_frames.psnr)
            .chain(c.baseline_metrics.iter().map(|b| b.volume.mean.psnr));
        let boxed = std::iter::once(c.volume.fitted_frames_box.psnr)
            .chain(c.baseline_metrics.iter().map(|b| b.volume.mean_box.psnr));
        let fig = GroupedBars::new("volume PSNR (dB), peak = truth's max − min", names)
            .title(format!(
                "{id}: volumes against the ground truth, frames with fitted views"
            ))
            .series("inside the support (r ≤ R)", inside.map(finite))
            .series("whole box", boxed.map(finite));
        out.push((
            format!("{id}_volume.svg"),
            fig.to_svg().map_err(plot_error)?,
        ));
    }
    Ok(out
        .into_iter()
        .map(|(name, svg)| (name, svg.into_bytes()))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::shown_frames;

    #[test]
    fn shown_frames_are_distinct_and_in_range() {
        assert_eq!(shown_frames(1), vec![0]);
        assert_eq!(shown_frames(2), vec![0, 1]);
        assert_eq!(shown_frames(9), vec![0, 4, 8]);
    }
}
