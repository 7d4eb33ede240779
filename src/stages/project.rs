//! `project`: radiographs of every frame, `[t, view, v, u]` (`sdt_xray::project_scene`).
//!
//! ```toml
//! [stages.project]
//! kind = "project"
//! inputs = { volume = "perturb" }
//! params = { num_views = 72, noise = { model = "poisson", i0 = 1e5 } }
//! ```
//! Parameters are those of `sdt_xray::ProjectParams`: `geometry` (`"parallel"` or `"cone"`),
//! `num_views` (evenly over 360°) or `angles_deg`, `detector` (`nu`, `nv`, `du`, `dv`,
//! `offset_u`, `offset_v`, `v_centre`), `source_distance`, `detector_distance`, `attenuation` κ
//! (μ = κ·ρ), `noise` (`{ model = "poisson", i0 }` or `{ model = "gaussian", sigma }`), `blur`
//! (pixels), `output` (`"line_integral"` or `"intensity"`), `step`, `method` (`"auto"`,
//! `"ray_march"`, `"voxel"`), `seed`.
//!
//! Per frame the cheapest exact path is taken: a symmetric frame is one Abel projection copied to
//! every view, spheres are added by their analytic chords, other perturbations are ray-marched
//! over their support only; no 3D volume is built unless `method = "voxel"` or the input is an
//! imported voxel volume. With noise, blur or intensity output the noise-free line integrals are
//! kept as `projections_clean`. See `docs/artifacts.md`, "projections".

use ndarray::{Array4, Axis, Ix4};
use sdt_volume::{FramePerturbation, VolumeGrid};
use sdt_xray::{
    FrameRecord, NoiseModel, Output, ProjectParams, ProjectionPath, ProjectionRecord,
    VolumeProjector, apply_detector, project_scene, stream_seed,
};
use serde::Serialize;

use super::common::{
    FramesInfo, SequenceInfo, attr, copy_attrs, failed, param_error, read, read_vec, sequence_id,
    write_vec, write4,
};
use super::lift::read_lifted;
use crate::artifact::ArtifactReader;
use crate::stage::{Arity, InputSlot, ParamError, Stage, StageContext, StageError};

/// The `project` kind.
pub struct Project;

/// The neighbourhood of an embedded perturbation, for region metrics (`sdt_field::Region`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Region {
    /// Centre `[x, y, z]`.
    pub centre: [f64; 3],
    /// Radius.
    pub radius: f64,
}

/// How much larger than a sphere its evaluation region is.
pub const REGION_SCALE: f64 = 1.5;

/// The distinct spheres of a sequence, as regions.
fn regions(perts: &[FramePerturbation]) -> Vec<Region> {
    let mut out: Vec<Region> = Vec::new();
    for s in perts.iter().flat_map(|p| &p.spheres) {
        let r = Region {
            centre: s.centre,
            radius: REGION_SCALE * s.radius,
        };
        if !out.contains(&r) {
            out.push(r);
        }
    }
    out
}

fn noisy(p: &ProjectParams) -> bool {
    p.noise != NoiseModel::None || p.blur > 0.0 || p.output == Output::Intensity
}

/// Noise-free line integrals, their record, the grid, the material radius and the regions.
type Projected = (Array4<f32>, ProjectionRecord, VolumeGrid, f64, Vec<Region>);

/// Noise-free line integrals of a lazy (lifted or perturbed) volume.
fn project_lazy(
    input: &ArtifactReader,
    p: &ProjectParams,
    seed: u64,
) -> Result<Projected, StageError> {
    let seq = read_lifted(input)?;
    let perts: Vec<FramePerturbation> = attr(input, "perturbations")?;
    let clean = ProjectParams {
        noise: NoiseModel::None,
        blur: 0.0,
        output: Output::LineIntegral,
        ..p.clone()
    };
    let (proj, record) =
        project_scene(&seq, &perts, &clean, seed).map_err(|e| failed("projection failed", e))?;
    Ok((proj, record, seq.grid, seq.radius, regions(&perts)))
}

