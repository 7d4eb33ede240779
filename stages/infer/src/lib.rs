//! # sdt-infer: physical parameters from radiographs, and forecasts by simulation
//!
//! Given the observed radiographs of one Rayleigh–Taylor sequence (its first frames, one or a
//! few views each, with photon noise) and the fixed experimental setup, this crate estimates
//! the Atwood number A, gravity g and initial amplitude k·a0 by simulation-based inversion —
//! `sdt-hydro` simulation → lift → exact (Abel) projection → Poisson misfit against the
//! observed views — reports intervals, the correlation matrix and the fit's history, and
//! simulates the estimate forward to every frame time (the later frames a neural field never
//! saw). Two baselines come with it: the nearest library entry (e.g. a training sequence) by
//! misfit, and a linear-theory fit a0·cosh(σ t) of the interface amplitude measured from the
//! radiographs.
//!
//! ## Getting started
//! ```
//! use sdt_infer::{
//!     Acquisition, FlowSetup, InferConfig, KnownSetup, Observation, PhysParams, TimeGrid,
//!     forecast, infer,
//! };
//! use sdt_volume::LiftParams;
//! use sdt_xray::ProjectParams;
//!
//! // The known setup: the vessel and gas (here sdt-hydro's defaults), the lift and projection.
//! let setup = KnownSetup {
//!     flow: FlowSetup { interface_width: 4.0 / 48.0, ..FlowSetup::default() },
//!     acquisition: Acquisition {
//!         lift: LiftParams { size: 24, ..LiftParams::default() },
//!         project: ProjectParams { num_views: 4, ..ProjectParams::default() },
//!     },
//! };
//! // Synthetic noise-free data: a 12 × 48 simulation at 7 frames, projected (all views alike).
//! let truth = PhysParams::new(0.5, 1.0, 0.1);
//! let times: Vec<f64> = (0..7).map(|i| 0.6 * i as f64).collect();
//! let frames = forecast(&setup, &truth, 12, &times).unwrap();
//! let p = frames.line_integrals(&setup).unwrap(); // [t, v, u]
//! let projections = ndarray::Array4::from_shape_fn((7, 4, p.dim().1, p.dim().2),
//!     |(t, _, v, u)| p[[t, v, u]]);
//! // Observe view 0 of the first 5 frames; infer at the data's resolution only.
//! let obs = Observation::first_frames(times, projections, 5, &[0]).unwrap();
//! let config = InferConfig { levels: vec![12], ..InferConfig::default() };
//! let fit = infer(&setup, &obs, &config, &[]).unwrap();
//! assert!((fit.atwood.value - 0.5).abs() < 0.01);
//! assert!((fit.g.value / 1.0 - 1.0).abs() < 0.05);
//! assert!(fit.atwood.contains(fit.estimate.atwood));
//! assert_eq!(fit.forecast.frames.density.dim().0, 7); // every frame time, later ones included
//! # let _ = TimeGrid::new(&[0.0, 1.0]).unwrap();
//! ```
//!
//! ## Design
//! **Known setup versus inferred.** [`KnownSetup`] holds what an experimenter fixes before the
//! shot: the vessel (radius R, height, interface height), the gas (γ, the background-pressure
//! rule), the initial interface profile's width, the lift (voxel grid, interpolation) and the
//! acquisition (geometry, detector, attenuation κ, noise model and I0, blur, output quantity),
//! plus the physical frame times. Inferred: A, g, k·a0. Deliberately *not* known: the
//! simulation's `t_end` and `time_unit` — sdt's pipelines set `t_end` in e-folding times
//! 1/sqrt(A g k), so the time grid of a sequence encodes σ; the inference uses only the
//! physical times of the frames it sees ([`FlowSetup::from_sim_params`] drops those fields).
//!
//! **Identifiability.** In the linear regime the interface grows as a0·cosh(σ t) with
//! σ = sqrt(A g k), so the *shape* of the growth only reveals σ·t and a0, and g and the time unit
//! are interchangeable. Three things break the degeneracy here:
//! 1. *The attenuation contrast reveals A directly.* μ = κρ with the same κ for both fluids, so
//!    the line integrals above and below the interface (same chords) have the ratio ρ_h/ρ_l, and
//!    A = (ρ_h − ρ_l)/(ρ_h + ρ_l) by definition — whatever the density model and without
//!    knowing κ. With sdt's ρ = 1 ± A and a known κ, the absolute level says the same again. At
//!    I0 = 1e4–1e5 over ~10⁴ pixels per frame, A is measured to ~1e-4 from the first frame.
//! 2. *Physical times are known*, so σ (not σ·t) is measured, and with A and k = j₁,₁/R known,
//!    g = σ²/(A k).
//! 3. *Nonlinear growth* (bubbles approach U_b ∝ sqrt(A/(1+A)), spikes sqrt(A/(1−A))) gives A a
//!    second, independent handle once k·h ≳ 1.
//!
//! So all three parameters are identifiable from the observed frames; what remains is a
//! correlation between g and k·a0 (a larger seed growing more slowly fits the early frames
//! nearly as well), reported in [`Inference::correlation`]. If the contrast were unusable (an
//! unknown, different κ for each fluid), only σ and a0 would be identified from linear frames.
//!
//! **Misfit.** Records are converted back to photon counts N = I0·e^{−p} and compared with the
//! expected counts λ = I0·e^{−P} of the model's exact line integrals P by the Poisson deviance
//! 2[λ − N + N ln(N/λ)] (Gaussian noise: squared normalised residuals), so the misfit is the
//! negative log-likelihood and its Fisher matrix gives the covariance. An optional robust loss
//! ([`Loss`]) bounds each pixel's influence. The forward model is axisymmetric, so one
//! projection serves every view.
//!
//! **Symmetry-broken data.** A dense sphere off the axis is something the model cannot
//! explain; fitted by least squares it would bias the interface. But every view of an
//! axisymmetric scene is mirror-symmetric in u, so [`SymmetryMask`] flags, from the data alone,
//! pixels whose antisymmetric part p(v, u) − p(v, −u) exceeds the noise, and drops them and their
//! mirror pixels: the misfit stays one fixed function of the parameters, the sphere's footprint
//! is removed from every view, and a symmetric sequence loses almost nothing. It cannot see a
//! perturbation centred on the axis.
//!
//! **Search.** The start is the linear-theory estimate (A from contrast, σ and a0 from the
//! cosh fit), a small grid of factors around it and any caller-given candidates or library
//! entries, all evaluated on the coarsest level; the best is refined level by level (default
//! 16 then 32 cells across the radius) by Levenberg–Marquardt on the Gauss–Newton/Fisher model
//! of the misfit, whose Jacobian of the expected counts comes from forward differences (three
//! simulations per iteration, run in parallel) — derivative-free as far as the solver is
//! concerned; Nelder–Mead is available too. Coordinates are (A, ln g, ln k·a0). Simulations are
//! cached by parameters and resolution within a fit. Fewer frames would not save much: a run
//! costs what its last frame time costs, so the budget goes to resolution instead.
//!
//! **Resolution.** The solver's growth depends on its resolution (numerical diffusion thickens
//! the interface and slows the growth: fitted at 32 cells across the radius to data made at 64,
//! g comes out ~10% high and k·a0 ~15% low). The error is close to first order in the cell
//! size, so the optima of the last two levels are extrapolated (Richardson, order 1 by default)
//! to the data's resolution when the setup knows it ([`FlowSetup::data_nr`], a resolution option
//! of synthetic data) and to the continuum otherwise. A finer *correction* resolution is then
//! used a few times (by default once, at the data's resolution, when the setup knows it and it
//! is finer than the last level: [`InferConfig::correction_for`]): its prediction at the current
//! estimate corrects the last level's additively (output space mapping) and the last level is
//! refined again. On 8 validation sequences simulated at twice the last level's resolution
//! this took the k·a0 error from 18 % to 2 % (mean) for ~10 % more time (BENCHMARKS.md,
//! "infer"). The forecast
//! is simulated at the correction resolution, else at the data's when extrapolating to it,
//! else at the last level.
//!
//! **Intervals.** The covariance is the inverse Fisher matrix (central differences at the
//! estimate) times the dispersion max(1, deviance/(n − 3)), which absorbs model error the
//! noise model does not know about. Resolution error is systematic and dwarfs photon noise, so
//! a systematic standard deviation is added in quadrature ([`Inference::systematic`]): half the
//! shift of the last extrapolation or correction (or the whole shift over the last change of
//! resolution when neither ran). Intervals are the estimate ± 1.96 of the total, in the
//! coordinates (so g and k·a0 get multiplicative intervals).
//!
//! **No leakage.** The observation carries every frame and view plus the mask `observed`; a
//! private gate reads the masked-in images only, so replacing the others by noise leaves the
//! estimate bit-identical (tested). **Determinism.** No randomness; every parallel sum is split
//! per frame and added in frame order, and `sdt-hydro` is bit-identical for any thread count.

mod config;
mod error;
mod fit;
mod fitter;
mod forecast;
mod forward;
mod linear;
mod misfit;
mod observation;
mod optim;
mod params;
mod result;
mod setup;

pub use config::{InferConfig, LibraryEntry, Refine, StartConfig};
pub use error::InferError;
pub use fit::infer;
pub use forecast::{Forecast, forecast, projection_psnr, support_mask, support_psnr};
pub use forward::{
    MAX_GRID_FRAMES, SimFrames, TimeGrid, lift_frames, line_integrals, simulate_frames,
};
pub use linear::{LinearFit, fit_cosh, linear_baseline};
pub use misfit::{Loss, SymmetryMask};
pub use observation::Observation;
pub use optim::{
    LmOptions, Minimum, NmOptions, Quadratic, invert_spd, levenberg_marquardt, nelder_mead,
    solve_spd,
};
pub use params::{Bounds, PARAMETER_NAMES, PhysParams};
pub use result::{Evaluation, Inference, Interval, LevelKind, LevelResult, NearestMatch, Phase};
pub use setup::{Acquisition, Fidelity, FlowSetup, KnownSetup};
