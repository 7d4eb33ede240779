//! The driver: validate, initialise, step to each frame time, record frames and diagnostics.

use ndarray::{Array3, ArrayView2};
use serde::Serialize;

use crate::diagnostics::{column_heights, integral_width, interface_positions, mode_amplitude};
use crate::grid::Grid;
use crate::init::initial_state;
use crate::params::{Geometry, ParamError, SimParams};
use crate::solver::{NV, Solver};

/// Why a simulation failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HydroError {
    /// A parameter is out of range.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// Density or pressure could not be kept positive even with the low-order fallback and
    /// repeated halving of the time step.
    #[error(
        "hydro: density or pressure could not be kept positive at t = {time:.6} (step {step}, \
         last tried dt = {dt:.3e}); reduce `cfl`, `a0`/`ka0` or `t_end`, or raise `p0`"
    )]
    Positivity {
        /// Simulation time of the failed step.
        time: f64,
        /// Number of accepted steps before it.
        step: u64,
        /// The smallest time step tried.
        dt: f64,
    },
}

/// Diagnostics of one frame. Heights are in domain units; `None` where the heavy-fraction 0.5
/// contour does not exist (e.g. the light fluid has reached the top).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameDiagnostics {
    /// Frame time (simulation units).
    pub time: f64,
    /// Frame time in linear e-folding times, σ t.
    pub growth_time: f64,
    /// Height of the bubble front (topmost heavy-fraction 0.5 crossing).
    pub bubble: Option<f64>,
    /// Height of the spike front (lowest 0.5 crossing).
    pub spike: Option<f64>,
    /// Bubble height above the unperturbed interface, `bubble − interface_height`.
    pub bubble_height: Option<f64>,
    /// Spike depth below the unperturbed interface, `interface_height − spike`.
    pub spike_depth: Option<f64>,
    /// `bubble − spike`.
    pub mixing_width: Option<f64>,
    /// Topmost 0.5 crossing on the axis (first column).
    pub axis_top: Option<f64>,
    /// Lowest 0.5 crossing on the axis.
    pub axis_bottom: Option<f64>,
    /// Topmost 0.5 crossing at the wall (last column).
    pub wall_top: Option<f64>,
    /// Lowest 0.5 crossing at the wall.
    pub wall_bottom: Option<f64>,
    /// Integral width 6 ∫ X̄(1 − X̄) dz of the horizontally averaged heavy fraction.
    pub integral_width: f64,
    /// Amplitude of the fundamental mode of the column interface heights (from the heavy inventory).
    pub amplitude: f64,
    /// Total mass (2π-weighted volume in cylindrical geometry, per unit depth in planar).
    pub mass: f64,
    /// Heavy-fluid mass ∫ ρX dV.
    pub heavy_mass: f64,
    /// Total energy: internal + kinetic + gravitational ρ g z.
    pub energy: f64,
    /// Kinetic energy.
    pub kinetic_energy: f64,
    /// Largest speed |v|.
    pub max_speed: f64,
    /// Largest Mach number.
    pub max_mach: f64,
    /// Smallest density.
    pub min_density: f64,
    /// Smallest pressure.
    pub min_pressure: f64,
}

