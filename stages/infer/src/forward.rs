//! The forward model: candidate parameters → `sdt-hydro` frames → lift → exact projection.

use ndarray::{Array3, Axis};
use sdt_volume::{FramePerturbation, LiftedSequence, lift};
use sdt_xray::{NoiseModel, Output, ProjectParams, SceneProjector};

use crate::error::InferError;
use crate::params::PhysParams;
use crate::setup::{Fidelity, KnownSetup};

/// Largest number of frames a forward simulation may record.
pub const MAX_GRID_FRAMES: usize = 4096;

/// Times as integer multiples of one step: `t_i = steps[i]·dt`.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeGrid {
    /// The step.
    pub dt: f64,
    /// The multiple of `dt` of each time.
    pub steps: Vec<usize>,
}

impl TimeGrid {
    /// The coarsest uniform grid from 0 that contains every time (to a relative 1e-6).
    ///
    /// # Errors
    /// [`InferError::Observation`] if no step of the form (smallest gap)/m, m ≤ 64, fits, or
    /// the grid would need more than [`MAX_GRID_FRAMES`] frames.
    pub fn new(times: &[f64]) -> Result<Self, InferError> {
        let mut sorted: Vec<f64> = times.to_vec();
        sorted.push(0.0);
        sorted.sort_by(f64::total_cmp);
        sorted.dedup();
        let t_max = *sorted.last().unwrap_or(&0.0);
        let gap = sorted
            .windows(2)
            .map(|w| w[1] - w[0])
            .filter(|&d| d > 1e-9 * t_max.max(1e-300))
            .fold(f64::INFINITY, f64::min);
        if !gap.is_finite() {
            return Err(InferError::Observation(
                "the frame times span no interval (all are 0)".into(),
            ));
        }
        for m in 1..=64 {
            let dt = gap / m as f64;
            let steps: Vec<usize> = times.iter().map(|t| (t / dt).round() as usize).collect();
            let fits = times
                .iter()
                .zip(&steps)
                .all(|(t, &k)| (t / dt - k as f64).abs() <= 1e-6);
            if fits {
                let max = steps.iter().copied().max().unwrap_or(0);
                if max + 1 > MAX_GRID_FRAMES {
                    return Err(InferError::Observation(format!(
                        "the frame times need a grid of {} frames (step {dt}); at most {MAX_GRID_FRAMES}",
                        max + 1
                    )));
                }
                return Ok(Self { dt, steps });
            }
        }
        Err(InferError::Observation(
            "the frame times are not on a uniform grid k·dt (what `simulate` records)".into(),
        ))
    }

    /// The last step.
    #[must_use]
    pub fn last(&self) -> usize {
        self.steps.iter().copied().max().unwrap_or(0)
    }
}

/// Frames of one forward simulation at the requested times.
#[derive(Debug, Clone)]
pub struct SimFrames {
    /// Density `[t, z, r]` at the requested times.
    pub density: Array3<f32>,
    /// Heavy-fluid mass fraction `[t, z, r]`.
    pub heavy_fraction: Array3<f32>,
    /// Cell-centre radii.
    pub r: Vec<f64>,
    /// Cell-centre heights.
    pub z: Vec<f64>,
}

/// Runs `sdt-hydro` for `theta` at `fidelity` and returns the frames at `grid`'s times.
///
/// # Errors
/// The solver's error (a parameter out of its range, or a positivity failure).
pub fn simulate_frames(
    setup: &KnownSetup,
    theta: &PhysParams,
    fidelity: Fidelity,
    grid: &TimeGrid,
) -> Result<SimFrames, sdt_hydro::HydroError> {
    let last = grid.last().max(1);
    let params = setup
        .flow
        .sim_params(theta, fidelity, last as f64 * grid.dt, last + 1);
    let sim = sdt_hydro::simulate(&params, &mut |_| {})?;
    Ok(SimFrames {
        density: sim.density.select(Axis(0), &grid.steps),
        heavy_fraction: sim.heavy_fraction.select(Axis(0), &grid.steps),
        r: sim.r,
        z: sim.z,
    })
}

/// The projection parameters of the symmetric forward model: one view, noise-free line
/// integrals (every view of an axisymmetric scene about the rotation axis is the same).
pub(crate) fn single_view(p: &ProjectParams) -> ProjectParams {
    ProjectParams {
        angles_deg: Some(vec![0.0]),
        noise: NoiseModel::None,
        blur: 0.0,
        output: Output::LineIntegral,
        ..p.clone()
    }
}

/// Lifts simulated frames as the data's `lift` stage did.
///
/// # Errors
/// Lift errors (bad parameters or frames).
pub fn lift_frames(setup: &KnownSetup, frames: &SimFrames) -> Result<LiftedSequence, InferError> {
    let f = &setup.flow;
    Ok(lift(
        frames.density.view(),
        &frames.r,
        &frames.z,
        f.radius,
        f.height,
        &setup.acquisition.lift,
    )?)
}

/// Noise-free attenuation line integrals `[t, v, u]` (κ applied) of simulated frames, valid for
/// every view.
///
/// # Errors
/// Lift or projection errors.
pub fn line_integrals(setup: &KnownSetup, frames: &SimFrames) -> Result<Array3<f32>, InferError> {
    let seq = lift_frames(setup, frames)?;
    let params = single_view(&setup.acquisition.project);
    let projector = SceneProjector::new(&seq, &params)?;
    let [_, nv, nu] = projector.geometry().shape();
    let nt = seq.num_frames();
    let kappa = setup.acquisition.project.attenuation as f32;
    let mut out = Array3::<f32>::zeros((nt, nv, nu));
    for (t, mut img) in out.outer_iter_mut().enumerate() {
        let buf = img.as_slice_mut().expect("fresh arrays are contiguous");
        projector.line_integrals(t, &FramePerturbation::identity(t), buf)?;
        for v in buf.iter_mut() {
            *v *= kappa;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_grid_finds_the_step() {
        let g = TimeGrid::new(&[0.0, 0.25, 0.5, 1.0]).unwrap();
        assert!((g.dt - 0.25).abs() < 1e-15);
        assert_eq!(g.steps, vec![0, 1, 2, 4]);
        let g = TimeGrid::new(&[0.5, 0.75]).unwrap();
        assert_eq!(g.steps, vec![2, 3]);
        let g = TimeGrid::new(&[0.0, 0.3, 0.5]).unwrap();
        assert_eq!(g.steps, vec![0, 3, 5]);
        assert!(TimeGrid::new(&[0.0, 0.0]).is_err());
        assert!(TimeGrid::new(&[0.0, 1.0, std::f64::consts::PI]).is_err());
    }
}
