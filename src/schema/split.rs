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
    /// Names by code.
    pub const NAMES: [&str; 6] = [
        "unused",
        "train",
        "test_view",
        "test_time",
        "finetune",
        "test_sequence",
    ];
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
    /// Held out of training.
    pub held_out: bool,
    /// (g, A, a0), if its projections say.
    pub physical: Option<PhysicalParams>,
    /// Perturbation family, if its projections say.
    pub variant: Option<String>,
}

/// The content attributes of a split artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitAttrs {
    /// Role names by code ([`role::NAMES`]).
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

    /// The indices of the held-out (`true`) or training (`false`) sequences.
    pub fn indices(&self, held_out: bool) -> Vec<usize> {
        (0..self.attrs.sequences.len())
            .filter(|&s| self.attrs.sequences[s].held_out == held_out)
            .collect()
    }
}
