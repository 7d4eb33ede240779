//! The fit's forward evaluations: cached simulations, the misfit, its Gauss–Newton model, and
//! one level's refinement.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use ndarray::Array3;
use rayon::prelude::*;

use crate::config::{InferConfig, Refine};
use crate::error::InferError;
use crate::forward::{TimeGrid, line_integrals, simulate_frames};
use crate::misfit::Stats;
use crate::observation::ObservedData;
use crate::optim::{Quadratic, levenberg_marquardt, nelder_mead};
use crate::params::PhysParams;
use crate::result::{Evaluation, LevelKind, LevelResult, Phase};
use crate::setup::{Fidelity, KnownSetup};

type Key = (usize, usize, [u64; 3]);
pub(crate) type Prediction = Option<Arc<Array3<f32>>>;
/// The predictions at a coordinate's two finite-difference points.
type Pair = (Arc<Array3<f32>>, Arc<Array3<f32>>);

/// The forward evaluations of one fit, with their cache and history.
pub(crate) struct Fitter<'a> {
    setup: &'a KnownSetup,
    data: &'a ObservedData,
    config: &'a InferConfig,
    grid: TimeGrid,
    cache: BTreeMap<Key, Prediction>,
    order: VecDeque<Key>,
    /// Simulations run (cache misses).
    pub simulations: usize,
    /// Every evaluation, in order.
    pub history: Vec<Evaluation>,
}

fn key(x: &[f64; 3], f: Fidelity) -> Key {
    (f.nr, f.nz, x.map(f64::to_bits))
}

impl<'a> Fitter<'a> {
    /// A fitter for `data`, simulating the observed frames' times.
    pub fn new(
        setup: &'a KnownSetup,
        data: &'a ObservedData,
        config: &'a InferConfig,
    ) -> Result<Self, InferError> {
        let times: Vec<f64> = data.frames.iter().map(|f| f.time).collect();
        Ok(Self {
            setup,
            data,
            config,
            grid: TimeGrid::new(&times)?,
            cache: BTreeMap::new(),
            order: VecDeque::new(),
            simulations: 0,
            history: Vec::new(),
        })
    }

    /// Predicted line integrals at each point (`None` where the simulation failed).
    pub fn predictions(
        &mut self,
        xs: &[[f64; 3]],
        f: Fidelity,
    ) -> Result<Vec<Prediction>, InferError> {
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
    pub fn misfit(&self, p: &Array3<f32>, delta: Option<&Array3<f32>>) -> (f64, f64) {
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

    /// Appends one evaluation to the history.
    pub fn record(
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
    pub fn value(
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
    pub fn quadratic(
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

    pub fn refine(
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
