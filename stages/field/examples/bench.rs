//! Benchmark harness (not a test): real Rayleigh–Taylor data from `sdt-hydro` → `sdt-volume` →
//! `sdt-xray`, both field models and the classical baselines on the same cases, time against
//! error. Prints one JSON object.
//!
//! `cargo run --release -p sdt-field --example bench -- [size] [experiments]`, e.g.
//! `-- 64 sym-default,sym-paper,broken-default`.

use std::time::Instant;

use ndarray::{Array2, Array3, Array4, s};
use sdt_field::*;
use sdt_volume::{LiftParams, PerturbParams, lift, materialize_perturbed, perturb};
use sdt_xray::{Detector, Geometry, LinearOperator, ParallelBeam, VolumeProjector, even_angles};
use serde_json::json;

struct Case {
    seq: Sequence,
    volumes: Array4<f32>,
}

fn rt_case(id: &str, atwood: f64, g: f64, ka0: f64, size: usize, sphere: Option<u64>) -> Case {
    let mut p = sdt_hydro::SimParams::new(atwood, g, 5.0);
    p.ka0 = Some(ka0);
    p.height = 2.0;
    p.nr = size / 2;
    p.nz = size;
    p.frames = 6;
    let sim = sdt_hydro::simulate(&p, &mut |_| {}).expect("hydro run");
    let lp = LiftParams {
        size,
        ..LiftParams::default()
    };
    let lifted = lift(sim.density.view(), &sim.r, &sim.z, p.radius, p.height, &lp).expect("lift");
    let grid = lifted.grid;
    let perts = match sphere {
        Some(seed) => {
            let pp: PerturbParams = serde_json::from_str(
                r#"{"variant": ["sphere"], "sphere": {"radius": 0.12, "density": 2.5}}"#,
            )
            .unwrap();
            perturb(&lifted, &pp, seed, 1).expect("perturb")
        }
        None => vec![],
    };
    let geometry = Geometry::Parallel(ParallelBeam {
        angles: even_angles(72),
        detector: Detector::matching(&grid),
    });
    let proj = VolumeProjector::new(grid, &geometry).unwrap();
    let nt = sim.times.len();
    let [nvw, nv, nu] = geometry.shape();
    let mut volumes = Array4::<f32>::zeros((nt, grid.nz, grid.ny, grid.nx));
    let mut projections = Array4::<f32>::zeros((nt, nvw, nv, nu));
    for t in 0..nt {
        let v = materialize_perturbed(&lifted, &perts, t).unwrap();
        let mut y = vec![0.0f32; proj.range_len()];
        proj.forward(v.as_slice().unwrap(), &mut y);
        projections
            .slice_mut(s![t, .., .., ..])
            .assign(&Array3::from_shape_vec((nvw, nv, nu), y).unwrap());
        volumes.slice_mut(s![t, .., .., ..]).assign(&v);
    }
    let regions = perts
        .first()
        .map(|f| {
            f.spheres
                .iter()
                .map(|s| Region {
                    centre: s.centre,
                    radius: s.radius,
                })
                .collect()
        })
        .unwrap_or_default();
    let seq = Sequence {
        id: id.into(),
        params: PhysicalParams {
            gravity: g,
            atwood,
            amplitude: sim.a0,
        },
        times: sim.times.clone(),
        geometry,
        grid,
        radius: p.radius,
        attenuation: 1.0,
        interface_height: sim.interface_height,
        projections,
        usable: Array2::from_elem((nt, nvw), true),
        regions,
        noise: Noise::default(),
    };
    Case { seq, volumes }
}

/// Keep views `views` usable (all frames).
fn with_views(mut s: Sequence, views: &[usize]) -> Sequence {
    for ((_, v), u) in s.usable.indexed_iter_mut() {
        *u = views.contains(&v);
    }
    s
}

