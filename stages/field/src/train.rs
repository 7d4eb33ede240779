//! `train`: fit the network and the training sequences' latent codes jointly (auto-decoder),
//! from projections only, with checkpoints, resume and progress reports.

use std::path::Path;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::fit::{OptimState, iteration_loss, step};
use crate::model::{FieldModel, Objective, device};
use crate::problem::Problem;
use crate::registry::{ModelFn, with_model};
use crate::trained::{Header, Trained, TrainedModel, decode, encode};
use crate::{FieldError, TrainConfig, TrainingSet};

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
    let peak = set.projection_peak();
    if peak.is_nan() || peak <= 0.0 {
        return Err(FieldError::Data("all usable projections are zero".into()));
    }
    with_model(
        cfg.model,
        Run {
            cfg,
            set,
            scratch,
            progress,
            cancelled,
            peak,
        },
    )
}

/// One training run, for a model type chosen by [`with_model`].
struct Run<'a> {
    cfg: &'a TrainConfig,
    set: &'a TrainingSet,
    scratch: Option<&'a Path>,
    progress: &'a mut dyn FnMut(&TrainProgress),
    cancelled: &'a dyn Fn() -> bool,
    peak: f64,
}

impl ModelFn for Run<'_> {
    type Output = Result<TrainedModel, FieldError>;
    fn call<M: FieldModel>(self) -> Self::Output {
        run::<M>(self)
    }
}

fn run<M: FieldModel>(r: Run) -> Result<TrainedModel, FieldError> {
    let Run {
        cfg,
        set,
        scratch,
        progress,
        cancelled,
        peak,
    } = r;
    let device = device();
    let fp = fingerprint(cfg, set);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let model = M::new(cfg, set, peak);
    let schedule = M::schedule(cfg);
    let weights = model.init(set.sequences.len(), &mut rng, &device);
    let mut header = Header {
        config: cfg.clone(),
        sequence_ids: set.sequences.iter().map(|s| s.id.clone()).collect(),
        peak,
        iteration: 0,
        fingerprint: fp,
    };
    let mut trained = Trained { model, weights };
    let mut optim = OptimState::new();
    if let Some(dir) = scratch
        && let Ok(bytes) = std::fs::read(dir.join(CHECKPOINT))
    {
        // A checkpoint of another run (or unreadable) is ignored: training starts afresh.
        let resumed = decode(&bytes).and_then(|d| {
            let same = d.header.fingerprint == fp && d.header.iteration <= cfg.iterations;
            match (same, d.optim(OptimState::new())?) {
                (true, Some(o)) => Ok(Some((d.header.iteration, d.load::<M>()?, o))),
                _ => Ok(None),
            }
        });
        if let Ok(Some((iteration, t, o))) = resumed {
            header.iteration = iteration;
            trained = t;
            optim = o;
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
    let ops = trained.model.bind();
    let objective = Objective {
        config: cfg,
        latent_penalty: 0.0,
        batch: schedule.batch,
    };
    let start = header.iteration;
    // Some models place parts once the smooth fields have settled (a run resumed past that
    // point has them in its checkpoint).
    let detect_at = trained.model.detect_at(cfg.iterations);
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
                write_atomic(dir, CHECKPOINT, &encode(&header, &trained, Some(&optim))?)?;
            }
            return Err(FieldError::Cancelled { iteration: it });
        }
        if detect_at == Some(it) {
            trained.weights = trained
                .model
                .detect(&ops, trained.weights, &problem, &device)?;
        }
        let loss = iteration_loss(
            &trained.model,
            &ops,
            &trained.weights,
            &problem,
            &objective,
            cfg.seed,
            it,
            &device,
        )?;
        let lv = f64::from(loss.total.clone().into_scalar::<f32>());
        if !lv.is_finite() {
            return Err(FieldError::NonFiniteLoss {
                iteration: it,
                loss: lv,
                last_good,
            });
        }
        let mv = f64::from(loss.mse.into_scalar::<f32>());
        let decay = cfg.lr_decay.powf(it as f64 / cfg.iterations as f64);
        trained.weights = step(
            trained.weights,
            loss.total,
            &mut optim,
            schedule.lr_network * decay,
            schedule.lr_latent * decay,
            false,
        );
        header.iteration = it + 1;
        let done = header.iteration;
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
            write_atomic(dir, CHECKPOINT, &encode(&header, &trained, Some(&optim))?)?;
            last_good = done;
        }
    }
    if report.iteration != header.iteration {
        progress(&TrainProgress {
            iteration: header.iteration,
            ..report
        });
    }
    Ok(TrainedModel::new(header, trained))
}
