//! `latents`: the fitted latent codes of held-out sequences (`finetune`), one file each, plus
//! the fine-tuning progression.

use ndarray::{Array1, Array2, Ix1, Ix2};
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use super::common::{read_array, read_attrs, write_attrs};
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArtifactReader, ArtifactWriter};
use sdt_engine::key::Digest;
use sdt_engine::stage::StageError;

/// The artifact type.
pub const TYPE: ArtifactType = ArtifactType::new("latents");

/// The file of the `k`-th held-out sequence's latent code.
pub fn latents_file(k: usize) -> String {
    format!("latents_{k}.bin")
}

/// One fitted sequence (attribute `sequences`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FittedSequence {
    /// Sequence id.
    pub id: String,
    /// Its `project` node.
    pub node: String,
    /// That artifact's digest.
    pub digest: Digest,
    /// The file holding its latent code.
    pub latents: String,
    /// The views fitted, per frame.
    pub views: Vec<Vec<usize>>,
    /// The PSNR peak of its fitted views (max − min of their projections).
    #[serde(default)]
    pub peak: Option<f64>,
    /// What the fit's closing residual solve did per fitted frame: the ridge taken and the
    /// noise-weighted misfits before and after (empty without one).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub residual_solve: Vec<sdt_field::FrameSolve>,
    /// What the fit's closing profile solve chose per fitted frame under
    /// `profile_solve_discrepancy` (empty at the fixed ridge).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub profile_solve: Vec<sdt_field::ProfileSolve>,
}

/// Which model the codes belong to (attribute `model`): the `train` node and its digest.
pub type ModelRef = super::common::ArtifactRef;

/// The content attributes of a latents artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatentsAttrs {
    /// The fitted sequences, in `psnr`/`ssim` row order.
    pub sequences: Vec<FittedSequence>,
    /// The model fitted with.
    pub model: ModelRef,
    /// The seed used.
    pub seed: u64,
    /// The fine-tuning configuration.
    pub finetune_config: Json,
    /// Per sequence and mean: initial and final PSNR, SSIM, gain.
    pub metrics: Json,
}

impl Attributes for LatentsAttrs {
    const TYPE: ArtifactType = TYPE;
    const ARRAYS: &'static [ArrayDoc] = &[
        ArrayDoc {
            name: "iteration",
            dtype: "uint32",
            dims: &["record"],
            always: true,
        },
        ArrayDoc {
            name: "psnr",
            dtype: "float64",
            dims: &["sequence", "record"],
            always: true,
        },
        ArrayDoc {
            name: "ssim",
            dtype: "float64",
            dims: &["sequence", "record"],
            always: true,
        },
    ];
}

/// The fine-tuning progression of every fitted sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Progression {
    /// Iterations done at each record (0: the starting code).
    pub iteration: Vec<u32>,
    /// PSNR (dB) of the fitted views `[sequence, record]`.
    pub psnr: Array2<f64>,
    /// SSIM of the fitted views `[sequence, record]`.
    pub ssim: Array2<f64>,
}

/// Writes a latents artifact; `codes[k]` is the `k`-th sequence's latent code.
pub fn write(
    w: &mut ArtifactWriter,
    codes: &[Vec<u8>],
    progression: &Progression,
    attrs: &LatentsAttrs,
) -> Result<(), StageError> {
    for (k, c) in codes.iter().enumerate() {
        w.file(&latents_file(k), c)?;
    }
    w.array(
        "iteration",
        &["record"],
        Array1::from(progression.iteration.clone())
            .view()
            .into_dyn(),
    )?;
    w.array(
        "psnr",
        &["sequence", "record"],
        progression.psnr.view().into_dyn(),
    )?;
    w.array(
        "ssim",
        &["sequence", "record"],
        progression.ssim.view().into_dyn(),
    )?;
    write_attrs(w, attrs)
}

/// A latents artifact opened for reading.
#[derive(Debug, Clone)]
pub struct Latents<'a> {
    /// Attributes.
    pub attrs: LatentsAttrs,
    artifact: &'a ArtifactReader,
}

impl<'a> Latents<'a> {
    /// Opens a latents artifact (reads its attributes).
    pub fn open(artifact: &'a ArtifactReader) -> Result<Self, StageError> {
        Ok(Self {
            attrs: read_attrs(artifact)?,
            artifact,
        })
    }

    /// The progression, checked against the sequences.
    pub fn progression(&self) -> Result<Progression, StageError> {
        let a = self.artifact;
        let p = Progression {
            iteration: read_array::<u32, Ix1>(a, "iteration")?.to_vec(),
            psnr: read_array::<f64, Ix2>(a, "psnr")?,
            ssim: read_array::<f64, Ix2>(a, "ssim")?,
        };
        let want = (self.attrs.sequences.len(), p.iteration.len());
        if p.psnr.dim() != want || p.ssim.dim() != want {
            return Err(StageError::failed(format!(
                "input {}: `psnr`/`ssim` do not match its {} sequences × {} records",
                a.provenance().node,
                want.0,
                want.1
            )));
        }
        Ok(p)
    }

    /// The latent code of fitted sequence `s`.
    pub fn code(&self, s: &FittedSequence) -> Result<Vec<u8>, StageError> {
        Ok(self.artifact.file(&s.latents)?)
    }

    /// The artifact.
    pub fn artifact(&self) -> &'a ArtifactReader {
        self.artifact
    }
}
