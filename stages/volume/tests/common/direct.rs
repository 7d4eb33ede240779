//! The reference voxelisations, one point at a time: the symmetric base (`ProfileView::eval_row`
//! averaged over `supersample²` points at each voxel's z centre) and, where a support touches,
//! [`FramePerturbation::density`] averaged over `supersample³` points: how `materialize` and
//! `materialize_perturbed` worked before they shared work between samples. Shared by the tests
//! and the `materialize` bench.

use ndarray::{Array3, Axis};
use rayon::prelude::*;
use sdt_volume::{FramePerturbation, LiftedSequence, Support};

/// Frame `t` of `seq` without perturbation, evaluated point by point.
#[must_use]
pub fn materialize_base_direct(seq: &LiftedSequence, t: usize) -> Array3<f32> {
    let prof = seq.profile(t);
    let g = seq.grid;
    let s = seq.supersample;
    let off = |a: usize, d: f64| ((a as f64 + 0.5) / s as f64 - 0.5) * d;
    let mut out = Array3::<f32>::zeros(g.shape());
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(k, mut slice)| {
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let (xc, yc) = (g.x_centre(i), g.y_centre(j));
                    let mut acc = 0.0;
                    for oy in 0..s {
                        for ox in 0..s {
                            acc += prof.eval_row(k, (xc + off(ox, g.dx)).hypot(yc + off(oy, g.dy)));
                        }
                    }
                    slice[[j, i]] = (acc * (1.0 / (s * s) as f64)) as f32;
                }
            }
        });
    out
}

/// Frame `t` of `seq` with `pert`, evaluated point by point.
#[must_use]
pub fn materialize_direct(seq: &LiftedSequence, pert: &FramePerturbation, t: usize) -> Array3<f32> {
    let mut vol = materialize_base_direct(seq, t);
    if pert.is_identity() {
        return vol;
    }
    let base = seq.profile(t);
    let g = seq.grid;
    let s = seq.supersample;
    let balls = pert.support_balls();
    let global = pert.support() == Support::Global;
    let half = [g.dx / 2.0, g.dy / 2.0, g.dz / 2.0];
    let off = |a: usize, d: f64| ((a as f64 + 0.5) / s as f64 - 0.5) * d;
    vol.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(k, mut slice)| {
            let zc = g.z_centre(k);
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let c = [g.x_centre(i), g.y_centre(j), zc];
                    let touched = global
                        || balls.iter().any(|b| {
                            let d2: f64 = (0..3)
                                .map(|a| ((b.centre[a] - c[a]).abs() - half[a]).max(0.0).powi(2))
                                .sum();
                            d2 <= b.radius * b.radius
                        });
                    if !touched {
                        continue;
                    }
                    let mut acc = 0.0;
                    for cz in 0..s {
                        for by in 0..s {
                            for ax in 0..s {
                                acc += pert.density(
                                    &base,
                                    [
                                        c[0] + off(ax, g.dx),
                                        c[1] + off(by, g.dy),
                                        c[2] + off(cz, g.dz),
                                    ],
                                );
                            }
                        }
                    }
                    slice[[j, i]] = (acc / (s * s * s) as f64) as f32;
                }
            }
        });
    vol
}
