//! The settings of an inference and the library it may start from.

use serde::{Deserialize, Serialize};

use crate::error::InferError;
use crate::misfit::{Loss, SymmetryMask};
use crate::optim::{LmOptions, NmOptions};
use crate::params::{Bounds, PhysParams};
use crate::setup::FlowSetup;

/// How each level refines its start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum Refine {
    /// Levenberg–Marquardt on the Gauss–Newton (Fisher) model of the misfit, with a Jacobian of
    /// the predicted counts by forward differences (3 simulations per iteration, run in
    /// parallel). The default.
    LevenbergMarquardt(LmOptions),
    /// The Nelder–Mead simplex (no derivatives at all; more simulations).
    NelderMead(NmOptions),
}

impl Default for Refine {
    fn default() -> Self {
        Self::LevenbergMarquardt(LmOptions::default())
    }
}

/// The global start: candidates around the linear-theory estimate, plus any given.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct StartConfig {
    /// Factors applied to the linear-theory g (default `[0.6, 1, 1.6]`).
    pub g_factors: Vec<f64>,
    /// Factors applied to the linear-theory k·a0 (default `[0.5, 1, 2]`).
    pub ka0_factors: Vec<f64>,
    /// More candidates (e.g. a precomputed coarse table).
    pub candidates: Vec<PhysParams>,
}

impl Default for StartConfig {
    fn default() -> Self {
        Self {
            g_factors: vec![0.6, 1.0, 1.6],
            ka0_factors: vec![0.5, 1.0, 2.0],
            candidates: Vec::new(),
        }
    }
}

/// Settings of [`crate::infer`], as a pipeline would give them:
///
/// ```
/// use sdt_infer::{InferConfig, Loss, Refine};
/// let c: InferConfig = serde_json::from_str(r#"{
///     "levels": [16, 32],
///     "correction": 64,
///     "loss": { "kind": "huber", "c": 4.0 },
///     "refine": { "method": "nelder_mead", "max_evaluations": 80 }
/// }"#).unwrap();
/// c.validate().unwrap();
/// assert_eq!(c.loss, Loss::Huber { c: 4.0 });
/// assert!(matches!(c.refine, Refine::NelderMead(ref o) if o.max_evaluations == 80));
/// let bad = InferConfig { levels: vec![4], ..InferConfig::default() };
/// assert_eq!(bad.validate().unwrap_err().to_string(),
///     "parameter `levels` = 4 is out of range: allowed 8..=4096");
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct InferConfig {
    /// Solver resolutions (cells across the radius, square cells), coarse to fine; the start is
    /// chosen on the first, each level refines the previous optimum (default `[16, 32]`).
    #[schemars(inner(range(min = 8, max = 4096)))]
    pub levels: Vec<usize>,
    /// Extrapolate the last two levels' optima in resolution to the data's resolution
    /// ([`crate::FlowSetup::data_nr`]; the continuum when unknown), assuming an error ∝ h^order
    /// (default true).
    pub extrapolate: bool,
    /// Order of the resolution error in the extrapolation (default 1: the interface's numerical
    /// diffusion).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub extrapolation_order: f64,
    /// Systematic standard deviation of an extrapolated estimate, as a fraction of the
    /// extrapolation's shift (default 0.5).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub extrapolation_trust: f64,
    /// A finer resolution used sparingly: its prediction at the current estimate corrects the
    /// last level's additively (output space mapping), and the last level is refined again;
    /// `correction_iterations` times. Default none.
    #[schemars(range(min = 8, max = 4096))]
    pub correction: Option<usize>,
    /// With `correction` unset: one correction round at the data's resolution when the setup
    /// knows it (`data_nr`, data made by `sdt-hydro`) and it is finer than the last level
    /// (default true; chosen on validation sequences, BENCHMARKS.md "infer").
    pub correct_at_data_resolution: bool,
    /// Correction rounds (default 1).
    pub correction_iterations: usize,
    /// Systematic standard deviation of a corrected estimate, as a fraction of the last
    /// correction's shift (default 0.5).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub correction_trust: f64,
    /// Resolution of the forecast (default: `correction`, else the last level).
    #[schemars(range(min = 8, max = 4096))]
    pub forecast_nr: Option<usize>,
    /// Loss on each pixel's deviance (default the deviance itself).
    pub loss: Loss,
    /// Down-weighting of pixels that break the mirror symmetry (default on).
    pub symmetry_mask: Option<SymmetryMask>,
    /// Search box.
    pub bounds: Bounds,
    /// Global start.
    pub start: StartConfig,
    /// Refinement method.
    pub refine: Refine,
    /// Convergence tolerance in the coordinates (A, ln g, ln k·a0) (default `[2e-4, 2e-3, 5e-3]`).
    pub tolerance: [f64; 3],
    /// Finite-difference steps in the coordinates (default `[2e-3, 1e-2, 2e-2]`).
    pub fd_step: [f64; 3],
    /// Half-width of the intervals in standard deviations (default 1.96).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub interval_z: f64,
    /// σ assumed for noise-free records (default 1e-3; the dispersion rescales it).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub nominal_sigma: f64,
    /// Forward evaluations kept in memory within a fit (default 48).
    #[schemars(range(min = 8))]
    pub cache_entries: usize,
}

