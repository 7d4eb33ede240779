//! The inference: a global start, multi-fidelity refinement, extrapolation and correction in
//! resolution, intervals, and the forecast.

use ndarray::Array3;

use crate::config::{InferConfig, LibraryEntry};
use crate::error::InferError;
use crate::fitter::Fitter;
use crate::forecast::forecast;
use crate::linear::{LinearFit, linear_fit};
use crate::misfit::Stats;
use crate::observation::{Observation, ObservedData};
use crate::optim::invert_spd;
use crate::params::PhysParams;
use crate::result::{Inference, Interval, LevelKind, LevelResult, NearestMatch, Phase};
use crate::setup::{Fidelity, KnownSetup};

type Coords = [f64; 3];

/// `s·|a − b|` per coordinate.
fn shift(a: Coords, b: Coords, s: f64) -> Coords {
    std::array::from_fn(|i| s * (a[i] - b[i]).abs())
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
    let levels: Vec<Fidelity> = config
        .levels
        .iter()
        .map(|&n| Fidelity::square(n, &setup.flow))
        .collect();
    let mut fit = Fitter::new(setup, &data, config)?;

    let linear = linear_fit(&data, setup, &config.bounds);
    let (mut x, nearest) = global_start(&mut fit, config, linear.as_ref(), library, levels[0])?;

    // Refinement, coarse to fine.
    let mut results: Vec<LevelResult> = Vec::new();
    for (l, &f) in levels.iter().enumerate() {
        let r = fit.refine(x, l, f, None)?;
        x = r.params.to_coords();
        results.push(r);
    }
    let last = levels.len() - 1;
    let x_level = x;
    let mut systematic = if last >= 1 {
        shift(x, results[last - 1].params.to_coords(), 1.0)
    } else {
        [0.0; 3]
    };
    let extrapolated = extrapolate(setup, config, &results);
    if let Some(r) = &extrapolated {
        let xt = r.params.to_coords();
        systematic = shift(xt, x, config.extrapolation_trust);
        x = xt;
        results.push(r.clone());
    }
    let mut delta: Option<Array3<f32>> = None;
    let correction = config.correction_for(&setup.flow);
    if let Some(nc) = correction {
        for _ in 0..config.correction_iterations {
            let (r, d) = correct(
                &mut fit,
                x,
                last,
                levels[last],
                Fidelity::square(nc, &setup.flow),
            )?;
            let before = x;
            x = r.params.to_coords();
            systematic = shift(x, before, config.correction_trust);
            results.push(r);
            delta = Some(d);
        }
    }

    // The misfit of the model the estimate optimises: corrected, or the last level's optimum.
    let x_misfit = if delta.is_some() { x } else { x_level };
    let p = fit
        .predictions(&[x_misfit], levels[last])?
        .remove(0)
        .ok_or_else(|| InferError::Forward("the simulation at the estimate failed".into()))?;
    let (misfit, deviance) = fit.misfit(&p, delta.as_ref());
    let dispersion = (deviance / (data.kept as f64 - 3.0).max(1.0)).max(1.0);
    let fisher = fit
        .quadratic(&x, last, levels[last], delta.as_ref(), true)?
        .hessian;
    let covariance = covariance(&fisher, dispersion);
    let (atwood, g, ka0) = intervals(x, &covariance, systematic, config.interval_z);
    let correlation: [[f64; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| covariance[i][j] / (covariance[i][i] * covariance[j][j]).sqrt())
    });

    let estimate = PhysParams::from_coords(&x);
    let nr = config.forecast_nr.or(correction).unwrap_or_else(|| {
        match (extrapolated.is_some(), setup.flow.data_nr) {
            (true, Some(n)) => n,
            (true, None) => 2 * config.levels[last],
            (false, _) => config.levels[last],
        }
    });
    let forecast = forecast(setup, &estimate, nr, &observation.times)?;
    Ok(Inference {
        estimate,
        atwood,
        g,
        ka0,
        misfit,
        deviance,
        pixels: data.kept,
        masked_fraction: 1.0 - data.kept as f64 / data.total.max(1) as f64,
        dispersion,
        simulations: fit.simulations,
        history: std::mem::take(&mut fit.history),
        covariance,
        systematic,
        correlation,
        levels: results,
        linear,
        nearest,
        forecast,
    })
}

