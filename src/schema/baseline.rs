//! `baseline`: classical reconstructions of one sequence, `[method, t, z, y, x]`, from exactly the
//! views of each frame that the split lets a fit of that sequence see (`baseline`).

use ndarray::{Array5, Ix5};
use sdt_field::{Baseline, BaselineMetrics};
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
    /// How the reconstructions were scored against the ground truth (`scores.json`), when a
    /// `truth` was bound; `evaluate` uses those numbers when its own scoring parameters and
    /// truth are these.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scoring: Option<ScoringRecord>,
    /// Whether `reconstruction` holds the volumes (`false`: `[0, t, z, y, x]`, the scores only).
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub volumes: bool,
}

fn yes() -> bool {
    true
}

#[allow(clippy::trivially_copy_pass_by_ref)]
fn is_true(b: &bool) -> bool {
    *b
}

/// The scoring of a baseline artifact: `evaluate`'s parameters that the baselines' numbers
/// depend on, and the truth they were scored against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoringRecord {
    /// The angular table's angles (degrees).
    pub angles_deg: Vec<f64>,
    /// Most held-out views reprojected per frame.
    pub max_views: usize,
    /// Region radius as a multiple of each perturbation's radius.
    pub region_scale: f64,
    /// The `truth` artifact.
    pub truth: ArtifactRef,
}

/// The file with the scores, one [`BaselineMetrics`] per method, in `methods` order.
pub const SCORES_FILE: &str = "scores.json";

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

/// Writes a baseline artifact (`scores` when `attrs.scoring` is set; `reconstruction` with no
/// method when `attrs.volumes` is false).
pub fn write(
    w: &mut ArtifactWriter,
    reconstruction: &Array5<f32>,
    scores: &[BaselineMetrics],
    attrs: &BaselineAttrs,
) -> Result<(), StageError> {
    w.array("reconstruction", &DIMS, reconstruction.view().into_dyn())?;
    if attrs.scoring.is_some() {
        let bytes = serde_json::to_vec_pretty(scores)
            .map_err(|e| StageError::failed(format!("baseline scores: {e}")))?;
        w.file(SCORES_FILE, &bytes)?;
    }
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

    /// The scores of every method (`scoring` says how they were made), if it was scored.
    pub fn scores(&self) -> Result<Option<Vec<BaselineMetrics>>, StageError> {
        if self.attrs.scoring.is_none() {
            return Ok(None);
        }
        let node = &self.artifact.provenance().node;
        let bytes = self.artifact.file(SCORES_FILE)?;
        let v: Json = serde_json::from_slice(&bytes)
            .map_err(|e| StageError::failed(format!("input {node}: {SCORES_FILE}: {e}")))?;
        let scores: Vec<BaselineMetrics> = super::lenient::from_value(&v, &[])
            .map_err(|e| StageError::failed(format!("input {node}: {SCORES_FILE}: {e}")))?;
        if scores
            .iter()
            .map(|m| m.method)
            .ne(self.attrs.methods.iter().copied())
        {
            return Err(StageError::failed(format!(
                "input {node}: {SCORES_FILE} scores other methods than the artifact lists ({:?})",
                self.attrs.methods
            )));
        }
        Ok(Some(scores))
    }

    /// The reconstructions `[method, t, z, y, x]`, checked against `methods` (an error when
    /// the artifact kept the scores only).
    pub fn reconstruction(&self) -> Result<Array5<f32>, StageError> {
        if !self.attrs.volumes {
            return Err(StageError::failed(format!(
                "input {}: the baseline kept its scores only (`volumes = false`)",
                self.artifact.provenance().node
            )));
        }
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
