//! Parameter recovery, interval coverage, forecasts and cost on synthetic sequences made the way
//! sdt's pipeline makes them: `sdt-hydro` at the data resolution with `t_end` in e-folding times
//! → lift → perturb (identity or a dense sphere) → exact projection of 72 views over 360° with
//! Poisson noise; the inference sees the first 80% of the frames with 1 or 4 views.
//!
//! ```text
//! cargo run --release -p sdt-infer --example recovery
//! CASES=validation VIEWS=4 I0=1e4 VARIANT=sphere LEVELS=16,32 CORRECTION=64 \
//!     cargo run --release -p sdt-infer --example recovery
//! ```
//! Settings (environment): `CASES` (`test`: 12 paper-grid points and 12 off-grid points;
//! `validation`: 8 other off-grid points; `smoke`: 2 points), `N` (at most this many cases),
//! `DATA_NR` (data resolution, default 64), `SIZE` (volume and detector size, default 128),
//! `FRAMES` (default 25), `VIEWS` (1 or 4), `I0` (default 1e5), `VARIANT` (`identity` or
//! `sphere`), `LEVELS` (default `16,32`), `CORRECTION` (a finer resolution, default none),
//! `LOSS` (`deviance`, `huber:C`, `cauchy:C`), `MASK` (`1`/`0`), `LIBRARY` (`1`: the paper
//! grid minus the case itself, for the start and the nearest-sequence baseline), `BASELINES`
//! (`1`: also forecast with the baselines' parameters), `DATA_NR_KNOWN` (`0`: the data's
//! resolution is not given to the inference, which then extrapolates to the continuum),
//! `JSON` (a file for every number).

use std::time::Instant;

use ndarray::{Array4, Axis};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sdt_hydro::{SimParams, TimeUnit, simulate};
use sdt_infer::{
    Acquisition, FlowSetup, Forecast, InferConfig, KnownSetup, LibraryEntry, Loss, Observation,
    PhysParams, forecast, infer, projection_psnr, support_mask, support_psnr,
};
use sdt_volume::{
    FramePerturbation, LiftParams, LiftedSequence, PerturbParams, SphereParams, Variant,
    VariantSpec, lift, materialize_perturbed, perturb,
};
use sdt_xray::{NoiseModel, ProjectParams, project_scene};

const GRID_A: [f64; 6] = [0.1, 0.2, 0.33, 0.5, 0.7, 0.9];
const GRID_G: [f64; 3] = [0.5, 1.0, 2.0];
const GRID_KA0: [f64; 3] = [0.02, 0.05, 0.1];

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

struct Options {
    cases: String,
    n: usize,
    data_nr: usize,
    size: usize,
    frames: usize,
    views: usize,
    i0: f64,
    sphere: bool,
    config: InferConfig,
    library: bool,
    baselines: bool,
    data_nr_known: bool,
    json: Option<String>,
}

fn options() -> Options {
    let mut config = InferConfig::default();
    if let Ok(l) = std::env::var("LEVELS") {
        config.levels = l.split(',').filter_map(|s| s.trim().parse().ok()).collect();
    }
    config.correction = std::env::var("CORRECTION")
        .ok()
        .and_then(|v| v.parse().ok());
    if let Ok(l) = std::env::var("LOSS") {
        let c = |s: &str| {
            s.split(':')
                .nth(1)
                .and_then(|v| v.parse().ok())
                .unwrap_or(3.0)
        };
        config.loss = match l.split(':').next() {
            Some("huber") => Loss::Huber { c: c(&l) },
            Some("cauchy") => Loss::Cauchy { c: c(&l) },
            _ => Loss::Deviance,
        };
    }
    if env("MASK", 1u8) == 0 {
        config.symmetry_mask = None;
    }
    Options {
        cases: env("CASES", "test".to_string()),
        n: env("N", usize::MAX),
        data_nr: env("DATA_NR", 64),
        size: env("SIZE", 128),
        frames: env("FRAMES", 25),
        views: env("VIEWS", 1),
        i0: env("I0", 1e5),
        sphere: env("VARIANT", "identity".to_string()) == "sphere",
        config,
        library: env("LIBRARY", 0u8) == 1,
        baselines: env("BASELINES", 0u8) == 1,
        data_nr_known: env("DATA_NR_KNOWN", 1u8) == 1,
        json: std::env::var("JSON").ok(),
    }
}

