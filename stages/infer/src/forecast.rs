//! Forecasts: the fitted (or any) parameters simulated forward to requested frame times, and
//! helpers to score them against held-out frames.

use ndarray::{Array3, ArrayView3, ArrayView4, Axis};
use sdt_volume::{LiftedSequence, VolumeGrid};

use crate::error::InferError;
use crate::forward::{SimFrames, TimeGrid, lift_frames, line_integrals, simulate_frames};
use crate::params::PhysParams;
use crate::setup::{Fidelity, KnownSetup};

/// A simulation of some parameters at requested frame times.
#[derive(Debug, Clone)]
pub struct Forecast {
    /// The simulated parameters.
    pub params: PhysParams,
    /// The solver resolution.
    pub fidelity: Fidelity,
    /// The frame times, as requested.
    pub times: Vec<f64>,
    /// The frames (`density`, `heavy_fraction` `[t, z, r]`, cell centres `r`, `z`).
    pub frames: SimFrames,
}

impl Forecast {
    /// The frames lifted as the data's `lift` stage does (a lazy volume: profiles per frame).
    ///
    /// # Errors
    /// Lift errors.
    pub fn lifted(&self, setup: &KnownSetup) -> Result<LiftedSequence, InferError> {
        lift_frames(setup, &self.frames)
    }

    /// Noise-free attenuation line integrals `[t, v, u]` (κ applied): the projection of every
    /// view, since the forecast is axisymmetric about the rotation axis.
    ///
    /// # Errors
    /// Lift or projection errors.
    pub fn line_integrals(&self, setup: &KnownSetup) -> Result<Array3<f32>, InferError> {
        line_integrals(setup, &self.frames)
    }
}

/// Simulates `params` at `fidelity` (solver cells across the radius; square cells) to `times`.
///
/// # Errors
/// Times not on a uniform grid, or the simulation failed.
pub fn forecast(
    setup: &KnownSetup,
    params: &PhysParams,
    nr: usize,
    times: &[f64],
) -> Result<Forecast, InferError> {
    setup.validate()?;
    let fidelity = Fidelity::square(nr, &setup.flow);
    let grid = TimeGrid::new(times)?;
    let frames = simulate_frames(setup, params, fidelity, &grid).map_err(|source| {
        InferError::Simulation {
            atwood: params.atwood,
            g: params.g,
            ka0: params.ka0,
            source,
        }
    })?;
    Ok(Forecast {
        params: *params,
        fidelity,
        times: times.to_vec(),
        frames,
    })
}

/// Mean over `frames` of the PSNR (dB, peak `peak`) of the predicted image `[t, v, u]` against
/// every view of the true projections `[t, view, v, u]`.
///
/// # Errors
/// Shapes that disagree, no frame, or a non-positive peak.
pub fn projection_psnr(
    truth: ArrayView4<f32>,
    predicted: ArrayView3<f32>,
    frames: &[usize],
    peak: f64,
) -> Result<f64, InferError> {
    let (nt, _, nv, nu) = truth.dim();
    if predicted.dim() != (nt, nv, nu) {
        return Err(InferError::Observation(format!(
            "predicted [t, v, u] = {:?} but the truth [t, view, v, u] is {:?}",
            predicted.dim(),
            truth.dim()
        )));
    }
    if frames.is_empty() || frames.iter().any(|&t| t >= nt) || !(peak > 0.0) {
        return Err(InferError::Observation(
            "projection_psnr needs frames in range and a positive peak".into(),
        ));
    }
    let mut sum = 0.0;
    for &t in frames {
        let p = predicted.index_axis(Axis(0), t);
        let mut se = 0.0;
        let mut n = 0usize;
        for view in truth.index_axis(Axis(0), t).outer_iter() {
            for (a, b) in view.iter().zip(p.iter()) {
                se += (f64::from(*a) - f64::from(*b)).powi(2);
                n += 1;
            }
        }
        sum += sdt_metrics::psnr_from_mse(se / n as f64, peak);
    }
    Ok(sum / frames.len() as f64)
}

/// `[z, y, x]` true at the voxels whose centre lies inside the cylinder of radius `radius`.
#[must_use]
pub fn support_mask(grid: &VolumeGrid, radius: f64) -> ndarray::Array3<bool> {
    Array3::from_shape_fn(grid.shape(), |(_, j, i)| {
        grid.x_centre(i).hypot(grid.y_centre(j)) <= radius
    })
}

/// PSNR (dB, peak `peak`) of a predicted volume `[z, y, x]` against the truth inside `mask`.
///
/// # Errors
/// Shapes that disagree, an empty mask, or a non-positive peak.
pub fn support_psnr(
    truth: ArrayView3<f32>,
    predicted: ArrayView3<f32>,
    mask: ArrayView3<bool>,
    peak: f64,
) -> Result<f64, InferError> {
    sdt_metrics::masked_psnr(
        truth.into_dyn(),
        predicted.into_dyn(),
        mask.into_dyn(),
        peak,
    )
    .map_err(|e| InferError::Observation(e.to_string()))
}
