//! `projections`: radiographs of every frame, `[t, view, v, u]` (`project`).

use ndarray::{Array4, Ix4};
use sdt_volume::VolumeGrid;
use sdt_xray::{Geometry, NoiseModel, Output, ProjectParams, ProjectionRecord};
use serde::{Deserialize, Serialize};

use super::common::{
    FramesInfo, PhysicalParams, Region, SequenceRecord, read_array, read_attrs, read_vec,
    write_attrs, write_vec,
};
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArtifactReader, ArtifactWriter};
use sdt_engine::stage::StageError;

/// The artifact type.
pub const TYPE: ArtifactType = ArtifactType::new("projections");

/// How much larger than a sphere its evaluation region is.
pub const REGION_SCALE: f64 = 1.5;

/// The content attributes of a projections artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProjectionsAttrs {
    /// The acquisition geometry, resolved.
    pub geometry: Geometry,
    /// Which path each frame took, and the noise realised.
    pub record: ProjectionRecord,
    /// The parameters used.
    pub project_params: ProjectParams,
    /// The voxel grid of the volume.
    pub grid: VolumeGrid,
    /// Radius of the material cylinder (the support).
    pub radius: f64,
    /// Attenuation κ (μ = κ·ρ).
    pub attenuation: f64,
    /// Height of the unperturbed interface.
    pub interface_height: f64,
    /// The neighbourhood of every embedded sphere, [`REGION_SCALE`] × its radius.
    pub regions: Vec<Region>,
    /// The volume's variant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<String>,
    /// The 2D frames' description.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<FramesInfo>,
    /// (g, A, a0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physical: Option<PhysicalParams>,
    /// The sequence.
    pub sequence: SequenceRecord,
}

impl Attributes for ProjectionsAttrs {
    const TYPE: ArtifactType = TYPE;
    const ARRAYS: &'static [ArrayDoc] = &[
        ArrayDoc {
            name: "projections",
            dtype: "float32",
            dims: &["t", "view", "v", "u"],
            always: true,
        },
        ArrayDoc {
            name: "projections_clean",
            dtype: "float32",
            dims: &["t", "view", "v", "u"],
            always: false,
        },
        ArrayDoc {
            name: "angles",
            dtype: "float64",
            dims: &["view"],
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

const DIMS: [&str; 4] = ["t", "view", "v", "u"];

/// Writes a projections artifact (`clean` only when it differs from what the detector recorded).
pub fn write(
    w: &mut ArtifactWriter,
    projections: &Array4<f32>,
    clean: Option<&Array4<f32>>,
    angles: &[f64],
    time: &[f64],
    attrs: &ProjectionsAttrs,
) -> Result<(), StageError> {
    w.array("projections", &DIMS, projections.view().into_dyn())?;
    if let Some(c) = clean {
        w.array("projections_clean", &DIMS, c.view().into_dyn())?;
    }
    write_vec(w, "angles", "view", angles)?;
    write_vec(w, "time", "t", time)?;
    write_attrs(w, attrs)
}

/// A projections artifact opened for reading.
#[derive(Debug, Clone)]
pub struct Projections<'a> {
    /// Attributes.
    pub attrs: ProjectionsAttrs,
    artifact: &'a ArtifactReader,
}

impl<'a> Projections<'a> {
    /// Opens a projections artifact (reads its attributes).
    pub fn open(artifact: &'a ArtifactReader) -> Result<Self, StageError> {
        Ok(Self {
            attrs: read_attrs(artifact)?,
            artifact,
        })
    }

    /// What the detector recorded.
    pub fn projections(&self) -> Result<Array4<f32>, StageError> {
        read_array::<f32, Ix4>(self.artifact, "projections")
    }

    /// The noise-free line integrals (the recorded ones when no noise was added).
    pub fn clean(&self) -> Result<Array4<f32>, StageError> {
        if self.artifact.has_array("projections_clean") {
            read_array::<f32, Ix4>(self.artifact, "projections_clean")
        } else {
            self.projections()
        }
    }