/// The start candidates (a grid of factors around the linear-theory estimate, the given
/// candidates, the library) scored on the first level: the best one's coordinates and the
/// nearest library entry.
fn global_start(
    fit: &mut Fitter<'_>,
    config: &InferConfig,
    linear: Option<&LinearFit>,
    library: &[LibraryEntry],
    level0: Fidelity,
) -> Result<(Coords, Option<NearestMatch>), InferError> {
    let bounds = &config.bounds;
    let centre = PhysParams::new(
        0.5 * (bounds.atwood[0] + bounds.atwood[1]),
        (bounds.g[0] * bounds.g[1]).sqrt(),
        (bounds.ka0[0] * bounds.ka0[1]).sqrt(),
    );
    let base = linear.map_or(centre, |l| l.params);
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
    let xs: Vec<Coords> = candidates.iter().map(|(p, _)| p.to_coords()).collect();
    let preds = fit.predictions(&xs, level0)?;
    let mut scores = Vec::with_capacity(xs.len());
    for ((x, (_, phase)), p) in xs.iter().zip(&candidates).zip(&preds) {
        let v = p.as_ref().map_or(f64::INFINITY, |p| fit.misfit(p, None).0);
        fit.record(x, v, 0, level0, *phase, false);
        scores.push(v);
    }
    let best_of = |range: std::ops::Range<usize>| {
        range
            .filter(|&i| scores[i].is_finite())
            .min_by(|&a, &b| scores[a].total_cmp(&scores[b]))
    };
    let best = best_of(0..xs.len()).ok_or(InferError::NoStart { tried: xs.len() })?;
    let nearest = best_of(n_start..xs.len()).map(|i| NearestMatch {
        label: library[i - n_start].label.clone(),
        params: library[i - n_start].params,
        misfit: scores[i],
    });
    Ok((xs[best], nearest))
}

/// The last two levels' optima extrapolated (error ∝ h^order) to the data's resolution, or to
/// the continuum; `None` when disabled, with one level, or when the target is not finer.
fn extrapolate(
    setup: &KnownSetup,
    config: &InferConfig,
    results: &[LevelResult],
) -> Option<LevelResult> {
    let last = config.levels.len() - 1;
    if !config.extrapolate || last == 0 {
        return None;
    }
    let h = |n: usize| 1.0 / n as f64;
    let (h1, h2) = (h(config.levels[last - 1]), h(config.levels[last]));
    let ht = setup.flow.data_nr.map_or(0.0, h);
    if !(ht < h2 && h1 > h2) {
        return None;
    }
    let p = config.extrapolation_order;
    let factor = (h2.powf(p) - ht.powf(p)) / (h1.powf(p) - h2.powf(p));
    let (x1, x2) = (
        results[last - 1].params.to_coords(),
        results[last].params.to_coords(),
    );
    let xt: Coords = std::array::from_fn(|i| x2[i] + factor * (x2[i] - x1[i]));
    Some(LevelResult {
        fidelity: setup.flow.data_nr.map(|n| Fidelity::square(n, &setup.flow)),
        params: PhysParams::from_coords(&config.bounds.clamp(&xt)),
        misfit: f64::NAN,
        iterations: 0,
        evaluations: 0,
        converged: true,
        kind: LevelKind::Extrapolated,
    })
}

/// One round of output space mapping: the correction resolution's prediction at `x` minus the
/// last level's corrects the last level, which is refined again from `x`.
fn correct(
    fit: &mut Fitter<'_>,
    x: Coords,
    last: usize,
    fl: Fidelity,
    fc: Fidelity,
) -> Result<(LevelResult, Array3<f32>), InferError> {
    let fine = fit.predictions(&[x], fc)?.remove(0).ok_or_else(|| {
        InferError::Forward("the correction resolution's simulation failed".into())
    })?;
    let v = fit.misfit(&fine, None).0;
    fit.record(&x, v, last + 1, fc, Phase::Correction, false);
    let coarse = fit.predictions(&[x], fl)?.remove(0).ok_or_else(|| {
        InferError::Forward("the last level's simulation at the estimate failed".into())
    })?;
    let delta = &*fine - &*coarse;
    let mut r = fit.refine(x, last, fl, Some(&delta))?;
    r.kind = LevelKind::Corrected;
    Ok((r, delta))
}

/// The inverse Fisher matrix times the dispersion; a direction without information gets a
/// huge variance instead of failing.
fn covariance(fisher: &[f64], dispersion: f64) -> [[f64; 3]; 3] {
    let inv = invert_spd(fisher, 3).unwrap_or_else(|| {
        let mut h = fisher.to_vec();
        let dmax = (0..3).map(|i| h[i * 4]).fold(0.0f64, f64::max).max(1e-300);
        for i in 0..3 {
            h[i * 4] += 1e-9 * dmax;
        }
        invert_spd(&h, 3).unwrap_or_else(|| vec![f64::INFINITY; 9])
    });
    std::array::from_fn(|i| std::array::from_fn(|j| dispersion * inv[i * 3 + j]))
}

/// Intervals ±z of the statistical and systematic deviations added in quadrature, in the
/// coordinates (A, ln g, ln k·a0).
fn intervals(
    x: Coords,
    covariance: &[[f64; 3]; 3],
    systematic: Coords,
    z: f64,
) -> (Interval, Interval, Interval) {
    let sd: Coords =
        std::array::from_fn(|i| (covariance[i][i] + systematic[i] * systematic[i]).sqrt());
    let atwood = Interval {
        value: x[0],
        low: (x[0] - z * sd[0]).max(0.0),
        high: (x[0] + z * sd[0]).min(1.0),
    };
    let log = |i: usize| Interval {
        value: x[i].exp(),
        low: (x[i] - z * sd[i]).exp(),
        high: (x[i] + z * sd[i]).exp(),
    };
    (atwood, log(1), log(2))
}
