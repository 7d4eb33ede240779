//! Inference on tiny synthetic sequences made the way the pipeline makes them (simulate → lift →
//! perturb → exact projection with Poisson noise): recovery, intervals, no leakage, determinism,
//! the linear-theory baseline and the symmetry mask.

use ndarray::{Array3, Array4};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sdt_hydro::{SimParams, TimeUnit};
use sdt_infer::{
    Acquisition, FlowSetup, InferConfig, InferError, KnownSetup, Observation, PhysParams,
    SimFrames, forecast, infer, line_integrals, linear_baseline,
};
use sdt_volume::{LiftParams, PerturbParams, SphereParams, Variant, VariantSpec, lift, perturb};
use sdt_xray::{NoiseModel, ProjectParams, project_scene};

const NR: usize = 12;
const SIZE: usize = 24;

struct Case {
    setup: KnownSetup,
    observation: Observation,
}

/// A 12 × 48 run to 5 e-folding times (9 frames), lifted onto 24³, 4 views with photon noise;
/// the first 7 frames are observed through view 0 (and view 1 when `two_views`).
fn case(truth: PhysParams, sphere: Option<[f64; 3]>, i0: f64, two_views: bool) -> Case {
    case_at(NR, truth, sphere, i0, two_views)
}

/// [`case`] with the data simulated at `nr` cells across the radius.
fn case_at(
    nr: usize,
    truth: PhysParams,
    sphere: Option<[f64; 3]>,
    i0: f64,
    two_views: bool,
) -> Case {
    let mut sp = SimParams::new(truth.atwood, truth.g, 5.0);
    sp.ka0 = Some(truth.ka0);
    sp.nr = nr;
    sp.nz = 4 * nr;
    sp.time_unit = TimeUnit::Growth;
    sp.frames = 9;
    let sim = sdt_hydro::simulate(&sp, &mut |_| {}).unwrap();
    let lift_params = LiftParams {
        size: SIZE,
        ..LiftParams::default()
    };
    let seq = lift(sim.density.view(), &sim.r, &sim.z, 1.0, 4.0, &lift_params).unwrap();
    let pp = PerturbParams {
        variant: VariantSpec::One(if sphere.is_some() {
            Variant::Sphere
        } else {
            Variant::Identity
        }),
        sphere: SphereParams {
            radius: 0.15,
            density: 8.0,
            centre: sphere,
            ..SphereParams::default()
        },
        ..PerturbParams::default()
    };
    let perts = perturb(&seq, &pp, 1, 0).unwrap();
    let project = ProjectParams {
        num_views: 4,
        noise: NoiseModel::Poisson { i0 },
        ..ProjectParams::default()
    };
    let (proj, _) = project_scene(&seq, &perts, &project, 7).unwrap();
    let views: &[usize] = if two_views { &[0, 1] } else { &[0] };
    let observation = Observation::first_frames(sim.times.clone(), proj, 7, views).unwrap();
    let setup = KnownSetup {
        flow: FlowSetup::from_sim_params(&sp).unwrap(),
        acquisition: Acquisition {
            lift: lift_params,
            project,
        },
    };
    Case { setup, observation }
}

fn config() -> InferConfig {
    InferConfig {
        levels: vec![NR],
        ..InferConfig::default()
    }
}

#[test]
fn recovers_the_parameters_of_a_tiny_case_and_covers_them() {
    let truth = PhysParams::new(0.6, 1.5, 0.08);
    let c = case(truth, None, 1e5, false);
    let fit = infer(&c.setup, &c.observation, &config(), &[]).unwrap();
    let e = fit.estimate;
    assert!((e.atwood - truth.atwood).abs() < 0.005, "{e:?}");
    assert!((e.g / truth.g - 1.0).abs() < 0.03, "{e:?}");
    assert!((e.ka0 / truth.ka0 - 1.0).abs() < 0.05, "{e:?}");
    assert!(fit.atwood.contains(truth.atwood), "{:?}", fit.atwood);
    assert!(fit.g.contains(truth.g), "{:?}", fit.g);
    assert!(fit.ka0.contains(truth.ka0), "{:?}", fit.ka0);
    // Intervals are informative, not the whole box.
    assert!(fit.g.high / fit.g.low < 1.3, "{:?}", fit.g);
    // The Fisher covariance says g and k·a0 trade off (a larger seed grows more slowly).
    assert!(fit.correlation[1][2] < -0.3, "{:?}", fit.correlation);
    assert!((fit.correlation[0][0] - 1.0).abs() < 1e-12);
    // Bookkeeping: the history holds every simulation, the forecast every frame.
    assert!(fit.simulations > 5 && fit.history.len() >= fit.simulations);
    assert!(fit.history.iter().all(|h| h.fidelity.nr == NR));
    assert_eq!(fit.forecast.frames.density.dim(), (9, 4 * NR, NR));
    // The forecast of the held-out frames is close to the truth's.
    let truth_frames = forecast(&c.setup, &truth, NR, &c.observation.times).unwrap();
    let a = truth_frames.line_integrals(&c.setup).unwrap();
    let b = fit.forecast.line_integrals(&c.setup).unwrap();
    let peak = sdt_metrics::data_range(a.view().into_dyn());
    let psnr = sdt_metrics::psnr(
        a.slice(ndarray::s![7.., .., ..]).into_dyn(),
        b.slice(ndarray::s![7.., .., ..]).into_dyn(),
        peak,
    )
    .unwrap();
    assert!(psnr > 35.0, "{psnr}");
}