/// Noise-free line integrals of imported voxels `volume [t, z, y, x]` (Joseph's method).
fn project_voxels(
    input: &ArtifactReader,
    p: &ProjectParams,
    seed: u64,
) -> Result<(Array4<f32>, ProjectionRecord, VolumeGrid, f64), StageError> {
    let grid: VolumeGrid = attr(input, "grid")?;
    let radius: f64 = attr(input, "radius")?;
    let vol = read::<f32, Ix4>(input, "volume")?;
    let geometry = p.geometry(&grid).map_err(|e| failed("bad geometry", e))?;
    let a = VolumeProjector::new(grid, &geometry).map_err(|e| failed("projector", e))?;
    let [nviews, nv, nu] = geometry.shape();
    let nt = vol.len_of(Axis(0));
    let mut out = Array4::<f32>::zeros((nt, nviews, nv, nu));
    let kappa = p.attenuation as f32;
    for (t, mut o) in out.outer_iter_mut().enumerate() {
        let frame = vol.index_axis(Axis(0), t);
        let x = frame.as_standard_layout();
        let y = a.project(x.as_slice().expect("standard layout"));
        for (d, s) in o.iter_mut().zip(y) {
            *d = s * kappa;
        }
    }
    let record = ProjectionRecord {
        angles_deg: geometry.angles().iter().map(|a| a.to_degrees()).collect(),
        geometry,
        attenuation: p.attenuation,
        output: Output::LineIntegral,
        step: p.step_on(&grid),
        seed: seed ^ p.seed,
        frames: (0..nt)
            .map(|t| FrameRecord {
                frame: t,
                path: ProjectionPath::Voxel,
                marched_segments: 0,
                noise: None,
            })
            .collect(),
    };
    Ok((out, record, grid, radius))
}

impl Stage for Project {
    type Config = ProjectParams;
    const KIND: &'static str = "project";
    const VERSION: u32 = 1;
    const SEEDED: bool = true;
    const SUMMARY: &'static str = "radiographs [t, view, v, u]: parallel or cone beam, noise, skipping work a scene does not need";

    fn inputs(&self) -> &'static [InputSlot] {
        &[InputSlot {
            name: "volume",
            arity: Arity::One,
            required: true,
            accepts: &["lift", "perturb", "import"],
            doc: "a lazy volume (lift, perturb) or imported voxels [t, z, y, x]",
        }]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &["projections", "angles", "time"]
    }

    fn validate(&self, p: &ProjectParams) -> Result<(), ParamError> {
        p.validate().map_err(|e| param_error(&e.parameter, &e))
    }

    fn run(&self, p: &ProjectParams, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let input = ctx.input("volume")?;
        let times = read_vec(input, "time")?;
        ctx.progress(0.0, "projecting");
        let (clean, mut record, grid, radius, regions) = if input.has_array("profile") {
            project_lazy(input, p, ctx.seed)?
        } else if input.has_array("volume") {
            let (c, r, g, rad) = project_voxels(input, p, ctx.seed)?;
            (c, r, g, rad, Vec::new())
        } else {
            return Err(StageError::failed(format!(
                "input {} has neither `profile` nor `volume`",
                input.provenance().node
            )));
        };
        let dims = ["t", "view", "v", "u"];
        if noisy(p) {
            let mut out = clean.clone();
            let (_, _, nv, nu) = out.dim();
            for (t, mut frame) in out.outer_iter_mut().enumerate() {
                let buf = frame.as_slice_mut().expect("fresh arrays are contiguous");
                let rec = apply_detector(
                    buf,
                    nv,
                    nu,
                    p.noise,
                    p.blur,
                    p.output,
                    stream_seed(record.seed, t as u64),
                );
                record.frames[t].noise = Some(rec);
            }
            record.output = p.output;
            write4(ctx, "projections", dims, &out)?;
            write4(ctx, "projections_clean", dims, &clean)?;
        } else {
            write4(ctx, "projections", dims, &clean)?;
        }
        let angles: Vec<f64> = record.geometry.angles().to_vec();
        write_vec(ctx, "angles", "view", &angles)?;
        write_vec(ctx, "time", "t", &times)?;
        let mut sequence: SequenceInfo = attr(input, "sequence")?;
        sequence.id = sequence_id(ctx.coords);
        let interface_height = attr::<FramesInfo>(input, "frames")
            .map(|f| f.interface_height)
            .unwrap_or(grid.z_mid());
        copy_attrs(ctx, input, &["frames", "physical", "variant"])?;
        ctx.output
            .attr("geometry", &record.geometry)?
            .attr("record", &record)?
            .attr("project_params", p)?
            .attr("grid", grid)?
            .attr("radius", radius)?
            .attr("attenuation", p.attenuation)?
            .attr("interface_height", interface_height)?
            .attr("regions", regions)?
            .attr("sequence", sequence)?;
        Ok(())
    }
}
