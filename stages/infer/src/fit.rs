//! The inference: a global start, multi-fidelity refinement, intervals, and the forecast.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use ndarray::Array3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::InferError;
use crate::forecast::{Forecast, forecast};
use crate::forward::{TimeGrid, line_integrals, simulate_frames};
use crate::linear::{LinearFit, linear_fit};
use crate::misfit::{Loss, Stats, SymmetryMask};
use crate::observation::{Observation, ObservedData};
use crate::optim::{LmOptions, NmOptions, Quadratic, invert_spd, levenberg_marquardt, nelder_mead};
use crate::params::{Bounds, PhysParams};
use crate::setup::{Fidelity, KnownSetup};

/// How each level refines its start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

/// Settings of [`infer`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InferConfig {
    /// Solver resolutions (cells across the radius, square cells), coarse to fine; the start is
    /// chosen on the first, each level refines the previous optimum (default `[16, 32]`).
    pub levels: Vec<usize>,
    /// Extrapolate the last two levels' optima in resolution to the data's resolution
    /// ([`crate::FlowSetup::data_nr`]; the continuum when unknown), assuming an error ∝ h^order
    /// (default true).
    pub extrapolate: bool,
    /// Order of the resolution error in the extrapolation (default 1: the interface's numerical
    /// diffusion).
    pub extrapolation_order: f64,
    /// Systematic standard deviation of an extrapolated estimate, as a fraction of the
    /// extrapolation's shift (default 0.5).
    pub extrapolation_trust: f64,
    /// A finer resolution used sparingly: its prediction at the current estimate corrects the
    /// last level's additively (output space mapping), and the last level is refined again;
    /// `correction_iterations` times. Default none.
    pub correction: Option<usize>,
    /// Correction rounds (default 1).
    pub correction_iterations: usize,
    /// Systematic standard deviation of a corrected estimate, as a fraction of the last
    /// correction's shift (default 0.5).
    pub correction_trust: f64,
    /// Resolution of the forecast (default: `correction`, else the last level).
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
    pub interval_z: f64,
    /// σ assumed for noise-free records (default 1e-3; the dispersion rescales it).
    pub nominal_sigma: f64,
    /// Forward evaluations kept in memory within a fit (default 48).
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

/// The result of [`infer`].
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
    /// The misfit `½ Σ ρ(d)` at the estimate (final level, corrected if a correction ran).
    pub misfit: f64,
    /// The deviance `Σ d` there.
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

type Key = (usize, usize, [u64; 3]);
type Prediction = Option<Arc<Array3<f32>>>;
/// The predictions at a coordinate's two finite-difference points.
type Pair = (Arc<Array3<f32>>, Arc<Array3<f32>>);

struct Fitter<'a> {
    setup: &'a KnownSetup,
    data: &'a ObservedData,
    config: &'a InferConfig,
    grid: TimeGrid,
    cache: BTreeMap<Key, Prediction>,
    order: VecDeque<Key>,
    simulations: usize,
    history: Vec<Evaluation>,
}

fn key(x: &[f64; 3], f: Fidelity) -> Key {
    (f.nr, f.nz, x.map(f64::to_bits))
}

impl<'a> Fitter<'a> {
    /// Predicted line integrals at each point (`None` where the simulation failed).
    fn predictions(&mut self, xs: &[[f64; 3]], f: Fidelity) -> Result<Vec<Prediction>, InferError> {
        let mut missing: Vec<[f64; 3]> = Vec::new();
        for x in xs {
            let k = key(x, f);
            if !self.cache.contains_key(&k) && !missing.iter().any(|m| key(m, f) == k) {
                missing.push(*x);
            }
        }
        let (setup, grid) = (self.setup, &self.grid);
        let computed: Vec<Result<Prediction, InferError>> = missing
            .par_iter()
            .map(|x| {
                let theta = PhysParams::from_coords(x);
                match simulate_frames(setup, &theta, f, grid) {
                    Ok(frames) => Ok(Some(Arc::new(line_integrals(setup, &frames)?))),
                    Err(_) => Ok(None),
                }
            })
            .collect();
        self.simulations += missing.len();
        for (x, p) in missing.iter().zip(computed) {
            let k = key(x, f);
            self.cache.insert(k, p?);
            self.order.push_back(k);
        }
        let out = xs.iter().map(|x| self.cache[&key(x, f)].clone()).collect();
        while self.order.len() > self.config.cache_entries {
            if let Some(old) = self.order.pop_front() {
                self.cache.remove(&old);
            }
        }
        Ok(out)
    }

