//! `train`: fit the network and the training sequences' latent codes jointly (auto-decoder),
//! from projections only, with checkpoints, resume and progress reports.

use std::path::Path;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use std::collections::HashMap;

use burn::optim::GradientsParams;
use burn::prelude::*;

use crate::fit::{OptimState, iteration_loss, step};
use crate::model::{FieldModel, Objective, Weights, device};
use crate::problem::{Problem, pick};
use crate::registry::{ModelFn, with_model};
use crate::rows::RowAdam;
use crate::trained::{EncodeError, Header, Trained, TrainedModel, decode, encode_to};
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

/// Writes what `write` writes to `dir/name` through a temporary file (a crash leaves the old
/// file or the new one, never half of one).
fn write_atomic_with(
    dir: &Path,
    name: &str,
    write: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> Result<(), EncodeError>,
) -> Result<(), FieldError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| FieldError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let tmp = dir.join(format!("{name}.tmp"));
    let file = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
    write(&mut w).map_err(|e| e.into_field_error(io(&tmp)))?;
    w.into_inner()
        .map_err(|e| e.into_error())
        .map_err(io(&tmp))?;
    let dst = dir.join(name);
    std::fs::rename(&tmp, &dst).map_err(io(&dst))
}

/// A checkpoint of `trained` and `optim` at `header`'s iteration, streamed to `dir`.
fn write_checkpoint<M: FieldModel>(
    dir: &Path,
    header: &Header,
    trained: &Trained<M>,
    optim: &OptimState,
) -> Result<(), FieldError> {
    write_atomic_with(dir, CHECKPOINT, |w| {
        encode_to(w, header, trained, Some(optim))
    })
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
    let sparse = M::row_sparse(cfg);
    let fresh = |t: &Trained<M>| -> Result<OptimState, FieldError> {
        let mut o = OptimState::new();
        if sparse {
            o.rows = Some(RowAdam::new(&t.weights.latents)?);
        }
        Ok(o)
    };
    let mut trained = Trained { model, weights };
    let mut optim = fresh(&trained)?;
    if let Some(dir) = scratch
        && let Ok(bytes) = std::fs::read(dir.join(CHECKPOINT))
    {
        // A checkpoint of another run (or unreadable) is ignored: training starts afresh.
        let resumed = decode(&bytes).and_then(|d| {
            if d.header.fingerprint != fp || d.header.iteration > cfg.iterations {
                return Ok(None);
            }
            let t = d.load::<M>()?;
            Ok(d.optim(fresh(&t)?)?.map(|o| (d.header.iteration, t, o)))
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
        row_share: 1.0,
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
    // Row-sparse training keeps the latents in `optim.rows`; `trained` holds a one-row
    // stand-in (not a second copy of every row), and gets every row back where they are read
    // (detection, checkpoints, the end).
    let rows_total = set.sequences.len();
    let skeleton = |trained: &Trained<M>, rows: usize| {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        trained.model.init(rows, &mut rng, &device).latents
    };
    let sync = |trained: &mut Trained<M>, optim: &OptimState| {
        if let Some(rows) = &optim.rows {
            trained.weights.latents = rows.module(skeleton(trained, rows_total), &device);
        }
    };
    let shrink = |trained: &mut Trained<M>, optim: &OptimState| {
        if optim.rows.is_some() {
            trained.weights.latents = skeleton(trained, 1);
        }
    };
    shrink(&mut trained, &optim);
    let mut skeletons = HashMap::new();
    for it in start..cfg.iterations {
        if cancelled() {
            if let Some(dir) = scratch
                && it > last_good
            {
                sync(&mut trained, &optim);
                write_checkpoint(dir, &header, &trained, &optim)?;
            }
            return Err(FieldError::Cancelled { iteration: it });
        }
        if detect_at == Some(it) {
            sync(&mut trained, &optim);
            trained.weights = trained
                .model
                .detect(&ops, trained.weights, &problem, &device)?;
            if let Some(rows) = &mut optim.rows {
                rows.reload(&trained.weights.latents)?;
            }
            shrink(&mut trained, &optim);
        }
        let decay = cfg.lr_decay.powf(it as f64 / cfg.iterations as f64);
        let (lr_net, lr_lat) = (schedule.lr_network * decay, schedule.lr_latent * decay);
        let (lv, mv) = if sparse {
            sparse_step(
                &mut trained,
                &ops,
                &problem,
                &objective,
                (cfg.seed, it),
                &mut optim,
                (lr_net, lr_lat),
                &mut skeletons,
                &device,
            )?
        } else {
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
            let mv = f64::from(loss.mse.clone().into_scalar::<f32>());
            if lv.is_finite() {
                trained.weights = step(
                    trained.weights,
                    loss.total,
                    &mut optim,
                    lr_net,
                    lr_lat,
                    false,
                    &[],
                );
            }
            (lv, mv)
        };
        if !lv.is_finite() {
            return Err(FieldError::NonFiniteLoss {
                iteration: it,
                loss: lv,
                last_good,
            });
        }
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
            sync(&mut trained, &optim);
            write_checkpoint(dir, &header, &trained, &optim)?;
            shrink(&mut trained, &optim);
            last_good = done;
        }
    }
    sync(&mut trained, &optim);
    if report.iteration != header.iteration {
        progress(&TrainProgress {
            iteration: header.iteration,
            ..report
        });
    }
    Ok(TrainedModel::new(header, trained))
}

/// One row-sparse iteration: the batch's frames drawn as the model would draw them, its
/// sequences' latent rows gathered into a module of their own, the loss of those frames on it
/// (penalties over all rows scaled by the share of the rows held), an Adam step of the network
/// and a row-sparse step of those rows. Returns the loss and its data term; a non-finite loss
/// steps nothing.
#[allow(clippy::too_many_arguments)]
fn sparse_step<M: FieldModel>(
    trained: &mut Trained<M>,
    ops: &M::Ops,
    problem: &Problem,
    objective: &Objective,
    (seed, iteration): (u64, usize),
    optim: &mut OptimState,
    (lr_net, lr_lat): (f64, f64),
    skeletons: &mut HashMap<usize, M::Latents>,
    device: &Device,
) -> Result<(f64, f64), FieldError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(iteration as u64);
    let frames = pick(&problem.frames(), objective.batch, &mut rng);
    let mut rows: Vec<usize> = frames.iter().map(|&(i, _)| i).collect();
    rows.sort_unstable();
    rows.dedup();
    let batch = Problem {
        sequences: rows.iter().map(|&r| problem.sequences[r]).collect(),
        views: rows
            .iter()
            .map(|&r| {
                (0..problem.views[r].len())
                    .map(|t| {
                        if frames.contains(&(r, t)) {
                            problem.views[r][t].clone()
                        } else {
                            vec![]
                        }
                    })
                    .collect()
            })
            .collect(),
        peak: problem.peak,
    };
    let state = optim
        .rows
        .as_mut()
        .expect("row-sparse training has row state");
    let skeleton = skeletons
        .entry(rows.len())
        .or_insert_with(|| {
            trained
                .model
                .init(rows.len(), &mut ChaCha8Rng::seed_from_u64(0), device)
                .latents
        })
        .clone();
    let weights = Weights::<M> {
        net: trained.weights.net.clone(),
        latents: state.gather(skeleton, &rows, device),
    };
    let sub = Objective {
        batch: frames.len(),
        row_share: rows.len() as f64 / problem.sequences.len() as f64,
        ..*objective
    };
    let loss = trained
        .model
        .loss(ops, &weights, &batch, &sub, &mut rng, device)?;
    let lv = f64::from(loss.total.clone().into_scalar::<f32>());
    let mv = f64::from(loss.mse.into_scalar::<f32>());
    if !lv.is_finite() {
        return Ok((lv, mv));
    }
    let mut grads = loss.total.backward();
    let Weights { net, latents } = weights;
    let gl = GradientsParams::from_module(&mut grads, &latents);
    let gn = GradientsParams::from_module(&mut grads, &net);
    trained.weights.net = optim.net.step(lr_net, net, gn);
    state.step(&latents, &gl, &rows, lr_lat)?;
    Ok((lv, mv))
}