/// Off-grid points: A uniform in [0.1, 0.9], g and k·a0 log-uniform in [0.5, 2] and
/// [0.02, 0.1].
fn off_grid(seed: u64, n: usize) -> Vec<PhysParams> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let a = 0.1 + 0.8 * rng.random::<f64>();
            let g = (0.5f64.ln() + (4.0f64).ln() * rng.random::<f64>()).exp();
            let k = (0.02f64.ln() + (5.0f64).ln() * rng.random::<f64>()).exp();
            PhysParams::new(
                (a * 1000.0).round() / 1000.0,
                (g * 1000.0).round() / 1000.0,
                (k * 10000.0).round() / 10000.0,
            )
        })
        .collect()
}

fn paper_grid() -> Vec<PhysParams> {
    let mut out = Vec::new();
    for a in GRID_A {
        for g in GRID_G {
            for k in GRID_KA0 {
                out.push(PhysParams::new(a, g, k));
            }
        }
    }
    out
}

fn cases(which: &str) -> Vec<PhysParams> {
    match which {
        "smoke" => vec![
            PhysParams::new(0.5, 1.0, 0.05),
            PhysParams::new(0.2, 2.0, 0.02),
        ],
        "validation" => off_grid(11, 8),
        _ => {
            // Every 4th point of the paper grid (a spread over A, g and k·a0) and off-grid ones.
            let grid: Vec<PhysParams> = paper_grid().into_iter().step_by(4).collect();
            let mut out: Vec<PhysParams> = grid.into_iter().take(12).collect();
            out.extend(off_grid(2026, 12));
            out
        }
    }
}

struct Case {
    setup: KnownSetup,
    observation: Observation,
    clean: Array4<f32>,
    seq: LiftedSequence,
    perts: Vec<FramePerturbation>,
    held_out: Vec<usize>,
}

fn make_case(truth: &PhysParams, o: &Options, id: u64) -> Case {
    let mut sp = SimParams::new(truth.atwood, truth.g, 6.0);
    sp.ka0 = Some(truth.ka0);
    sp.nr = o.data_nr;
    sp.nz = 4 * o.data_nr;
    sp.time_unit = TimeUnit::Growth;
    sp.frames = o.frames;
    let sim = simulate(&sp, &mut |_| {}).expect("data simulation");
    let lift_params = LiftParams {
        size: o.size,
        ..LiftParams::default()
    };
    let seq = lift(
        sim.density.view(),
        &sim.r,
        &sim.z,
        sp.radius,
        sp.height,
        &lift_params,
    )
    .expect("lift");
    let pp = PerturbParams {
        variant: VariantSpec::One(if o.sphere {
            Variant::Sphere
        } else {
            Variant::Identity
        }),
        sphere: SphereParams {
            radius: 0.08,
            density: 3.0,
            ..SphereParams::default()
        },
        ..PerturbParams::default()
    };
    let perts = perturb(&seq, &pp, 2026, id).expect("perturb");
    let project = ProjectParams {
        num_views: 72,
        noise: NoiseModel::Poisson { i0: o.i0 },
        ..ProjectParams::default()
    };
    let (proj, _) = project_scene(&seq, &perts, &project, 2026 ^ id).expect("project");
    let clean_params = ProjectParams {
        noise: NoiseModel::None,
        ..project.clone()
    };
    let (clean, _) = project_scene(&seq, &perts, &clean_params, 0).expect("project");
    let held = (0.2 * o.frames as f64).ceil() as usize;
    let observed_frames = o.frames - held;
    // 1 view, or 4 evenly over the 36 distinct directions (0°, 45°, 90°, 135°).
    let views: Vec<usize> = if o.views >= 4 {
        vec![0, 9, 18, 27]
    } else {
        vec![0]
    };
    let observation =
        Observation::first_frames(sim.times.clone(), proj, observed_frames, &views).expect("obs");
    let mut flow = FlowSetup::from_sim_params(&sp).expect("setup");
    if !o.data_nr_known {
        flow.data_nr = None;
    }
    let setup = KnownSetup {
        flow,
        acquisition: Acquisition {
            lift: lift_params,
            project,
        },
    };
    Case {
        setup,
        observation,
        clean,
        seq,
        perts,
        held_out: (observed_frames..o.frames).collect(),
    }
}

/// Projection PSNR (peak: max − min of the clean projections of the whole sequence) and
/// volume PSNR inside the cylinder (peak: max − min of the true volumes), over the held-out
/// frames.
fn scores(case: &Case, f: &Forecast) -> (f64, f64) {
    let p = f.line_integrals(&case.setup).expect("forecast projection");
    let peak = sdt_metrics::data_range(case.clean.view().into_dyn());
    let proj = projection_psnr(case.clean.view(), p.view(), &case.held_out, peak).expect("psnr");
    let lifted = f.lifted(&case.setup).expect("lift");
    let mask = support_mask(&case.seq.grid, case.seq.radius);
    let truth: Vec<_> = (0..case.seq.num_frames())
        .map(|t| materialize_perturbed(&case.seq, &case.perts, t).expect("volume"))
        .collect();
    let vpeak = truth
        .iter()
        .map(|v| sdt_metrics::data_range(v.view().into_dyn()))
        .fold(0.0, f64::max);
    let mut vol = 0.0;
    for &t in &case.held_out {
        let pred = lifted.materialize(t);
        vol += support_psnr(truth[t].view(), pred.view(), mask.view(), vpeak).expect("psnr");
    }
    (proj, vol / case.held_out.len() as f64)
}

