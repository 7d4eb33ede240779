//! `simulate`: one axisymmetric (or planar) two-fluid Rayleigh–Taylor run per node
//! (`sdt_hydro::simulate`), frames `[t, z, r]` at uniformly spaced times.
//!
//! ```toml
//! [stages.simulate]
//! kind = "simulate"
//! foreach = "params"          # a sweep over atwood, g, ka0 (or a0)
//! params = { nr = 16, nz = 64, t_end = 6.0, time_unit = "growth", frames = 9 }
//! ```
//! Parameters are those of `sdt_hydro::SimParams` (`geometry`, `g`, `atwood`, `a0` or `ka0`,
//! `radius`, `height`, `nr`, `nz`, `t_end`, `time_unit`, `frames`, `gamma`, `p0`, `modes`,
//! `seed`, `velocities`, `cfl`, `interface_height`, `interface_cells`); unknown names and values
//! out of range are errors naming the parameter.
//!
//! Artifact (`docs/artifacts.md`, "frames"): `density`, `heavy_fraction` `f32 [t, z, r]`
//! (`velocity_r`, `velocity_z` with `velocities = true`), `r`, `z`, `time`; attributes `frames`,
//! `physical`, `sequence`, `simulation` (every parameter and derived quantity) and `diagnostics`
//! (per frame: bubble and spike fronts, mixing width, mass, energy).

use sdt_hydro::{SimParams, simulate};

use super::common::{failed, param_error};
use crate::schema;
use crate::schema::frames::{Frames, FramesAttrs};
use crate::schema::{FramesInfo, PhysicalParams, SequenceRecord};
use crate::stage::{ArtifactType, ParamError, Stage, StageContext, StageError};

/// The `simulate` kind.
pub struct Simulate;

impl Stage for Simulate {
    type Config = SimParams;
    const KIND: &'static str = "simulate";
    const OUTPUTS: &'static [ArtifactType] = &[schema::frames::TYPE];
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "axisymmetric two-fluid Rayleigh-Taylor simulation: density frames [t, z, r]";

    fn outputs(&self) -> &'static [&'static str] {
        &["density", "heavy_fraction", "r", "z", "time"]
    }

    fn validate(&self, p: &SimParams) -> Result<(), ParamError> {
        p.validate().map_err(|e| param_error(&e.parameter, &e))
    }

    fn run(&self, p: &SimParams, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let sim = {
            let mut report = |f: f64| ctx.progress(f, "simulating");
            simulate(p, &mut report).map_err(|e| match e {
                sdt_hydro::HydroError::Param(p) => {
                    StageError::bad_parameter(p.parameter.clone(), p.to_string())
                }
                e => failed("simulation failed", e),
            })?
        };
        let geometry = match p.geometry {
            sdt_hydro::Geometry::Cylindrical => "cylindrical",
            sdt_hydro::Geometry::Planar => "planar",
        };
        let attrs = FramesAttrs {
            frames: FramesInfo {
                radius: p.radius,
                height: p.height,
                geometry: geometry.into(),
                rho_light: sim.rho_light,
                rho_heavy: sim.rho_heavy,
                interface_height: sim.interface_height,
            },
            physical: PhysicalParams {
                gravity: p.g,
                atwood: p.atwood,
                amplitude: sim.a0,
            },
            sequence: SequenceRecord::own(ctx.node, ctx.coords),
            simulation: Some(sim.attributes()),
            diagnostics: Some(
                serde_json::to_value(&sim.diagnostics).map_err(|e| failed("diagnostics", e))?,
            ),
            source: None,
        };
        Frames {
            attrs,
            density: sim.density,
            heavy_fraction: Some(sim.heavy_fraction),
            velocity: sim.velocity_r.zip(sim.velocity_z),
            r: sim.r,
            z: sim.z,
            time: sim.times,
        }
        .write(ctx.output)?;
        Ok(())
    }
}
