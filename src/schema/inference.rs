//! `inference`: physical parameters fitted to held-out sequences' radiographs, and the fitted
//! simulations run forward to every frame time (`infer`).

use std::collections::BTreeMap;

use ndarray::{Array3, Array4, Ix4};
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use super::common::{read_array, read_attrs, read_vec, write_attrs, write_vec};
use super::model::SourceRecord;
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArtifactReader, ArtifactWriter};
use sdt_engine::stage::StageError;

/// The artifact type.
pub const TYPE: ArtifactType = ArtifactType::new("inference");

/// An estimate with its interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The estimate.
    pub value: f64,
    /// Lower end of its interval.
    pub low: f64,
    /// Upper end of its interval.
    pub high: f64,
}

/// What was inferred for one sequence (attribute `estimates`, by sequence id).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceEstimate {
    /// Atwood number.
    pub atwood: Estimate,
    /// Gravity.
    pub g: Estimate,
    /// Initial amplitude k·a0.
    pub ka0: Estimate,
    /// The misfit at the estimate (the Poisson deviance or the robust loss).
    pub misfit: f64,
    /// Simulations run.
    pub simulations: usize,
    /// Projection PSNR (dB) of the forecast on the later frames (no observed view), every view.
    pub forecast_psnr: Option<f64>,
    /// Volume PSNR (dB) inside the support of the forecast on the later frames.
    pub forecast_volume_psnr: Option<f64>,
}

/// The artifact's content attributes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InferenceAttrs {
    /// The fitted sequences, in the arrays' `sequence` order.
    pub sequences: Vec<SourceRecord>,
    /// Per sequence id: the estimates, their intervals, the misfit, the simulations run and the
    /// forecast scores.
    pub estimates: BTreeMap<String, SequenceEstimate>,
    /// Per sequence id: the correlation matrix of (A, ln g, ln k·a0).
    pub correlation: BTreeMap<String, [[f64; 3]; 3]>,
    /// Per sequence id: the true (A, g, k·a0), read after the fit for scoring only.
    pub truth: BTreeMap<String, Json>,
    /// Per sequence id: the nearest training sequence and the linear-theory fit, with their
    /// parameters and forecast scores.
    pub baselines: BTreeMap<String, Json>,
    /// Per sequence id: every forward evaluation of the fit (parameters, misfit, resolution,
    /// phase).
    pub history: BTreeMap<String, Json>,
    /// Per sequence id: the frames observed (with at least one view fitted).
    pub observed_frames: BTreeMap<String, Vec<usize>>,
    /// The solver resolution of the forecasts (cells across the radius).
    pub forecast_nr: usize,
    /// The configuration used.
    pub infer_config: Json,
    /// `mean` over sequences and per sequence: recovery errors, interval coverage and forecast
    /// scores.
    pub metrics: Json,
}

impl Attributes for InferenceAttrs {
    const TYPE: ArtifactType = TYPE;
    const ARRAYS: &'static [ArrayDoc] = &[
        ArrayDoc {
            name: "forecast_density",
            dtype: "float32",
            dims: &["sequence", "t", "z_sim", "r_sim"],
            always: true,
        },
        ArrayDoc {
            name: "forecast_profile",
            dtype: "float32",
            dims: &["sequence", "t", "z", "r_node"],
            always: true,
        },
        ArrayDoc {
            name: "forecast_projections",
            dtype: "float32",
            dims: &["sequence", "t", "v", "u"],
            always: true,
        },
        ArrayDoc {
            name: "time",
            dtype: "float64",
            dims: &["t"],
            always: true,
        },
    ];
}

/// The forecasts of every fitted sequence.
#[derive(Debug, Clone)]
pub struct Forecasts {
    /// Density frames of the fitted simulations `[sequence, t, z_sim, r_sim]`.
    pub density: Array4<f32>,
    /// Their lifted radial profiles on the volume grid `[sequence, t, z, r_node]`.
    pub profile: Array4<f32>,
    /// Their noise-free line integrals (the same in every view) `[sequence, t, v, u]`.
    pub projections: Array4<f32>,
    /// Frame times.
    pub time: Vec<f64>,
}

/// Writes an inference artifact.
pub fn write(
    w: &mut ArtifactWriter,
    f: &Forecasts,
    attrs: &InferenceAttrs,
) -> Result<(), StageError> {
    w.array(
        "forecast_density",
        &["sequence", "t", "z_sim", "r_sim"],
        f.density.view().into_dyn(),
    )?;
    w.array(
        "forecast_profile",
        &["sequence", "t", "z", "r_node"],
        f.profile.view().into_dyn(),
    )?;
    w.array(
        "forecast_projections",
        &["sequence", "t", "v", "u"],
        f.projections.view().into_dyn(),
    )?;
    write_vec(w, "time", "t", &f.time)?;
    write_attrs(w, attrs)
}

/// An inference artifact opened for reading.
#[derive(Debug, Clone)]
pub struct Inference<'a> {
    /// Attributes.
    pub attrs: InferenceAttrs,
    artifact: &'a ArtifactReader,
}

impl<'a> Inference<'a> {
    /// Opens an inference artifact (reads its attributes).
    pub fn open(artifact: &'a ArtifactReader) -> Result<Self, StageError> {
        Ok(Self {
            attrs: read_attrs(artifact)?,
            artifact,
        })
    }

    /// The index of sequence `id` in the arrays.
    pub fn index_of(&self, id: &str) -> Option<usize> {
        self.attrs.sequences.iter().position(|s| s.id == id)
    }

    /// The lifted forecast profiles `[t, z, r_node]` of sequence `k`.
    pub fn profile(&self, k: usize) -> Result<Array3<f32>, StageError> {
        let p = read_array::<f32, Ix4>(self.artifact, "forecast_profile")?;
        Ok(p.index_axis(ndarray::Axis(0), k).to_owned())
    }

    /// The forecast line integrals `[t, v, u]` of sequence `k`.
    pub fn projections(&self, k: usize) -> Result<Array3<f32>, StageError> {
        let p = read_array::<f32, Ix4>(self.artifact, "forecast_projections")?;
        Ok(p.index_axis(ndarray::Axis(0), k).to_owned())
    }

    /// Frame times.
    pub fn time(&self) -> Result<Vec<f64>, StageError> {
        read_vec(self.artifact, "time")
    }

    /// The density frames `[t, z_sim, r_sim]` of sequence `k`.
    pub fn density(&self, k: usize) -> Result<Array3<f32>, StageError> {
        let d = read_array::<f32, Ix4>(self.artifact, "forecast_density")?;
        Ok(d.index_axis(ndarray::Axis(0), k).to_owned())
    }

    /// The artifact.
    pub fn artifact(&self) -> &'a ArtifactReader {
        self.artifact
    }
}
