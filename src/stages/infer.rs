//! `infer`: the physical parameters (A, g, k·a0) of every held-out sequence fitted to the
//! radiographs of its observed frames (`sdt_infer::infer`: simulation → lift → exact projection →
//! Poisson misfit), and the fitted simulation run forward to every frame time.
//!
//! ```toml
//! [stages.infer]
//! kind = "infer"
//! inputs = { projections = "project[*]", split = "split", frames = "simulate[*]", volumes = "perturb[*]" }
//! params = { fit = { levels = [8, 16] } }
//! ```
//! Parameters: `fit` (`sdt_infer::InferConfig`: `levels`, `extrapolate`, `correction`, `loss`,
//! `symmetry_mask`, `bounds`, `start`, `refine`, …), `flow` (`sdt_infer::FlowSetup`, the vessel,
//! gas and interface profile; only used when no `frames` are bound), `lift` (the
//! `sdt_volume::LiftParams` the data's volumes were lifted with; default: the projections' grid
//! with `lift`'s default interpolation) and `library` (default true: the training sequences'
//! parameters join the global start and give the nearest-sequence baseline).
//!
//! ## What it reads, and what it may not
//! For each held-out sequence of the split it reads the `project` artifact's records of the views
//! the split lets a model fit (role `finetune`) and nothing else of them; the later frames and
//! the other views enter only the scores computed after the fit. The known setup — the vessel,
//! the gas, the interface profile and the simulation's resolution, as an experimenter knows them —
//! comes from the bound `frames` artifact's simulation parameters with A, g, a0, `t_end` and the
//! time unit removed (`sdt_infer::FlowSetup::from_sim_params`); the acquisition (geometry,
//! detector, κ, noise, I0) from the projections. The true (A, g, k·a0) of the projections and the
//! `volumes` ground truth are read after the fit, to score it.

use std::collections::BTreeMap;

use ndarray::{Array3, Array4, s};
use sdt_infer::{
    Acquisition, FlowSetup, InferConfig, KnownSetup, LibraryEntry, Observation, PhysParams,
};
use sdt_volume::{LiftParams, materialize_perturbed};
use serde::{Deserialize, Serialize};
use serde_json::{Value as Json, json};

use crate::schema::common::sequence_of;
use crate::schema::frames::Frames;
use crate::schema::inference::{Estimate, Forecasts, InferenceAttrs, SequenceEstimate};
use crate::schema::model::SourceRecord;
use crate::schema::projections::Projections;
use crate::schema::split::{Group, Split, role};
use crate::schema::volume::Volume;
use crate::schema::{self, ArtifactType};
use crate::stage::{Arity, BoundInput, InputSlot, ParamError, Stage, StageContext, StageError};

/// The `infer` kind.
pub struct Infer;

/// Parameters of `infer`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct InferStageConfig {
    /// The inference's settings.
    #[serde(default)]
    pub fit: InferConfig,
    /// The flow's known setup when no `frames` are bound.
    #[serde(default)]
    pub flow: Option<FlowSetup>,
    /// How the data's volumes were lifted (default: the projections' grid, default
    /// interpolation).
    #[serde(default)]
    pub lift: Option<LiftParams>,
    /// Use the training sequences' parameters as a library (start candidates and the
    /// nearest-sequence baseline).
    #[serde(default = "yes")]
    pub library: bool,
}

fn yes() -> bool {
    true
}

fn infer_error(context: &str, e: sdt_infer::InferError) -> StageError {
    match e {
        sdt_infer::InferError::Param {
            parameter,
            value,
            allowed,
        } => StageError::bad_parameter(
            format!("fit.{parameter}"),
            format!("{parameter} = {value} is out of range: allowed {allowed}"),
        ),
        other => StageError::failed(format!("{context}: {other}")),
    }
}

/// The artifacts of a `Many` slot by sequence id.
fn by_id(inputs: &[BoundInput]) -> Result<BTreeMap<String, &BoundInput>, StageError> {
    inputs
        .iter()
        .map(|b| Ok((sequence_of(&b.artifact)?.id, b)))
        .collect()
}

