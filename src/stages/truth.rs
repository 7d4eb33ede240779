//! `truth`: the ground-truth attenuation volumes `μ = κ·ρ` of one sequence, made once from its
//! volume artifact and the κ of its projections, and read by every `evaluate` (and every
//! retraining: a change of the model never recomputes them).
//!
//! ```toml
//! [stages.truth]
//! kind = "truth"
//! inputs = { volume = "perturb", projections = "project" }
//! ```
//! It fans out with its inputs (one node per sequence). A lazy volume (`lift`, `perturb`: the
//! radial profile plus perturbation descriptions) is rebuilt voxel by voxel with
//! `sdt_volume::materialize_perturbed`, exactly as `project` saw it; a voxel volume (`import`) is
//! copied. The densities are multiplied by the projections' attenuation κ, so the truth is in
//! the units the fields reconstruct. It has no parameters:
//! ```
//! let t: toml::Table = toml::from_str("[stages.truth]\nkind = \"truth\"\nparams = {}").unwrap();
//! let _: sdt::stages::truth::TruthConfig = t["stages"]["truth"]["params"].clone().try_into().unwrap();
//! ```
//! The artifact (`docs/artifacts.md`, "truth") is `volume` `float32 [t, z, y, x]` and `time`,
//! with the embedded spheres (each with its own radius) for region metrics.

use ndarray::{Array4, s};
use sdt_volume::materialize_perturbed;
use serde::{Deserialize, Serialize};

use crate::schema;
use crate::schema::ArtifactRef;
use crate::schema::projections::Projections;
use crate::schema::truth::TruthAttrs;
use crate::schema::volume::Volume;
use crate::stage::{Arity, ArtifactType, InputSlot, Stage, StageContext, StageError};

/// The `truth` kind.
pub struct Truth;

/// Parameters of `truth`: none.
#[derive(Debug, Clone, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TruthConfig {}

impl Stage for Truth {
    type Config = TruthConfig;
    const KIND: &'static str = "truth";
    const OUTPUTS: &'static [ArtifactType] = &[schema::truth::TYPE];
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "ground-truth attenuation volumes μ [t, z, y, x] of one sequence, for evaluations";

    fn inputs(&self) -> &'static [InputSlot] {
        &[
            InputSlot {
                name: "volume",
                arity: Arity::One,
                required: true,
                accepts: &[schema::volume::TYPE],
                doc: "the sequence's volume (`perturb`, `lift`, or `import` voxels)",
            },
            InputSlot {
                name: "projections",
                arity: Arity::One,
                required: true,
                accepts: &[schema::projections::TYPE],
                doc: "its projections (`project`): their attenuation κ and sequence id",
            },
        ]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &["volume", "time"]
    }

    fn run(&self, _: &TruthConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let (vb, pb) = (&ctx.inputs("volume")[0], &ctx.inputs("projections")[0]);
        let v = Volume::open(&vb.artifact)?;
        let p = Projections::open(&pb.artifact)?;
        let pa = &p.attrs;
        if v.attrs.sequence.frames_node != pa.sequence.frames_node || v.attrs.grid != pa.grid {
            return Err(StageError::failed(format!(
                "volume {} (sequence `{}` of {}) is not what projections {} (sequence `{}` of {}) were made from: bind the matching nodes",
                vb.node,
                v.attrs.sequence.id,
                v.attrs.sequence.frames_node,
                pb.node,
                pa.sequence.id,
                pa.sequence.frames_node
            )));
        }
        let time = v.time()?;
        let [nt, _, _, _] = p.shape()?;
        if time.len() != nt {
            return Err(StageError::failed(format!(
                "volume {} has {} frames, projections {} {nt}",
                vb.node,
                time.len(),
                pb.node
            )));
        }
        let grid = v.attrs.grid;
        let kappa = pa.attenuation as f32;
        let fail =
            |e: sdt_volume::VolumeError| StageError::failed(format!("volume {}: {e}", vb.node));
        let truth = if v.is_lazy() {
            let lifted = v.lifted()?;
            let perts = &v.attrs.perturbations;
            let mut truth = Array4::<f32>::zeros((nt, grid.nz, grid.ny, grid.nx));
            for t in 0..nt {
                if ctx.is_cancelled() {
                    return Err(StageError::Cancelled);
                }
                ctx.progress(t as f64 / nt as f64, &format!("frame {}/{nt}", t + 1));
                let vol = materialize_perturbed(&lifted, perts, t).map_err(fail)?;
                truth
                    .slice_mut(s![t, .., .., ..])
                    .assign(&vol.mapv(|x| x * kappa));
            }
            truth
        } else if v.has_voxels() {
            let vox = v.voxels()?;
            if vox.dim() != (nt, grid.nz, grid.ny, grid.nx) {
                return Err(StageError::failed(format!(
                    "volume {} has shape {:?}, expected {:?}",
                    vb.node,
                    vox.shape(),
                    [nt, grid.nz, grid.ny, grid.nx]
                )));
            }
            vox.mapv(|x| x * kappa)
        } else {
            return Err(StageError::failed(format!(
                "input {} has neither `profile` nor `volume`",
                vb.node
            )));
        };
        let mut spheres: Vec<schema::Region> = Vec::new();
        for sp in v.attrs.perturbations.iter().flat_map(|p| &p.spheres) {
            let r = schema::Region {
                centre: sp.centre,
                radius: sp.radius,
            };
            if !spheres.contains(&r) {
                spheres.push(r);
            }
        }
        let attrs = TruthAttrs {
            grid,
            radius: v.attrs.radius,
            attenuation: pa.attenuation,
            spheres,
            variant: v.attrs.variant.clone(),
            volume: ArtifactRef::of(vb),
            projections: ArtifactRef::of(pb),
            physical: pa.physical.or(v.attrs.physical),
            sequence: pa.sequence.clone(),
        };
        schema::truth::write(ctx.output, &truth, &time, &attrs)?;
        Ok(())
    }
}