    /// `(½ Σ ρ(d), Σ d)` of a prediction.
    fn misfit(&self, p: &Array3<f32>, delta: Option<&Array3<f32>>) -> (f64, f64) {
        let (nv, nu) = (self.data.nv, self.data.nu);
        let (stats, loss) = (self.data.stats, self.config.loss);
        let parts: Vec<(f64, f64)> = (0..self.data.frames.len())
            .into_par_iter()
            .map(|f| {
                let m = predict(p, delta, f, stats, nv, nu);
                let (mut obj, mut dev) = (0.0, 0.0);
                for view in &self.data.frames[f].views {
                    for ((&keep, &y), &m) in view.keep.iter().zip(&view.y).zip(&m) {
                        if keep {
                            let d = stats.deviance(f64::from(y), m);
                            obj += loss.rho(d);
                            dev += d;
                        }
                    }
                }
                (obj, dev)
            })
            .collect();
        let (obj, dev) = parts
            .iter()
            .fold((0.0, 0.0), |(a, b), (c, d)| (a + c, b + d));
        (0.5 * obj, dev)
    }

    fn record(
        &mut self,
        x: &[f64; 3],
        misfit: f64,
        level: usize,
        f: Fidelity,
        phase: Phase,
        corrected: bool,
    ) {
        self.history.push(Evaluation {
            params: PhysParams::from_coords(x),
            misfit,
            level,
            fidelity: f,
            phase,
            corrected,
        });
    }

    /// The misfit at `x` (`+∞` where the simulation fails).
    fn value(
        &mut self,
        x: &[f64; 3],
        level: usize,
        f: Fidelity,
        delta: Option<&Array3<f32>>,
        phase: Phase,
    ) -> Result<f64, InferError> {
        let p = self.predictions(std::slice::from_ref(x), f)?.remove(0);
        let v = p.map_or(f64::INFINITY, |p| self.misfit(&p, delta).0);
        self.record(x, v, level, f, phase, delta.is_some());
        Ok(v)
    }

    /// The Gauss–Newton model of the misfit at `x`: forward (or central) differences of the
    /// predictions, Fisher curvature.
    fn quadratic(
        &mut self,
        x: &[f64; 3],
        level: usize,
        f: Fidelity,
        delta: Option<&Array3<f32>>,
        central: bool,
    ) -> Result<Quadratic, InferError> {
        let (lo, hi) = self.config.bounds.coords();
        let mut points = vec![*x];
        let mut steps = [0.0; 3];
        for j in 0..3 {
            let h = self.config.fd_step[j];
            let up = x[j] + h <= hi[j];
            let down = x[j] - h >= lo[j];
            let mut xp = *x;
            let mut xm = *x;
            if central && up && down {
                xp[j] += h;
                xm[j] -= h;
                steps[j] = 2.0 * h;
                points.push(xp);
                points.push(xm);
            } else {
                let s = if up { h } else { -h };
                xp[j] += s;
                steps[j] = s;
                points.push(xp);
                points.push(*x);
            }
        }
        let preds = self.predictions(&points, f)?;
        let base = preds[0].clone().ok_or_else(|| {
            InferError::Forward("the simulation at an accepted point failed".into())
        })?;
        let (nv, nu) = (self.data.nv, self.data.nu);
        let (stats, loss) = (self.data.stats, self.config.loss);
        // Pairs (plus, minus) per coordinate; a failed neighbour leaves that column zero.
        let pairs: Vec<Option<Pair>> = (0..3)
            .map(|j| match (&preds[1 + 2 * j], &preds[2 + 2 * j]) {
                (Some(a), Some(b)) => Some((a.clone(), b.clone())),
                _ => None,
            })
            .collect();
        let parts: Vec<(f64, f64, [f64; 3], [f64; 9])> = (0..self.data.frames.len())
            .into_par_iter()
            .map(|fr| {
                let m0 = predict(&base, delta, fr, stats, nv, nu);
                let cols: Vec<Option<Vec<f64>>> = pairs
                    .iter()
                    .zip(steps)
                    .map(|(pair, s)| {
                        pair.as_ref().map(|(a, b)| {
                            let ma = predict(a, delta, fr, stats, nv, nu);
                            let mb = predict(b, delta, fr, stats, nv, nu);
                            ma.iter().zip(&mb).map(|(p, q)| (p - q) / s).collect()
                        })
                    })
                    .collect();
                let (mut obj, mut dev, mut g, mut h) = (0.0, 0.0, [0.0; 3], [0.0; 9]);
                for view in &self.data.frames[fr].views {
                    for i in 0..nv * nu {
                        if !view.keep[i] {
                            continue;
                        }
                        let y = f64::from(view.y[i]);
                        let d = stats.deviance(y, m0[i]);
                        obj += loss.rho(d);
                        dev += d;
                        let w = loss.weight(d);
                        let (gm, cm) = stats.gradient_curvature(y, m0[i]);
                        let jac: [f64; 3] =
                            std::array::from_fn(|j| cols[j].as_ref().map_or(0.0, |c| c[i]));
                        for a in 0..3 {
                            g[a] += w * gm * jac[a];
                            for b in 0..3 {
                                h[a * 3 + b] += w * cm * jac[a] * jac[b];
                            }
                        }
                    }
                }
                (obj, dev, g, h)
            })
            .collect();
        let mut q = Quadratic {
            f: 0.0,
            gradient: vec![0.0; 3],
            hessian: vec![0.0; 9],
        };
        for (obj, _, g, h) in &parts {
            q.f += 0.5 * obj;
            for (qa, a) in q.gradient.iter_mut().zip(g) {
                *qa += a;
            }
            for (qa, a) in q.hessian.iter_mut().zip(h) {
                *qa += a;
            }
        }
        let corrected = delta.is_some();
        self.record(x, q.f, level, f, Phase::Refine, corrected);
        for (p, pred) in points.iter().zip(&preds).skip(1) {
            if p != x {
                let v = pred
                    .as_ref()
                    .map_or(f64::INFINITY, |pr| self.misfit(pr, delta).0);
                self.record(p, v, level, f, Phase::Jacobian, corrected);
            }
        }
        Ok(q)
    }

