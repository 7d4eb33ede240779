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

use ndarray::{Array4, Axis};
use sdt_volume::{FramePerturbation, VolumeGrid};
use sdt_xray::{
    FrameRecord, NoiseModel, Output, ProjectParams, ProjectionPath, ProjectionRecord,
    VolumeProjector, apply_detector, project_scene, stream_seed,
};

use super::common::{failed, param_error};
use crate::schema;
use crate::schema::Region;
use crate::schema::projections::{ProjectionsAttrs, REGION_SCALE};
use crate::schema::volume::Volume;
use crate::stage::{Arity, ArtifactType, InputSlot, ParamError, Stage, StageContext, StageError};

/// The `project` kind.
pub struct Project;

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
fn project_lazy(input: &Volume<'_>, p: &ProjectParams, seed: u64) -> Result<Projected, StageError> {
    let seq = input.lifted()?;
    let perts = &input.attrs.perturbations;
    let clean = ProjectParams {
        noise: NoiseModel::None,
        blur: 0.0,
        output: Output::LineIntegral,
        ..p.clone()
    };
    let (proj, record) =
        project_scene(&seq, perts, &clean, seed).map_err(|e| failed("projection failed", e))?;
    Ok((proj, record, seq.grid, seq.radius, regions(perts)))
}

/// Noise-free line integrals of imported voxels `volume [t, z, y, x]` (Joseph's method).
fn project_voxels(
    input: &Volume<'_>,
    p: &ProjectParams,
    seed: u64,
) -> Result<(Array4<f32>, ProjectionRecord, VolumeGrid, f64), StageError> {
    let grid = input.attrs.grid;
    let radius = input.attrs.radius;
    let vol = input.voxels()?;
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
    const OUTPUTS: &'static [ArtifactType] = &[schema::projections::TYPE];
    const VERSION: u32 = 1;
    const SEEDED: bool = true;
    const SUMMARY: &'static str = "radiographs [t, view, v, u]: parallel or cone beam, noise, skipping work a scene does not need";

    fn inputs(&self) -> &'static [InputSlot] {
        &[InputSlot {
            name: "volume",
            arity: Arity::One,
            required: true,
            accepts: &[schema::volume::TYPE],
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
        let artifact = ctx.input("volume")?;
        let input = Volume::open(artifact)?;
        let times = input.time()?;
        ctx.progress(0.0, "projecting");
        let (clean, mut record, grid, radius, regions) = if input.is_lazy() {
            project_lazy(&input, p, ctx.seed)?
        } else if input.has_voxels() {
            let (c, r, g, rad) = project_voxels(&input, p, ctx.seed)?;
            (c, r, g, rad, Vec::new())
        } else {
            return Err(StageError::failed(format!(
                "input {} has neither `profile` nor `volume`",
                artifact.provenance().node
            )));
        };
        let noisy_out = if noisy(p) {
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
            Some(out)
        } else {
            None
        };
        let angles: Vec<f64> = record.geometry.angles().to_vec();
        let interface_height = input
            .attrs
            .frames
            .as_ref()
            .map_or(grid.z_mid(), |f| f.interface_height);
        let attrs = ProjectionsAttrs {
            geometry: record.geometry.clone(),
            record,
            project_params: p.clone(),
            grid,
            radius,
            attenuation: p.attenuation,
            interface_height,
            regions,
            variant: Some(input.attrs.variant.clone()),
            frames: input.attrs.frames.clone(),
            physical: input.attrs.physical,
            sequence: input.attrs.sequence.clone().at(ctx.coords),
        };
        match &noisy_out {
            Some(out) => {
                schema::projections::write(ctx.output, out, Some(&clean), &angles, &times, &attrs)?
            }
            None => schema::projections::write(ctx.output, &clean, None, &angles, &times, &attrs)?,
        }
        Ok(())
    }
}
