//! `evaluation`: a field's reconstructions scored against the ground truth and the classical
//! baselines (`evaluate`).

use ndarray::Array5;
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use super::common::ArtifactRef;
use super::common::{read_attrs, write_attrs};
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArtifactReader, ArtifactWriter};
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

/// Writes an evaluation artifact: reconstructions, the metrics file, figures, attributes.
pub fn write(
    w: &mut ArtifactWriter,
    reconstruction: &Array5<f32>,
    metrics_json: &[u8],
    figures: &[(String, Vec<u8>)],
    attrs: &EvaluationAttrs,
) -> Result<(), StageError> {
    w.array(
        "reconstruction",
        &["sequence", "t", "z", "y", "x"],
        reconstruction.view().into_dyn(),
    )?;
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
