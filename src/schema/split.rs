//! `split`: the role of every (sequence, frame, view) sample, `[sequence, t, view]` (`split`).

use ndarray::{Array2, Array3, Ix3};
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use super::common::{PhysicalParams, read_array, read_attrs, write_attrs};
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArtifactReader, ArtifactWriter};
use sdt_engine::key::Digest;
use sdt_engine::stage::StageError;

/// The artifact type.
pub const TYPE: ArtifactType = ArtifactType::new("split");

/// Role codes of the `roles` array.
pub mod role {
    /// Not used.
    pub const UNUSED: u8 = 0;
    /// Training sample.
    pub const TRAIN: u8 = 1;
    /// Training sequence and time, held-out angle.
    pub const TEST_VIEW: u8 = 2;
    /// Training sequence, held-out later time.
    pub const TEST_TIME: u8 = 3;
    /// Held-out sequence: a view fine-tuning may use.
    pub const FINETUNE: u8 = 4;
    /// Held-out sequence: every other sample.
    pub const TEST_SEQUENCE: u8 = 5;
    /// Validation sequence: a view fine-tuning may use.
    pub const VALIDATION_FINETUNE: u8 = 6;
    /// Validation sequence: every other sample.
    pub const VALIDATION_TEST: u8 = 7;
    /// Names by code.
    pub const NAMES: [&str; 8] = [
        "unused",
        "train",
        "test_view",
        "test_time",
        "finetune",
        "test_sequence",
        "validation_finetune",
        "validation_test",
    ];
    /// The codes of a split without validation sequences (`0..=5`): such a split lists only
    /// their names, as every split did before validation roles existed, so its artifact is
    /// unchanged.
    pub const WITHOUT_VALIDATION: usize = 6;
}

/// The three groups of sequences of a split: each (g, A, a0) point, with every variant of it,
/// is in exactly one.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// Trained on (roles 1, 2, 3).
    Training,
    /// Held out for the final test (roles 4, 5).
    HeldOut,
    /// Held out for choosing constants (roles 6, 7).
    Validation,
}

impl Group {
    /// Every group, in the order evaluations report them.
    pub const ALL: [Group; 3] = [Group::HeldOut, Group::Validation, Group::Training];

    /// Its name in artifacts and metrics: `"held_out"`, `"validation"`, `"training"`.
    pub fn name(self) -> &'static str {
        match self {
            Group::Training => "training",
            Group::HeldOut => "held_out",
            Group::Validation => "validation",
        }
    }

    /// The role of the samples a fit of a sequence of this group may see: training views
    /// (`train`), or fine-tuning views (`finetune`, `validation_finetune`).
    pub fn fit_role(self) -> u8 {
        match self {
            Group::Training => role::TRAIN,
            Group::HeldOut => role::FINETUNE,
            Group::Validation => role::VALIDATION_FINETUNE,
        }
    }

    /// The roles of the samples its sequences are scored on.
    pub fn scored_roles(self) -> &'static [u8] {
        match self {
            Group::Training => &[role::TEST_VIEW, role::TEST_TIME],
            Group::HeldOut => &[role::TEST_SEQUENCE],
            Group::Validation => &[role::VALIDATION_TEST],
        }
    }
}

/// One entry of the `sequences` attribute: a sequence of the split, in `roles` order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitSequence {
    /// Sequence id.
    pub id: String,
    /// Its `project` node.
    pub node: String,
    /// That artifact's content digest.
    pub digest: Digest,
    /// Held out of training for the test (group `held_out`).
    pub held_out: bool,
    /// Held out of training for validation (group `validation`); absent (false) in splits
    /// without validation sequences.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub validation: bool,
    /// (g, A, a0), if its projections say.
    pub physical: Option<PhysicalParams>,
    /// Perturbation family, if its projections say.
    pub variant: Option<String>,
}

impl SplitSequence {
    /// Its group.
    pub fn group(&self) -> Group {
        if self.held_out {
            Group::HeldOut
        } else if self.validation {
            Group::Validation
        } else {
            Group::Training
        }
    }
}

