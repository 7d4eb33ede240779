//! `train`: fit the network and the training sequences' latent codes jointly (auto-decoder),
//! from projections only, with checkpoints, resume and progress reports.

use std::path::Path;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::fit::{
    Bound, LossWeights, Problem, detect_inclusions, iteration_loss, optimisers, step,
};
use crate::model::{Layout, OptimState, TrainedModel, device};
use crate::paper::PaperLayout;
use crate::physics::PhysicsLayout;
use crate::time_axis::TimeAxis;
use crate::{FieldError, ModelKind, TrainConfig, TrainingSet};

/// A progress report, sent every `report_every` iterations and at the end.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainProgress {
    /// Iterations done.
    pub iteration: usize,
    /// Total iterations.
    pub iterations: usize,
    /// Loss of the last batch.
    pub loss: f64,
    /// PSNR (dB, peak = the training projection peak) of the last batch.
    pub psnr: f64,
    /// Seconds since this run (or resume) started.
    pub elapsed_s: f64,
    /// Estimated seconds left.
    pub eta_s: f64,
}

const CHECKPOINT: &str = "checkpoint.sdtf";

fn fnv(h: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *h ^= u64::from(b);
        *h = h.wrapping_mul(0x0100_0000_01b3);
    }
}

/// A digest of the configuration and the usable data: a checkpoint resumes only the same run.
fn fingerprint(cfg: &TrainConfig, set: &TrainingSet) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    fnv(
        &mut h,
        serde_json::to_string(cfg).unwrap_or_default().as_bytes(),
    );
    for s in &set.sequences {
        fnv(&mut h, s.id.as_bytes());
        for ((t, v), &u) in s.usable.indexed_iter() {
            if u {
                fnv(&mut h, &(t as u64).to_le_bytes());
                fnv(&mut h, &(v as u64).to_le_bytes());
                for p in s.image(t, v) {
                    fnv(&mut h, &p.to_bits().to_le_bytes());
                }
            }
        }
    }
    h
}

fn time_axis(set: &TrainingSet, nodes: usize) -> TimeAxis {
    let mut times: Vec<f64> = set
        .sequences
        .iter()
        .flat_map(|s| s.times.iter().copied())
        .collect();
    times.sort_by(f64::total_cmp);
    times.dedup();
    let n = if nodes == 0 {
        times.len().min(256)
    } else {
        nodes
    };
    TimeAxis {
        t_min: times[0],
        t_max: *times.last().expect("non-empty"),
        nodes: n.max(1),
    }
}

fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), FieldError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| FieldError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let tmp = dir.join(format!("{name}.tmp"));
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    let dst = dir.join(name);
    std::fs::rename(&tmp, &dst).map_err(io(&dst))
}

/// Train a field on `set` (see [`train_with`]; this one cannot be cancelled).
///
/// # Errors
/// Invalid configuration or data, a non-finite loss, or an unreadable scratch directory.
pub fn train(
    cfg: &TrainConfig,
    set: &TrainingSet,
    scratch: Option<&Path>,
    progress: &mut dyn FnMut(&TrainProgress),
) -> Result<TrainedModel, FieldError> {
    train_with(cfg, set, scratch, progress, &|| false)
}

