//! `lift`: revolves each 2D frame `S_t(r, z)` around the axis into a lazy 3D volume on a
//! `[t, z, y, x]` grid (`sdt_volume::lift`).
//!
//! ```toml
//! [stages.lift]
//! kind = "lift"
//! inputs = { frames = "simulate" }
//! params = { size = 64 }       # or nx, ny, nz; interpolation = "pchip" | "linear"
//! ```
//! The artifact keeps the radial profile per frame on the grid's z rows (`profile`
//! `[t, z, r_node]`), which is exactly the lifted field: a consumer that needs only projections of
//! a symmetric scene never builds voxels. `materialize = true` also stores the voxels `volume`
//! `[t, z, y, x]`. See `docs/artifacts.md`, "volume".

use ndarray::{Array4, Axis};
use sdt_volume::{Interpolation, LiftParams, LiftedSequence, lift};
use serde::{Deserialize, Serialize};

use super::common::{failed, param_error};
use crate::schema;
use crate::schema::SequenceRecord;
use crate::schema::frames::Frames;
use crate::schema::volume::VolumeAttrs;
use crate::stage::{Arity, ArtifactType, InputSlot, ParamError, Stage, StageContext, StageError};

/// The `lift` kind.
pub struct Lift;

/// Parameters of `lift`.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LiftConfig {
    /// Voxels along each axis unless `nx`/`ny`/`nz` override it (default 64, allowed 1..=4096).
    #[serde(default = "default_size")]
    #[schemars(range(min = 1, max = 4096))]
    pub size: usize,
    /// Voxels along x.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 1, max = 4096))]
    pub nx: Option<usize>,
    /// Voxels along y.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 1, max = 4096))]
    pub ny: Option<usize>,
    /// Voxels along z.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 1, max = 4096))]
    pub nz: Option<usize>,
    /// `"pchip"` (default) or `"linear"`.
    #[serde(default = "default_interp")]
    pub interpolation: Interpolation,
    /// Radial nodes of the lifted profile per frame cell (default 4, allowed 1..=64).
    #[serde(default = "default_oversample")]
    #[schemars(range(min = 1, max = 64))]
    pub radial_oversample: usize,
    /// Sub-samples per voxel along x and y when materialising (default 3, allowed 1..=16).
    #[serde(default = "default_supersample")]
    #[schemars(range(min = 1, max = 16))]
    pub supersample: usize,
    /// Also store the voxels (default false).
    #[serde(default)]
    pub materialize: bool,
}

fn default_size() -> usize {
    LiftParams::default().size
}
fn default_interp() -> Interpolation {
    LiftParams::default().interpolation
}
fn default_oversample() -> usize {
    LiftParams::default().radial_oversample
}
fn default_supersample() -> usize {
    LiftParams::default().supersample
}

impl LiftConfig {
    fn params(&self) -> LiftParams {
        LiftParams {
            size: self.size,
            nx: self.nx,
            ny: self.ny,
            nz: self.nz,
            interpolation: self.interpolation,
            radial_oversample: self.radial_oversample,
            supersample: self.supersample,
        }
    }
}

/// Writes a lazy volume (`lift`, `perturb`): its profile, times and attributes and, if asked, the
/// voxels of every frame (`voxels(t)`).
pub(super) fn write_volume(
    ctx: &mut StageContext<'_>,
    seq: &LiftedSequence,
    times: &[f64],
    materialize: bool,
    voxels: impl Fn(usize) -> Result<ndarray::Array3<f32>, StageError> + Sync,
    attrs: &VolumeAttrs,
) -> Result<(), StageError> {
    let vol = if materialize {
        let g = seq.grid;
        let mut vol = Array4::<f32>::zeros((seq.num_frames(), g.nz, g.ny, g.nx));
        for (t, mut v) in vol.axis_iter_mut(Axis(0)).enumerate() {
            if ctx.is_cancelled() {
                return Err(StageError::Cancelled);
            }
            v.assign(&voxels(t)?);
        }
        Some(vol)
    } else {
        None
    };
    schema::volume::write_lazy(ctx.output, seq, times, vol.as_ref(), attrs)
}

/// The attributes of a lazy volume made from `seq`.
pub(super) fn lazy_attrs(seq: &LiftedSequence, sequence: SequenceRecord) -> VolumeAttrs {
    VolumeAttrs {
        grid: seq.grid,
        radius: seq.radius,
        dr: Some(seq.dr),
        supersample: Some(seq.supersample),
        variant: "identity".into(),
        perturbations: Vec::new(),
        perturb_params: None,
        frames: None,
        physical: None,
        sequence,
        source: None,
    }
}

impl Stage for Lift {
    type Config = LiftConfig;
    const KIND: &'static str = "lift";
    const OUTPUTS: &'static [ArtifactType] = &[schema::volume::TYPE];
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "revolves 2D frames [t, z, r] into lazy 3D volumes on a [t, z, y, x] grid";

    fn inputs(&self) -> &'static [InputSlot] {
        &[InputSlot {
            name: "frames",
            arity: Arity::One,
            required: true,
            accepts: &[schema::frames::TYPE],
            doc: "2D frames [t, z, r] (density, r, z, time)",
        }]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &["profile", "time"]
    }

    fn validate(&self, c: &LiftConfig) -> Result<(), ParamError> {
        c.params()
            .validate()
            .map_err(|e| param_error(&e.parameter, &e))
    }

    fn run(&self, c: &LiftConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let bound = ctx
            .inputs("frames")
            .first()
            .ok_or_else(|| StageError::failed("input `frames` is not bound"))?;
        let input = &bound.artifact;
        let frames = Frames::read(input)?;
        let info = &frames.attrs.frames;
        ctx.progress(0.0, "lifting");
        let seq = lift(
            frames.density.view(),
            &frames.r,
            &frames.z,
            info.radius,
            info.height,
            &c.params(),
        )
        .map_err(|e| failed("lift failed", e))?;
        let attrs = VolumeAttrs {
            frames: Some(frames.attrs.frames.clone()),
            physical: Some(frames.attrs.physical),
            ..lazy_attrs(&seq, SequenceRecord::from_frames(input, ctx.coords))
        };
        write_volume(
            ctx,
            &seq,
            &frames.time,
            c.materialize,
            |t| Ok(seq.materialize(t)),
            &attrs,
        )?;
        Ok(())
    }
}