/// Data simulated at twice the fit's resolution: by default the fit corrects its last level once
/// at the data's resolution (the setup knows it), which removes most of the resolution bias
/// that the fit without it keeps, and forecasts at that resolution.
#[test]
fn the_default_corrects_at_the_data_resolution() {
    let truth = PhysParams::new(0.6, 1.5, 0.08);
    let c = case_at(2 * NR, truth, None, 1e5, false);
    assert_eq!(config().correction_for(&c.setup.flow), Some(2 * NR));
    let corrected = infer(&c.setup, &c.observation, &config(), &[]).unwrap();
    let plain_config = InferConfig {
        correct_at_data_resolution: false,
        ..config()
    };
    let plain = infer(&c.setup, &c.observation, &plain_config, &[]).unwrap();
    assert!(corrected.history.iter().any(|h| h.fidelity.nr == 2 * NR));
    assert!(plain.history.iter().all(|h| h.fidelity.nr == NR));
    assert_eq!(corrected.forecast.frames.density.dim(), (9, 8 * NR, 2 * NR));
    // Error in (ln g, ln k·a0): the correction must shrink it.
    let err = |e: &PhysParams| {
        let dg = (e.g / truth.g).ln();
        let dk = (e.ka0 / truth.ka0).ln();
        (dg * dg + dk * dk).sqrt()
    };
    let (ec, ep) = (err(&corrected.estimate), err(&plain.estimate));
    assert!(
        ec < 0.5 * ep,
        "corrected {:?} ({ec:.4}) vs plain {:?} ({ep:.4})",
        corrected.estimate,
        plain.estimate
    );
    assert!(corrected.g.contains(truth.g) && corrected.ka0.contains(truth.ka0));
}

#[test]
fn estimates_are_bit_identical_when_unseen_data_are_noise() {
    let c = case(PhysParams::new(0.4, 1.0, 0.05), None, 1e5, false);
    let a = infer(&c.setup, &c.observation, &config(), &[]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let noisy = c
        .observation
        .with_unobserved(|_, _, _, _| 5.0 * rng.random::<f32>());
    assert_ne!(noisy.projections, c.observation.projections);
    let b = infer(&c.setup, &noisy, &config(), &[]).unwrap();
    let bits = |p: PhysParams| p.values().map(f64::to_bits);
    assert_eq!(bits(a.estimate), bits(b.estimate));
    assert_eq!(a.misfit.to_bits(), b.misfit.to_bits());
    assert_eq!(a.history, b.history);
    assert_eq!(a.covariance, b.covariance);
    assert_eq!(a.forecast.frames.density, b.forecast.frames.density);
    // And the estimate does depend on the observed data.
    let mut seen = c.observation.clone();
    seen.projections
        .slice_mut(ndarray::s![3, 0, .., ..])
        .mapv_inplace(|p| p * 1.01);
    let d = infer(&c.setup, &seen, &config(), &[]).unwrap();
    assert_ne!(bits(a.estimate), bits(d.estimate));
}

#[test]
fn estimates_are_bit_identical_for_any_thread_count() {
    let c = case(PhysParams::new(0.7, 0.8, 0.1), None, 1e4, true);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| infer(&c.setup, &c.observation, &config(), &[]).unwrap())
    };
    let (a, b) = (run(1), run(3));
    assert_eq!(a.history, b.history);
    assert_eq!(a.estimate, b.estimate);
    assert_eq!(a.covariance, b.covariance);
}

