//! `evaluate`: held-out views, the angular table, the fine-tuning progression, volumes against
//! ground truth, regions around perturbations, mixing descriptors, and classical baselines on
//! the same views.
//!
//! ## Protocol
//! - Held-out views are the views whose *direction* was not fitted in that frame: in a parallel
//!   beam the view at θ + 180° is the mirror of the one at θ (the same line integrals), so the
//!   mirrors of fitted views are never scored as held out; a cone beam has no such rule.
//!   [`CaseMetrics::heldout_directions`] counts the distinct directions held out, and the
//!   angular table marks rows whose direction was fitted ([`AngleRow::fitted_direction`]).
//! - Volume metrics are scored inside the support ([`Support`]: the cylinder of radius `R`,
//!   full height), where the material is; the whole box, whose air outside the cylinder a
//!   support-aware method gets right for free, is kept beside them (`*_box`). Every volume
//!   PSNR/SSIM has the peak [`CaseMetrics::volume_peak`] (max − min of the ground-truth
//!   volumes, whole box); SSIM inside the support is the SSIM map averaged over the support's
//!   window centres ([`Support::ssim`]).
//! - The classical baselines are scored the same way, plain and with the support
//!   ([`Baseline`]'s `*_support` variants).

use std::time::Instant;

use ndarray::{Array3, Array4, ArrayView3, ArrayView4, Axis, s};
use sdt_metrics::{
    MixingDescriptors, azimuthal_average, ball_mask, masked_psnr, mixing_descriptors, psnr,
};
use sdt_xray::{Geometry, LinearOperator, VolumeProjector};
use serde::{Deserialize, Serialize};

use crate::baseline::{BaselineVolumes, restrict, xerr};
use crate::data::distance;
use crate::directions::shares_direction;
use crate::finetune::{FinetuneRecord, FinetuneResult, view_scores};
use crate::fitted::bind;
use crate::problem::truth_views;
use crate::{
    Baseline, EvaluateConfig, FieldError, ModelKind, Region, Sequence, Support, TrainedModel,
    figures, unique_directions,
};

/// One case: a sequence's ground truth, its fit, and the classical reconstructions to score
/// beside it.
#[derive(Debug, Clone, Copy)]
pub struct EvalCase<'a> {
    /// The sequence with the projections of all views (ground truth).
    pub sequence: &'a Sequence,
    /// Ground-truth volumes `[t, z, y, x]` (attenuation), precomputed (the engine's `truth`
    /// stage).
    pub truth: ArrayView4<'a, f32>,
    /// The fine-tuned latents of this sequence.
    pub fit: &'a FinetuneResult,
    /// The views to score as held out, per frame (`None`: every view not fitted in that frame).
    /// Views looking along a fitted direction of their frame (a fitted view's mirror in a
    /// parallel beam) are left out; at most `max_views` of the rest are rendered per frame.
    pub heldout: Option<&'a [Vec<usize>]>,
    /// Classical reconstructions of the sequence ([`crate::reconstruct_baselines`], the
    /// engine's `baseline` stage), each from exactly the views the fit saw (checked): scored
    /// in the frames with fitted views.
    pub baselines: &'a [BaselineVolumes],
    /// The same reconstructions already scored by [`score_baselines`] (the engine's `baseline`
    /// stage with the truth bound), used in place of scoring `baselines` again; empty: score
    /// `baselines`. `baselines` may then be empty (no "every method" figure).
    pub baseline_scores: &'a [BaselineMetrics],
}

/// PSNR (dB) and SSIM, means.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    /// Mean PSNR in dB.
    pub psnr: f64,
    /// Mean SSIM.
    pub ssim: f64,
}

/// One row of the angular table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AngleRow {
    /// The requested angle (degrees).
    pub angle_deg: f64,
    /// The nearest view.
    pub view: usize,
    /// Its angle (degrees).
    pub view_angle_deg: f64,
    /// Whether that view was fitted in some frame.
    pub fitted: bool,
    /// Whether its direction was fitted in some frame (the view or, in a parallel beam, its
    /// mirror at θ ± 180°): such a row is not a held-out direction.
    pub fitted_direction: bool,
    /// Mean over frames.
    pub scores: Scores,
}

