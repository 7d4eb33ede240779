//! `truth`: the ground-truth attenuation volumes `μ = κ·ρ` of one sequence, `[t, z, y, x]`, with
//! the regions of its embedded spheres (`truth`), made once and read by every evaluation.

use ndarray::{Array4, Ix4};
use sdt_volume::VolumeGrid;
use serde::{Deserialize, Serialize};

use super::common::{
    ArtifactRef, PhysicalParams, Region, SequenceRecord, read_array, read_attrs, read_vec,
    write_attrs, write_vec,
};
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArtifactReader, ArtifactWriter};
use sdt_engine::stage::StageError;

/// The artifact type.
pub const TYPE: ArtifactType = ArtifactType::new("truth");

/// The content attributes of a truth artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthAttrs {
    /// The voxel grid.
    pub grid: VolumeGrid,
    /// Radius of the material cylinder (the support).
    pub radius: f64,
    /// Attenuation κ the densities were multiplied by (that of the projections).
    pub attenuation: f64,
    /// The embedded spheres, each with its own radius (an evaluation scores a region of
    /// `region_scale ×` that radius around it).
    pub spheres: Vec<Region>,
    /// The volume's variant.
    pub variant: String,
    /// The volume artifact the voxels were rebuilt (or copied) from.
    pub volume: ArtifactRef,
    /// The projections artifact κ was read from.
    pub projections: ArtifactRef,
    /// (g, A, a0), if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physical: Option<PhysicalParams>,
    /// The sequence (that of the projections, whose id a split lists).
    pub sequence: SequenceRecord,
}

impl Attributes for TruthAttrs {
    const TYPE: ArtifactType = TYPE;
    const ARRAYS: &'static [ArrayDoc] = &[
        ArrayDoc {
            name: "volume",
            dtype: "float32",
            dims: &["t", "z", "y", "x"],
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

/// Writes a truth artifact.
pub fn write(
    w: &mut ArtifactWriter,
    volume: &Array4<f32>,
    time: &[f64],
    attrs: &TruthAttrs,
) -> Result<(), StageError> {
    w.array("volume", &["t", "z", "y", "x"], volume.view().into_dyn())?;
    write_vec(w, "time", "t", time)?;
    write_attrs(w, attrs)
}

/// A truth artifact opened for reading.
#[derive(Debug, Clone)]
pub struct Truth<'a> {
    /// Attributes.
    pub attrs: TruthAttrs,
    artifact: &'a ArtifactReader,
}

impl<'a> Truth<'a> {
    /// Opens a truth artifact (reads its attributes).
    pub fn open(artifact: &'a ArtifactReader) -> Result<Self, StageError> {
        Ok(Self {
            attrs: read_attrs(artifact)?,
            artifact,
        })
    }

    /// The attenuation volumes `[t, z, y, x]`.
    pub fn volume(&self) -> Result<Array4<f32>, StageError> {
        read_array::<f32, Ix4>(self.artifact, "volume")
    }

    /// Frame times.
    pub fn time(&self) -> Result<Vec<f64>, StageError> {
        read_vec(self.artifact, "time")
    }

    /// The artifact.
    pub fn artifact(&self) -> &'a ArtifactReader {
        self.artifact
    }
}
