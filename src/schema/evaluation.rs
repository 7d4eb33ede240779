//! `evaluation`: a field's reconstructions scored against the ground truth and the classical
//! baselines (`evaluate`).

use ndarray::Array3;
use sdt_field::EvaluationMetrics;
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use super::common::ArtifactRef;
use super::common::{read_attrs, write_attrs};
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArrayStream, ArtifactReader, ArtifactWriter};
use sdt_engine::key::Digest;
use sdt_engine::stage::StageError;

/// The artifact type.
pub const TYPE: ArtifactType = ArtifactType::new("evaluation");

/// The file with every number of the evaluation.
pub const METRICS_FILE: &str = "evaluation.json";

/// One scored case (attribute `cases`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseEntry {
    /// Sequence id.
    pub id: String,
    /// Its `project` node.
    pub node: String,
    /// That artifact's digest.
    pub digest: Digest,
    /// Its group: `"held_out"`, `"validation"` or `"training"`.
    pub role: String,
    /// The `truth` artifact it was scored against (`volume`, the volume artifact, in
    /// evaluations made before truth artifacts existed).
    #[serde(alias = "volume")]
    pub truth: ArtifactRef,
    /// The `baseline` artifact its baselines came from, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline: Option<ArtifactRef>,
    /// The names of its figures under `files/`.
    pub figures: Vec<String>,
}

/// The content attributes of an evaluation artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationAttrs {
    /// The cases, in `reconstruction` order.
    pub cases: Vec<CaseEntry>,
    /// The model's registered name.
    pub model: String,
    /// The evaluation configuration.
    pub evaluate_config: Json,
    /// Per group (`held_out`, `validation`, `training`): the `mean` and, per sequence id, the
    /// headline scores.
    pub metrics: Json,
}

impl Attributes for EvaluationAttrs {
    const TYPE: ArtifactType = TYPE;
    const ARRAYS: &'static [ArrayDoc] = &[ArrayDoc {
        name: "reconstruction",
        dtype: "float32",
        dims: &["sequence", "t", "z", "y", "x"],
        always: true,
    }];
}

/// Starts an evaluation's `reconstruction` (`[sequence, t, z, y, x]`), written one case at a
/// time ([`ArrayStream::push`] of `[1, t, z, y, x]`), so that an evaluation of many sequences
/// never holds their volumes at once. Finish it before [`write()`].
pub fn reconstruction(
    w: &ArtifactWriter,
    shape: [usize; 5],
) -> Result<ArrayStream<f32>, StageError> {
    Ok(w.array_stream("reconstruction", &["sequence", "t", "z", "y", "x"], &shape)?)
}

/// Writes the rest of an evaluation artifact (its [`reconstruction`] finished): the metrics
/// file, figures, attributes.
pub fn write(
    w: &mut ArtifactWriter,
    metrics_json: &[u8],
    figures: &[(String, Vec<u8>)],
    attrs: &EvaluationAttrs,
) -> Result<(), StageError> {
    if !w.array_names().any(|n| n == "reconstruction") {
        return Err(StageError::failed(
            "an evaluation artifact needs its reconstruction written first".to_string(),
        ));
    }
    w.file(METRICS_FILE, metrics_json)?;
    for (name, bytes) in figures {
        w.file(name, bytes)?;
    }
    write_attrs(w, attrs)
}

/// Reads an evaluation artifact's attributes.
pub fn attrs(a: &ArtifactReader) -> Result<EvaluationAttrs, StageError> {
    read_attrs(a)
}

/// The fields the stage removes from [`METRICS_FILE`] (wall times), read back as 0.
const REMOVED_FIELDS: &[&str] = &["seconds", "elapsed_s"];

/// An evaluation artifact opened for reading.
#[derive(Debug, Clone)]
pub struct Evaluation<'a> {
    /// Attributes.
    pub attrs: EvaluationAttrs,
    artifact: &'a ArtifactReader,
}

impl<'a> Evaluation<'a> {
    /// Opens an evaluation artifact (reads its attributes).
    pub fn open(artifact: &'a ArtifactReader) -> Result<Self, StageError> {
        Ok(Self {
            attrs: read_attrs(artifact)?,
            artifact,
        })
    }

    /// Every number of the evaluation ([`METRICS_FILE`]), as the stage computed it: non-finite
    /// values (written as `null`) read as NaN, the wall times it left out as 0.
    pub fn metrics(&self) -> Result<EvaluationMetrics, StageError> {
        let node = &self.artifact.provenance().node;
        let bytes = self.artifact.file(METRICS_FILE)?;
        let v: Json = serde_json::from_slice(&bytes)
            .map_err(|e| StageError::failed(format!("input {node}: {METRICS_FILE}: {e}")))?;
        super::lenient::from_value(&v, REMOVED_FIELDS).map_err(|e| {
            StageError::failed(format!(
                "input {node}: {METRICS_FILE} at `{}`: {}",
                e.path(),
                e.inner()
            ))
        })
    }

    /// `(cases, t, z, y, x)` of `reconstruction`, from the array's record (nothing is read).
    pub fn shape(&self) -> Result<[usize; 5], StageError> {
        let rec = self.artifact.array_record("reconstruction")?;
        match rec.shape.as_slice() {
            &[c, t, z, y, x] => Ok([c, t, z, y, x].map(|n| n as usize)),
            other => Err(StageError::failed(format!(
                "input {}: `reconstruction` has shape {other:?}, expected [sequence, t, z, y, x]",
                self.artifact.provenance().node
            ))),
        }
    }

    /// The reconstruction `[z, y, x]` of case `case` (index into `cases`) at frame `t`.
    pub fn reconstruction(&self, case: usize, t: usize) -> Result<Array3<f32>, StageError> {
        let [c, nt, nz, ny, nx] = self.shape()?;
        if case >= c || t >= nt {
            return Err(StageError::failed(format!(
                "input {}: no case {case} at frame {t} in a reconstruction of {c} cases × {nt} frames",
                self.artifact.provenance().node
            )));
        }
        let (case, t) = (case as u64, t as u64);
        let a = self.artifact.read_subset::<f32>(
            "reconstruction",
            &[
                case..case + 1,
                t..t + 1,
                0..nz as u64,
                0..ny as u64,
                0..nx as u64,
            ],
        )?;
        a.into_shape_with_order((nz, ny, nx))
            .map_err(|e| StageError::failed(format!("reconstruction: {e}")))
    }

    /// Where attached file `name` (a figure of `cases[k].figures`) is on disk.
    pub fn file_path(&self, name: &str) -> std::path::PathBuf {
        self.artifact.dir().join("files").join(name)
    }

    /// The artifact.
    pub fn artifact(&self) -> &'a ArtifactReader {
        self.artifact
    }
}
