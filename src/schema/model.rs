//! `model`: a trained field (`train`): `files/model.bin` plus the loss history.

use ndarray::{Array1, Ix1};
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use super::common::{read_array, read_attrs, write_attrs};
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArtifactReader, ArtifactWriter};
use sdt_engine::key::Digest;
use sdt_engine::stage::StageError;

/// The artifact type.
pub const TYPE: ArtifactType = ArtifactType::new("model");

/// The file that holds the model's bytes (`sdt_field::TrainedModel::to_bytes`).
pub const MODEL_FILE: &str = "model.bin";

/// An input artifact an artifact was made from: `{ id, node, digest }`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceRecord {
    /// Sequence id.
    pub id: String,
    /// The input's node.
    pub node: String,
    /// Its content digest.
    pub digest: Digest,
}

impl SourceRecord {
    /// The record of sequence `id`'s input artifact `a`, bound from node `node`.
    pub fn of(id: &str, node: &str, a: &ArtifactReader) -> Self {
        Self {
            id: id.to_string(),
            node: node.to_string(),
            digest: a.digest(),
        }
    }
}

/// The content attributes of a model artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelAttrs {
    /// The model's registered name (`"default"`, `"paper"`).
    pub model: String,
    /// The model's sizes and constants.
    pub layout: Json,
    /// Ids of the training sequences, in latent-row order.
    pub sequence_ids: Vec<String>,
    /// The `project` artifacts trained on.
    pub sequences: Vec<SourceRecord>,
    /// The largest training projection value (the losses' normalisation).
    pub peak: f64,
    /// Iterations done.
    pub iterations: usize,
    /// The seed used (node seed `^` the `seed` parameter).
    pub seed: u64,
    /// The training configuration.
    pub train_config: Json,
    /// `{ "loss", "train_psnr" }` of the last batch.
    pub metrics: Json,
}

impl Attributes for ModelAttrs {
    const TYPE: ArtifactType = TYPE;
    const ARRAYS: &'static [ArrayDoc] = &[
        ArrayDoc {
            name: "iteration",
            dtype: "uint32",
            dims: &["report"],
            always: true,
        },
        ArrayDoc {
            name: "loss",
            dtype: "float64",
            dims: &["report"],
            always: true,
        },
        ArrayDoc {
            name: "psnr",
            dtype: "float64",
            dims: &["report"],
            always: true,
        },
    ];
}

/// The loss history of a training, one entry per progress report.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct History {
    /// Iterations done at each report.
    pub iteration: Vec<u32>,
    /// Loss of that iteration's batch.
    pub loss: Vec<f64>,
    /// PSNR (dB) of that batch.
    pub psnr: Vec<f64>,
}

/// Writes a model artifact.
pub fn write(
    w: &mut ArtifactWriter,
    model_bytes: &[u8],
    history: &History,
    attrs: &ModelAttrs,
) -> Result<(), StageError> {
    w.file(MODEL_FILE, model_bytes)?;
    let dims = ["report"];
    w.array(
        "iteration",
        &dims,
        Array1::from(history.iteration.clone()).view().into_dyn(),
    )?;
    w.array(
        "loss",
        &dims,
        Array1::from(history.loss.clone()).view().into_dyn(),
    )?;
    w.array(
        "psnr",
        &dims,
        Array1::from(history.psnr.clone()).view().into_dyn(),
    )?;
    write_attrs(w, attrs)
}

/// A model artifact opened for reading.
#[derive(Debug, Clone)]
pub struct Model<'a> {
    /// Attributes.
    pub attrs: ModelAttrs,
    artifact: &'a ArtifactReader,
}

impl<'a> Model<'a> {
    /// Opens a model artifact (reads its attributes).
    pub fn open(artifact: &'a ArtifactReader) -> Result<Self, StageError> {
        Ok(Self {
            attrs: read_attrs(artifact)?,
            artifact,
        })
    }

    /// The model's bytes.
    pub fn bytes(&self) -> Result<Vec<u8>, StageError> {
        Ok(self.artifact.file(MODEL_FILE)?)
    }

    /// The loss history.
    pub fn history(&self) -> Result<History, StageError> {
        Ok(History {
            iteration: read_array::<u32, Ix1>(self.artifact, "iteration")?.to_vec(),
            loss: read_array::<f64, Ix1>(self.artifact, "loss")?.to_vec(),
            psnr: read_array::<f64, Ix1>(self.artifact, "psnr")?.to_vec(),
        })
    }

    /// The artifact.
    pub fn artifact(&self) -> &'a ArtifactReader {
        self.artifact
    }
}
