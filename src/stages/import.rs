//! `import`: bring-your-own data. Reads 2D frames `[t, z, r]` or 3D volumes `[t, z, y, x]` of
//! density from a `.npy` file or a Zarr array, with declared spacing, validates them
//! (`sdt_volume::validate_frames` / `validate_volumes`) and writes a frames artifact (for `lift`)
//! or a voxel-volume artifact (for `project`).
//!
//! ```toml
//! [stages.flash]
//! kind = "import"
//! params = { path = "data/flash_rt.npy", layout = "frames", radius = 1.0, height = 4.0, dt = 0.1 }
//!
//! [stages.athena]
//! kind = "import"
//! params = { path = "data/athena.zarr", array = "rho", layout = "volumes", spacing = [0.05, 0.05, 0.05] }
//! ```
//! Parameters: `path` (a `.npy` file, or a Zarr v3 array directory; with `array`, the array of
//! that name inside a Zarr group), `layout` (`"frames"` or `"volumes"`), for frames `radius` and
//! `height` (cells are uniform: `r_j = (j + ½)·R/nr`, `z_k = (k + ½)·H/nz`), for volumes `spacing =
//! [dz, dy, dx]` and `z0` (bottom, default 0), `times` (explicit frame times) or `dt` (times
//! `t·dt`, default 1), `physical` (`{ gravity, atwood, amplitude }`, recorded as metadata) and
//! `interface_height` (default mid-height). `float32` and `float64` data are accepted.
//!
//! The node's key includes the blake3 digest of the data (`source_digest`, filled in when
//! planning), so editing the file re-runs the import and everything downstream of it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use ndarray::{Array3, Array4, ArrayD, Ix3, Ix4, IxDyn};
use sdt_volume::{VolumeGrid, validate_frames, validate_volumes};
use serde::{Deserialize, Serialize};

use crate::schema::frames::{Frames, FramesAttrs, ImportSource};
use crate::schema::volume::VolumeAttrs;
use crate::schema::{self, SequenceRecord};
use crate::schema::{FramesInfo, PhysicalParams};
use crate::stage::{ArtifactType, ParamError, Stage, StageContext, StageError};

/// The `import` kind.
pub struct Import;

/// What the data holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// 2D axisymmetric frames `[t, z, r]`.
    Frames,
    /// 3D volumes `[t, z, y, x]`.
    Volumes,
}

/// Parameters of `import`.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ImportConfig {
    /// A `.npy` file or a Zarr array (or group, with `array`).
    pub path: PathBuf,
    /// The array inside a Zarr group.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub array: Option<String>,
    /// `"frames"` or `"volumes"`.
    pub layout: Layout,
    /// Frames: the radius R of the domain.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub radius: Option<f64>,
    /// Frames: the height of the domain.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub height: Option<f64>,
    /// Volumes: voxel spacing `[dz, dy, dx]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spacing: Option<[f64; 3]>,
    /// Volumes: bottom of the grid (default 0).
    #[serde(default)]
    pub z0: f64,
    /// Frame times (default `t·dt`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub times: Option<Vec<f64>>,
    /// Time between frames when `times` is not given (default 1).
    #[serde(default = "one")]
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub dt: f64,
    /// (g, A, a0) of the data, recorded as metadata (default zeros: unknown).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physical: Option<PhysicalParams>,
    /// Height of the unperturbed interface (default mid-height).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interface_height: Option<f64>,
    /// blake3 of the data, filled in when planning (any value given is replaced).
    #[serde(default)]
    pub source_digest: String,
}

fn one() -> f64 {
    1.0
}

fn bad(parameter: &str, message: String) -> ParamError {
    ParamError::new(parameter, message)
}

