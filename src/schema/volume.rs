//! `volume`: a 3D sequence `[t, z, y, x]`, lazy (the per-frame radial profile plus perturbation
//! descriptions, from `lift` and `perturb`) or as voxels (`import` with `layout = "volumes"`, or
//! `materialize = true`).

use ndarray::{Array3, Array4, Ix3, Ix4};
use sdt_volume::{FramePerturbation, LiftedSequence, PerturbParams, VolumeGrid};
use serde::{Deserialize, Serialize};

use super::common::{
    FramesInfo, PhysicalParams, SequenceRecord, read_array, read_attrs, read_vec, write_attrs,
    write_vec,
};
use super::frames::ImportSource;
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArtifactReader, ArtifactWriter};
use sdt_engine::stage::StageError;

/// The artifact type.
pub const TYPE: ArtifactType = ArtifactType::new("volume");

/// The content attributes of a volume artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VolumeAttrs {
    /// The voxel grid.
    pub grid: VolumeGrid,
    /// Radius of the material cylinder.
    pub radius: f64,
    /// Radial node spacing of `profile` (lazy volumes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dr: Option<f64>,
    /// Sub-samples per voxel axis when voxels are rebuilt (lazy volumes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supersample: Option<usize>,
    /// `"identity"`, `"sphere"`, `"deformation"`, `"noise"`, a `+`-joined combination, or
    /// `"imported"`.
    pub variant: String,
    /// One perturbation description per frame (empty: none).
    pub perturbations: Vec<FramePerturbation>,
    /// The perturbation parameters (`perturb` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perturb_params: Option<PerturbParams>,
    /// The 2D frames' description.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<FramesInfo>,
    /// (g, A, a0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physical: Option<PhysicalParams>,
    /// The sequence.
    pub sequence: SequenceRecord,
    /// `import`: the file and its digest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<ImportSource>,
}

impl Attributes for VolumeAttrs {
    const TYPE: ArtifactType = TYPE;
    const ARRAYS: &'static [ArrayDoc] = &[
        ArrayDoc {
            name: "profile",
            dtype: "float32",
            dims: &["t", "z", "r_node"],
            always: false,
        },
        ArrayDoc {
            name: "volume",
            dtype: "float32",
            dims: &["t", "z", "y", "x"],
            always: false,
        },
        ArrayDoc {
            name: "time",
            dtype: "float64",
            dims: &["t"],
            always: true,
        },
    ];
}

/// A volume artifact opened for reading.
#[derive(Debug, Clone)]
pub struct Volume<'a> {
    /// Attributes.
    pub attrs: VolumeAttrs,
    artifact: &'a ArtifactReader,
}

impl<'a> Volume<'a> {
    /// Opens a volume artifact (reads its attributes).
    pub fn open(artifact: &'a ArtifactReader) -> Result<Self, StageError> {
        Ok(Self {
            attrs: read_attrs(artifact)?,
            artifact,
        })
    }

    /// Frame times.
    pub fn time(&self) -> Result<Vec<f64>, StageError> {
        read_vec(self.artifact, "time")
    }

    /// Whether it is lazy (a profile to revolve) rather than voxels.
    pub fn is_lazy(&self) -> bool {
        self.artifact.has_array("profile")
    }

    /// Whether it stores voxels.
    pub fn has_voxels(&self) -> bool {
        self.artifact.has_array("volume")
    }

    /// The lazy volume (`lift`, `perturb`), rebuilt from its profile.
    pub fn lifted(&self) -> Result<LiftedSequence, StageError> {
        let node = &self.artifact.provenance().node;
        let profile: Array3<f32> = read_array::<f32, Ix3>(self.artifact, "profile")?;
        let supersample = self.attrs.supersample.ok_or_else(|| {
            StageError::failed(format!("input {node}: a lazy volume without `supersample`"))
        })?;
        LiftedSequence::from_profiles(self.attrs.grid, profile, self.attrs.radius, supersample)
            .map_err(|e| StageError::failed(format!("input {node}: {e}")))
    }

    /// The voxels `[z, y, x]` of frame `t`: rebuilt with its perturbation (lazy volumes, as
    /// `evaluate` rebuilds its ground truth) or read (stored voxels).
    pub fn frame_voxels(&self, t: usize) -> Result<Array3<f32>, StageError> {
        let node = &self.artifact.provenance().node;
        if self.has_voxels() {
            let rec = self.artifact.array_record("volume")?;
            let &[nt, nz, ny, nx] = rec.shape.as_slice() else {
                return Err(StageError::failed(format!(
                    "input {node}: `volume` has shape {:?}, expected [t, z, y, x]",
                    rec.shape
                )));
            };
            if t as u64 >= nt {
                return Err(StageError::failed(format!(
                    "input {node}: no frame {t} in a volume of {nt} frames"
                )));
            }
            let t = t as u64;
            let a = self
                .artifact
                .read_subset::<f32>("volume", &[t..t + 1, 0..nz, 0..ny, 0..nx])?;
            return a
                .into_shape_with_order((nz as usize, ny as usize, nx as usize))
                .map_err(|e| StageError::failed(format!("volume: {e}")));
        }
        let lifted = self.lifted()?;
        sdt_volume::materialize_perturbed(&lifted, &self.attrs.perturbations, t)
            .map_err(|e| StageError::failed(format!("input {node}: {e}")))
    }

    /// The stored voxels `[t, z, y, x]`.
    pub fn voxels(&self) -> Result<Array4<f32>, StageError> {
        read_array::<f32, Ix4>(self.artifact, "volume")
    }

    /// The artifact.
    pub fn artifact(&self) -> &'a ArtifactReader {
        self.artifact
    }
}

/// Writes a lazy volume: `profile`, `time`, its attributes and, if given, its voxels.
pub fn write_lazy(
    w: &mut ArtifactWriter,
    seq: &LiftedSequence,
    time: &[f64],
    voxels: Option<&Array4<f32>>,
    attrs: &VolumeAttrs,
) -> Result<(), StageError> {
    w.array(
        "profile",
        &["t", "z", "r_node"],
        seq.profiles.view().into_dyn(),
    )?;
    write_vec(w, "time", "t", time)?;
    if let Some(v) = voxels {
        w.array("volume", &["t", "z", "y", "x"], v.view().into_dyn())?;
    }
    write_attrs(w, attrs)
}

/// Writes a voxel volume: `volume`, `time` and its attributes.
pub fn write_voxels(
    w: &mut ArtifactWriter,
    voxels: &Array4<f32>,
    time: &[f64],
    attrs: &VolumeAttrs,
) -> Result<(), StageError> {
    w.array("volume", &["t", "z", "y", "x"], voxels.view().into_dyn())?;
    write_vec(w, "time", "t", time)?;
    write_attrs(w, attrs)
}