/// Volume metrics of one reconstruction: inside the support (the headline numbers) and over
/// the whole box (`*_box`), all with peak = the case's `volume_peak`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VolumeMetrics {
    /// PSNR per frame inside the support (dB); NaN for a frame not reconstructed (a baseline in
    /// a frame without fitted views), ∞ where the support voxels are exact.
    pub psnr_per_frame: Vec<f64>,
    /// 3D SSIM per frame inside the support ([`Support::ssim`]; NaN likewise, and for grids
    /// under 11 voxels a side).
    pub ssim_per_frame: Vec<f64>,
    /// Means over the reconstructed frames, inside the support.
    pub mean: Scores,
    /// Means over the frames with fitted views, the frames every baseline reconstructs (for a
    /// baseline the same as `mean`; for a field, `mean` also counts the frames it predicts
    /// without a view of them, e.g. a split's held-out times), inside the support.
    pub fitted_frames: Scores,
    /// PSNR per frame over the whole box.
    pub psnr_per_frame_box: Vec<f64>,
    /// 3D SSIM per frame over the whole box (mean of the SSIM map over its valid region).
    pub ssim_per_frame_box: Vec<f64>,
    /// `mean` over the whole box.
    pub mean_box: Scores,
    /// `fitted_frames` over the whole box.
    pub fitted_frames_box: Scores,
    /// PSNR inside each perturbation region (mean over the reconstructed frames), same peak.
    pub region_psnr: Vec<f64>,
    /// The same over the frames with fitted views only (the frames the baselines reconstruct:
    /// the numbers to set beside theirs). Empty in evaluations made before it existed.
    #[serde(default)]
    pub region_psnr_fitted: Vec<f64>,
    /// Mean PSNR of held-out views reprojected from this volume (baselines only; NaN otherwise).
    pub heldout_psnr: f64,
}

/// Interface fronts by `sdt_hydro::diagnostics::interface_positions` (topmost and lowest 0.5
/// crossings of the heavy fraction, heights in domain units; `None` when there is none).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fronts {
    /// Bubble front height.
    pub bubble: Option<f64>,
    /// Spike front height.
    pub spike: Option<f64>,
    /// `bubble − spike`.
    pub mixing_width: Option<f64>,
}

/// Descriptors of one frame, truth against reconstruction, both from the azimuthal average of
/// the volume's heavy fraction `(μ − μ_l)/(μ_h − μ_l)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DescriptorRow {
    /// Frame time.
    pub time: f64,
    /// Layer-mean descriptors (`sdt_metrics`) of the ground truth.
    pub truth: MixingDescriptors,
    /// Layer-mean descriptors of the field's reconstruction.
    pub reconstruction: MixingDescriptors,
    /// Fronts (`sdt_hydro::diagnostics`) of the ground truth.
    pub truth_fronts: Fronts,
    /// Fronts of the reconstruction.
    pub reconstruction_fronts: Fronts,
}

/// A classical baseline's metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaselineMetrics {
    /// Which method.
    pub method: Baseline,
    /// Volume metrics.
    pub volume: VolumeMetrics,
}

/// Everything measured on one case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseMetrics {
    /// The sequence.
    pub sequence_id: String,
    /// Fitted views per frame.
    pub fitted_views: Vec<Vec<usize>>,
    /// Unique view directions fitted per frame (θ and θ + 180° count once in parallel beam).
    pub unique_fit_directions: Vec<usize>,
    /// Views rendered as held-out per frame (none along a fitted direction of that frame).
    pub heldout_views: Vec<Vec<usize>>,
    /// Distinct directions among the held-out views, per frame (θ and θ + 180° count once in
    /// parallel beam).
    pub heldout_directions: Vec<usize>,
    /// Peak of every projection PSNR/SSIM: max − min of the sequence's ground-truth projections.
    pub projection_peak: f64,
    /// Peak of every volume PSNR/SSIM, inside the support and over the box: max − min of the
    /// ground-truth volumes over the whole box.
    pub volume_peak: f64,
    /// Voxels inside the support (radius `R`, full height), where the headline volume metrics
    /// are scored.
    pub support_voxels: usize,
    /// Held-out views: the mean over frames with held-out views of each frame's mean.
    pub heldout: Scores,
    /// Held-out views per frame (NaN in a frame without any).
    pub heldout_per_frame: Vec<Scores>,
    /// Fitted views: the mean over frames with fitted views.
    pub fitted: Scores,
    /// The angular table.
    pub angular: Vec<AngleRow>,
    /// Fine-tuning progression (peak: its own, see [`FinetuneResult::peak`]).
    pub finetune: Vec<FinetuneRecord>,
    /// The field's volumes.
    pub volume: VolumeMetrics,
    /// Mixing descriptors over time.
    pub descriptors: Vec<DescriptorRow>,
    /// Classical baselines on the fitted views.
    pub baselines: Vec<BaselineMetrics>,
    /// The default model's fitted inclusions, each with the distance from its centre to the
    /// nearest perturbation region's centre (NaN without regions).
    pub inclusions: Vec<InclusionMetrics>,
    /// Seconds spent on this case.
    pub seconds: f64,
}

