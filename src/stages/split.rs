//! `split`: deterministic, seeded evaluation splits over every sequence of a `project` stage.
//!
//! ```toml
//! [stages.split]
//! kind = "split"
//! inputs = { projections = "project[*]" }
//! params = { hold_out_sequences = 1, hold_out_time_fraction = 0.25, train_views = 3 }
//! ```
//! It combines three hold-outs:
//! - **sequences**: whole (g, A, a0) points are held out (with every variant of them), drawn with
//!   the node seed (`hold_out_sequences = N`), or listed by sequence id (`hold_out = ["params=3"]`,
//!   matching a sequence id or its `params=…` prefix). `validation_sequences = M` (or
//!   `validation = [...]`) holds out M more points, disjoint from those, as *validation*
//!   sequences: they get roles of their own (6 `validation_finetune`, 7 `validation_test`), so
//!   that constants can be chosen on them (`finetune` with `sequences = "validation"`) and the
//!   test sequences scored once;
//! - **times**: the last `ceil(fraction · frames)` frames of training sequences are test frames;
//! - **views**: `train_views` views per frame for training (evenly spread over the distinct
//!   directions — over 180° in parallel beam, where θ and θ + 180° are mirror images — or listed
//!   in `train_view_indices`), evaluation on `test_views` other views (default: all others), and
//!   `finetune_views` views (the first training views) for fitting a held-out sequence.
//!
//! The artifact is `roles` `u8 [sequence, t, view]` with the attributes described in
//! `docs/artifacts.md`, "split".

use std::collections::BTreeSet;

use ndarray::Array3;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::schema;
use crate::schema::projections::Projections;
use crate::schema::split::{SplitAttrs, SplitSequence, role};
use crate::stage::{Arity, ArtifactType, InputSlot, ParamError, Stage, StageContext, StageError};

/// The `split` kind.
pub struct Split;

/// How training views are chosen.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ViewSelection {
    /// Evenly spread over the distinct directions, the same in every frame (default).
    #[default]
    Even,
    /// Drawn at random per (sequence, frame) with the node seed.
    Random,
}

/// Parameters of `split`.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SplitConfig {
    /// How many (g, A, a0) points to hold out at random (default 0).
    #[serde(default)]
    pub hold_out_sequences: usize,
    /// Sequence ids (or `params=…` prefixes) to hold out, in addition.
    #[serde(default)]
    pub hold_out: Vec<String>,
    /// How many more (g, A, a0) points to hold out at random as validation sequences, disjoint
    /// from the held-out ones (default 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub validation_sequences: usize,
    /// Sequence ids (or `params=…` prefixes) to hold out as validation sequences, in addition.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub validation: Vec<String>,
    /// Fraction of the last frames held out of training (default 0, allowed [0, 1)).
    #[serde(default)]
    #[schemars(extend("minimum" = 0.0, "exclusiveMaximum" = 1.0))]
    pub hold_out_time_fraction: f64,
    /// Training views per frame (default 3, allowed ≥ 1).
    #[serde(default = "three")]
    #[schemars(range(min = 1))]
    pub train_views: usize,
    /// Explicit training view indices (override `train_views` and `view_selection`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_view_indices: Option<Vec<usize>>,
    /// `"even"` (default) or `"random"`.
    #[serde(default)]
    pub view_selection: ViewSelection,
    /// Evaluation views per training frame among the others (default: all of them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_views: Option<usize>,
    /// Views a fine-tuning of a held-out sequence may see per frame (default 1).
    #[serde(default = "one")]
    #[schemars(range(min = 1))]
    pub finetune_views: usize,
    /// Extra seed mixed into the node seed (default 0).
    #[serde(default)]
    pub seed: u64,
}

// Unset validation parameters are left out of the canonical parameters, so that the key (and the
// artifact) of a split without validation sequences is what it was before they existed.
fn is_zero(n: &usize) -> bool {
    *n == 0
}
fn three() -> usize {
    3
}
fn one() -> usize {
    1
}

/// Evenly spread `k` of the views at `angles` over the distinct directions.
fn even_views(angles: &[f64], k: usize, parallel: bool) -> Vec<usize> {
    let period = if parallel {
        std::f64::consts::PI
    } else {
        2.0 * std::f64::consts::PI
    };
    // Distinct directions: the first view of each direction modulo the period.
    let mut distinct: Vec<(f64, usize)> = Vec::new();
    for (i, a) in angles.iter().enumerate() {
        let d = a.rem_euclid(period);
        if !distinct
            .iter()
            .any(|(e, _)| (e - d).abs() < 1e-9 || (period - (e - d).abs()) < 1e-9)
        {
            distinct.push((d, i));
        }
    }
    distinct.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = distinct.len();
    let k = k.min(n);
    let mut out: Vec<usize> = (0..k).map(|j| distinct[j * n / k].1).collect();
    out.sort_unstable();
    out.dedup();
    out
}

