//! `baseline`: classical reconstructions of one sequence, `[method, t, z, y, x]`, from exactly the
//! views of each frame that the split lets a fit of that sequence see (`baseline`).

use ndarray::{Array5, Ix5};
use sdt_field::Baseline;
use sdt_volume::VolumeGrid;
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use super::common::{ArtifactRef, SequenceRecord, read_array, read_attrs, write_attrs};
use super::split::Group;
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArtifactReader, ArtifactWriter};
use sdt_engine::stage::StageError;

/// The artifact type.
pub const TYPE: ArtifactType = ArtifactType::new("baseline");

/// The content attributes of a baseline artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaselineAttrs {
    /// The methods, in `reconstruction` order (empty when the sequence's group was not asked
    /// for; Abel is left out in a cone beam).
    pub methods: Vec<Baseline>,
    /// The sequence's group in the split.
    pub group: Group,
    /// Per frame, the views reconstructed from (a frame without any is NaN in
    /// `reconstruction`).
    pub views: Vec<Vec<usize>>,
    /// The voxel grid.
    pub grid: VolumeGrid,
    /// Radius of the material cylinder (the support of the `*_support` methods).
    pub radius: f64,
    /// The projections reconstructed from.
    pub projections: ArtifactRef,
    /// The split whose roles chose the views.
    pub split: ArtifactRef,
    /// The stage's parameters.
    pub baseline_config: Json,
    /// The sequence.
    pub sequence: SequenceRecord,
}

impl Attributes for BaselineAttrs {
    const TYPE: ArtifactType = TYPE;
    const ARRAYS: &'static [ArrayDoc] = &[ArrayDoc {
        name: "reconstruction",
        dtype: "float32",
        dims: &["method", "t", "z", "y", "x"],
        always: true,
    }];
}

const DIMS: [&str; 5] = ["method", "t", "z", "y", "x"];

/// Writes a baseline artifact.
pub fn write(
    w: &mut ArtifactWriter,
    reconstruction: &Array5<f32>,
    attrs: &BaselineAttrs,
) -> Result<(), StageError> {
    w.array("reconstruction", &DIMS, reconstruction.view().into_dyn())?;
    write_attrs(w, attrs)
}

/// A baseline artifact opened for reading.
#[derive(Debug, Clone)]
pub struct Baselines<'a> {
    /// Attributes.
    pub attrs: BaselineAttrs,
    artifact: &'a ArtifactReader,
}

impl<'a> Baselines<'a> {
    /// Opens a baseline artifact (reads its attributes).
    pub fn open(artifact: &'a ArtifactReader) -> Result<Self, StageError> {
        Ok(Self {
            attrs: read_attrs(artifact)?,
            artifact,
        })
    }

    /// The reconstructions `[method, t, z, y, x]`, checked against `methods`.
    pub fn reconstruction(&self) -> Result<Array5<f32>, StageError> {
        let r = read_array::<f32, Ix5>(self.artifact, "reconstruction")?;
        if r.dim().0 != self.attrs.methods.len() || r.dim().1 != self.attrs.views.len() {
            return Err(StageError::failed(format!(
                "input {}: `reconstruction` has shape {:?}, but {} methods × {} frames are listed",
                self.artifact.provenance().node,
                r.shape(),
                self.attrs.methods.len(),
                self.attrs.views.len()
            )));
        }
        Ok(r)
    }

    /// The artifact.
    pub fn artifact(&self) -> &'a ArtifactReader {
        self.artifact
    }
}