/// Train a field on `set`, asking `cancelled` before every iteration.
///
/// With a `scratch` directory, a checkpoint is written there every `checkpoint_every`
/// iterations (atomically); a later call with the same configuration and data resumes from it
/// and gives the same result as an uninterrupted run. A non-finite loss stops training with
/// [`FieldError::NonFiniteLoss`] and leaves the last good checkpoint in place. When `cancelled`
/// returns true, a checkpoint of the iterations done is written (with a scratch directory) and
/// training stops with [`FieldError::Cancelled`]; the next call resumes there.
///
/// # Errors
/// Invalid configuration or data, a non-finite loss, cancellation, or an unreadable scratch
/// directory.
pub fn train_with(
    cfg: &TrainConfig,
    set: &TrainingSet,
    scratch: Option<&Path>,
    progress: &mut dyn FnMut(&TrainProgress),
    cancelled: &dyn Fn() -> bool,
) -> Result<TrainedModel, FieldError> {
    cfg.validate()?;
    set.validate()?;
    let device = device();
    let peak = set.projection_peak();
    if peak.is_nan() || peak <= 0.0 {
        return Err(FieldError::Data("all usable projections are zero".into()));
    }
    let fp = fingerprint(cfg, set);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let n = set.sequences.len();
    let (layout, batch, lr_net, lr_lat) = match cfg.model {
        ModelKind::Paper => {
            let time = time_axis(set, 0);
            let g = set.sequences[0].grid;
            let r = set.sequences[0].radius;
            let l = PaperLayout {
                config: cfg.paper.clone(),
                grid: g,
                time,
                mu_scale: peak / (2.0 * r),
            };
            (
                Layout::Paper(l),
                cfg.paper.images_per_batch,
                cfg.paper.lr_network,
                cfg.paper.lr_latent,
            )
        }
        ModelKind::Default => {
            let time = time_axis(set, cfg.physics.time_nodes);
            let l = PhysicsLayout::new(&cfg.physics, &set.sequences, peak, time);
            (
                Layout::Default(l),
                cfg.physics.frames_per_batch,
                cfg.physics.lr_network,
                cfg.physics.lr_latent,
            )
        }
    };
    let weights = layout.fresh(n, &mut rng, &device);
    let mut model = TrainedModel {
        config: cfg.clone(),
        layout,
        sequence_ids: set.sequences.iter().map(|s| s.id.clone()).collect(),
        peak,
        iteration: 0,
        weights,
        fingerprint: fp,
    };
    let (on, ol) = optimisers();
    let mut optim = OptimState { net: on, lat: ol };
    if let Some(dir) = scratch {
        let path = dir.join(CHECKPOINT);
        if let Ok(bytes) = std::fs::read(&path) {
            let (o1, o2) = optimisers();
            match TrainedModel::decode(&bytes, Some(OptimState { net: o1, lat: o2 })) {
                Ok((m, Some(o))) if m.fingerprint == fp && m.iteration <= cfg.iterations => {
                    model = m;
                    optim = o;
                }
                _ => {} // A checkpoint of another run (or unreadable): start afresh.
            }
        }
    }
    let problem = Problem {
        sequences: set.sequences.iter().collect(),
        views: set
            .sequences
            .iter()
            .map(|s| (0..s.num_frames()).map(|t| s.usable_views(t)).collect())
            .collect(),
        peak,
    };
    let bound = Bound::new(&model.layout);
    let weights = LossWeights {
        mse: cfg.mse_weight,
        ssim: cfg.ssim_weight,
        residual: cfg.physics.residual_weight,
        latent: 0.0,
    };
    let start = model.iteration;
    // Inclusions are placed once the smooth fields have had a quarter of the iterations (a run
    // resumed past that point has them in its checkpoint).
    let detect_at = match &model.layout {
        Layout::Default(l) if l.inclusions > 0 => Some(cfg.iterations / 4),
        _ => None,
    };
    let clock = Instant::now();
    let mut last_good = start;
    let mut report = TrainProgress {
        iteration: start,
        iterations: cfg.iterations,
        loss: f64::NAN,
        psnr: f64::NAN,
        elapsed_s: 0.0,
        eta_s: 0.0,
    };
    for it in start..cfg.iterations {
        if cancelled() {
            if let Some(dir) = scratch
                && it > last_good
            {
                write_atomic(dir, CHECKPOINT, &model.encode(Some(&optim))?)?;
            }
            return Err(FieldError::Cancelled { iteration: it });
        }
        if detect_at == Some(it) {
            model.weights = detect_inclusions(&bound, model.weights, &problem, &device)?;
        }
        let (loss, mse) = iteration_loss(
            &bound,
            &model.weights,
            &problem,
            batch,
            weights,
            cfg.seed,
            it,
            &device,
        )?;
        let lv = f64::from(loss.clone().into_scalar::<f32>());
        if !lv.is_finite() {
            return Err(FieldError::NonFiniteLoss {
                iteration: it,
                loss: lv,
                last_good,
            });
        }
        let mv = f64::from(mse.into_scalar::<f32>());
        let decay = cfg.lr_decay.powf(it as f64 / cfg.iterations as f64);
        model.weights = step(
            model.weights,
            loss,
            &mut optim.net,
            &mut optim.lat,
            lr_net * decay,
            lr_lat * decay,
            false,
        );
        model.iteration = it + 1;
        let done = model.iteration;
        if done.is_multiple_of(cfg.report_every) || done == cfg.iterations {
            let el = clock.elapsed().as_secs_f64();
            report = TrainProgress {
                iteration: done,
                iterations: cfg.iterations,
                loss: lv,
                psnr: sdt_metrics::psnr_from_mse(mv, 1.0),
                elapsed_s: el,
                eta_s: el / (done - start) as f64 * (cfg.iterations - done) as f64,
            };
            progress(&report);
        }
        if let Some(dir) = scratch
            && (done.is_multiple_of(cfg.checkpoint_every) || done == cfg.iterations)
        {
            write_atomic(dir, CHECKPOINT, &model.encode(Some(&optim))?)?;
            last_good = done;
        }
    }
    if report.iteration != model.iteration {
        progress(&TrainProgress {
            iteration: model.iteration,
            ..report
        });
    }
    Ok(model)
}