/// The known flow setup of a sequence: from its frames artifact's simulation parameters (A, g,
/// a0, the end time and the time unit dropped), else the stage's `flow`, else the vessel the
/// projections record.
fn flow_setup(
    c: &InferStageConfig,
    p: &Projections<'_>,
    frames: Option<&BoundInput>,
) -> Result<FlowSetup, StageError> {
    if let Some(f) = frames {
        let attrs = Frames::attrs(&f.artifact)?;
        let params = attrs
            .simulation
            .as_ref()
            .and_then(|s| s.get("params"))
            .ok_or_else(|| {
                StageError::failed(format!(
                    "input {}: frames without simulation parameters (only `simulate` frames can be inferred)",
                    f.node
                ))
            })?;
        let params: sdt_hydro::SimParams = serde_json::from_value(params.clone())
            .map_err(|e| StageError::failed(format!("input {}: simulation.params: {e}", f.node)))?;
        return FlowSetup::from_sim_params(&params).map_err(|e| infer_error("setup", e));
    }
    if let Some(flow) = &c.flow {
        return Ok(flow.clone());
    }
    let height = p.attrs.frames.as_ref().map_or(4.0, |f| f.height);
    Ok(FlowSetup {
        radius: p.attrs.radius,
        height,
        interface_height: Some(p.attrs.interface_height),
        ..FlowSetup::default()
    })
}

/// How the data were lifted: the stage's `lift`, else the projections' grid.
fn lift_params(c: &InferStageConfig, p: &Projections<'_>) -> LiftParams {
    c.lift.clone().unwrap_or_else(|| {
        let g = p.attrs.grid;
        LiftParams {
            size: g.nx,
            nx: Some(g.nx),
            ny: Some(g.ny),
            nz: Some(g.nz),
            ..LiftParams::default()
        }
    })
}

/// The true (A, g, k·a0) a projections artifact records (for scoring only).
fn truth_of(p: &Projections<'_>, flow: &FlowSetup) -> Option<PhysParams> {
    p.attrs
        .physical
        .map(|ph| PhysParams::new(ph.atwood, ph.gravity, ph.amplitude * flow.wavenumber()))
}

fn estimate(i: &sdt_infer::Interval) -> Estimate {
    Estimate {
        value: i.value,
        low: i.low,
        high: i.high,
    }
}

/// Projection PSNR of a forecast over `frames` (every view), peak `peak`.
fn forecast_psnr(
    recorded: &Array4<f32>,
    predicted: &Array3<f32>,
    frames: &[usize],
    peak: f64,
) -> Option<f64> {
    if frames.is_empty() {
        return None;
    }
    sdt_infer::projection_psnr(recorded.view(), predicted.view(), frames, peak).ok()
}

/// Support volume PSNR of a forecast against the ground truth over `frames`.
fn forecast_volume_psnr(
    truth: &Volume<'_>,
    predicted: &sdt_volume::LiftedSequence,
    frames: &[usize],
    kappa: f32,
) -> Result<Option<f64>, StageError> {
    if frames.is_empty() {
        return Ok(None);
    }
    let fail = |e: &dyn std::fmt::Display| StageError::failed(format!("ground truth: {e}"));
    let lifted = truth.lifted()?;
    let grid = lifted.grid;
    let mask = sdt_infer::support_mask(&grid, truth.attrs.radius);
    let mut t_all = Vec::new();
    let mut p_all = Vec::new();
    for &t in frames {
        let v =
            materialize_perturbed(&lifted, &truth.attrs.perturbations, t).map_err(|e| fail(&e))?;
        t_all.push(v.mapv(|x| x * kappa));
        p_all.push(predicted.materialize(t).mapv(|x| x * kappa));
    }
    let peak = t_all
        .iter()
        .flat_map(|v| v.iter().copied())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    let peak = f64::from(peak.1 - peak.0);
    let mut sum = 0.0;
    for (tv, pv) in t_all.iter().zip(&p_all) {
        sum += sdt_infer::support_psnr(tv.view(), pv.view(), mask.view(), peak)
            .map_err(|e| fail(&e))?;
    }
    Ok(Some(sum / frames.len() as f64))
}

/// What one held-out sequence gave.
struct Fitted {
    source: SourceRecord,
    inference: sdt_infer::Inference,
    truth: Option<PhysParams>,
    observed: Vec<usize>,
    density: Array3<f32>,
    profile: Array3<f32>,
    projections: Array3<f32>,
    scores: (Option<f64>, Option<f64>),
    baselines: Json,
}