/// CPU seconds used by this process so far (all threads; Linux `/proc/self/stat`, 100 ticks
/// a second), NaN elsewhere: a cost measure that other jobs on a shared machine do not inflate.
fn cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let rest = s.rsplit_once(')')?.1.to_string();
            let f: Vec<&str> = rest.split_whitespace().collect();
            let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
            Some(ticks / 100.0)
        })
        .unwrap_or(f64::NAN)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b) / b
}

fn main() {
    let o = options();
    let cases: Vec<PhysParams> = cases(&o.cases).into_iter().take(o.n).collect();
    println!(
        "# recovery: {} cases ({}), data nr {} (known: {}), {}³ volumes, {} frames (first {} observed), {} view(s), I0 {:e}, {}, levels {:?}, correction {:?}, loss {:?}, mask {}",
        cases.len(),
        o.cases,
        o.data_nr,
        o.data_nr_known,
        o.size,
        o.frames,
        o.frames - (0.2 * o.frames as f64).ceil() as usize,
        o.views,
        o.i0,
        if o.sphere { "sphere" } else { "symmetric" },
        o.config.levels,
        o.config.correction,
        o.config.loss,
        o.config.symmetry_mask.is_some()
    );
    println!(
        "{:>5} {:>5} {:>6} | {:>7} {:>7} {:>7} | {:>6} {:>6} {:>6} | {:>3} {:>4} {:>6} {:>6} | {:>5} {:>5} | lin dA   dg     dka0  | {:>5} {:>5}",
        "A",
        "g",
        "ka0",
        "A^",
        "g^",
        "ka0^",
        "dA",
        "dg%",
        "dka0%",
        "cov",
        "sims",
        "wall",
        "cpu",
        "pPSNR",
        "vPSNR",
        "nPSNR",
        "lPSNR"
    );
    let mut rows = Vec::new();
    let grid = paper_grid();
    for (i, truth) in cases.iter().enumerate() {
        let case = make_case(truth, &o, i as u64);
        let library: Vec<LibraryEntry> = if o.library {
            grid.iter()
                .filter(|p| *p != truth)
                .map(|p| LibraryEntry {
                    label: format!("A={} g={} ka0={}", p.atwood, p.g, p.ka0),
                    params: *p,
                })
                .collect()
        } else {
            Vec::new()
        };
        let (start, cpu0) = (Instant::now(), cpu_seconds());
        let fit = infer(&case.setup, &case.observation, &o.config, &library).expect("infer");
        let seconds = start.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - cpu0;
        let (pp, vp) = scores(&case, &fit.forecast);
        let covered = [
            fit.atwood.contains(truth.atwood),
            fit.g.contains(truth.g),
            fit.ka0.contains(truth.ka0),
        ];
        let lin = fit.linear.as_ref().map(|l| l.params);
        let nr_f = o
            .config
            .correction
            .unwrap_or(*o.config.levels.last().unwrap_or(&32));
        let base_scores = |p: Option<PhysParams>| -> f64 {
            match p {
                Some(p) if o.baselines => forecast(&case.setup, &p, nr_f, &case.observation.times)
                    .map(|f| scores(&case, &f).0)
                    .unwrap_or(f64::NAN),
                _ => f64::NAN,
            }
        };
        let near_psnr = base_scores(fit.nearest.as_ref().map(|n| n.params));
        let lin_psnr = base_scores(lin);
        let l = lin.unwrap_or(PhysParams::new(f64::NAN, f64::NAN, f64::NAN));
        println!(
            "{:5.3} {:5.3} {:6.4} | {:7.4} {:7.4} {:7.5} | {:+6.3} {:+6.1} {:+6.1} | {}{}{} {:4} {:6.1} {:6.1} | {:5.1} {:5.1} | {:+5.3} {:+6.1} {:+6.1} | {:5.1} {:5.1}",
            truth.atwood,
            truth.g,
            truth.ka0,
            fit.estimate.atwood,
            fit.estimate.g,
            fit.estimate.ka0,
            fit.estimate.atwood - truth.atwood,
            100.0 * rel(fit.estimate.g, truth.g),
            100.0 * rel(fit.estimate.ka0, truth.ka0),
            u8::from(covered[0]),
            u8::from(covered[1]),
            u8::from(covered[2]),
            fit.simulations,
            seconds,
            cpu,
            pp,
            vp,
            l.atwood - truth.atwood,
            100.0 * rel(l.g, truth.g),
            100.0 * rel(l.ka0, truth.ka0),
            near_psnr,
            lin_psnr,
        );
        rows.push(serde_json::json!({
            "truth": truth, "estimate": fit.estimate,
            "atwood": fit.atwood, "g": fit.g, "ka0": fit.ka0,
            "covered": covered, "simulations": fit.simulations, "seconds": seconds, "cpu_seconds": cpu,
            "misfit": fit.misfit, "dispersion": fit.dispersion, "masked_fraction": fit.masked_fraction,
            "correlation": fit.correlation, "systematic": fit.systematic,
            "levels": fit.levels, "forecast_psnr": pp, "forecast_volume_psnr": vp,
            "linear": lin, "nearest": fit.nearest, "nearest_psnr": near_psnr, "linear_psnr": lin_psnr,
        }));
    }
    summary(&rows);
    if let Some(path) = &o.json {
        std::fs::write(path, serde_json::to_string_pretty(&rows).expect("json")).expect("write");
    }
}

