//! `frames`: 2D (r, z) frames of a sequence, `[t, z, r]` (`simulate`, `import` with
//! `layout = "frames"`).

use ndarray::{Array3, Ix3};
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use super::common::{
    FramesInfo, PhysicalParams, SequenceRecord, read_array, read_attrs, read_optional, read_vec,
    write_attrs, write_vec,
};
use super::{ArrayDoc, ArtifactType, Attributes};
use sdt_engine::artifact::{ArtifactReader, ArtifactWriter};
use sdt_engine::stage::StageError;

/// The artifact type.
pub const TYPE: ArtifactType = ArtifactType::new("frames");

/// Where imported data came from (attribute `source` of `import` artifacts).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImportSource {
    /// The file read.
    pub path: std::path::PathBuf,
    /// The blake3 of its data.
    pub digest: String,
}

/// The content attributes of a frames artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FramesAttrs {
    /// The domain and the two fluids.
    pub frames: FramesInfo,
    /// (g, A, a0).
    pub physical: PhysicalParams,
    /// The sequence.
    pub sequence: SequenceRecord,
    /// `simulate`: every parameter and derived quantity (`sdt_hydro::Simulation::attributes`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulation: Option<Json>,
    /// `simulate`: one object per frame (time, bubble and spike heights, mixing width, mass,
    /// energy).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<Json>,
    /// `import`: the file and its digest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<ImportSource>,
}

impl Attributes for FramesAttrs {
    const TYPE: ArtifactType = TYPE;
    const ARRAYS: &'static [ArrayDoc] = &[
        ArrayDoc {
            name: "density",
            dtype: "float32",
            dims: &["t", "z", "r"],
            always: true,
        },
        ArrayDoc {
            name: "heavy_fraction",
            dtype: "float32",
            dims: &["t", "z", "r"],
            always: false,
        },
        ArrayDoc {
            name: "velocity_r",
            dtype: "float32",
            dims: &["t", "z", "r"],
            always: false,
        },
        ArrayDoc {
            name: "velocity_z",
            dtype: "float32",
            dims: &["t", "z", "r"],
            always: false,
        },
        ArrayDoc {
            name: "r",
            dtype: "float64",
            dims: &["r"],
            always: true,
        },
        ArrayDoc {
            name: "z",
            dtype: "float64",
            dims: &["z"],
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

/// A frames artifact in memory.
#[derive(Debug, Clone)]
pub struct Frames {
    /// Attributes.
    pub attrs: FramesAttrs,
    /// Density at cell centres `[t, z, r]`.
    pub density: Array3<f32>,
    /// Heavy-fluid mass fraction `[t, z, r]`, when known.
    pub heavy_fraction: Option<Array3<f32>>,
    /// Radial and axial velocity `[t, z, r]`, when kept.
    pub velocity: Option<(Array3<f32>, Array3<f32>)>,
    /// Cell-centre radii.
    pub r: Vec<f64>,
    /// Cell-centre heights.
    pub z: Vec<f64>,
    /// Frame times.
    pub time: Vec<f64>,
}

const DIMS: [&str; 3] = ["t", "z", "r"];

impl Frames {
    /// Writes the artifact.
    pub fn write(&self, w: &mut ArtifactWriter) -> Result<(), StageError> {
        w.array("density", &DIMS, self.density.view().into_dyn())?;
        if let Some(h) = &self.heavy_fraction {
            w.array("heavy_fraction", &DIMS, h.view().into_dyn())?;
        }
        if let Some((vr, vz)) = &self.velocity {
            w.array("velocity_r", &DIMS, vr.view().into_dyn())?;
            w.array("velocity_z", &DIMS, vz.view().into_dyn())?;
        }
        write_vec(w, "r", "r", &self.r)?;
        write_vec(w, "z", "z", &self.z)?;
        write_vec(w, "time", "t", &self.time)?;
        write_attrs(w, &self.attrs)
    }

    /// Reads the attributes only.
    pub fn attrs(a: &ArtifactReader) -> Result<FramesAttrs, StageError> {
        read_attrs(a)
    }

    /// Reads the frame times only.
    pub fn time(a: &ArtifactReader) -> Result<Vec<f64>, StageError> {
        read_vec(a, "time")
    }

    /// Reads the attributes, the density and the coordinates only (no heavy fraction or
    /// velocities), for looking at the frames.
    pub fn read_density(a: &ArtifactReader) -> Result<Self, StageError> {
        Ok(Self {
            attrs: read_attrs(a)?,
            density: read_array(a, "density")?,
            heavy_fraction: None,
            velocity: None,
            r: read_vec(a, "r")?,
            z: read_vec(a, "z")?,
            time: read_vec(a, "time")?,
        })
    }

    /// Reads the whole artifact.
    pub fn read(a: &ArtifactReader) -> Result<Self, StageError> {
        let velocity = match (
            read_optional::<f32, Ix3>(a, "velocity_r")?,
            read_optional::<f32, Ix3>(a, "velocity_z")?,
        ) {
            (Some(vr), Some(vz)) => Some((vr, vz)),
            _ => None,
        };
        Ok(Self {
            attrs: read_attrs(a)?,
            density: read_array(a, "density")?,
            heavy_fraction: read_optional(a, "heavy_fraction")?,
            velocity,
            r: read_vec(a, "r")?,
            z: read_vec(a, "z")?,
            time: read_vec(a, "time")?,
        })
    }
}