/// A fitted inclusion against the ground truth's perturbation regions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InclusionMetrics {
    /// The fitted ball.
    pub inclusion: crate::Inclusion,
    /// Index of the nearest region (by centre), if any.
    pub nearest_region: Option<usize>,
    /// Distance between the two centres (domain units; NaN without regions).
    pub centre_error: f64,
    /// Fitted radius minus the region's perturbation radius (NaN without regions).
    pub radius_error: f64,
}

/// The JSON-serialisable metrics of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationMetrics {
    /// Which model.
    pub model: ModelKind,
    /// Per case.
    pub cases: Vec<CaseMetrics>,
}

/// Arrays returned for one case.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseOutput {
    /// The sequence.
    pub sequence_id: String,
    /// The field's volumes `[t, z, y, x]`.
    pub volumes: Array4<f32>,
    /// Rendered held-out projections `[t, k, v, u]` of views `heldout_views[t][k]`.
    pub projections: Array4<f32>,
}

/// Metrics, figures and arrays.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// Metrics.
    pub metrics: EvaluationMetrics,
    /// SVG figures `(file name, bytes)`, `"<sequence id>_<what>.svg"`.
    pub figures: Vec<(String, Vec<u8>)>,
    /// Arrays per case.
    pub outputs: Vec<CaseOutput>,
}

impl Evaluation {
    /// The metrics as JSON.
    pub fn metrics_json(&self) -> serde_json::Value {
        serde_json::to_value(&self.metrics).unwrap_or(serde_json::Value::Null)
    }
}

fn range_of<'a>(it: impl Iterator<Item = &'a f32>) -> f64 {
    let (lo, hi) = it.fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
        (l.min(v), h.max(v))
    });
    if lo > hi {
        0.0
    } else {
        (f64::from(hi) - f64::from(lo)).max(f64::MIN_POSITIVE)
    }
}

fn heavy_fraction(vol: ArrayView3<f32>, seq: &Sequence) -> Array3<f32> {
    let (lo, hi) = seq.fluid_attenuations();
    vol.mapv(|m| ((f64::from(m) - lo) / (hi - lo)).clamp(0.0, 1.0) as f32)
}

fn descriptors(
    vol: ArrayView3<f32>,
    seq: &Sequence,
    eps: f64,
) -> Result<(MixingDescriptors, Fronts), FieldError> {
    let g = seq.grid;
    let nr = g.nx / 2;
    let frame = azimuthal_average(
        heavy_fraction(vol, seq).view(),
        g.dx,
        g.dy,
        nr,
        seq.radius / nr as f64,
    );
    let z: Vec<f64> = (0..g.nz).map(|k| g.z_centre(k)).collect();
    let p = sdt_hydro::diagnostics::interface_positions(frame.view(), &z);
    let fronts = Fronts {
        bubble: p.bubble,
        spike: p.spike,
        mixing_width: p.mixing_width,
    };
    Ok((
        mixing_descriptors(frame.view(), g.z0, g.dz, seq.interface_height, eps)?,
        fronts,
    ))
}

/// Per-frame scores over `frames` (the others NaN) and their means over `frames` and `fitted`.
struct FrameScores {
    psnr: Vec<f64>,
    ssim: Vec<f64>,
}

impl FrameScores {
    fn new(nt: usize) -> Self {
        Self {
            psnr: vec![f64::NAN; nt],
            ssim: vec![f64::NAN; nt],
        }
    }
    /// `(mean over frames, mean over fitted frames)`, NaN for an empty set.
    fn means(&self, frames: &[usize], fitted: &[usize]) -> (Scores, Scores) {
        let mean = |v: &[f64], over: &[usize]| {
            if over.is_empty() {
                f64::NAN
            } else {
                over.iter().map(|&t| v[t]).sum::<f64>() / over.len() as f64
            }
        };
        let at = |over: &[usize]| Scores {
            psnr: mean(&self.psnr, over),
            ssim: mean(&self.ssim, over),
        };
        (at(frames), at(fitted))
    }
}