fn summary(ev: &Evaluation) -> serde_json::Value {
    let cases: Vec<_> = ev
        .metrics
        .cases
        .iter()
        .map(|c| {
            json!({
                "sequence": c.sequence_id,
                "unique_fit_directions": c.unique_fit_directions[0],
                "projection_peak": c.projection_peak,
                "volume_peak": c.volume_peak,
                "heldout_view_psnr": c.heldout.psnr,
                "heldout_view_ssim": c.heldout.ssim,
                "fitted_view_psnr": c.fitted.psnr,
                "volume_psnr": c.volume.mean.psnr,
                "volume_ssim": c.volume.mean.ssim,
                "volume_psnr_box": c.volume.mean_box.psnr,
                "volume_ssim_box": c.volume.mean_box.ssim,
                "volume_psnr_fitted_frames": c.volume.fitted_frames.psnr,
                "region_psnr": c.volume.region_psnr,
                "inclusions": c.inclusions.iter().map(|i| json!({"centre": i.inclusion.centre, "radius": i.inclusion.radius, "density": i.inclusion.density, "centre_error": i.centre_error, "radius_error": i.radius_error})).collect::<Vec<_>>(),
                "angular": c.angular.iter().map(|a| json!([a.angle_deg, a.scores.psnr, a.scores.ssim])).collect::<Vec<_>>(),
                "finetune": c.finetune.iter().map(|r| json!([r.iteration, r.elapsed_s, r.psnr, r.ssim])).collect::<Vec<_>>(),
                "fronts_last": c.descriptors.last().map(|d| json!({"truth": d.truth_fronts, "recon": d.reconstruction_fronts})),
                "baselines": c.baselines.iter().map(|b| json!({
                    "method": b.method, "volume_psnr": b.volume.mean.psnr, "volume_ssim": b.volume.mean.ssim,
                    "volume_psnr_box": b.volume.mean_box.psnr,
                    "region_psnr": b.volume.region_psnr, "heldout_view_psnr": b.volume.heldout_psnr
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!(cases)
}

#[allow(deprecated)]
fn ftz() {
    #[cfg(target_arch = "x86_64")]
    unsafe {
        use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
        _mm_setcsr(_mm_getcsr() | 0x8040);
    }
}

fn main() {
    if std::env::var("FTZ").is_ok() {
        ftz();
        rayon::ThreadPoolBuilder::new()
            .start_handler(|_| ftz())
            .build_global()
            .unwrap();
    }
    let args: Vec<String> = std::env::args().collect();
    let size: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(32);
    let which = args
        .get(2)
        .cloned()
        .unwrap_or_else(|| "sym-default,sym-paper,broken-default".into());
    let paper_iters: usize = std::env::var("PAPER_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1500);
    let default_iters: usize = std::env::var("DEFAULT_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    let ft_iters: usize = std::env::var("FT_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    let ft_lr: f64 = std::env::var("FT_LR")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    let ft_penalty: f64 = std::env::var("FT_PENALTY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(FinetuneConfig::default().latent_penalty);
    let residual_weight: f64 = std::env::var("RESIDUAL_WEIGHT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(PhysicsConfig::default().residual_weight);
    let four = [0usize, 9, 18, 27]; // 0°, 45°, 90°, 135°: four unique directions
    let params = [
        (0.2, 1.0, 0.05),
        (0.5, 1.0, 0.1),
        (0.7, 0.5, 0.05),
        (0.9, 2.0, 0.1),
    ];
    let clock = Instant::now();
    let mut out = serde_json::Map::new();
    out.insert("size".into(), json!(size));
    out.insert("threads".into(), json!(rayon::current_num_threads()));
    let cases = |broken: bool| -> (Vec<Case>, Case) {
        let train: Vec<Case> = params
            .iter()
            .enumerate()
            .map(|(i, &(a, g, k))| {
                rt_case(
                    &format!("{}{i}", if broken { "b" } else { "s" }),
                    a,
                    g,
                    k,
                    size,
                    broken.then_some(i as u64 + 10),
                )
            })
            .collect();
        let held = rt_case(
            if broken { "b-held" } else { "s-held" },
            0.33,
            1.0,
            0.07,
            size,
            broken.then_some(99),
        );
        (train, held)
    };
    let t0 = Instant::now();
    let (sym_train, sym_held) = cases(false);
    eprintln!("data (symmetric) {:.1}s", t0.elapsed().as_secs_f64());
    out.insert("data_seconds".into(), json!(t0.elapsed().as_secs_f64()));
    let set = TrainingSet {
        sequences: sym_train
            .iter()
            .map(|c| with_views(c.seq.clone(), &four))
            .collect(),
    };
    let ecfg = EvaluateConfig {
        max_views: 12,
        ..EvaluateConfig::default()
    };
    for exp in which.split(',') {
        let t = Instant::now();
        let result = match exp {
            "sym-default" | "sym-paper" => {
                let model_kind = if exp == "sym-default" {
                    ModelKind::Default
                } else {
                    ModelKind::Paper
                };
                let iterations = if model_kind == ModelKind::Default {
                    default_iters
                } else {
                    paper_iters
                };
                let cfg = train_config(model_kind, iterations, residual_weight);
                let tt = Instant::now();
                // MODEL_IN: evaluate a model saved by an earlier run (MODEL_OUT) instead of
                // training; RENDER_SAMPLES: the paper model's evaluation samples per ray.
                let mut model = match std::env::var("MODEL_IN") {
                    Ok(path) => TrainedModel::from_bytes(&std::fs::read(path).unwrap()).unwrap(),
                    Err(_) => train(&cfg, &set, None, &mut |p| eprintln!("{exp} {p:?}")).unwrap(),
                };
                let train_s = tt.elapsed().as_secs_f64();
                if let Ok(path) = std::env::var("MODEL_OUT") {
                    std::fs::write(path, model.to_bytes().unwrap()).unwrap();
                }
                if let (Ok(n), Some(l)) = (
                    std::env::var("RENDER_SAMPLES"),
                    model.layout_mut::<sdt_field::paper::PaperLayout>(),
                ) {
                    l.config.render_samples = n.parse().unwrap();
                }
                // Held-out sequence from ONE view (0°), and the training sequences at held-out angles.
                let ft = FinetuneConfig {
                    iterations: ft_iters,
                    record_every: 25,
                    lr: ft_lr,
                    latent_penalty: ft_penalty,
                    ..FinetuneConfig::default()
                };
                let fit1 = finetune(&ft, &model, &sym_held.seq).unwrap();
                let ft4 = FinetuneConfig {
                    num_views: 4,
                    ..ft.clone()
                };
                let ft4 = finetune(&ft4, &model, &with_views(sym_held.seq.clone(), &four)).unwrap();
                let train_fit = training_latents(&model, &set.sequences[1]).unwrap();
                let held4 = with_views(sym_held.seq.clone(), &four);
                let (bl1, bl4, blt) = (
                    baselines(&sym_held.seq, &fit1),
                    baselines(&held4, &ft4),
                    baselines(&set.sequences[1], &train_fit),
                );
                let ev = evaluate(
                    &ecfg,
                    &model,
                    &[
                        EvalCase {
                            sequence: &sym_held.seq,
                            truth: sym_held.volumes.view(),
                            fit: &fit1,
                            heldout: None,
                            baselines: &bl1,
                            baseline_scores: &[],
                        },
                        EvalCase {
                            sequence: &held4,
                            truth: sym_held.volumes.view(),
                            fit: &ft4,
                            heldout: None,
                            baselines: &bl4,
                            baseline_scores: &[],
                        },
                        EvalCase {
                            sequence: &set.sequences[1],
                            truth: sym_train[1].volumes.view(),
                            fit: &train_fit,
                            heldout: None,
                            baselines: &blt,
                            baseline_scores: &[],
                        },
                    ],
                )
                .unwrap();
                save_figures(exp, &ev);
                json!({"train_seconds": train_s, "iterations": iterations, "finetune_seconds_1view": fit1.elapsed_s,
                       "finetune_seconds_4view": ft4.elapsed_s, "cases": summary(&ev)})
            }
            "probe" => {
                // The paper model on PROBE_SEQS training sequences × PROBE_FRAMES frames × 4
                // views: how well it fits its own training sequences at held-out angles (no
                // fine-tuning, no baselines).
                let env = |k: &str, d: usize| {
                    std::env::var(k)
                        .ok()
                        .and_then(|v| v.parse().ok())
                        .unwrap_or(d)
                };
                let (nseq, frames) = (env("PROBE_SEQS", 4), env("PROBE_FRAMES", 6));
                let seqs: Vec<Sequence> = set.sequences[..nseq]
                    .iter()
                    .map(|s| {
                        let mut s = s.clone();
                        for ((t, _), u) in s.usable.indexed_iter_mut() {
                            *u = *u && t < frames;
                        }
                        s
                    })
                    .collect();
                let cfg = TrainConfig {
                    report_every: 100,
                    ..train_config(ModelKind::Paper, paper_iters, residual_weight)
                };
                let tt = Instant::now();
                let one = TrainingSet {
                    sequences: seqs.clone(),
                };
                // MODEL_IN: score a saved model (MODEL_OUT of sym-paper) instead of training.
                let model = match std::env::var("MODEL_IN") {
                    Ok(path) => TrainedModel::from_bytes(&std::fs::read(path).unwrap()).unwrap(),
                    Err(_) => train(&cfg, &one, None, &mut |p| {
                        eprintln!(
                            "probe {} {:.1}s psnr {:.2}",
                            p.iteration, p.elapsed_s, p.psnr
                        )
                    })
                    .unwrap(),
                };
                let train_s = tt.elapsed().as_secs_f64();
                let fits: Vec<_> = seqs
                    .iter()
                    .map(|s| training_latents(&model, s).unwrap())
                    .collect();
                let cases: Vec<EvalCase> = seqs
                    .iter()
                    .zip(&fits)
                    .enumerate()
                    .map(|(i, (s, f))| EvalCase {
                        sequence: s,
                        truth: sym_train[i].volumes.view(),
                        fit: f,
                        heldout: None,
                        baselines: &[],
                        baseline_scores: &[],
                    })
                    .collect();
                let pcfg = EvaluateConfig {
                    figures: false,
                    ..ecfg.clone()
                };
                let ev = evaluate(&pcfg, &model, &cases).unwrap();
                json!({"train_seconds": train_s, "iterations": paper_iters, "cases": summary(&ev)})
            }
            "broken-default" | "broken-paper" => {
                let (b_train, b_held) = cases(true);
                let bset = TrainingSet {
                    sequences: b_train
                        .iter()
                        .map(|c| with_views(c.seq.clone(), &four))
                        .collect(),
                };
                let model_kind = if exp == "broken-default" {
                    ModelKind::Default
                } else {
                    ModelKind::Paper
                };
                let iterations = if model_kind == ModelKind::Default {
                    default_iters
                } else {
                    paper_iters
                };
                let cfg = train_config(model_kind, iterations, residual_weight);
                let tt = Instant::now();
                let model = train(&cfg, &bset, None, &mut |p| eprintln!("{exp} {p:?}")).unwrap();
                let train_s = tt.elapsed().as_secs_f64();
                let held4 = with_views(b_held.seq.clone(), &four);
                let ft = FinetuneConfig {
                    iterations: ft_iters,
                    record_every: 25,
                    num_views: 4,
                    lr: ft_lr,
                    latent_penalty: ft_penalty,
                    ..FinetuneConfig::default()
                };
                let ft4 = finetune(&ft, &model, &held4).unwrap();
                // More held-out sequences: the same (A, g, ka0), spheres from other seeds.
                let extra: Vec<Case> = std::env::var("EXTRA_SPHERE_SEEDS")
                    .unwrap_or_default()
                    .split(',')
                    .filter_map(|v| v.parse::<u64>().ok())
                    .map(|seed| {
                        let mut c =
                            rt_case(&format!("b-held-{seed}"), 0.33, 1.0, 0.07, size, Some(seed));
                        c.seq = with_views(c.seq, &four);
                        c
                    })
                    .collect();
                let extra_fits: Vec<FinetuneResult> = extra
                    .iter()
                    .map(|c| finetune(&ft, &model, &c.seq).unwrap())
                    .collect();
                let train_fit = training_latents(&model, &bset.sequences[1]).unwrap();
                let (bl4, blt) = (
                    baselines(&held4, &ft4),
                    baselines(&bset.sequences[1], &train_fit),
                );
                let extra_bl: Vec<Vec<BaselineVolumes>> = extra
                    .iter()
                    .zip(&extra_fits)
                    .map(|(c, f)| baselines(&c.seq, f))
                    .collect();
                let mut cases = vec![
                    EvalCase {
                        sequence: &held4,
                        truth: b_held.volumes.view(),
                        fit: &ft4,
                        heldout: None,
                        baselines: &bl4,
                        baseline_scores: &[],
                    },
                    EvalCase {
                        sequence: &bset.sequences[1],
                        truth: b_train[1].volumes.view(),
                        fit: &train_fit,
                        heldout: None,
                        baselines: &blt,
                        baseline_scores: &[],
                    },
                ];
                cases.extend(
                    extra
                        .iter()
                        .zip(&extra_fits)
                        .zip(&extra_bl)
                        .map(|((c, f), b)| EvalCase {
                            sequence: &c.seq,
                            truth: c.volumes.view(),
                            fit: f,
                            heldout: None,
                            baselines: b,
                            baseline_scores: &[],
                        }),
                );
                let ev = evaluate(&ecfg, &model, &cases).unwrap();
                save_figures(exp, &ev);
                let extra_s: Vec<f64> = extra_fits.iter().map(|f| f.elapsed_s).collect();
                json!({"train_seconds": train_s, "iterations": iterations, "finetune_seconds_4view": ft4.elapsed_s,
                       "finetune_seconds_extra": extra_s, "cases": summary(&ev)})
            }
            other => panic!("unknown experiment {other}"),
        };
        eprintln!("{exp} done in {:.1}s", t.elapsed().as_secs_f64());
        out.insert(exp.into(), result);
    }
    out.insert("total_seconds".into(), json!(clock.elapsed().as_secs_f64()));
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::Value::Object(out)).unwrap()
    );
}

/// The training configuration of an experiment; `PAPER_JSON` (a `[paper]` table as JSON),
/// `LR_DECAY` and `INCLUSIONS` override the defaults.
fn train_config(model: ModelKind, iterations: usize, residual_weight: f64) -> TrainConfig {
    let paper: PaperConfig = std::env::var("PAPER_JSON")
        .map(|j| serde_json::from_str(&j).expect("PAPER_JSON"))
        .unwrap_or_default();
    let lr_decay = std::env::var("LR_DECAY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1.0);
    TrainConfig {
        iterations,
        report_every: 100,
        lr_decay,
        paper,
        physics: PhysicsConfig {
            residual_weight,
            inclusions: std::env::var("INCLUSIONS")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(PhysicsConfig::default().inclusions),
            ..PhysicsConfig::default()
        },
        ..TrainConfig::quick(model)
    }
}

/// Every classical baseline of `seq` from the views `fit` saw.
fn baselines(seq: &Sequence, fit: &FinetuneResult) -> Vec<BaselineVolumes> {
    reconstruct_baselines(&BaselineConfig::default(), seq, &fit.views).unwrap()
}

fn save_figures(exp: &str, ev: &Evaluation) {
    if let Ok(dir) = std::env::var("FIGURES") {
        let dir = std::path::Path::new(&dir).join(exp);
        std::fs::create_dir_all(&dir).unwrap();
        for (name, bytes) in &ev.figures {
            std::fs::write(dir.join(name), bytes).unwrap();
        }
    }
}
