//! `baseline`: the classical reconstructions (FBP/FDK, SIRT, CGLS, Abel; plain and constrained
//! to the support) of one sequence from exactly the views the split lets a fit of it see, made
//! once per sequence and read by every `evaluate` (a change of the model never recomputes them).
//!
//! ```toml
//! [stages.baseline]
//! kind = "baseline"
//! inputs = { projections = "project", split = "split" }
//! params = { methods = ["fbp_support", "sirt_support", "abel"], iterations = 30, num_views = 1 }
//! ```
//! It fans out with `projections` (one node per sequence). The views, per frame, are those of
//! the sequence's group's fit role in the split: for a held-out or validation sequence its
//! fine-tuning views (roles 4 or 6), `num_views` of them spread evenly as `finetune` picks them
//! (default: all of them, the split's `finetune_views`); for a training sequence its training
//! views (role 1), as `train` saw them. `evaluate` checks that they are the views its fit saw.
//! A sequence whose group is not in `groups` gets an artifact with no method (cheap), so that a
//! large pipeline can leave the training sequences out. Parameters:
//! ```
//! let t: toml::Table = toml::from_str(r#"
//! [stages.baseline]
//! kind = "baseline"
//! params = { methods = ["fbp", "abel"], num_views = 4, groups = ["held_out", "validation"] }
//! "#).unwrap();
//! let c: sdt::stages::baseline::BaselineParams =
//!     t["stages"]["baseline"]["params"].clone().try_into().unwrap();
//! assert_eq!((c.iterations, c.num_views), (30, Some(4)));
//! ```
//! The artifact (`docs/artifacts.md`, "baseline") is `reconstruction` `float32 [method, t, z,
//! y, x]` (NaN in frames without views), with the methods and the views of each frame.
//!
//! With the sequence's `truth` bound (`inputs = { …, truth = "truth" }`), the node also scores
//! its reconstructions as `evaluate` would (`sdt_field::score_baselines`, with `scoring`'s
//! `angles_deg`, `max_views` and `region_scale`), and an `evaluate` that scores the same way
//! reads those numbers instead of the volumes. `volumes = false` then keeps the scores only:
//! at 128³ the volumes are about 1.2 GB a sequence, the scores a few kilobytes.

use ndarray::{Array2, Array5, s};
use sdt_field::{Baseline, BaselineConfig, EvaluateConfig};
use serde::{Deserialize, Serialize};

use super::field::{by_sequence_id, field_error, param_error, read_sequence, read_truth, to_json};
use crate::schema;
use crate::schema::ArtifactRef;
use crate::schema::baseline::{BaselineAttrs, ScoringRecord};
use crate::schema::projections::Projections;
use crate::schema::split::{Group, Split};
use crate::stage::{Arity, ArtifactType, InputSlot, ParamError, Stage, StageContext, StageError};

/// The `baseline` kind.
pub struct Baselines;

/// Parameters of `baseline`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineParams {
    /// The methods (default every one: `fbp`, `fbp_support`, `sirt`, `sirt_support`, `cgls`,
    /// `cgls_support`, `abel`).
    pub methods: Vec<Baseline>,
    /// Iterations of SIRT and CGLS (default 30, allowed 1..=10000).
    #[schemars(range(min = 1, max = 10_000))]
    pub iterations: usize,
    /// Regularisation λ of the Abel inversion (default 1e-3, allowed [0, 1e6]).
    #[schemars(range(min = 0.0, max = 1e6))]
    pub abel_lambda: f64,
    /// Views per frame of a held-out or validation sequence, the first of its fine-tuning
    /// views (default: all of them); match `finetune`'s `num_views`.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 1))]
    pub num_views: Option<usize>,
    /// The groups whose sequences are reconstructed (default all: `held_out`, `validation`,
    /// `training`).
    pub groups: Vec<Group>,
    /// How the reconstructions are scored when `truth` is bound: `evaluate`'s `angles_deg`,
    /// `max_views` and `region_scale` (defaults: `evaluate`'s). An `evaluate` with the same
    /// three and the same truth reads these scores instead of scoring the volumes again.
    #[serde(skip_serializing_if = "is_default")]
    pub scoring: BaselineScoring,
    /// Keep the reconstructions (default true). `false` keeps the scores only (`truth` must be
    /// bound): a 128³ sequence's seven methods over 20 frames are about 1.2 GB of float32.
    #[serde(skip_serializing_if = "is_true")]
    #[schemars(default = "yes")]
    pub volumes: bool,
}