    fn refine(
        &mut self,
        x0: [f64; 3],
        level: usize,
        f: Fidelity,
        delta: Option<&Array3<f32>>,
    ) -> Result<LevelResult, InferError> {
        let (lo, hi) = self.config.bounds.coords();
        let tol = self.config.tolerance;
        let refine = self.config.refine.clone();
        let min = match &refine {
            Refine::LevenbergMarquardt(opts) => {
                let cell = std::cell::RefCell::new(&mut *self);
                levenberg_marquardt(
                    &x0,
                    &lo,
                    &hi,
                    &tol,
                    opts,
                    |x| cell.borrow_mut().quadratic(&as3(x), level, f, delta, false),
                    |x| {
                        cell.borrow_mut()
                            .value(&as3(x), level, f, delta, Phase::Refine)
                    },
                )?
            }
            Refine::NelderMead(opts) => {
                let step = self.config.fd_step.map(|h| 5.0 * h);
                nelder_mead(&x0, &step, &lo, &hi, &tol, opts, |x| {
                    self.value(&as3(x), level, f, delta, Phase::Refine)
                })?
            }
        };
        Ok(LevelResult {
            fidelity: Some(f),
            params: PhysParams::from_coords(&min.x),
            misfit: min.f,
            iterations: min.iterations,
            evaluations: min.evaluations,
            converged: min.converged,
            kind: LevelKind::Refined,
        })
    }
}

fn as3(x: &[f64]) -> [f64; 3] {
    [x[0], x[1], x[2]]
}

/// The prediction `m` of frame `f` of `p` (+ `delta`).
fn predict(
    p: &Array3<f32>,
    delta: Option<&Array3<f32>>,
    f: usize,
    stats: Stats,
    nv: usize,
    nu: usize,
) -> Vec<f64> {
    let frame = p.index_axis(ndarray::Axis(0), f);
    let mut m: Vec<f64> = match delta {
        Some(d) => frame
            .iter()
            .zip(d.index_axis(ndarray::Axis(0), f).iter())
            .map(|(a, b)| f64::from(*a) + f64::from(*b))
            .collect(),
        None => frame.iter().map(|&a| f64::from(a)).collect(),
    };
    stats.predict(&mut m, nv, nu);
    m
}