/// The result of [`simulate`]: frames `[t, z, r]` at uniformly spaced times and their diagnostics.
///
/// `r` and `z` are cell centres: r_i = (i + ½)·R/nr, z_j = (j + ½)·height/nz; the domain edges are
/// r ∈ [0, R] (x ∈ [0, width] in planar mode) and z ∈ [0, height].
#[derive(Debug, Clone)]
pub struct Simulation {
    /// The parameters, as given.
    pub params: SimParams,
    /// Cell-centre radii (or x), length nr.
    pub r: Vec<f64>,
    /// Cell-centre heights, length nz.
    pub z: Vec<f64>,
    /// Frame times (simulation units), `times[0] = 0`, `times[frames − 1] = t_end`.
    pub times: Vec<f64>,
    /// Density, `[t, z, r]`.
    pub density: Array3<f32>,
    /// Heavy-fluid mass fraction, `[t, z, r]`.
    pub heavy_fraction: Array3<f32>,
    /// Radial (or x) velocity, `[t, z, r]`, when `velocities = true`.
    pub velocity_r: Option<Array3<f32>>,
    /// Vertical velocity, `[t, z, r]`, when `velocities = true`.
    pub velocity_z: Option<Array3<f32>>,
    /// Diagnostics per frame.
    pub diagnostics: Vec<FrameDiagnostics>,
    /// Light-fluid density 1 − A.
    pub rho_light: f64,
    /// Heavy-fluid density 1 + A.
    pub rho_heavy: f64,
    /// Wavenumber of the fundamental mode.
    pub wavenumber: f64,
    /// Classical linear growth rate sqrt(A g k).
    pub growth_rate: f64,
    /// Resolved initial amplitude a0.
    pub a0: f64,
    /// Resolved pressure at the interface height.
    pub p0: f64,
    /// Unperturbed interface height.
    pub interface_height: f64,
    /// Accepted time steps.
    pub steps: u64,
    /// Cell-steps that used first-order face states (the positivity fallback).
    pub fallback_cells: u64,
    /// Step attempts that were redone because an update was not positive.
    pub retries: u64,
}

impl Simulation {
    /// Everything an artifact's attributes need: the parameters, the resolved quantities and the
    /// per-frame diagnostics, as JSON.
    #[must_use]
    pub fn attributes(&self) -> serde_json::Value {
        serde_json::json!({
            "params": self.params,
            "rho_light": self.rho_light,
            "rho_heavy": self.rho_heavy,
            "wavenumber": self.wavenumber,
            "growth_rate": self.growth_rate,
            "a0": self.a0,
            "p0": self.p0,
            "interface_height": self.interface_height,
            "steps": self.steps,
            "fallback_cells": self.fallback_cells,
            "retries": self.retries,
            "times": self.times,
            "diagnostics": self.diagnostics,
        })
    }

    /// Number of frames.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.times.len()
    }
}

/// Runs one simulation. `progress` receives the fraction done (0 to 1), once per frame and every
/// 64 steps. Deterministic: the same parameters give bit-identical output for any thread count.
///
/// # Errors
/// [`HydroError::Param`] if a parameter is out of range (checked first, see
/// [`SimParams::validate`]); [`HydroError::Positivity`] if a step cannot keep density and pressure
/// positive.
pub fn simulate(
    params: &SimParams,
    progress: &mut dyn FnMut(f64),
) -> Result<Simulation, HydroError> {
    params.validate()?;
    let grid = Grid::new(
        params.geometry,
        params.nr,
        params.nz,
        params.radius,
        params.height,
    );
    let init = initial_state(params, &grid);
    let fields: [&[f64]; NV] = std::array::from_fn(|v| &init.fields[v][..]);
    let mut solver = Solver::new(grid.clone(), params.gamma, params.g, params.cfl, fields);
    drop(init);

    let frames = params.frames;
    let (nr, nz) = (params.nr, params.nz);
    let t_end = params.t_end_physical();
    let times: Vec<f64> = (0..frames)
        .map(|k| t_end * k as f64 / (frames - 1) as f64)
        .collect();
    let mut out = Output::new(frames, nz, nr, params.velocities);
    let context = DiagContext::new(params, &grid);
    out.record(0, &solver, &context, 0.0);
    let mut done = 0.0f64;
    let mut report = |fraction: f64| {
        done = done.max(fraction.min(1.0));
        progress(done);
    };
    report(0.0);
    let mut t = 0.0;
    for (k, &target) in times.iter().enumerate().skip(1) {
        while t < target {
            let remaining = target - t;
            let dt = solver
                .advance(remaining)
                .map_err(|f| HydroError::Positivity {
                    time: t,
                    step: solver.steps,
                    dt: f.dt,
                })?;
            t = if dt >= remaining { target } else { t + dt };
            if solver.steps.is_multiple_of(64) {
                report(t / t_end);
            }
        }
        out.record(k, &solver, &context, target);
        report(k as f64 / (frames - 1) as f64);
    }
    Ok(Simulation {
        params: params.clone(),
        r: grid.r.clone(),
        z: grid.z.clone(),
        times,
        density: out.density,
        heavy_fraction: out.heavy,
        velocity_r: out.vr,
        velocity_z: out.vz,
        diagnostics: out.diagnostics,
        rho_light: params.rho_light(),
        rho_heavy: params.rho_heavy(),
        wavenumber: params.wavenumber(),
        growth_rate: params.growth_rate(),
        a0: params.amplitude(),
        p0: params.pressure_at_interface(),
        interface_height: params.interface_z(),
        steps: solver.steps,
        fallback_cells: solver.fallback_cells,
        retries: solver.retries,
    })
}

