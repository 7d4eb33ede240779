//! # sdt-hydro: two-fluid Rayleigh–Taylor hydrodynamics in (r, z) or (x, z)
//!
//! A compressible Euler solver with gravity (ideal gas, one γ) that carries a passive heavy-fluid
//! mass fraction, in axisymmetric cylindrical (r, z) or planar (x, z) geometry. Heavy fluid
//! (ρ_h = 1 + A) lies over light fluid (ρ_l = 1 − A) in hydrostatic equilibrium, gravity along
//! −z, the interface displaced by a0·J0(k r) (k = 3.8317/R) or a0·cos(k x) (k = 2π/width); the
//! solver returns frames `[t, z, r]` of density and heavy fraction at uniformly spaced times with
//! per-frame diagnostics (bubble and spike fronts, mixing width, mass, energy).
//!
//! ## Getting started
//! ```
//! use sdt_hydro::{simulate, SimParams, TimeUnit};
//!
//! // A coarse axisymmetric run to 4 linear e-folding times, from TOML as a pipeline gives it.
//! let params: SimParams = toml::from_str(r#"
//!     atwood = 0.5
//!     g = 1.0
//!     ka0 = 0.1
//!     t_end = 4.0
//!     time_unit = "growth"
//!     nr = 16
//!     nz = 64
//!     frames = 5
//! "#).unwrap();
//! let sim = simulate(&params, &mut |_fraction| {}).unwrap();
//! assert_eq!(sim.density.shape(), &[5, 64, 16]);
//! let (first, last) = (&sim.diagnostics[0], &sim.diagnostics[4]);
//! // The bubble has risen and mass is conserved to round-off.
//! assert!(last.bubble_height.unwrap() > 2.0 * first.bubble_height.unwrap());
//! assert!(((last.mass - first.mass) / first.mass).abs() < 1e-12);
//! # let _ = TimeUnit::Growth;
//! ```
//!
//! Bad parameters give an error that names the parameter and its allowed range:
//! ```
//! let mut params = sdt_hydro::SimParams::new(1.2, 1.0, 1.0);
//! let err = params.validate().unwrap_err();
//! assert_eq!(err.to_string(), "parameter `atwood` = 1.2 is out of range: allowed 0 < atwood < 1");
//! ```
//!
//! ## Recommended settings
//! In incompressible flow g only rescales time, and with the default `p0` (∝ g) the compressible
//! problem scales the same way; so a sweep over (A, g) reaches the same stage of growth only if
//! `t_end` is measured in e-folding times. Both configurations below use `time_unit = "growth"`,
//! height 4R (interface at mid-height) and the default `p0`.
//!
//! - Quick pipeline (seconds for a few sequences): `nr = 16`, `nz = 64`, `t_end = 6`,
//!   `frames = 13` — about 0.2–0.4 s per run on one core (26 cells per wavelength: growth rate
//!   ~13% low, fine for smoke tests).
//! - Paper sweep (54 sequences, A ∈ {0.1, 0.2, 0.33, 0.5, 0.7, 0.9} × g ∈ {0.5, 1, 2} ×
//!   k·a0 ∈ {0.02, 0.05, 0.1}): `nr = 64`, `nz = 256`, `t_end = 6`, `frames = 25` — 105 cells
//!   per wavelength (linear growth rate within ~3% of sqrt(A g k)); every run is nonlinear by the
//!   last frames (k·h_b > 2 even for A = 0.1, k·a0 = 0.02) and the fastest spikes (A = 0.9,
//!   k·a0 = 0.1) stay inside the domain. About 10–20 s per run on one core.
//!
//! ```
//! let paper: sdt_hydro::SimParams = toml::from_str(r#"
//!     atwood = 0.9
//!     g = 2.0
//!     ka0 = 0.1
//!     nr = 64
//!     nz = 256
//!     height = 4.0
//!     t_end = 6.0
//!     time_unit = "growth"
//!     frames = 25
//! "#).unwrap();
//! paper.validate().unwrap();
//! ```
//!
//! ## Design
//! **Equations.** Conserved variables (ρ, ρv_r, ρv_z, E, ρX) with
//! ∂U/∂t + (1/r^α) ∂(r^α F)/∂r + ∂G/∂z = S, α = 1 (cylindrical) or 0 (planar). The sources are
//! the geometric pressure term p/r in the radial momentum equation and gravity: −ρg in the
//! z momentum and −g·(mass flux) in the energy equation.
//!
//! **Scheme.** Unsplit MUSCL-Hancock (second order in space and time): monotonised-central
//! limited slopes of the primitive variables, a half-step predictor with the primitive-form
//! equations (including the u/r geometric terms and gravity), HLLC fluxes at every face, and one
//! conservative update with r-weighted face areas and volumes. The time step is adaptive,
//! Δt = cfl / max((|v_r| + c)/Δr + (|v_z| + c)/Δz), and lands exactly on each frame time.
//!
//! **Well-balancing.** The hydrostatic state kept exactly at rest is the *discrete* one,
//! p_{j+1} − p_j = −gΔz(ρ_j + ρ_{j+1})/2, which is how the initial pressure is built. In z the
//! pressure is reconstructed as a deviation from that balance: the limited slope acts on
//! δp = Δp + gΔz·ρ̄, which vanishes at rest, and the face pressures are p_j ∓ gΔzρ_j/2 plus the
//! limited deviation. At rest the two states at every z face then have equal pressure and zero
//! velocity, HLLC returns exactly the pressure as momentum flux and zero mass and energy flux, and
//! the face pressure difference cancels the source −gρ_j (time-centred as (ρⁿ + ρⁿ⁺¹)/2) to
//! round-off. In r, the geometric source is written as a flux difference,
//! −[r₊(F₊ − p_c) − r₋(F₋ − p_c)]/(r_iΔr), so a radially uniform pressure gives exactly zero. The
//! energy source uses the face mass fluxes, so mass and total energy (including ρgz) are
//! conserved to round-off. Top and bottom ghost cells are mirrored with the pressure extrapolated
//! hydrostatically; walls (and the axis, whose face has zero area) pass only a pressure.
//!
//! **Positivity.** Face states whose predicted density or pressure is not positive fall back to
//! piecewise-constant states in that cell. If an update would still give a non-positive or
//! non-finite density or pressure, the step is redone with those cells and their neighbours on
//! first-order states and the more diffusive HLL flux (Einfeldt speeds); after three such tries
//! the time step is halved. A run either stays positive and finite or returns
//! [`HydroError::Positivity`]; it never outputs NaN.
//!
//! **Parallelism and determinism.** Each step processes bands of rows in parallel with rayon; the
//! rows of a band are pipelined so that face states are predicted once per row. The arithmetic of
//! every cell is independent of the banding, the time step is a max-reduction, and the diagnostic
//! sums run in a fixed order (Neumaier-compensated), so output is bit-identical for any thread
//! count.
//!
//! **Parameters.** See [`SimParams`]; `time_unit = "growth"` measures `t_end` in 1/sqrt(A g k) so
//! one sweep value reaches the same stage for every (A, g). With the default `p0` the top
//! pressure is 10·ρ_h·g·R, so the flow stays at low Mach number for every g.
#![warn(missing_docs)]

pub mod bessel;
pub mod diagnostics;
mod grid;
mod init;
mod params;
mod riemann;
mod simulate;
mod solver;

pub use params::{
    DEFAULT_KA0, Geometry, MAX_A0_DEPTH_FRACTION, MAX_A0_WAVELENGTHS, MAX_FRAMES, MAX_MODES,
    MAX_NR, MAX_NZ, MAX_STEPS, MEMORY_LIMIT_BYTES, MIN_CELLS, ParamError, SimParams, TimeUnit,
};
pub use simulate::{FrameDiagnostics, HydroError, Simulation, simulate};

/// Selects the portable build of the solver kernels even where AVX2 is available (`true`), or
/// the fastest available (`false`, the default). Both give bit-identical results; this exists so
/// that tests can check it.
#[doc(hidden)]
pub fn use_portable_kernels(portable: bool) {
    solver::PORTABLE_KERNELS.store(portable, std::sync::atomic::Ordering::Relaxed);
}
