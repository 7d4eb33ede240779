//! What an inference returns.

use serde::{Deserialize, Serialize};

use crate::forecast::Forecast;
use crate::linear::LinearFit;
use crate::params::PhysParams;
use crate::setup::Fidelity;

/// An estimate and its interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// The estimate.
    pub value: f64,
    /// Lower end.
    pub low: f64,
    /// Upper end.
    pub high: f64,
}

impl Interval {
    /// True when `x` lies in `[low, high]`.
    #[must_use]
    pub fn contains(&self, x: f64) -> bool {
        self.low <= x && x <= self.high
    }
}

/// What an evaluation was for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// A start candidate.
    Start,
    /// A library entry.
    Library,
    /// A trial point of the refinement.
    Refine,
    /// A finite-difference neighbour for the Jacobian.
    Jacobian,
    /// The correction resolution's prediction.
    Correction,
}

/// One forward evaluation of the fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The parameters.
    pub params: PhysParams,
    /// The misfit `½ Σ ρ(d)` (`+∞` where the simulation failed).
    pub misfit: f64,
    /// Index of the level in `levels` (`levels.len()` for the correction resolution).
    pub level: usize,
    /// The solver resolution.
    pub fidelity: Fidelity,
    /// Why it was evaluated.
    pub phase: Phase,
    /// True when a correction was applied to the prediction.
    pub corrected: bool,
}

/// What a [`LevelResult`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LevelKind {
    /// The optimum of one level.
    Refined,
    /// The last two levels' optima extrapolated in resolution (no optimisation).
    Extrapolated,
    /// The optimum of the last level corrected by the correction resolution.
    Corrected,
}

/// The optimum of one level, an extrapolation, or a correction round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelResult {
    /// The resolution refined on (extrapolated to: `None` for the continuum).
    pub fidelity: Option<Fidelity>,
    /// The optimum.
    pub params: PhysParams,
    /// The misfit there.
    pub misfit: f64,
    /// Optimiser iterations.
    pub iterations: usize,
    /// Optimiser evaluations.
    pub evaluations: usize,
    /// True when the optimiser met its tolerance.
    pub converged: bool,
    /// What this result is.
    pub kind: LevelKind,
}

/// The library entry with the lowest misfit (the nearest-sequence baseline).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NearestMatch {
    /// Its label.
    pub label: String,
    /// Its parameters.
    pub params: PhysParams,
    /// Its misfit at the first level.
    pub misfit: f64,
}

/// The result of [`crate::infer`].
#[derive(Debug, Clone, Serialize)]
pub struct Inference {
    /// The estimate.
    pub estimate: PhysParams,
    /// Atwood number with its interval.
    pub atwood: Interval,
    /// Gravity with its interval.
    pub g: Interval,
    /// k·a0 with its interval.
    pub ka0: Interval,
    /// The misfit `½ Σ ρ(d)` of the model the estimate optimises: the corrected last level at
    /// the estimate after a correction, else the last level at its own optimum (an
    /// extrapolated estimate has no simulated misfit of its own).
    pub misfit: f64,
    /// The deviance `Σ d` there (it sets the dispersion).
    pub deviance: f64,
    /// Pixels in the misfit (observed and kept by the symmetry mask).
    pub pixels: usize,
    /// Fraction of observed pixels the symmetry mask removed.
    pub masked_fraction: f64,
    /// The dispersion `max(1, deviance/(pixels − 3))` that scales the covariance.
    pub dispersion: f64,
    /// Simulations run (cache misses).
    pub simulations: usize,
    /// Every forward evaluation, in order.
    pub history: Vec<Evaluation>,
    /// Statistical covariance of the coordinates (A, ln g, ln k·a0): the inverse Fisher matrix
    /// times the dispersion.
    pub covariance: [[f64; 3]; 3],
    /// Systematic standard deviation per coordinate: the shift of the estimate over the last
    /// change of resolution.
    pub systematic: [f64; 3],
    /// Correlation matrix of (atwood, g, ka0) from `covariance`.
    pub correlation: [[f64; 3]; 3],
    /// The optimum of every level and correction round.
    pub levels: Vec<LevelResult>,
    /// The linear-theory baseline.
    pub linear: Option<LinearFit>,
    /// The nearest library entry (when a library was given).
    pub nearest: Option<NearestMatch>,
    /// The estimate simulated to every frame time of the observation.
    #[serde(skip)]
    pub forecast: Forecast,
}