struct DiagContext {
    geometry: Geometry,
    r: Vec<f64>,
    z: Vec<f64>,
    dz: f64,
    height: f64,
    z0: f64,
    k: f64,
    sigma: f64,
}

impl DiagContext {
    fn new(params: &SimParams, grid: &Grid) -> Self {
        Self {
            geometry: params.geometry,
            r: grid.r.clone(),
            z: grid.z.clone(),
            dz: grid.dz,
            height: params.height,
            z0: params.interface_z(),
            k: params.wavenumber(),
            sigma: params.growth_rate(),
        }
    }
}

struct Output {
    density: Array3<f32>,
    heavy: Array3<f32>,
    vr: Option<Array3<f32>>,
    vz: Option<Array3<f32>>,
    diagnostics: Vec<FrameDiagnostics>,
    scratch: ndarray::Array2<f64>,
}

impl Output {
    fn new(frames: usize, nz: usize, nr: usize, velocities: bool) -> Self {
        let arr = || Array3::<f32>::zeros((frames, nz, nr));
        Self {
            density: arr(),
            heavy: arr(),
            vr: velocities.then(arr),
            vz: velocities.then(arr),
            diagnostics: Vec::with_capacity(frames),
            scratch: ndarray::Array2::zeros((nz, nr)),
        }
    }

    #[allow(clippy::cast_possible_truncation)]
    fn record(&mut self, k: usize, solver: &Solver, ctx: &DiagContext, time: f64) {
        let (nr, nz) = (solver.grid.nr, solver.grid.nz);
        for j in 0..nz {
            for i in 0..nr {
                self.density[(k, j, i)] = solver.prim(0, j, i) as f32;
                self.heavy[(k, j, i)] = solver.prim(4, j, i) as f32;
                self.scratch[(j, i)] = solver.prim(4, j, i);
                if let (Some(vr), Some(vz)) = (self.vr.as_mut(), self.vz.as_mut()) {
                    vr[(k, j, i)] = solver.prim(1, j, i) as f32;
                    vz[(k, j, i)] = solver.prim(2, j, i) as f32;
                }
            }
        }
        let heavy: ArrayView2<f64> = self.scratch.view();
        let pos = interface_positions(heavy, &ctx.z);
        let heights = column_heights(heavy, ctx.dz, ctx.height);
        let totals = solver.totals();
        self.diagnostics.push(FrameDiagnostics {
            time,
            growth_time: time * ctx.sigma,
            bubble: pos.bubble,
            spike: pos.spike,
            bubble_height: pos.bubble.map(|b| b - ctx.z0),
            spike_depth: pos.spike.map(|s| ctx.z0 - s),
            mixing_width: pos.mixing_width,
            axis_top: pos.axis.top,
            axis_bottom: pos.axis.bottom,
            wall_top: pos.wall.top,
            wall_bottom: pos.wall.bottom,
            integral_width: integral_width(heavy, &ctx.r, ctx.geometry, ctx.dz),
            amplitude: mode_amplitude(&heights, &ctx.r, ctx.geometry, ctx.k),
            mass: totals.mass,
            heavy_mass: totals.heavy_mass,
            energy: totals.energy,
            kinetic_energy: totals.kinetic,
            max_speed: totals.max_speed,
            max_mach: totals.max_mach,
            min_density: totals.min_density,
            min_pressure: totals.min_pressure,
        });
    }
}