/// Volume metrics over the frames `frames` (the others are NaN).
#[allow(clippy::too_many_arguments)]
fn volume_metrics(
    truth: ArrayView4<f32>,
    recon: &Array4<f32>,
    frames: &[usize],
    fitted: &[usize],
    regions: &[Region],
    support: &Support,
    region_scale: f64,
    peak: f64,
) -> Result<VolumeMetrics, FieldError> {
    let shape = [truth.dim().1, truth.dim().2, truth.dim().3];
    let g = support.grid();
    let masks: Vec<_> = regions
        .iter()
        .map(|r| {
            let c = [
                (r.centre[2] - g.z_centre(0)) / g.dz,
                (r.centre[1] - g.y_centre(0)) / g.dy,
                (r.centre[0] - g.x_centre(0)) / g.dx,
            ];
            let rad = r.radius * region_scale;
            ball_mask(shape, c, [rad / g.dz, rad / g.dy, rad / g.dx])
        })
        .collect::<Result<_, _>>()?;
    let nt = truth.dim().0;
    let (mut inside, mut whole) = (FrameScores::new(nt), FrameScores::new(nt));
    let mut region = vec![0.0; masks.len()];
    let mut region_fitted = vec![0.0; masks.len()];
    let n = frames.len() as f64;
    let n_fitted = fitted.iter().filter(|t| frames.contains(t)).count() as f64;
    for &t in frames {
        let (a, b) = (truth.index_axis(Axis(0), t), recon.index_axis(Axis(0), t));
        inside.psnr[t] = support.psnr(a, b, peak)?;
        whole.psnr[t] = psnr(a.into_dyn(), b.into_dyn(), peak)?;
        (inside.ssim[t], whole.ssim[t]) = support.ssim(a, b, peak)?;
        for (k, m) in masks.iter().enumerate() {
            let p = masked_psnr(a.into_dyn(), b.into_dyn(), m.view().into_dyn(), peak)?;
            region[k] += p / n;
            if fitted.contains(&t) {
                region_fitted[k] += p / n_fitted;
            }
        }
    }
    let (mean, fitted_frames) = inside.means(frames, fitted);
    let (mean_box, fitted_frames_box) = whole.means(frames, fitted);
    Ok(VolumeMetrics {
        psnr_per_frame: inside.psnr,
        ssim_per_frame: inside.ssim,
        mean,
        fitted_frames,
        psnr_per_frame_box: whole.psnr,
        ssim_per_frame_box: whole.ssim,
        mean_box,
        fitted_frames_box,
        region_psnr: region,
        region_psnr_fitted: if n_fitted > 0.0 {
            region_fitted
        } else {
            vec![f64::NAN; masks.len()]
        },
        heldout_psnr: f64::NAN,
    })
}

/// The held-out views rendered in one frame: at most `max` of `candidates` (default: every
/// view) whose direction was not fitted (neither the view nor, in a parallel beam, its mirror),
/// evenly subsampled, plus the angular table's views among them.
fn heldout_for(
    geometry: &Geometry,
    fitted: &[usize],
    candidates: Option<&[usize]>,
    table: &[usize],
    max: usize,
) -> Vec<usize> {
    let n = geometry.num_views();
    let held = |v: &usize| *v < n && !shares_direction(geometry, *v, fitted);
    let rest: Vec<usize> = match candidates {
        Some(c) => c.iter().copied().filter(held).collect(),
        None => (0..n).filter(held).collect(),
    };
    let mut pick: Vec<usize> = if rest.len() <= max {
        rest.clone()
    } else {
        (0..max).map(|k| rest[k * rest.len() / max]).collect()
    };
    pick.extend(table.iter().filter(|v| rest.contains(v)));
    pick.sort_unstable();
    pick.dedup();
    pick
}

fn nearest_view(geometry: &Geometry, deg: f64) -> usize {
    let target = deg.to_radians().rem_euclid(std::f64::consts::TAU);
    let dist = |a: f64| {
        let d = (a.rem_euclid(std::f64::consts::TAU) - target).abs();
        d.min(std::f64::consts::TAU - d)
    };
    (0..geometry.num_views())
        .min_by(|&a, &b| dist(geometry.angles()[a]).total_cmp(&dist(geometry.angles()[b])))
        .unwrap_or(0)
}