fn summary(rows: &[serde_json::Value]) {
    let n = rows.len() as f64;
    let get = |r: &serde_json::Value, a: &str, b: &str| r[a][b].as_f64().unwrap_or(f64::NAN);
    let count = |f: &dyn Fn(&serde_json::Value) -> bool| rows.iter().filter(|r| f(r)).count();
    let da =
        |r: &serde_json::Value| (get(r, "estimate", "atwood") - get(r, "truth", "atwood")).abs();
    let dg = |r: &serde_json::Value| rel(get(r, "estimate", "g"), get(r, "truth", "g")).abs();
    let dk = |r: &serde_json::Value| rel(get(r, "estimate", "ka0"), get(r, "truth", "ka0")).abs();
    let ds = |r: &serde_json::Value| {
        let s = |k: &str| (get(r, k, "atwood") * get(r, k, "g")).sqrt();
        rel(s("estimate"), s("truth")).abs()
    };
    let cov = |i: usize| count(&|r| r["covered"][i].as_bool() == Some(true));
    let all_cov = count(&|r| (0..3).all(|i| r["covered"][i].as_bool() == Some(true)));
    let mean = |k: &str| {
        rows.iter()
            .map(|r| r[k].as_f64().unwrap_or(f64::NAN))
            .sum::<f64>()
            / n
    };
    let max = |f: &dyn Fn(&serde_json::Value) -> f64| rows.iter().map(f).fold(0.0, f64::max);
    let min_of = |k: &str| {
        rows.iter()
            .map(|r| r[k].as_f64().unwrap_or(f64::NAN))
            .fold(f64::INFINITY, f64::min)
    };
    println!(
        "# pass: |dA|<=0.02 {}/{n}, g within 10% {}/{n}, ka0 within 10% {}/{n}, sqrt(A g) within 2% {}/{n}",
        count(&|r| da(r) <= 0.02),
        count(&|r| dg(r) <= 0.1),
        count(&|r| dk(r) <= 0.1),
        count(&|r| ds(r) <= 0.02)
    );
    println!(
        "# max error: dA {:.4}, dg {:.1}%, dka0 {:.1}%, sqrt(A g) {:.1}%",
        max(&da),
        100.0 * max(&dg),
        100.0 * max(&dk),
        100.0 * max(&ds)
    );
    println!(
        "# coverage: atwood {}/{n}, g {}/{n}, ka0 {}/{n}, all three {}/{n}",
        cov(0),
        cov(1),
        cov(2),
        all_cov
    );
    println!(
        "# forecast (held-out frames): projection PSNR mean {:.1} dB (min {:.1}), volume PSNR in support mean {:.1} dB (min {:.1}); nearest {:.1} dB, linear {:.1} dB",
        mean("forecast_psnr"),
        min_of("forecast_psnr"),
        mean("forecast_volume_psnr"),
        min_of("forecast_volume_psnr"),
        mean("nearest_psnr"),
        mean("linear_psnr"),
    );
    println!(
        "# cost: {:.1} s wall ({:.1} s CPU) and {:.1} simulations per sequence (mean), max {:.1} s wall ({:.1} s CPU)",
        mean("seconds"),
        mean("cpu_seconds"),
        mean("simulations"),
        rows.iter()
            .map(|r| r["seconds"].as_f64().unwrap_or(0.0))
            .fold(0.0, f64::max),
        rows.iter()
            .map(|r| r["cpu_seconds"].as_f64().unwrap_or(0.0))
            .fold(0.0, f64::max)
    );
    let _ = Axis(0);
}