/// Estimates (A, g, k·a0) of one sequence from its observed radiographs and forecasts every
/// frame time of the observation.
///
/// Only the images with `observation.observed[t, view]` are read; the times of every frame are
/// used for the forecast. `library` entries (e.g. the training sequences' parameters) join the
/// global start and give the nearest-sequence baseline.
///
/// # Errors
/// Bad configuration or setup, a malformed observation, no start candidate that simulates, or
/// a failed forecast.
pub fn infer(
    setup: &KnownSetup,
    observation: &Observation,
    config: &InferConfig,
    library: &[LibraryEntry],
) -> Result<Inference, InferError> {
    config.validate()?;
    setup.validate()?;
    let stats = Stats::new(&setup.acquisition.project, config.nominal_sigma);
    let data = ObservedData::new(observation, setup, stats, config.symmetry_mask.as_ref())?;
    let times: Vec<f64> = data.frames.iter().map(|f| f.time).collect();
    let grid = TimeGrid::new(&times)?;
    let levels: Vec<Fidelity> = config
        .levels
        .iter()
        .map(|&n| Fidelity::square(n, &setup.flow))
        .collect();
    let mut fit = Fitter {
        setup,
        data: &data,
        config,
        grid,
        cache: BTreeMap::new(),
        order: VecDeque::new(),
        simulations: 0,
        history: Vec::new(),
    };
    let bounds = &config.bounds;

    // Global start on the coarsest level.
    let linear = linear_fit(&data, setup, bounds);
    let centre = PhysParams::new(
        0.5 * (bounds.atwood[0] + bounds.atwood[1]),
        (bounds.g[0] * bounds.g[1]).sqrt(),
        (bounds.ka0[0] * bounds.ka0[1]).sqrt(),
    );
    let base = linear.as_ref().map_or(centre, |l| l.params);
    let mut candidates: Vec<(PhysParams, Phase)> = Vec::new();
    for &fg in &config.start.g_factors {
        for &fk in &config.start.ka0_factors {
            let p = PhysParams::new(base.atwood, base.g * fg, base.ka0 * fk);
            candidates.push((bounds.clamp_params(p), Phase::Start));
        }
    }
    candidates.extend(
        config
            .start
            .candidates
            .iter()
            .map(|p| (bounds.clamp_params(*p), Phase::Start)),
    );
    if candidates.is_empty() {
        candidates.push((base, Phase::Start));
    }
    let n_start = candidates.len();
    candidates.extend(
        library
            .iter()
            .map(|e| (bounds.clamp_params(e.params), Phase::Library)),
    );
    let xs: Vec<[f64; 3]> = candidates.iter().map(|(p, _)| p.to_coords()).collect();
    let preds = fit.predictions(&xs, levels[0])?;
    let mut scores = Vec::with_capacity(xs.len());
    for ((x, (_, phase)), p) in xs.iter().zip(&candidates).zip(&preds) {
        let v = p.as_ref().map_or(f64::INFINITY, |p| fit.misfit(p, None).0);
        fit.record(x, v, 0, levels[0], *phase, false);
        scores.push(v);
    }
    let best = (0..xs.len())
        .filter(|&i| scores[i].is_finite())
        .min_by(|&a, &b| scores[a].total_cmp(&scores[b]))
        .ok_or(InferError::NoStart { tried: xs.len() })?;
    let nearest = (n_start..xs.len())
        .filter(|&i| scores[i].is_finite())
        .min_by(|&a, &b| scores[a].total_cmp(&scores[b]))
        .map(|i| NearestMatch {
            label: library[i - n_start].label.clone(),
            params: library[i - n_start].params,
            misfit: scores[i],
        });

    // Refinement, coarse to fine.
    let mut x = xs[best];
    let mut results: Vec<LevelResult> = Vec::new();
    for (l, &f) in levels.iter().enumerate() {
        let r = fit.refine(x, l, f, None)?;
        x = r.params.to_coords();
        results.push(r);
    }
    let last = levels.len() - 1;
    let fl = levels[last];
    let x_level = x;
    let shift = |a: [f64; 3], b: [f64; 3], s: f64| -> [f64; 3] {
        std::array::from_fn(|i| s * (a[i] - b[i]).abs())
    };
    let mut systematic = if last >= 1 {
        shift(x, results[last - 1].params.to_coords(), 1.0)
    } else {
        [0.0; 3]
    };

    // Extrapolation in resolution, to the data's (or to the continuum).
    let data_nr = setup.flow.data_nr;
    let mut extrapolated = false;
    if config.extrapolate && last >= 1 {
        let h = |n: usize| 1.0 / n as f64;
        let (h1, h2) = (h(config.levels[last - 1]), h(config.levels[last]));
        let ht = data_nr.map_or(0.0, h);
        if ht < h2 && h1 > h2 {
            let p = config.extrapolation_order;
            let factor = (h2.powf(p) - ht.powf(p)) / (h1.powf(p) - h2.powf(p));
            let x1 = results[last - 1].params.to_coords();
            let xt: [f64; 3] = std::array::from_fn(|i| x[i] + factor * (x[i] - x1[i]));
            let xt = bounds.clamp(&xt);
            systematic = shift(xt, x, config.extrapolation_trust);
            results.push(LevelResult {
                fidelity: data_nr.map(|n| Fidelity::square(n, &setup.flow)),
                params: PhysParams::from_coords(&xt),
                misfit: f64::NAN,
                iterations: 0,
                evaluations: 0,
                converged: true,
                kind: LevelKind::Extrapolated,
            });
            x = xt;
            extrapolated = true;
        }
    }

    // Output space mapping to the correction resolution.
    let mut delta: Option<Array3<f32>> = None;
    if let Some(nc) = config.correction {
        let fc = Fidelity::square(nc, &setup.flow);
        for _ in 0..config.correction_iterations {
            let fine = fit.predictions(&[x], fc)?.remove(0).ok_or_else(|| {
                InferError::Forward("the correction resolution's simulation failed".into())
            })?;
            let v = fit.misfit(&fine, None).0;
            fit.record(&x, v, levels.len(), fc, Phase::Correction, false);
            let coarse = fit.predictions(&[x], fl)?.remove(0).ok_or_else(|| {
                InferError::Forward("the last level's simulation at the estimate failed".into())
            })?;
            let d = &*fine - &*coarse;
            let before = x;
            let mut r = fit.refine(x, last, fl, Some(&d))?;
            r.kind = LevelKind::Corrected;
            x = r.params.to_coords();
            systematic = shift(x, before, config.correction_trust);
            results.push(r);
            delta = Some(d);
        }
    }

    // Intervals: Fisher information by central differences, dispersion, systematic shift.
    let q = fit.quadratic(&x, last, fl, delta.as_ref(), true)?;
    // The misfit of the model the estimate optimises: corrected, or the last level's optimum.
    let x_misfit = if delta.is_some() { x } else { x_level };
    let p_final = fit
        .predictions(&[x_misfit], fl)?
        .remove(0)
        .ok_or_else(|| InferError::Forward("the simulation at the estimate failed".into()))?;
    let (misfit, deviance) = fit.misfit(&p_final, delta.as_ref());
    let pixels = data.kept;
    let dispersion = (deviance / (pixels as f64 - 3.0).max(1.0)).max(1.0);
    let inv = invert_spd(&q.hessian, 3).unwrap_or_else(|| {
        // A direction without information: a large variance where the curvature vanishes.
        let mut h = q.hessian.clone();
        let dmax = (0..3).map(|i| h[i * 4]).fold(0.0f64, f64::max).max(1e-300);
        for i in 0..3 {
            h[i * 4] += 1e-9 * dmax;
        }
        invert_spd(&h, 3).unwrap_or_else(|| vec![f64::INFINITY; 9])
    });
    let covariance: [[f64; 3]; 3] =
        std::array::from_fn(|i| std::array::from_fn(|j| dispersion * inv[i * 3 + j]));
    let sd: [f64; 3] =
        std::array::from_fn(|i| (covariance[i][i] + systematic[i] * systematic[i]).sqrt());
    let correlation: [[f64; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| covariance[i][j] / (covariance[i][i] * covariance[j][j]).sqrt())
    });
    let z = config.interval_z;
    let estimate = PhysParams::from_coords(&x);
    let atwood = Interval {
        value: estimate.atwood,
        low: (x[0] - z * sd[0]).max(0.0),
        high: (x[0] + z * sd[0]).min(1.0),
    };
    let log_interval = |i: usize| Interval {
        value: x[i].exp(),
        low: (x[i] - z * sd[i]).exp(),
        high: (x[i] + z * sd[i]).exp(),
    };

    let nr_forecast =
        config
            .forecast_nr
            .or(config.correction)
            .unwrap_or_else(|| match (extrapolated, data_nr) {
                (true, Some(n)) => n,
                (true, None) => 2 * config.levels[last],
                (false, _) => config.levels[last],
            });
    let forecast = forecast(setup, &estimate, nr_forecast, &observation.times)?;
    Ok(Inference {
        estimate,
        atwood,
        g: log_interval(1),
        ka0: log_interval(2),
        misfit,
        deviance,
        pixels,
        masked_fraction: 1.0 - data.kept as f64 / data.total.max(1) as f64,
        dispersion,
        simulations: fit.simulations,
        history: fit.history,
        covariance,
        systematic,
        correlation,
        levels: results,
        linear,
        nearest,
        forecast,
    })
}