impl Stage for Infer {
    type Config = InferStageConfig;
    const KIND: &'static str = "infer";
    const OUTPUTS: &'static [ArtifactType] = &[schema::inference::TYPE];
    const VERSION: u32 = 2;
    const METRICS: bool = true;
    const SUMMARY: &'static str = "fits (A, g, k·a0) of held-out sequences to their radiographs by simulation, and forecasts every frame";

    fn inputs(&self) -> &'static [InputSlot] {
        &[
            InputSlot {
                name: "projections",
                arity: Arity::Many,
                required: true,
                accepts: &[schema::projections::TYPE],
                doc: "every sequence's projections (`project[*]`), matched to the split by sequence id",
            },
            InputSlot {
                name: "split",
                arity: Arity::One,
                required: true,
                accepts: &[schema::split::TYPE],
                doc: "the split: held-out sequences and the views they may fit (role 4)",
            },
            InputSlot {
                name: "frames",
                arity: Arity::Many,
                required: false,
                accepts: &[schema::frames::TYPE],
                doc: "the simulations behind the data (`simulate[*]`): the known setup, A, g and a0 removed",
            },
            InputSlot {
                name: "volumes",
                arity: Arity::Many,
                required: false,
                accepts: &[schema::volume::TYPE],
                doc: "ground-truth volumes (`perturb[*]`), to score the forecast's volumes",
            },
        ]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &[
            "forecast_density",
            "forecast_profile",
            "forecast_projections",
            "time",
        ]
    }

    fn validate(&self, c: &InferStageConfig) -> Result<(), ParamError> {
        c.fit.validate().map_err(|e| match &e {
            sdt_infer::InferError::Param { parameter, .. } => {
                ParamError::new(format!("fit.{parameter}"), e.to_string())
            }
            other => ParamError::new("fit", other.to_string()),
        })?;
        if let Some(f) = &c.flow {
            f.validate()
                .map_err(|e| ParamError::new("flow", e.to_string()))?;
        }
        Ok(())
    }

    fn run(&self, c: &InferStageConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let split = Split::read(ctx.input("split")?)?;
        let projections = by_id(ctx.inputs("projections"))?;
        let frames_by_node: BTreeMap<String, &BoundInput> = ctx
            .inputs("frames")
            .iter()
            .map(|b| (b.node.clone(), b))
            .collect();
        let volumes = by_id(ctx.inputs("volumes"))?;
        let held = split.indices(Group::HeldOut);
        if held.is_empty() {
            return Err(StageError::failed(format!(
                "input `split` ({}) holds out no sequence: nothing to infer (set the split's `hold_out` or `hold_out_sequences`)",
                split.node
            )));
        }
        let lookup = |id: &str| {
            projections.get(id).copied().ok_or_else(|| {
                StageError::failed(format!(
                    "split {} lists sequence `{id}`, but no `projections` input is that sequence",
                    split.node
                ))
            })
        };

        // The training sequences' parameters: a library for the start and the nearest baseline.
        let mut library = Vec::new();
        if c.library {
            for s in split.indices(Group::Training) {
                let e = &split.sequences()[s];
                let b = lookup(&e.id)?;
                let p = Projections::open(&b.artifact)?;
                let flow = flow_setup(
                    c,
                    &p,
                    frames_by_node.get(&p.attrs.sequence.frames_node).copied(),
                )?;
                if let Some(t) = truth_of(&p, &flow)
                    && !library.iter().any(|l: &LibraryEntry| l.params == t)
                {
                    library.push(LibraryEntry {
                        label: e.id.clone(),
                        params: t,
                    });
                }
            }
        }

        let n = held.len();
        let mut fitted: Vec<Fitted> = Vec::with_capacity(n);
        for (k, &s) in held.iter().enumerate() {
            if ctx.is_cancelled() {
                return Err(StageError::Cancelled);
            }
            let e = &split.sequences()[s];
            ctx.progress(
                k as f64 / n as f64,
                &format!("inferring {} ({}/{n})", e.id, k + 1),
            );
            let b = lookup(&e.id)?;
            let p = Projections::open(&b.artifact)?;
            let flow = flow_setup(
                c,
                &p,
                frames_by_node.get(&p.attrs.sequence.frames_node).copied(),
            )?;
            let setup = KnownSetup {
                flow,
                acquisition: Acquisition {
                    lift: lift_params(c, &p),
                    project: p.attrs.project_params.clone(),
                },
            };
            let recorded = p.projections()?;
            let observed = split.mask(s, &[role::FINETUNE]);
            let obs = Observation {
                times: p.time()?,
                projections: recorded.clone(),
                observed,
            };
            let observed_frames = obs.observed_frames();
            let later = obs.unobserved_frames();
            let inference = sdt_infer::infer(&setup, &obs, &c.fit, &library)
                .map_err(|err| infer_error(&format!("inferring `{}`", e.id), err))?;

            // Scores, after the fit: the later frames, every view, and the ground truth.
            let lines = inference
                .forecast
                .line_integrals(&setup)
                .map_err(|err| infer_error("forecast projections", err))?;
            let line_integrals = p.line_integrals()?;
            let (lo, hi) = line_integrals
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
                    (a.min(x), b.max(x))
                });
            let peak = f64::from(hi - lo);
            let lifted = inference
                .forecast
                .lifted(&setup)
                .map_err(|err| infer_error("forecast volumes", err))?;
            let kappa = p.attrs.attenuation as f32;
            let truth_volume = volumes
                .get(&e.id)
                .map(|vb| Volume::open(&vb.artifact))
                .transpose()?;
            let volume_score = |l: &sdt_volume::LiftedSequence| -> Result<Option<f64>, StageError> {
                match &truth_volume {
                    Some(v) => forecast_volume_psnr(v, l, &later, kappa),
                    None => Ok(None),
                }
            };
            let scores = (
                forecast_psnr(&line_integrals, &lines, &later, peak),
                volume_score(&lifted)?,
            );

            // Baselines on the same case: their parameters simulated forward the same way.
            let nr = inference.forecast.fidelity.nr;
            let mut baselines = serde_json::Map::new();
            let candidates = [
                ("nearest", inference.nearest.as_ref().map(|m| m.params)),
                ("linear", inference.linear.as_ref().map(|l| l.params)),
            ];
            for (name, params) in candidates {
                let Some(params) = params else { continue };
                let (psnr, vpsnr) = match sdt_infer::forecast(&setup, &params, nr, &obs.times) {
                    Ok(f) => {
                        let l = f
                            .line_integrals(&setup)
                            .map_err(|err| infer_error(name, err))?;
                        let v = f.lifted(&setup).map_err(|err| infer_error(name, err))?;
                        (
                            forecast_psnr(&line_integrals, &l, &later, peak),
                            volume_score(&v)?,
                        )
                    }
                    Err(_) => (None, None),
                };
                baselines.insert(
                    name.into(),
                    json!({ "params": params, "forecast_psnr": psnr, "forecast_volume_psnr": vpsnr }),
                );
            }
            if let Some(m) = &inference.nearest {
                baselines["nearest"]["label"] = json!(m.label);
            }
            let frames = &inference.forecast.frames;
            fitted.push(Fitted {
                source: SourceRecord::of(&e.id, &b.node, &b.artifact),
                truth: truth_of(&p, &setup.flow),
                observed: observed_frames,
                density: frames.density.clone(),
                profile: lifted.profiles.clone(),
                projections: lines,
                scores,
                baselines: Json::Object(baselines),
                inference,
            });
        }
        write_inference(ctx, c, &fitted)
    }
}