/// Frames of an interface a0·cosh(σt)·J0(k r) with a tanh profile smooth on the detector rows
/// (so that the rows' sum is the column integral), no solver involved.
fn linear_frames(atwood: f64, sigma: f64, a0: f64, times: &[f64]) -> SimFrames {
    let (nr, nz) = (48, 192);
    let r: Vec<f64> = (0..nr).map(|i| (i as f64 + 0.5) / nr as f64).collect();
    let z: Vec<f64> = (0..nz)
        .map(|j| 4.0 * (j as f64 + 0.5) / nz as f64)
        .collect();
    let k = sdt_hydro::bessel::J1_FIRST_ZERO;
    let density = Array3::from_shape_fn((times.len(), nz, nr), |(t, j, i)| {
        let h = 2.0 + a0 * (sigma * times[t]).cosh() * sdt_hydro::bessel::j0(k * r[i]);
        let heavy = 0.5 * (1.0 + ((z[j] - h) / 0.08).tanh());
        ((1.0 - atwood) + 2.0 * atwood * heavy) as f32
    });
    SimFrames {
        heavy_fraction: density.clone(),
        density,
        r,
        z,
    }
}

#[test]
fn linear_theory_recovers_the_growth_rate_of_linear_data() {
    let (atwood, sigma, a0) = (0.3, 1.1, 0.01);
    let times: Vec<f64> = (0..8).map(|i| 0.4 * f64::from(i)).collect();
    let setup = KnownSetup {
        flow: FlowSetup::default(),
        acquisition: Acquisition {
            lift: LiftParams {
                size: 64,
                ..LiftParams::default()
            },
            project: ProjectParams {
                num_views: 1,
                ..ProjectParams::default()
            },
        },
    };
    let p = line_integrals(&setup, &linear_frames(atwood, sigma, a0, &times)).unwrap();
    let (nt, nv, nu) = p.dim();
    let proj = Array4::from_shape_fn((nt, 1, nv, nu), |(t, _, v, u)| p[[t, v, u]]);
    let obs = Observation::first_frames(times, proj, nt, &[0]).unwrap();
    let fit = linear_baseline(&setup, &obs, &InferConfig::default())
        .unwrap()
        .unwrap();
    assert!((fit.params.atwood - atwood).abs() < 1e-3, "{fit:?}");
    assert!((fit.growth_rate / sigma - 1.0).abs() < 0.02, "{fit:?}");
    assert!((fit.a0 / a0 - 1.0).abs() < 0.05, "{fit:?}");
    let k = sdt_hydro::bessel::J1_FIRST_ZERO;
    assert!((fit.params.g / (sigma * sigma / (atwood * k)) - 1.0).abs() < 0.05);
    // k·a(t) = 3.83 × 0.01 cosh(1.1 × 2.8) = 0.42 at the last frame: past the linear regime.
    assert_eq!(fit.frames_used, nt - 1);
}

#[test]
fn the_symmetry_mask_removes_an_off_axis_sphere() {
    let truth = PhysParams::new(0.5, 1.0, 0.08);
    let c = case(truth, Some([0.5, 0.0, 3.1]), 1e5, false);
    let masked = infer(&c.setup, &c.observation, &config(), &[]).unwrap();
    let unmasked = infer(
        &c.setup,
        &c.observation,
        &InferConfig {
            symmetry_mask: None,
            ..config()
        },
        &[],
    )
    .unwrap();
    assert!(
        masked.masked_fraction > 0.01 && masked.masked_fraction < 0.3,
        "{}",
        masked.masked_fraction
    );
    assert_eq!(unmasked.masked_fraction, 0.0);
    let err = |p: PhysParams| {
        let v = p.values();
        let t = truth.values();
        (0..3)
            .map(|i| ((v[i] - t[i]) / t[i]).abs())
            .fold(0.0, f64::max)
    };
    assert!(err(masked.estimate) < 0.03, "{:?}", masked.estimate);
    // Unmasked, the sphere's extra attenuation is read as density contrast.
    let da = |p: PhysParams| (p.atwood - truth.atwood).abs();
    assert!(
        da(masked.estimate) < da(unmasked.estimate) / 3.0,
        "{:?} vs {:?}",
        masked.estimate,
        unmasked.estimate
    );
    // The sphere-free model fits the kept pixels at the noise level.
    assert!(masked.dispersion < unmasked.dispersion);
}

#[test]
fn bad_inputs_name_what_is_wrong() {
    let c = case(PhysParams::new(0.5, 1.0, 0.05), None, 1e5, false);
    let bad = InferConfig {
        levels: vec![],
        ..config()
    };
    let e = infer(&c.setup, &c.observation, &bad, &[]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "parameter `levels` = [] is out of range: allowed at least one resolution"
    );
    let mut one = c.observation.clone();
    one.observed.fill(false);
    one.observed[[0, 0]] = true;
    let e = infer(&c.setup, &one, &config(), &[]).unwrap_err();
    assert!(matches!(e, InferError::Observation(_)), "{e}");
    assert!(e.to_string().contains("at least 2 distinct times"), "{e}");
    let mut short = c.observation.clone();
    short.times.pop();
    let e = infer(&c.setup, &short, &config(), &[]).unwrap_err();
    assert!(e.to_string().contains("8 times for 9 frames"), "{e}");
}