    /// Line integrals of what the detector recorded: intensities (`output = "intensity"`) are
    /// turned back into `−ln(max(I, 10⁻⁶))`, or with Poisson noise `−ln(max(N, 1)/I0)` of the
    /// photon counts `N`.
    pub fn line_integrals(&self) -> Result<Array4<f32>, StageError> {
        let mut p = self.projections()?;
        self.to_line_integrals(p.view_mut().into_dyn());
        Ok(p)
    }

    /// [`Projections::line_integrals`] of `views` only (indices into the views, in the order
    /// given), `[t, view, v, u]`. It reads one frame at a time, and only the chunks between the
    /// first and last of `views`: training on 8 of 72 views never holds the others' images.
    pub fn line_integrals_of(&self, views: &[usize]) -> Result<Array4<f32>, StageError> {
        let [nt, nv, rows, cols] = self.shape()?;
        if let Some(&bad) = views.iter().find(|&&v| v >= nv) {
            return Err(StageError::failed(format!(
                "input {}: no view {bad} in projections of {nv} views",
                self.artifact.provenance().node
            )));
        }
        let mut out = Array4::<f32>::zeros((nt, views.len(), rows, cols));
        let (Some(&lo), Some(&hi)) = (views.iter().min(), views.iter().max()) else {
            return Ok(out);
        };
        for t in 0..nt {
            let frame = self.artifact.read_subset::<f32>(
                "projections",
                &[
                    t as u64..t as u64 + 1,
                    lo as u64..hi as u64 + 1,
                    0..rows as u64,
                    0..cols as u64,
                ],
            )?;
            let frame = frame
                .into_shape_with_order((hi + 1 - lo, rows, cols))
                .map_err(|e| StageError::failed(format!("projections: {e}")))?;
            for (k, &v) in views.iter().enumerate() {
                out.slice_mut(ndarray::s![t, k, .., ..])
                    .assign(&frame.slice(ndarray::s![v - lo, .., ..]));
            }
        }
        self.to_line_integrals(out.view_mut().into_dyn());
        Ok(out)
    }

    /// Recorded values turned into line integrals in place (nothing to do for line integrals).
    fn to_line_integrals(&self, mut p: ndarray::ArrayViewMutD<'_, f32>) {
        let params = &self.attrs.project_params;
        if params.output == Output::Intensity {
            let (i0, floor) = match params.noise {
                NoiseModel::Poisson { i0 } => (i0, 1.0),
                _ => (1.0, 1e-6),
            };
            p.mapv_inplace(|i| -(f64::from(i).max(floor) / i0).ln() as f32);
        }
    }

    /// What the detector recorded in frame `t`, `[view, v, u]` (reads that frame only).
    pub fn frame(&self, t: usize) -> Result<ndarray::Array3<f32>, StageError> {
        let [nt, nv, rows, cols] = self.shape()?;
        if t >= nt {
            return Err(StageError::failed(format!(
                "input {}: no frame {t} in projections of {nt} frames",
                self.artifact.provenance().node
            )));
        }
        let t = t as u64;
        let a = self.artifact.read_subset::<f32>(
            "projections",
            &[t..t + 1, 0..nv as u64, 0..rows as u64, 0..cols as u64],
        )?;
        a.into_shape_with_order((nv, rows, cols))
            .map_err(|e| StageError::failed(format!("projections: {e}")))
    }

    /// View angles (radians).
    pub fn angles(&self) -> Result<Vec<f64>, StageError> {
        read_vec(self.artifact, "angles")
    }

    /// Frame times.
    pub fn time(&self) -> Result<Vec<f64>, StageError> {
        read_vec(self.artifact, "time")
    }

    /// `(frames, views, v, u)`, from the array's record (nothing is read).
    pub fn shape(&self) -> Result<[usize; 4], StageError> {
        let rec = self.artifact.array_record("projections")?;
        match rec.shape.as_slice() {
            &[t, view, v, u] => Ok([t as usize, view as usize, v as usize, u as usize]),
            other => Err(StageError::failed(format!(
                "input {}: `projections` has shape {other:?}, expected [t, view, v, u]",
                self.artifact.provenance().node
            ))),
        }
    }

    /// The artifact.
    pub fn artifact(&self) -> &'a ArtifactReader {
        self.artifact
    }
}
