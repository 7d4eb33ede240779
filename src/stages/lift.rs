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

use ndarray::{Array4, Axis, Ix3};
use sdt_volume::{Interpolation, LiftParams, LiftedSequence, lift};
use serde::{Deserialize, Serialize};

use super::common::{
    FramesInfo, attr, copy_attrs, failed, param_error, read, read_vec, sequence_from_frames,
    write_vec, write3, write4,
};
use crate::stage::{Arity, InputSlot, ParamError, Stage, StageContext, StageError};

/// The `lift` kind.
pub struct Lift;

/// Parameters of `lift`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiftConfig {
    /// Voxels along each axis unless `nx`/`ny`/`nz` override it (default 64, allowed 1..=4096).
    #[serde(default = "default_size")]
    pub size: usize,
    /// Voxels along x.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nx: Option<usize>,
    /// Voxels along y.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ny: Option<usize>,
    /// Voxels along z.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nz: Option<usize>,
    /// `"pchip"` (default) or `"linear"`.
    #[serde(default = "default_interp")]
    pub interpolation: Interpolation,
    /// Radial nodes of the lifted profile per frame cell (default 4, allowed 1..=64).
    #[serde(default = "default_oversample")]
    pub radial_oversample: usize,
    /// Sub-samples per voxel along x and y when materialising (default 3, allowed 1..=16).
    #[serde(default = "default_supersample")]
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

/// Writes a lazy volume: `profile`, `time`, grid attributes and, if asked, the voxels of every
/// frame (`voxels(t)`).
pub(super) fn write_volume(
    ctx: &mut StageContext<'_>,
    seq: &LiftedSequence,
    times: &[f64],
    materialize: bool,
    voxels: impl Fn(usize) -> Result<ndarray::Array3<f32>, StageError> + Sync,
) -> Result<(), StageError> {
    write3(ctx, "profile", ["t", "z", "r_node"], &seq.profiles)?;
    write_vec(ctx, "time", "t", times)?;
    ctx.output
        .attr("grid", seq.grid)?
        .attr("radius", seq.radius)?
        .attr("dr", seq.dr)?
        .attr("supersample", seq.supersample)?;
    if materialize {
        let g = seq.grid;
        let mut vol = Array4::<f32>::zeros((seq.num_frames(), g.nz, g.ny, g.nx));
        for (t, mut v) in vol.axis_iter_mut(Axis(0)).enumerate() {
            if ctx.is_cancelled() {
                return Err(StageError::Cancelled);
            }
            v.assign(&voxels(t)?);
        }
        write4(ctx, "volume", ["t", "z", "y", "x"], &vol)?;
    }
    Ok(())
}

/// Rebuilds the lazy volume of a `lift`/`perturb` artifact.
pub fn read_lifted(a: &crate::artifact::ArtifactReader) -> Result<LiftedSequence, StageError> {
    let profile = read::<f32, Ix3>(a, "profile")?;
    LiftedSequence::from_profiles(
        attr(a, "grid")?,
        profile,
        attr(a, "radius")?,
        attr(a, "supersample")?,
    )
    .map_err(|e| failed(&format!("input {}", a.provenance().node), e))
}

impl Stage for Lift {
    type Config = LiftConfig;
    const KIND: &'static str = "lift";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "revolves 2D frames [t, z, r] into lazy 3D volumes on a [t, z, y, x] grid";

    fn inputs(&self) -> &'static [InputSlot] {
        &[InputSlot {
            name: "frames",
            arity: Arity::One,
            required: true,
            accepts: &["simulate", "import"],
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
        if !input.has_array("density") {
            return Err(StageError::failed(format!(
                "input {} has no `density` array: `lift` takes 2D frames [t, z, r]",
                input.provenance().node
            )));
        }
        let density = read::<f32, Ix3>(input, "density")?;
        let r = read_vec(input, "r")?;
        let z = read_vec(input, "z")?;
        let times = read_vec(input, "time")?;
        let info: FramesInfo = attr(input, "frames")?;
        ctx.progress(0.0, "lifting");
        let seq = lift(
            density.view(),
            &r,
            &z,
            info.radius,
            info.height,
            &c.params(),
        )
        .map_err(|e| failed("lift failed", e))?;
        let sequence = sequence_from_frames(bound, ctx);
        write_volume(ctx, &seq, &times, c.materialize, |t| Ok(seq.materialize(t)))?;
        copy_attrs(ctx, input, &["frames", "physical"])?;
        ctx.output
            .attr("sequence", sequence)?
            .attr("variant", "identity")?
            .attr("perturbations", Vec::<sdt_volume::FramePerturbation>::new())?;
        Ok(())
    }
}