impl Stage for Split {
    type Config = SplitConfig;
    const KIND: &'static str = "split";
    const OUTPUTS: &'static [ArtifactType] = &[schema::split::TYPE];
    const VERSION: u32 = 1;
    const SEEDED: bool = true;
    const SUMMARY: &'static str = "evaluation splits: held-out sequences, later times and views, as roles [sequence, t, view]";

    fn inputs(&self) -> &'static [InputSlot] {
        &[InputSlot {
            name: "projections",
            arity: Arity::Many,
            required: true,
            accepts: &[schema::projections::TYPE],
            doc: "every sequence's projections (`project[*]`)",
        }]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &["roles"]
    }

    fn validate(&self, c: &SplitConfig) -> Result<(), ParamError> {
        if !(c.hold_out_time_fraction.is_finite() && (0.0..1.0).contains(&c.hold_out_time_fraction))
        {
            return Err(ParamError::new(
                "hold_out_time_fraction",
                format!(
                    "hold_out_time_fraction = {} is out of range: allowed 0 <= fraction < 1",
                    c.hold_out_time_fraction
                ),
            ));
        }
        if c.train_views == 0 {
            return Err(ParamError::new(
                "train_views",
                "train_views = 0 is out of range: allowed >= 1",
            ));
        }
        if c.finetune_views == 0 {
            return Err(ParamError::new(
                "finetune_views",
                "finetune_views = 0 is out of range: allowed >= 1",
            ));
        }
        if let Some(v) = &c.train_view_indices
            && v.is_empty()
        {
            return Err(ParamError::new(
                "train_view_indices",
                "train_view_indices is empty: list at least one view index",
            ));
        }
        Ok(())
    }

    fn run(&self, c: &SplitConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let inputs = ctx.inputs("projections");
        if inputs.is_empty() {
            return Err(StageError::failed("`split` needs at least one sequence"));
        }
        // Shapes and metadata of every sequence.
        let mut seqs = Vec::with_capacity(inputs.len());
        let mut shape: Option<(usize, usize)> = None;
        let mut angles: Vec<f64> = Vec::new();
        let mut parallel = true;
        for b in inputs {
            let p = Projections::open(&b.artifact)?;
            let [nt, nviews, _, _] = p.shape()?;
            match shape {
                None => {
                    shape = Some((nt, nviews));
                    angles = p.angles()?;
                    parallel = matches!(p.attrs.geometry, sdt_xray::Geometry::Parallel(_));
                }
                Some(s) if s != (nt, nviews) => {
                    return Err(StageError::failed(format!(
                        "input `projections`: node `{}` has {nt} frames × {nviews} views, but `{}` has {} × {}: \
                         a split needs one shape (bind projections made with one `num_views` or \
                         `angles_deg` from sequences of one frame count)",
                        b.node, inputs[0].node, s.0, s.1
                    )));
                }
                Some(_) => {}
            }
            seqs.push((b, p.attrs));
        }
        let (nt, nviews) = shape.expect("at least one input");

        // Hold out whole (g, A, a0) points: group sequences by their frames node.
        let points: BTreeSet<String> = seqs
            .iter()
            .map(|(_, s)| s.sequence.frames_node.clone())
            .collect();
        let points: Vec<String> = points.into_iter().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed ^ c.seed);
        let mut order = points.clone();
        order.shuffle(&mut rng);
        let mut held: BTreeSet<String> = order.iter().take(c.hold_out_sequences).cloned().collect();
        held.extend(points_named("hold_out", &c.hold_out, &seqs)?);
        let mut validation: BTreeSet<String> = points_named("validation", &c.validation, &seqs)?;
        if let Some(both) = validation.intersection(&held).next() {
            return Err(StageError::bad_parameter(
                "validation",
                format!(
                    "`validation` names a sequence of point {both}, which is also held out for the test: validation and test sequences must be disjoint"
                ),
            ));
        }
        let more: Vec<String> = order
            .iter()
            .filter(|p| !held.contains(*p) && !validation.contains(*p))
            .take(c.validation_sequences)
            .cloned()
            .collect();
        let more_len = more.len();
        validation.extend(more);
        let (n_held, n_validation) = (
            held.len().max(c.hold_out_sequences),
            validation.len() + c.validation_sequences.saturating_sub(more_len),
        );
        if n_held + n_validation >= points.len() && n_held + n_validation > 0 {
            let parameter = if c.validation_sequences > 0 {
                "validation_sequences"
            } else {
                "hold_out_sequences"
            };
            return Err(StageError::bad_parameter(
                parameter,
                format!(
                    "{n_held} held-out and {n_validation} validation (g, A, a0) points leave nothing to train on: there are {} points",
                    points.len()
                ),
            ));
        }

        // Views.
        let train_views: Vec<usize> = match &c.train_view_indices {
            Some(v) => {
                if let Some(bad) = v.iter().find(|&&i| i >= nviews) {
                    return Err(StageError::bad_parameter(
                        "train_view_indices",
                        format!(
                            "train_view_indices has view {bad}, but the projections have {nviews} \
                             views: allowed indices 0..={}",
                            nviews.saturating_sub(1)
                        ),
                    ));
                }
                let mut v = v.clone();
                v.sort_unstable();
                v.dedup();
                v
            }
            None => even_views(&angles, c.train_views, parallel),
        };
        let n_train_frames =
            nt - ((c.hold_out_time_fraction * nt as f64).ceil() as usize).min(nt - 1);
        let mut roles = Array3::<u8>::zeros((seqs.len(), nt, nviews));
        let mut entries = Vec::with_capacity(seqs.len());
        for (s, (b, seq)) in seqs.iter().enumerate() {
            let held_out = held.contains(&seq.sequence.frames_node);
            let is_validation = validation.contains(&seq.sequence.frames_node);
            let (fit_role, test_role) = if is_validation {
                (role::VALIDATION_FINETUNE, role::VALIDATION_TEST)
            } else {
                (role::FINETUNE, role::TEST_SEQUENCE)
            };
            for t in 0..nt {
                let train_here: Vec<usize> = match (c.view_selection, &c.train_view_indices) {
                    (ViewSelection::Random, None) => {
                        let mut v: Vec<usize> = (0..nviews).collect();
                        v.shuffle(&mut rng);
                        v.truncate(c.train_views.min(nviews));
                        v.sort_unstable();
                        v
                    }
                    _ => train_views.clone(),
                };
                let fit: Vec<usize> = train_here.iter().copied().take(c.finetune_views).collect();
                let others: Vec<usize> = (0..nviews).filter(|v| !train_here.contains(v)).collect();
                let tests: Vec<usize> = match c.test_views {
                    Some(k) if k < others.len() => {
                        (0..k).map(|j| others[j * others.len() / k]).collect()
                    }
                    _ => others.clone(),
                };
                for v in 0..nviews {
                    roles[[s, t, v]] = if held_out || is_validation {
                        if t < n_train_frames && fit.contains(&v) {
                            fit_role
                        } else {
                            test_role
                        }
                    } else if t >= n_train_frames {
                        role::TEST_TIME
                    } else if train_here.contains(&v) {
                        role::TRAIN
                    } else if tests.contains(&v) {
                        role::TEST_VIEW
                    } else {
                        role::UNUSED
                    };
                }
            }
            entries.push(SplitSequence {
                id: seq.sequence.id.clone(),
                node: b.node.clone(),
                digest: b.artifact.digest(),
                held_out,
                validation: is_validation,
                physical: seq.physical,
                variant: seq.variant.clone(),
            });
        }
        let mut ids: Vec<&str> = entries.iter().map(|e| e.id.as_str()).collect();
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(StageError::failed(format!(
                "input `projections`: two inputs have the sequence id `{}`; give each project node \
                 its own coordinates",
                w[0]
            )));
        }
        let attrs = SplitAttrs {
            role_names: role::NAMES[..if validation.is_empty() {
                role::WITHOUT_VALIDATION
            } else {
                role::NAMES.len()
            }]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            sequences: entries,
            train_frames: n_train_frames,
            finetune_views: train_views.iter().copied().take(c.finetune_views).collect(),
            train_views,
            split_params: serde_json::to_value(c)
                .map_err(|e| StageError::failed(format!("split_params: {e}")))?,
        };
        schema::split::write(ctx.output, &roles, &attrs)?;
        Ok(())
    }
}

