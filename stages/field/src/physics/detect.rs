//! Placing the inclusions where the fitted views' residual has its largest non-axisymmetric
//! excess.

use burn::prelude::*;

use super::layout::{PhysicsLatents, PhysicsLayout};
use super::render::{PhysicsOps, inclusion_values};
use crate::FieldError;
use crate::data::distance;
use crate::model::{FieldModel, Weights, param};
use crate::problem::{Problem, truth_views};

/// Threshold of inclusion detection: the mean residual along the rays through a candidate
/// centre, as a fraction of the projection peak.
const DETECTION_THRESHOLD: f64 = 0.02;

/// Place the inclusions of every latent row of `problem` (a layout without inclusions returns
/// the weights unchanged).
///
/// The residual `data − model` of every fitted view is back-projected through the voxel
/// projector and summed over the row's views and frames (inclusions are fixed in time, so every
/// view adds evidence at the same place), and its azimuthal mean is subtracted (what an
/// axisymmetric misfit leaves is a ring, which the profile must fix, not an inclusion). The
/// maximum inside the material, divided by the number of images and the voxel size, is the
/// excess mean residual along the rays through that voxel;
/// if it exceeds [`DETECTION_THRESHOLD`] of the peak an inclusion is switched on there with a
/// radius of 2 voxels and the density that explains that residual, and the neighbourhood is
/// cleared before the next one is sought. Rows with no evidence keep their inclusions off;
/// inclusions already on are kept, and only the slots still off are placed.
pub(super) fn detect_inclusions(
    layout: &PhysicsLayout,
    ops: &PhysicsOps,
    weights: Weights<PhysicsLayout>,
    problem: &Problem,
    device: &Device,
) -> Result<Weights<PhysicsLayout>, FieldError> {
    if layout.inclusions == 0 {
        return Ok(weights);
    }
    let g = layout.grid;
    let (mut values, dims) = inclusion_values(&weights.latents);
    let [rows, k_max, cols] = dims;
    for (row, seq) in problem.sequences.iter().enumerate().take(rows) {
        let mut bp = vec![0.0f32; g.len()];
        let mut images = 0usize;
        let mut first = None;
        for (t, views) in problem.views[row].iter().enumerate() {
            if views.is_empty() {
                continue;
            }
            first.get_or_insert(t);
            let pred = layout.render_views(ops, &weights, seq, row, t, views, device)?;
            let truth = truth_views(seq, t, views);
            for (k, &v) in views.iter().enumerate() {
                let vo = ops.view(&seq.geometry, v)?;
                let Some(proj) = vo.volume else { continue };
                let res: Vec<f32> = truth
                    .index_axis(ndarray::Axis(0), k)
                    .iter()
                    .zip(pred.index_axis(ndarray::Axis(0), k).iter())
                    .map(|(a, b)| a - b)
                    .collect();
                let mut back = vec![0.0f32; g.len()];
                proj.adjoint(&res, &mut back);
                for (a, b) in bp.iter_mut().zip(back) {
                    *a += b;
                }
                images += 1;
            }
        }
        let Some(t0) = first else { continue };
        if images == 0 {
            continue;
        }
        // Only what symmetry cannot explain: subtract the back-projection's azimuthal mean
        // (rings one voxel wide per z slice), so that an axisymmetric misfit of the profile
        // (a ring) is never taken for an inclusion. A ball on the axis is axisymmetric itself
        // and left to the profile.
        let nb = (g.nx / 2 + 2).max(2);
        let ring = |v: usize| {
            let p = g.voxel_centre(v);
            let b = (p[0].hypot(p[1]) / g.dx) as usize;
            (v / (g.ny * g.nx)) * nb + b.min(nb - 1)
        };
        let mut sum = vec![0.0f64; g.nz * nb];
        let mut count = vec![0usize; g.nz * nb];
        for (v, &b) in bp.iter().enumerate() {
            sum[ring(v)] += f64::from(b);
            count[ring(v)] += 1;
        }
        for (v, b) in bp.iter_mut().enumerate() {
            let k = ring(v);
            *b -= (sum[k] / count[k] as f64) as f32;
        }
        let vol = layout.volume(ops, &weights, row, &seq.times, t0, device)?;
        let vol = vol.as_slice().unwrap_or(&[]);
        let margin = 2.0 * g.dx;
        let inside = |v: usize| {
            let p = g.voxel_centre(v);
            let k = v / (g.ny * g.nx);
            p[0].hypot(p[1]) < layout.radius - margin && k >= 2 && k + 2 < g.nz
        };
        // Only slots still off are placed: a fit that starts from codes with inclusions (a
        // training sequence refined from its trained codes) keeps them, and a new one is not
        // sought on top of them.
        let mut free = vec![];
        for k in 0..k_max {
            let at = (row * k_max + k) * cols;
            if values[at + 5] == 0.0 {
                free.push(k);
                continue;
            }
            let (c, radius, _) = layout.inclusion_ball(&values[at..at + cols]);
            for (u, b) in bp.iter_mut().enumerate() {
                if distance(g.voxel_centre(u), c) < 3.0 * radius {
                    *b = f32::NEG_INFINITY;
                }
            }
        }
        for k in free {
            let best = (0..g.len())
                .filter(|&v| inside(v))
                .max_by(|&a, &b| bp[a].total_cmp(&bp[b]).then(b.cmp(&a)));
            let Some(v) = best else { break };
            let mean_residual = f64::from(bp[v]) / images as f64 / g.dx;
            if !(mean_residual > DETECTION_THRESHOLD * problem.peak) {
                break;
            }
            let c = g.voxel_centre(v);
            let radius = 2.0 * g.dx;
            let density =
                f64::from(vol.get(v).copied().unwrap_or(0.0)) + mean_residual / (2.0 * radius);
            let p = layout.inclusion_params(c, radius, density);
            let at = (row * k_max + k) * cols;
            values[at..at + cols].copy_from_slice(&p);
            // Clear the neighbourhood before looking for the next one.
            let clear = 3.0 * radius;
            for (u, b) in bp.iter_mut().enumerate() {
                if distance(g.voxel_centre(u), c) < clear {
                    *b = f32::NEG_INFINITY;
                }
            }
        }
    }
    let Weights { net, latents } = weights;
    let id = latents.inclusion.id.val();
    let t = Tensor::<3>::from_data(TensorData::new(values, dims), device);
    let latents = PhysicsLatents {
        inclusion: param(t, id),
        ..latents
    };
    Ok(Weights { net, latents })
}