impl Default for InferConfig {
    fn default() -> Self {
        Self {
            levels: vec![16, 32],
            extrapolate: true,
            extrapolation_order: 1.0,
            extrapolation_trust: 0.5,
            correction: None,
            correct_at_data_resolution: true,
            correction_iterations: 1,
            correction_trust: 0.5,
            forecast_nr: None,
            loss: Loss::Deviance,
            symmetry_mask: Some(SymmetryMask::default()),
            bounds: Bounds::default(),
            start: StartConfig::default(),
            refine: Refine::default(),
            tolerance: [2e-4, 2e-3, 5e-3],
            fd_step: [2e-3, 1e-2, 2e-2],
            interval_z: 1.96,
            nominal_sigma: 1e-3,
            cache_entries: 48,
        }
    }
}

impl InferConfig {
    /// The correction resolution a fit of data made with `flow` uses: `correction` when set,
    /// else the data's resolution when [`InferConfig::correct_at_data_resolution`] is on and
    /// the data are finer than the last level, else none.
    ///
    /// ```
    /// use sdt_infer::{FlowSetup, InferConfig};
    /// let c = InferConfig::default(); // levels [16, 32]
    /// let data = |n| FlowSetup { data_nr: Some(n), ..FlowSetup::default() };
    /// assert_eq!(c.correction_for(&data(64)), Some(64));
    /// assert_eq!(c.correction_for(&data(32)), None);           // the last level is the data's
    /// assert_eq!(c.correction_for(&FlowSetup::default()), None); // real data: unknown
    /// let off = InferConfig { correct_at_data_resolution: false, ..InferConfig::default() };
    /// assert_eq!(off.correction_for(&data(64)), None);
    /// let set = InferConfig { correction: Some(48), ..InferConfig::default() };
    /// assert_eq!(set.correction_for(&data(64)), Some(48));
    /// ```
    #[must_use]
    pub fn correction_for(&self, flow: &FlowSetup) -> Option<usize> {
        self.correction.or_else(|| {
            let last = *self.levels.last()?;
            flow.data_nr
                .filter(|&n| self.correct_at_data_resolution && n > last && n <= sdt_hydro::MAX_NR)
        })
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// [`InferError::Param`] naming the setting.
    pub fn validate(&self) -> Result<(), InferError> {
        if self.levels.is_empty() {
            return Err(InferError::param("levels", "[]", "at least one resolution"));
        }
        let nrs = self
            .levels
            .iter()
            .map(|&n| ("levels", n))
            .chain(self.correction.map(|n| ("correction", n)))
            .chain(self.forecast_nr.map(|n| ("forecast_nr", n)));
        for (name, n) in nrs {
            if !(8..=sdt_hydro::MAX_NR).contains(&n) {
                return Err(InferError::param(
                    name,
                    n,
                    format!("8..={}", sdt_hydro::MAX_NR),
                ));
            }
        }
        let positive3 = |name: &str, v: [f64; 3]| {
            if v.iter().all(|x| x.is_finite() && *x > 0.0) {
                Ok(())
            } else {
                Err(InferError::param(
                    name,
                    format!("{v:?}"),
                    "three finite numbers > 0",
                ))
            }
        };
        positive3("tolerance", self.tolerance)?;
        positive3("fd_step", self.fd_step)?;
        for (name, v) in [
            ("interval_z", self.interval_z),
            ("nominal_sigma", self.nominal_sigma),
            ("extrapolation_order", self.extrapolation_order),
            ("extrapolation_trust", self.extrapolation_trust),
            ("correction_trust", self.correction_trust),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(InferError::param(name, v, "finite and > 0"));
            }
        }
        if self.cache_entries < 8 {
            return Err(InferError::param(
                "cache_entries",
                self.cache_entries,
                ">= 8",
            ));
        }
        self.loss.validate()?;
        if let Some(m) = &self.symmetry_mask {
            m.validate()?;
        }
        self.bounds.validate()
    }
}

/// A labelled point of a library (e.g. a training sequence's parameters).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LibraryEntry {
    /// Its name (e.g. the sequence id).
    pub label: String,
    /// Its parameters.
    pub params: PhysParams,
}