/// `baseline`'s `scoring`: the `evaluate` parameters its scores depend on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineScoring {
    /// Angles (degrees) of the angular table, whose views are always reprojected (default
    /// `[0, 90, 180, 270, 360]`).
    pub angles_deg: Vec<f64>,
    /// Most held-out views reprojected per frame (default 72, allowed 1..=100000).
    #[schemars(range(min = 1, max = 100_000))]
    pub max_views: usize,
    /// Region radius as a multiple of each perturbation's radius (default 1.5, allowed (0, 100]).
    pub region_scale: f64,
}

impl Default for BaselineScoring {
    fn default() -> Self {
        let e = EvaluateConfig::default();
        Self {
            angles_deg: e.angles_deg,
            max_views: e.max_views,
            region_scale: e.region_scale,
        }
    }
}

impl BaselineScoring {
    /// The scoring of an `evaluate` configuration.
    pub fn of(c: &EvaluateConfig) -> Self {
        Self {
            angles_deg: c.angles_deg.clone(),
            max_views: c.max_views,
            region_scale: c.region_scale,
        }
    }

    /// The `evaluate` configuration that scores this way.
    fn evaluate_config(&self) -> EvaluateConfig {
        EvaluateConfig {
            angles_deg: self.angles_deg.clone(),
            max_views: self.max_views,
            region_scale: self.region_scale,
            ..EvaluateConfig::default()
        }
    }
}

fn is_default<T: Default + PartialEq>(t: &T) -> bool {
    *t == T::default()
}

#[allow(clippy::trivially_copy_pass_by_ref)]
fn is_true(b: &bool) -> bool {
    *b
}

fn yes() -> bool {
    true
}

impl Default for BaselineParams {
    fn default() -> Self {
        let d = BaselineConfig::default();
        Self {
            methods: d.methods,
            iterations: d.iterations,
            abel_lambda: d.abel_lambda,
            num_views: None,
            groups: Group::ALL.to_vec(),
            scoring: BaselineScoring::default(),
            volumes: true,
        }
    }
}

impl BaselineParams {
    /// The domain crate's configuration.
    fn domain(&self) -> BaselineConfig {
        BaselineConfig {
            methods: self.methods.clone(),
            iterations: self.iterations,
            abel_lambda: self.abel_lambda,
        }
    }
}

impl Stage for Baselines {
    type Config = BaselineParams;
    const KIND: &'static str = "baseline";
    const OUTPUTS: &'static [ArtifactType] = &[schema::baseline::TYPE];
    /// 2: `num_views` of the split's views spread through them, as `finetune` (version 2)
    /// picks them, instead of the first.
    /// 3: CGLS sums its inner products in an order fixed by the data, so that its
    /// reconstructions are the same bits whatever the thread count (they were not).
    const VERSION: u32 = 3;
    const SUMMARY: &'static str = "classical reconstructions (FBP, SIRT, CGLS, Abel) of one sequence from the views its fit sees";