/// The content attributes of a split artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitAttrs {
    /// Role names by code ([`role::NAMES`]; the first [`role::WITHOUT_VALIDATION`] when the
    /// split has no validation sequence).
    pub role_names: Vec<String>,
    /// The sequences, in `roles` order.
    pub sequences: Vec<SplitSequence>,
    /// How many leading frames are training frames.
    pub train_frames: usize,
    /// The training view indices (the same in every frame unless views are drawn at random).
    pub train_views: Vec<usize>,
    /// The view indices a fine-tuning may use.
    pub finetune_views: Vec<usize>,
    /// The `split` stage's parameters.
    pub split_params: Json,
}

impl Attributes for SplitAttrs {
    const TYPE: ArtifactType = TYPE;
    const ARRAYS: &'static [ArrayDoc] = &[ArrayDoc {
        name: "roles",
        dtype: "uint8",
        dims: &["sequence", "t", "view"],
        always: true,
    }];
}

/// Writes a split artifact.
pub fn write(
    w: &mut ArtifactWriter,
    roles: &Array3<u8>,
    attrs: &SplitAttrs,
) -> Result<(), StageError> {
    w.array("roles", &["sequence", "t", "view"], roles.view().into_dyn())?;
    write_attrs(w, attrs)
}

/// A split read whole: the role of every (sequence, frame, view), sequences in `roles` order.
#[derive(Debug, Clone)]
pub struct Split {
    /// The split's node.
    pub node: String,
    /// Roles `[sequence, t, view]`.
    pub roles: Array3<u8>,
    /// Attributes.
    pub attrs: SplitAttrs,
}

impl Split {
    /// Reads a split artifact.
    pub fn read(a: &ArtifactReader) -> Result<Self, StageError> {
        let roles = read_array::<u8, Ix3>(a, "roles")?;
        let attrs: SplitAttrs = read_attrs(a)?;
        if attrs.sequences.len() != roles.dim().0 {
            return Err(StageError::failed(format!(
                "input {}: `sequences` lists {} sequences but `roles` has {}",
                a.provenance().node,
                attrs.sequences.len(),
                roles.dim().0
            )));
        }
        Ok(Self {
            node: a.provenance().node.clone(),
            roles,
            attrs,
        })
    }

    /// The sequences, in `roles` order.
    pub fn sequences(&self) -> &[SplitSequence] {
        &self.attrs.sequences
    }

    /// `[t, view]`: which samples of sequence `s` have one of `roles`.
    pub fn mask(&self, s: usize, roles: &[u8]) -> Array2<bool> {
        self.roles
            .index_axis(ndarray::Axis(0), s)
            .mapv(|r| roles.contains(&r))
    }

    /// Per frame, the views of sequence `s` with one of `roles`.
    pub fn views(&self, s: usize, roles: &[u8]) -> Vec<Vec<usize>> {
        let m = self.mask(s, roles);
        m.outer_iter()
            .map(|row| (0..row.len()).filter(|&v| row[v]).collect())
            .collect()
    }

    /// The indices of the sequences of `group`, in `roles` order.
    pub fn indices(&self, group: Group) -> Vec<usize> {
        (0..self.attrs.sequences.len())
            .filter(|&s| self.attrs.sequences[s].group() == group)
            .collect()
    }

    /// The index of the sequence `id`.
    pub fn index_of(&self, id: &str) -> Option<usize> {
        self.attrs.sequences.iter().position(|e| e.id == id)
    }

    /// Per frame, the views a fit of sequence `s` sees: those with its group's fit role,
    /// `num_views` of them spread evenly in view order (`sdt_field::spread_views`; all of them
    /// with `None`), as `finetune` and `train` pick them.
    pub fn fit_views(&self, s: usize, num_views: Option<usize>) -> Vec<Vec<usize>> {
        let role = self.attrs.sequences[s].group().fit_role();
        self.views(s, &[role])
            .into_iter()
            .map(|v| sdt_field::spread_views(&v, num_views.unwrap_or(usize::MAX)))
            .collect()
    }
}