/// The files that make up the data, in a fixed order.
fn data_files(path: &Path) -> std::io::Result<Vec<PathBuf>> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut out = Vec::new();
    let mut stack = vec![path.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir)? {
            let p = e?.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// blake3 over every file's relative name, length and bytes.
fn digest_data(path: &Path) -> std::io::Result<String> {
    let mut h = blake3::Hasher::new();
    for f in data_files(path)? {
        let rel = f
            .strip_prefix(path)
            .unwrap_or(&f)
            .to_string_lossy()
            .into_owned();
        let bytes = std::fs::read(&f)?;
        h.update(&(rel.len() as u64).to_le_bytes());
        h.update(rel.as_bytes());
        h.update(&(bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    Ok(h.finalize().to_hex().to_string())
}

/// What the data files may be, for messages.
const ALLOWED_DATA: &str =
    "allowed: a float32 or float64 `.npy` file, or a Zarr v3 array (`array` names one in a group)";

/// The `path` parameter rejected with a reason.
fn bad_path(path: &Path, why: impl std::fmt::Display) -> StageError {
    StageError::bad_parameter(
        "path",
        format!(
            "path = {:?} {why}; {ALLOWED_DATA}",
            path.display().to_string()
        ),
    )
}

fn read_npy(path: &Path) -> Result<ArrayD<f32>, StageError> {
    use ndarray_npy::ReadNpyExt;
    let open = || {
        std::fs::File::open(path)
            .map_err(|e| StageError::io(format!("reading {}", path.display()), e))
    };
    match ArrayD::<f32>::read_npy(open()?) {
        Ok(a) => Ok(a),
        Err(_) => ArrayD::<f64>::read_npy(open()?)
            .map(|a| a.mapv(|v| v as f32))
            .map_err(|e| {
                bad_path(
                    path,
                    format_args!("is not a float32 or float64 .npy file ({e})"),
                )
            }),
    }
}

fn read_zarr(path: &Path, array: Option<&str>) -> Result<ArrayD<f32>, StageError> {
    let store = Arc::new(
        zarrs::filesystem::FilesystemStore::new(path)
            .map_err(|e| bad_path(path, format_args!("cannot be opened as a Zarr store ({e})")))?,
    );
    let node = array.map_or("/".to_string(), |a| {
        format!("/{}", a.trim_start_matches('/'))
    });
    let a = zarrs::array::Array::open(store, &node).map_err(|e| match array {
        Some(name) => StageError::bad_parameter(
            "array",
            format!(
                "array = {name:?} is no Zarr array in {} ({e}); allowed: the path of an array \
                 inside the group",
                path.display()
            ),
        ),
        None => bad_path(path, format_args!("holds no Zarr array ({e})")),
    })?;
    let shape: Vec<usize> = a.shape().iter().map(|&s| s as usize).collect();
    let all = a.subset_all();
    let v: Vec<f32> = match a.retrieve_array_subset::<Vec<f32>>(&all) {
        Ok(v) => v,
        Err(_) => a
            .retrieve_array_subset::<Vec<f64>>(&all)
            .map_err(|e| {
                bad_path(
                    path,
                    format_args!("is not a float32 or float64 array ({e})"),
                )
            })?
            .into_iter()
            .map(|x| x as f32)
            .collect(),
    };
    ArrayD::from_shape_vec(IxDyn(&shape), v).map_err(|e| StageError::failed(e.to_string()))
}

/// Data the domain crate rejected: densities (not finite, negative, an empty axis) are the
/// file's fault (`path`), a voxel spacing is `spacing`'s.
fn bad_data(path: &Path, e: sdt_volume::VolumeError) -> StageError {
    match e {
        sdt_volume::VolumeError::Param(p) => StageError::bad_parameter(
            "spacing",
            format!("spacing: {p}; allowed: [dz, dy, dx], each finite and > 0"),
        ),
        e => StageError::bad_parameter(
            "path",
            format!(
                "the data at path = {:?} are not densities: {e}; allowed: finite values ≥ 0 on \
                 non-empty axes",
                path.display().to_string()
            ),
        ),
    }
}

/// The array's shape, for messages.
fn shape_of(data: &ArrayD<f32>) -> String {
    format!("{:?}", data.shape())
}

impl Stage for Import {
    type Config = ImportConfig;
    const KIND: &'static str = "import";
    const OUTPUTS: &'static [ArtifactType] = &[schema::frames::TYPE, schema::volume::TYPE];
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "reads your own 2D frames [t, z, r] or 3D volumes [t, z, y, x] from .npy or Zarr";

    fn validate(&self, c: &ImportConfig) -> Result<(), ParamError> {
        if !c.path.exists() {
            return Err(bad(
                "path",
                format!("path = {:?} does not exist", c.path.display().to_string()),
            ));
        }
        match c.layout {
            Layout::Frames => {
                for (name, v) in [("radius", c.radius), ("height", c.height)] {
                    match v {
                        None => {
                            return Err(bad(
                                name,
                                format!(
                                    "layout = \"frames\" needs `{name}` (the domain's extent, > 0)"
                                ),
                            ));
                        }
                        Some(x) if !(x.is_finite() && x > 0.0) => {
                            return Err(bad(name, format!("{name} = {x} must be finite and > 0")));
                        }
                        Some(_) => {}
                    }
                }
            }
            Layout::Volumes => match c.spacing {
                None => {
                    return Err(bad(
                        "spacing",
                        "layout = \"volumes\" needs `spacing = [dz, dy, dx]`".into(),
                    ));
                }
                Some(s) if s.iter().any(|d| !(d.is_finite() && *d > 0.0)) => {
                    return Err(bad(
                        "spacing",
                        format!("spacing = {s:?}: every entry must be finite and > 0"),
                    ));
                }
                Some(_) => {}
            },
        }
        if !(c.dt.is_finite() && c.dt > 0.0) {
            return Err(bad("dt", format!("dt = {} must be finite and > 0", c.dt)));
        }
        if let Some(t) = &c.times
            && t.windows(2).any(|w| !(w[1] > w[0]))
        {
            return Err(bad("times", "times must be strictly increasing".into()));
        }
        Ok(())
    }

    fn output(&self, c: &ImportConfig) -> ArtifactType {
        match c.layout {
            Layout::Frames => schema::frames::TYPE,
            Layout::Volumes => schema::volume::TYPE,
        }
    }

    fn resolve(&self, c: &mut ImportConfig) -> Result<(), ParamError> {
        c.source_digest = digest_data(&c.path)
            .map_err(|e| bad("path", format!("reading {}: {e}", c.path.display())))?;
        Ok(())
    }

    fn run(&self, c: &ImportConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let is_npy = c.path.extension().is_some_and(|e| e == "npy");
        let data = if is_npy {
            read_npy(&c.path)
        } else {
            read_zarr(&c.path, c.array.as_deref())
        }?;
        if digest_data(&c.path).ok().as_deref() != Some(c.source_digest.as_str()) {
            return Err(StageError::failed(format!(
                "{} changed after planning; plan again",
                c.path.display()
            )));
        }
        let nt = data.shape().first().copied().unwrap_or(0);
        let times: Vec<f64> = match &c.times {
            Some(t) if t.len() != nt => {
                return Err(StageError::bad_parameter(
                    "times",
                    format!(
                        "times has {} entries, but the data at {} have {nt} frames: allowed {nt} \
                         strictly increasing times",
                        t.len(),
                        c.path.display()
                    ),
                ));
            }
            Some(t) => t.clone(),
            None => (0..nt).map(|t| t as f64 * c.dt).collect(),
        };
        let physical = c.physical.unwrap_or(PhysicalParams {
            gravity: 0.0,
            atwood: 0.0,
            amplitude: 0.0,
        });
        let sequence = SequenceRecord::own(ctx.node, ctx.coords);
        let source = Some(ImportSource {
            path: c.path.clone(),
            digest: c.source_digest.clone(),
        });
        match c.layout {
            Layout::Frames => {
                let shape = shape_of(&data);
                let frames: Array3<f32> = data.into_dimensionality::<Ix3>().map_err(|_| {
                    StageError::bad_parameter(
                        "layout",
                        format!(
                            "layout = \"frames\" needs a 3-D array [t, z, r], but the data at {} \
                             have shape {shape}; allowed: \"frames\" for [t, z, r], \"volumes\" \
                             for [t, z, y, x]",
                            c.path.display()
                        ),
                    )
                })?;
                let (_, nz, nr) = frames.dim();
                let (radius, height) = (c.radius.unwrap_or(1.0), c.height.unwrap_or(1.0));
                let r: Vec<f64> = (0..nr)
                    .map(|j| (j as f64 + 0.5) * radius / nr as f64)
                    .collect();
                let z: Vec<f64> = (0..nz)
                    .map(|k| (k as f64 + 0.5) * height / nz as f64)
                    .collect();
                validate_frames(frames.view(), &r, &z, radius, height)
                    .map_err(|e| bad_data(&c.path, e))?;
                let (lo, hi) = frames
                    .iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                        (a.min(v), b.max(v))
                    });
                let attrs = FramesAttrs {
                    frames: FramesInfo {
                        radius,
                        height,
                        geometry: "cylindrical".into(),
                        rho_light: f64::from(lo),
                        rho_heavy: f64::from(hi),
                        interface_height: c.interface_height.unwrap_or(height / 2.0),
                    },
                    physical,
                    sequence,
                    simulation: None,
                    diagnostics: None,
                    source,
                };
                Frames {
                    attrs,
                    density: frames,
                    heavy_fraction: None,
                    velocity: None,
                    r,
                    z,
                    time: times,
                }
                .write(ctx.output)?;
            }
            Layout::Volumes => {
                let shape = shape_of(&data);
                let vol: Array4<f32> = data.into_dimensionality::<Ix4>().map_err(|_| {
                    StageError::bad_parameter(
                        "layout",
                        format!(
                            "layout = \"volumes\" needs a 4-D array [t, z, y, x], but the data at \
                             {} have shape {shape}; allowed: \"frames\" for [t, z, r], \
                             \"volumes\" for [t, z, y, x]",
                            c.path.display()
                        ),
                    )
                })?;
                let s = c.spacing.unwrap_or([1.0; 3]);
                validate_volumes(vol.view(), s).map_err(|e| bad_data(&c.path, e))?;
                let (_, nz, ny, nx) = vol.dim();
                let grid = VolumeGrid {
                    nx,
                    ny,
                    nz,
                    dx: s[2],
                    dy: s[1],
                    dz: s[0],
                    z0: c.z0,
                };
                let height = nz as f64 * s[0];
                let radius = nx as f64 * s[2] / 2.0;
                let attrs = VolumeAttrs {
                    grid,
                    radius,
                    dr: None,
                    supersample: None,
                    variant: "imported".into(),
                    perturbations: Vec::new(),
                    perturb_params: None,
                    frames: Some(FramesInfo {
                        radius,
                        height,
                        geometry: "volume".into(),
                        rho_light: 0.0,
                        rho_heavy: 0.0,
                        interface_height: c.interface_height.unwrap_or(c.z0 + height / 2.0),
                    }),
                    physical: Some(physical),
                    sequence,
                    source,
                };
                schema::volume::write_voxels(ctx.output, &vol, &times, &attrs)?;
            }
        }
        Ok(())
    }
}