/// The estimates of one sequence with their errors against the truth (for `metrics`).
fn recovery(f: &Fitted) -> Json {
    let i = &f.inference;
    let mut m = json!({
        "forecast_psnr": f.scores.0,
        "forecast_volume_psnr": f.scores.1,
        "simulations": i.simulations,
    });
    if let Some(t) = &f.truth {
        m["abs_error_atwood"] = json!((i.atwood.value - t.atwood).abs());
        m["rel_error_g"] = json!((i.g.value / t.g - 1.0).abs());
        m["rel_error_ka0"] = json!((i.ka0.value / t.ka0 - 1.0).abs());
        let covered = [
            i.atwood.contains(t.atwood),
            i.g.contains(t.g),
            i.ka0.contains(t.ka0),
        ];
        m["covered"] = json!(covered.iter().filter(|&&c| c).count());
    }
    m
}

fn write_inference(
    ctx: &mut StageContext<'_>,
    c: &InferStageConfig,
    fitted: &[Fitted],
) -> Result<(), StageError> {
    let first = &fitted[0];
    let same = |a: &[usize], b: &[usize]| a == b;
    for f in fitted {
        if !same(f.density.shape(), first.density.shape())
            || !same(f.profile.shape(), first.profile.shape())
            || !same(f.projections.shape(), first.projections.shape())
        {
            return Err(StageError::failed(format!(
                "sequences `{}` and `{}` have forecasts of different shapes: one `infer` node needs one grid, detector and frame count",
                first.source.id, f.source.id
            )));
        }
    }
    let stack = |get: &dyn Fn(&Fitted) -> &Array3<f32>| -> Array4<f32> {
        let (a, b, c) = get(first).dim();
        let mut out = Array4::<f32>::zeros((fitted.len(), a, b, c));
        for (k, f) in fitted.iter().enumerate() {
            out.slice_mut(s![k, .., .., ..]).assign(get(f));
        }
        out
    };
    let forecasts = Forecasts {
        density: stack(&|f| &f.density),
        profile: stack(&|f| &f.profile),
        projections: stack(&|f| &f.projections),
        time: first.inference.forecast.times.clone(),
    };
    let mut attrs = InferenceAttrs {
        sequences: fitted.iter().map(|f| f.source.clone()).collect(),
        estimates: BTreeMap::new(),
        correlation: BTreeMap::new(),
        truth: BTreeMap::new(),
        baselines: BTreeMap::new(),
        history: BTreeMap::new(),
        observed_frames: BTreeMap::new(),
        forecast_nr: first.inference.forecast.fidelity.nr,
        infer_config: serde_json::to_value(c)
            .map_err(|e| StageError::failed(format!("infer_config: {e}")))?,
        metrics: Json::Null,
    };
    let mut per_sequence = serde_json::Map::new();
    for f in fitted {
        let id = f.source.id.clone();
        let i = &f.inference;
        attrs.estimates.insert(
            id.clone(),
            SequenceEstimate {
                atwood: estimate(&i.atwood),
                g: estimate(&i.g),
                ka0: estimate(&i.ka0),
                misfit: i.misfit,
                simulations: i.simulations,
                forecast_psnr: f.scores.0,
                forecast_volume_psnr: f.scores.1,
            },
        );
        attrs.correlation.insert(id.clone(), i.correlation);
        attrs.truth.insert(id.clone(), json!(f.truth));
        attrs.baselines.insert(id.clone(), f.baselines.clone());
        attrs.history.insert(
            id.clone(),
            serde_json::to_value(&i.history)
                .map_err(|e| StageError::failed(format!("history: {e}")))?,
        );
        attrs.observed_frames.insert(id.clone(), f.observed.clone());
        per_sequence.insert(id, recovery(f));
    }
    let mean = |key: &str| -> Json {
        let v: Vec<f64> = per_sequence
            .values()
            .filter_map(|m| m.get(key).and_then(Json::as_f64))
            .collect();
        if v.is_empty() {
            Json::Null
        } else {
            json!(v.iter().sum::<f64>() / v.len() as f64)
        }
    };
    let keys = [
        "abs_error_atwood",
        "rel_error_g",
        "rel_error_ka0",
        "forecast_psnr",
        "forecast_volume_psnr",
    ];
    let mut m = serde_json::Map::new();
    for k in keys {
        m.insert(k.into(), mean(k));
    }
    let covered: f64 = per_sequence
        .values()
        .filter_map(|m| m.get("covered").and_then(Json::as_f64))
        .sum();
    let with_truth = per_sequence
        .values()
        .filter(|m| m.get("covered").is_some())
        .count();
    if with_truth > 0 {
        m.insert("coverage".into(), json!(covered / (3 * with_truth) as f64));
    }
    attrs.metrics = json!({ "mean": m, "sequences": per_sequence });
    schema::inference::write(ctx.output, &forecasts, &attrs)
}