/// The (g, A, a0) points (frames nodes) of the sequences that `names` lists by id or `params=…`
/// prefix; a name that matches no sequence is an error at parameter `parameter`.
fn points_named(
    parameter: &str,
    names: &[String],
    seqs: &[(
        &crate::stage::BoundInput,
        schema::projections::ProjectionsAttrs,
    )],
) -> Result<BTreeSet<String>, StageError> {
    let mut out = BTreeSet::new();
    for want in names {
        let hits: Vec<&String> = seqs
            .iter()
            .filter(|(_, s)| {
                s.sequence.id == *want || s.sequence.id.split(',').next() == Some(want.as_str())
            })
            .map(|(_, s)| &s.sequence.frames_node)
            .collect();
        if hits.is_empty() {
            let ids: Vec<&str> = seqs.iter().map(|(_, s)| s.sequence.id.as_str()).collect();
            return Err(StageError::bad_parameter(
                parameter,
                format!(
                    "{parameter} names `{want}`, which is no sequence of the inputs; allowed: \
                     their sequence ids or `params=…` prefixes, {ids:?}"
                ),
            ));
        }
        out.extend(hits.into_iter().cloned());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::even_views;

    #[test]
    fn even_views_spread_over_distinct_parallel_directions() {
        let angles = sdt_xray::even_angles(72);
        // Parallel beam: 36 distinct directions; 4 views 45° apart, all in [0°, 180°).
        assert_eq!(even_views(&angles, 4, true), vec![0, 9, 18, 27]);
        // Cone beam: 72 distinct directions; 4 views 90° apart.
        assert_eq!(even_views(&angles, 4, false), vec![0, 18, 36, 54]);
        // Asking for more than there are gives every distinct direction once.
        assert_eq!(even_views(&angles, 100, true).len(), 36);
    }
}
