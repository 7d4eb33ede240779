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

use ndarray::{Array2, Array5, s};
use sdt_field::{Baseline, BaselineConfig};
use serde::{Deserialize, Serialize};

use super::field::{by_sequence_id, field_error, param_error, read_sequence, to_json};
use crate::schema;
use crate::schema::ArtifactRef;
use crate::schema::baseline::BaselineAttrs;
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
    const VERSION: u32 = 2;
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
        ]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &["reconstruction"]
    }

    fn validate(&self, c: &BaselineParams) -> Result<(), ParamError> {
        c.domain().validate().map_err(|e| param_error(&e))?;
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
        let methods = if c.groups.contains(&group) {
            let usable = Array2::from_shape_fn((nt, p.shape()?[1]), |(t, v)| views[t].contains(&v));
            let seq = read_sequence(b, &id, usable)?;
            ctx.progress(0.0, &format!("{} methods", c.methods.len()));
            sdt_field::reconstruct_baselines(&c.domain(), &seq, &views)
                .map_err(|e| field_error(&format!("baselines of `{id}`"), e))?
        } else {
            Vec::new()
        };
        let mut recon = Array5::<f32>::zeros((methods.len(), nt, grid.nz, grid.ny, grid.nx));
        for (k, m) in methods.iter().enumerate() {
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
        };
        schema::baseline::write(ctx.output, &recon, &attrs)?;
        Ok(())
    }
}
