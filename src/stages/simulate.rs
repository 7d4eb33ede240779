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

use super::common::{FramesInfo, Physical, failed, own_sequence, param_error, write_vec, write3};
use crate::stage::{ParamError, Stage, StageContext, StageError};

/// The `simulate` kind.
pub struct Simulate;

impl Stage for Simulate {
    type Config = SimParams;
    const KIND: &'static str = "simulate";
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
            simulate(p, &mut report).map_err(|e| failed("simulation failed", e))?
        };
        let dims = ["t", "z", "r"];
        write3(ctx, "density", dims, &sim.density)?;
        write3(ctx, "heavy_fraction", dims, &sim.heavy_fraction)?;
        if let (Some(vr), Some(vz)) = (&sim.velocity_r, &sim.velocity_z) {
            write3(ctx, "velocity_r", dims, vr)?;
            write3(ctx, "velocity_z", dims, vz)?;
        }
        write_vec(ctx, "r", "r", &sim.r)?;
        write_vec(ctx, "z", "z", &sim.z)?;
        write_vec(ctx, "time", "t", &sim.times)?;
        let geometry = match p.geometry {
            sdt_hydro::Geometry::Cylindrical => "cylindrical",
            sdt_hydro::Geometry::Planar => "planar",
        };
        let frames = FramesInfo {
            radius: p.radius,
            height: p.height,
            geometry: geometry.into(),
            rho_light: sim.rho_light,
            rho_heavy: sim.rho_heavy,
            interface_height: sim.interface_height,
        };
        let physical = Physical {
            gravity: p.g,
            atwood: p.atwood,
            amplitude: sim.a0,
        };
        let sequence = own_sequence(ctx);
        ctx.output
            .attr("frames", frames)?
            .attr("physical", physical)?
            .attr("sequence", sequence)?
            .attr("simulation", sim.attributes())?
            .attr("diagnostics", &sim.diagnostics)?;
        Ok(())
    }
}