    fn inputs(&self) -> &'static [InputSlot] {
        &[
            InputSlot {
                name: "projections",
                arity: Arity::One,
                required: true,
                accepts: &[schema::projections::TYPE],
                doc: "the sequence's projections (`project`)",
            },
            InputSlot {
                name: "split",
                arity: Arity::One,
                required: true,
                accepts: &[schema::split::TYPE],
                doc: "the split: the sequence's group and the views its fit sees",
            },
            InputSlot {
                name: "truth",
                arity: Arity::One,
                required: false,
                accepts: &[schema::truth::TYPE],
                doc: "the sequence's ground truth (`truth`): the reconstructions are scored against it, as `evaluate` would score them (`scores.json`)",
            },
        ]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &["reconstruction"]
    }

    fn validate(&self, c: &BaselineParams) -> Result<(), ParamError> {
        c.domain().validate().map_err(|e| param_error(&e))?;
        c.scoring
            .evaluate_config()
            .validate()
            .map_err(|e| ParamError::new(format!("scoring.{}", e.parameter), e.to_string()))?;
        if c.num_views == Some(0) {
            return Err(ParamError::new(
                "num_views",
                "num_views = 0 is out of range: allowed >= 1",
            ));
        }
        Ok(())
    }

    fn run(&self, c: &BaselineParams, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let split_input = &ctx.inputs("split")[0];
        let split = Split::read(&split_input.artifact)?;
        let by_id = by_sequence_id("projections", ctx.inputs("projections"))?;
        let (id, b) = by_id.into_iter().next().expect("one bound input");
        let s = split.index_of(&id).ok_or_else(|| {
            StageError::failed(format!(
                "projections {} are sequence `{id}`, which split {} does not list",
                b.node, split.node
            ))
        })?;
        let group = split.sequences()[s].group();
        if let Some(n) = c.num_views {
            let allowed = split.attrs.finetune_views.len();
            if group != Group::Training && n > allowed {
                return Err(StageError::bad_parameter(
                    "num_views",
                    format!(
                        "num_views = {n} asks for more views than the split (node `{}`) allows (`finetune_views` = {allowed})",
                        split.node
                    ),
                ));
            }
        }
        let views = if group == Group::Training {
            split.fit_views(s, None)
        } else {
            split.fit_views(s, c.num_views)
        };
        let p = Projections::open(&b.artifact)?;
        let grid = p.attrs.grid;
        let nt = views.len();
        let truth_input = ctx.inputs("truth").first();
        if !c.volumes && truth_input.is_none() {
            return Err(StageError::bad_parameter(
                "volumes",
                "volumes = false keeps nothing without a `truth` to score against: bind `truth` (e.g. `truth = \"truth\"`) or set volumes = true",
            ));
        }
        let (methods, scores) = if c.groups.contains(&group) {
            let usable = Array2::from_shape_fn((nt, p.shape()?[1]), |(t, v)| views[t].contains(&v));
            let mut seq = read_sequence(b, &id, usable)?;
            ctx.progress(0.0, &format!("{} methods", c.methods.len()));
            let methods = sdt_field::reconstruct_baselines(&c.domain(), &seq, &views)
                .map_err(|e| field_error(&format!("baselines of `{id}`"), e))?;
            let scores = match truth_input {
                Some(tb) => {
                    ctx.progress(0.8, "scoring");
                    let (truth, regions) = read_truth(tb, &seq)?;
                    seq.regions = regions;
                    let heldout = split.views(s, group.scored_roles());
                    sdt_field::score_baselines(
                        &c.scoring.evaluate_config(),
                        &seq,
                        truth.view(),
                        Some(&heldout),
                        &methods,
                    )
                    .map_err(|e| field_error(&format!("scoring the baselines of `{id}`"), e))?
                }
                None => Vec::new(),
            };
            (methods, scores)
        } else {
            (Vec::new(), Vec::new())
        };
        let kept = if c.volumes { methods.len() } else { 0 };
        let mut recon = Array5::<f32>::zeros((kept, nt, grid.nz, grid.ny, grid.nx));
        for (k, m) in methods.iter().take(kept).enumerate() {
            recon.slice_mut(s![k, .., .., .., ..]).assign(&m.volumes);
        }
        let attrs = BaselineAttrs {
            methods: methods.iter().map(|m| m.method).collect(),
            group,
            views,
            grid,
            radius: p.attrs.radius,
            projections: ArtifactRef::of(b),
            split: ArtifactRef::of(split_input),
            baseline_config: to_json("baseline_config", c)?,
            sequence: p.attrs.sequence.clone(),
            scoring: truth_input.map(|tb| ScoringRecord {
                angles_deg: c.scoring.angles_deg.clone(),
                max_views: c.scoring.max_views,
                region_scale: c.scoring.region_scale,
                truth: ArtifactRef::of(tb),
            }),
            volumes: c.volumes,
        };
        schema::baseline::write(ctx.output, &recon, &scores, &attrs)?;
        Ok(())
    }
}