/// Evaluate `model` on `cases`.
///
/// # Errors
/// Invalid configuration, mismatched inputs, or a failing baseline.
pub fn evaluate(
    cfg: &EvaluateConfig,
    model: &TrainedModel,
    cases: &[EvalCase],
) -> Result<Evaluation, FieldError> {
    cfg.validate()?;
    let bound = bind(model)?;
    let mut metrics = vec![];
    let mut figs = vec![];
    let mut outputs = vec![];
    for case in cases {
        let clock = Instant::now();
        let seq = case.sequence;
        seq.validate()?;
        let nt = seq.num_frames();
        let g = seq.grid;
        if case.truth.shape() != [nt, g.nz, g.ny, g.nx] {
            return Err(FieldError::Data(format!(
                "sequence `{}`: volumes have shape {:?}, expected {:?}",
                seq.id,
                case.truth.shape(),
                [nt, g.nz, g.ny, g.nx]
            )));
        }
        if case.fit.sequence_id != seq.id || case.fit.views.len() != nt {
            return Err(FieldError::Data(format!(
                "fine-tuning result `{}` does not belong to sequence `{}`",
                case.fit.sequence_id, seq.id
            )));
        }
        if let Some(h) = case.heldout
            && h.len() != nt
        {
            return Err(FieldError::Data(format!(
                "sequence `{}`: held-out views for {} frames, expected {nt}",
                seq.id,
                h.len()
            )));
        }
        let field = bound.fitted(case.fit)?;
        let support = Support::new(&g, seq.radius);
        let ppeak = range_of(seq.projections.iter());
        let vpeak = range_of(case.truth.iter());
        let table: Vec<usize> = cfg
            .angles_deg
            .iter()
            .map(|&a| nearest_view(&seq.geometry, a))
            .collect();
        let fitted_any: Vec<usize> = case.fit.views.iter().flatten().copied().collect();
        // Field volumes and held-out projections.
        let mut vols = Array4::<f32>::zeros((nt, g.nz, g.ny, g.nx));
        let mut held_views = vec![];
        let mut held_imgs = vec![];
        let (mut hp, mut hs, mut fp, mut fs, mut nh, mut nf) =
            (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut held_per_frame = vec![
            Scores {
                psnr: f64::NAN,
                ssim: f64::NAN
            };
            nt
        ];
        let mut angle_scores = vec![(0.0, 0.0); table.len()];
        for t in 0..nt {
            vols.slice_mut(s![t, .., .., ..])
                .assign(&field.volume(&seq.times, t)?);
            let fitted = &case.fit.views[t];
            let held = heldout_for(
                &seq.geometry,
                fitted,
                case.heldout.map(|h| h[t].as_slice()),
                &table,
                cfg.max_views,
            );
            let mut all: Vec<usize> = held.iter().chain(fitted).chain(&table).copied().collect();
            all.sort_unstable();
            all.dedup();
            let pred = field.views(seq, t, &all)?;
            let truth = truth_views(seq, t, &all);
            let sel = |vs: &[usize]| -> Vec<usize> {
                vs.iter()
                    .map(|v| all.iter().position(|a| a == v).expect("rendered"))
                    .collect()
            };
            let sub = |a: &Array3<f32>, idx: &[usize]| a.select(Axis(0), idx);
            if !held.is_empty() {
                let idx = sel(&held);
                let (p, s) = view_scores(&sub(&truth, &idx), &sub(&pred, &idx), ppeak)?;
                hp += p;
                hs += s;
                nh += 1.0;
                held_per_frame[t] = Scores { psnr: p, ssim: s };
                held_imgs.push(sub(&pred, &idx));
            } else {
                held_imgs.push(Array3::zeros((
                    0,
                    seq.geometry.detector().nv,
                    seq.geometry.detector().nu,
                )));
            }
            if !fitted.is_empty() {
                let idx = sel(fitted);
                let (p, s) = view_scores(&sub(&truth, &idx), &sub(&pred, &idx), ppeak)?;
                fp += p;
                fs += s;
                nf += 1.0;
            }
            for (k, &v) in table.iter().enumerate() {
                let idx = sel(&[v]);
                let (p, s) = view_scores(&sub(&truth, &idx), &sub(&pred, &idx), ppeak)?;
                angle_scores[k].0 += p / nt as f64;
                angle_scores[k].1 += s / nt as f64;
            }
            held_views.push(held);
        }
        let kmax = held_imgs.iter().map(|a| a.dim().0).max().unwrap_or(0);
        let det = seq.geometry.detector();
        let mut projections = Array4::<f32>::zeros((nt, kmax, det.nv, det.nu));
        for (t, a) in held_imgs.iter().enumerate() {
            projections.slice_mut(s![t, ..a.dim().0, .., ..]).assign(a);
        }
        let all_frames: Vec<usize> = (0..nt).collect();
        let fitted_frames: Vec<usize> =
            (0..nt).filter(|&t| !case.fit.views[t].is_empty()).collect();
        let volume = volume_metrics(
            case.truth,
            &vols,
            &all_frames,
            &fitted_frames,
            &seq.regions,
            &support,
            cfg.region_scale,
            vpeak,
        )?;
        let mut desc = vec![];
        for t in 0..nt {
            let (truth, truth_fronts) = descriptors(
                case.truth.index_axis(Axis(0), t),
                seq,
                cfg.descriptor_epsilon,
            )?;
            let (reconstruction, reconstruction_fronts) =
                descriptors(vols.index_axis(Axis(0), t), seq, cfg.descriptor_epsilon)?;
            desc.push(DescriptorRow {
                time: seq.times[t],
                truth,
                reconstruction,
                truth_fronts,
                reconstruction_fronts,
            });
        }
        // Baselines on the same fitted views, in the frames that have some.
        for b in case.baselines {
            check_baseline(seq, case.truth, &case.fit.views, b)?;
        }
        let baselines = if case.baseline_scores.is_empty() {
            score_baselines(cfg, seq, case.truth, case.heldout, case.baselines)?
        } else {
            case.baseline_scores.to_vec()
        };
        let angular = table
            .iter()
            .zip(&cfg.angles_deg)
            .zip(&angle_scores)
            .map(|((&v, &a), &(p, s))| AngleRow {
                angle_deg: a,
                view: v,
                view_angle_deg: seq.geometry.angles()[v].to_degrees(),
                fitted: fitted_any.contains(&v),
                fitted_direction: shares_direction(&seq.geometry, v, &fitted_any),
                scores: Scores { psnr: p, ssim: s },
            })
            .collect::<Vec<_>>();
        if cfg.figures {
            figs.extend(figures::case_figures(&figures::CaseFigures {
                seq,
                truth: case.truth,
                field: vols.view(),
                rendered: projections.view(),
                held: &held_views,
                fitted: &case.fit.views,
                progression: &case.fit.progression,
                angular: &angular,
                baselines: case.baselines,
                baseline_metrics: &baselines,
                volume: &volume,
            })?);
        }
        let inclusions = field
            .inclusions()
            .into_iter()
            .map(|inc| {
                let dist = |r: &crate::Region| distance(r.centre, inc.centre);
                let nearest = (0..seq.regions.len())
                    .min_by(|&a, &b| dist(&seq.regions[a]).total_cmp(&dist(&seq.regions[b])));
                InclusionMetrics {
                    inclusion: inc,
                    nearest_region: nearest,
                    centre_error: nearest.map_or(f64::NAN, |k| dist(&seq.regions[k])),
                    radius_error: nearest.map_or(f64::NAN, |k| inc.radius - seq.regions[k].radius),
                }
            })
            .collect();
        metrics.push(CaseMetrics {
            inclusions,
            sequence_id: seq.id.clone(),
            unique_fit_directions: case
                .fit
                .views
                .iter()
                .map(|v| unique_directions(&seq.geometry, v))
                .collect(),
            fitted_views: case.fit.views.clone(),
            heldout_directions: held_views
                .iter()
                .map(|v| unique_directions(&seq.geometry, v))
                .collect(),
            heldout_views: held_views,
            projection_peak: ppeak,
            volume_peak: vpeak,
            support_voxels: support.voxels(),
            heldout: Scores {
                psnr: hp / nh,
                ssim: hs / nh,
            },
            heldout_per_frame: held_per_frame,
            fitted: Scores {
                psnr: fp / nf,
                ssim: fs / nf,
            },
            angular,
            finetune: case.fit.progression.clone(),
            volume,
            descriptors: desc,
            baselines,
            seconds: clock.elapsed().as_secs_f64(),
        });
        outputs.push(CaseOutput {
            sequence_id: seq.id.clone(),
            volumes: vols,
            projections,
        });
    }
    Ok(Evaluation {
        metrics: EvaluationMetrics {
            model: model.config.model,
            cases: metrics,
        },
        figures: figs,
        outputs,
    })
}

/// Checks that `b` was reconstructed from `views` (a fit's) on the truth's grid and frames.
fn check_baseline(
    seq: &Sequence,
    truth: ArrayView4<f32>,
    views: &[Vec<usize>],
    b: &BaselineVolumes,
) -> Result<(), FieldError> {
    if b.views != views {
        let per_frame = |v: &[Vec<usize>]| v.iter().map(Vec::len).max().unwrap_or(0);
        return Err(FieldError::Data(format!(
            "sequence `{}`: the {} baseline was reconstructed from other views than the fit saw \
             (up to {} per frame against {}; frame 0: {:?} against {:?}): reconstruct it from the fit's views",
            seq.id,
            b.method.name(),
            per_frame(&b.views),
            per_frame(views),
            b.views.first(),
            views.first()
        )));
    }
    if b.volumes.shape() != truth.shape() {
        return Err(FieldError::Data(format!(
            "sequence `{}`: the {} baseline has shape {:?}, the ground truth {:?}",
            seq.id,
            b.method.name(),
            b.volumes.shape(),
            truth.shape()
        )));
    }
    Ok(())
}

/// Scores classical reconstructions of `seq` (each with the views it was made from) against
/// `truth`, exactly as [`evaluate`] scores them beside a fit from the same views: volume
/// metrics in the frames with views (inside the support, over the box, in the regions of
/// `seq.regions`), and the mean PSNR of the held-out views of those frames (`heldout` as in
/// [`EvalCase::heldout`], at most `cfg.max_views` a frame plus the angular table's), reprojected
/// by the exact voxel projector. The numbers depend on `cfg`'s `angles_deg`, `max_views` and
/// `region_scale` only.
///
/// # Errors
/// A reconstruction of another shape than `truth`, or reconstructions from different views.
pub fn score_baselines(
    cfg: &EvaluateConfig,
    seq: &Sequence,
    truth: ArrayView4<f32>,
    heldout: Option<&[Vec<usize>]>,
    baselines: &[BaselineVolumes],
) -> Result<Vec<BaselineMetrics>, FieldError> {
    let Some(first) = baselines.first() else {
        return Ok(Vec::new());
    };
    let views = &first.views;
    for b in baselines {
        check_baseline(seq, truth, views, b)?;
    }
    let nt = truth.dim().0;
    if views.len() != nt || heldout.is_some_and(|h| h.len() != nt) {
        return Err(FieldError::Data(format!(
            "sequence `{}`: views for {} frames (held out: {:?}), the truth has {nt}",
            seq.id,
            views.len(),
            heldout.map(<[_]>::len)
        )));
    }
    let g = seq.grid;
    let det = seq.geometry.detector();
    let support = Support::new(&g, seq.radius);
    let ppeak = range_of(seq.projections.iter());
    let vpeak = range_of(truth.iter());
    let table: Vec<usize> = cfg
        .angles_deg
        .iter()
        .map(|&a| nearest_view(&seq.geometry, a))
        .collect();
    let held_views: Vec<Vec<usize>> = (0..nt)
        .map(|t| {
            heldout_for(
                &seq.geometry,
                &views[t],
                heldout.map(|h| h[t].as_slice()),
                &table,
                cfg.max_views,
            )
        })
        .collect();
    let fitted_frames: Vec<usize> = (0..nt).filter(|&t| !views[t].is_empty()).collect();
    let nbh = fitted_frames
        .iter()
        .filter(|&&t| !held_views[t].is_empty())
        .count()
        .max(1) as f64;
    let mut out = vec![];
    if fitted_frames.is_empty() {
        return Ok(out);
    }
    for b in baselines {
        let mut held_p = 0.0;
        for &t in &fitted_frames {
            if held_views[t].is_empty() {
                continue;
            }
            let geo = restrict(&seq.geometry, &held_views[t]);
            let a = VolumeProjector::new(g, &geo).map_err(xerr)?;
            let mut y = vec![0.0f32; a.range_len()];
            let frame = b.volumes.slice(s![t, .., .., ..]);
            a.forward(&frame.iter().copied().collect::<Vec<f32>>(), &mut y);
            let pred = Array3::from_shape_vec((held_views[t].len(), det.nv, det.nu), y)
                .map_err(|e| FieldError::Data(e.to_string()))?;
            held_p += view_scores(&truth_views(seq, t, &held_views[t]), &pred, ppeak)?.0 / nbh;
        }
        let mut vm = volume_metrics(
            truth,
            &b.volumes,
            &fitted_frames,
            &fitted_frames,
            &seq.regions,
            &support,
            cfg.region_scale,
            vpeak,
        )?;
        vm.heldout_psnr = held_p;
        out.push(BaselineMetrics {
            method: b.method,
            volume: vm,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sdt_xray::{ConeBeam, Detector, ParallelBeam, VolumeGrid, even_angles};

    fn parallel(views: usize) -> Geometry {
        let grid = VolumeGrid::covering(1.0, 2.0, 8, 8, 8);
        Geometry::Parallel(ParallelBeam {
            angles: even_angles(views),
            detector: Detector::matching(&grid),
        })
    }

    #[test]
    fn mirrors_of_fitted_views_are_never_held_out_in_a_parallel_beam() {
        // 8 views over 360° (45° apart), the 0° view fitted: 180° is its mirror.
        let g = parallel(8);
        let held = heldout_for(&g, &[0], None, &[], 100);
        assert_eq!(held, vec![1, 2, 3, 5, 6, 7]);
        assert_eq!(
            unique_directions(&g, &held),
            3,
            "45°/225°, 90°/270°, 135°/315°"
        );
        // The angular table's 180° row is not added back, nor is a requested mirror.
        let table = [nearest_view(&g, 180.0), nearest_view(&g, 90.0)];
        assert_eq!(table, [4, 2]);
        assert_eq!(
            heldout_for(&g, &[0], None, &table, 1),
            vec![1, 2],
            "one subsampled view plus the 90° table view"
        );
        assert_eq!(heldout_for(&g, &[0], Some(&[4, 5, 0]), &[], 100), vec![5]);
        // Two fitted directions (0° and 90°) leave two held-out directions of six views... and
        // 72 views with 8 fitted every 45° leave 64 views but only 32 directions.
        assert_eq!(heldout_for(&g, &[0, 2], None, &[], 100), vec![1, 3, 5, 7]);
        let g72 = parallel(72);
        let fitted: Vec<usize> = (0..8).map(|k| 9 * k).collect();
        let held = heldout_for(&g72, &fitted, None, &[], 1000);
        assert_eq!(held.len(), 64);
        assert_eq!(unique_directions(&g72, &held), 32);
        assert!(held.iter().all(|&v| v % 9 != 0));
    }

    #[test]
    fn a_cone_beam_has_no_mirror_rule() {
        let grid = VolumeGrid::covering(1.0, 2.0, 8, 8, 8);
        let g = Geometry::Cone(ConeBeam {
            angles: even_angles(8),
            detector: Detector::matching(&grid),
            source_distance: 6.0,
            detector_distance: 3.0,
        });
        let held = heldout_for(&g, &[0], None, &[], 100);
        assert_eq!(held, vec![1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(unique_directions(&g, &held), 7);
    }

    #[test]
    fn a_volume_exact_in_the_support_scores_infinite_inside_and_low_over_the_box() {
        // 40³: the SSIM windows that fit in the box reach past the cylinder's edge.
        let n = 40;
        let grid = VolumeGrid::covering(1.0, 2.0, n, n, n);
        let support = Support::new(&grid, 1.0);
        let mask = support.mask();
        let truth = Array4::from_shape_fn((2, n, n, n), |(t, k, j, i)| {
            if mask[[k, j, i]] {
                0.5 + (k as f32 / n as f32) + 0.3 * t as f32
            } else {
                0.0
            }
        });
        // Exact inside, a haze of 0.5 outside.
        let recon = Array4::from_shape_fn(truth.dim(), |(t, k, j, i)| {
            if mask[[k, j, i]] {
                truth[[t, k, j, i]]
            } else {
                0.5
            }
        });
        let peak = range_of(truth.iter());
        let m = volume_metrics(
            truth.view(),
            &recon,
            &[0, 1],
            &[0],
            &[],
            &support,
            1.5,
            peak,
        )
        .unwrap();
        assert_eq!(m.psnr_per_frame, vec![f64::INFINITY; 2]);
        assert_eq!(m.mean.psnr, f64::INFINITY);
        // Box: MSE = 0.25 × (outside fraction ≈ 1 − π/4), peak ≈ 1.8.
        let outside = (grid.len() - support.voxels()) as f64 / grid.len() as f64;
        let expect = 10.0 * (peak * peak / (0.25 * outside)).log10();
        for p in &m.psnr_per_frame_box {
            assert!((p - expect).abs() < 1e-3, "{p} vs {expect}");
        }
        assert!(m.mean_box.psnr < 20.0, "{}", m.mean_box.psnr);
        assert_eq!(m.fitted_frames_box.psnr, m.psnr_per_frame_box[0]);
        // SSIM: every support window centre sees exact values inside, the haze outside lowers
        // the box mean.
        assert!(m.ssim_per_frame_box[0] < m.ssim_per_frame[0]);
        // The other way round (air exact, material wrong) the support scores lower than the box.
        let wrong_inside = Array4::from_shape_fn(truth.dim(), |(t, k, j, i)| {
            truth[[t, k, j, i]] + if mask[[k, j, i]] { 0.1 } else { 0.0 }
        });
        let w = volume_metrics(
            truth.view(),
            &wrong_inside,
            &[0, 1],
            &[0, 1],
            &[],
            &support,
            1.5,
            peak,
        )
        .unwrap();
        let inside = 10.0 * (peak * peak / 0.01).log10();
        assert!((w.mean.psnr - inside).abs() < 1e-3, "{}", w.mean.psnr);
        assert!(w.mean_box.psnr > w.mean.psnr + 0.5);
    }
}
