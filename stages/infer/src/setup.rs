//! The known experimental setup (what an experimenter knows before looking at the data) and the
//! resolution ladder of the forward model.

use sdt_hydro::{Geometry, SimParams, TimeUnit};
use sdt_volume::{LiftParams, VolumeGrid};
use sdt_xray::ProjectParams;
use serde::{Deserialize, Serialize};

use crate::error::InferError;
use crate::params::PhysParams;

/// The flow's fixed setup: the vessel, the gas and the initial interface profile.
///
/// Everything here is chosen by the experimenter and is the same for every candidate
/// (A, g, k·a0). What is *not* here is deliberate: the Atwood number, gravity and amplitude are
/// inferred, and the simulation's end time and time unit are not known setup either (a pipeline
/// that sets `t_end` in e-folding times 1/sqrt(A g k) encodes σ in its time grid); only the
/// physical frame times of the observation are used. The flow resolution is not setup but a
/// choice of the forward model ([`Fidelity`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FlowSetup {
    /// Radius R of the cylinder (default 1). The single mode is J0(k r), k = j₁,₁/R.
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub radius: f64,
    /// Height of the domain (default 4).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub height: f64,
    /// Height of the unperturbed interface (default: height/2).
    pub interface_height: Option<f64>,
    /// Ratio of specific heats (default 1.4).
    pub gamma: f64,
    /// Pressure at the interface height; `None` (default) is `sdt_hydro`'s rule
    /// ρ_h·g·(10·R + height − interface height), which scales with the candidate's A and g.
    pub p0: Option<f64>,
    /// Half-width of the initial tanh interface profile in length units (default 1/64: one cell
    /// of a 256-cell column of height 4). The forward model keeps this physical width at every
    /// resolution (clamped to what the solver allows, 0.25 to 8 cells).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub interface_width: f64,
    /// Courant number of the solver (default 0.8).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub cfl: f64,
    /// Cells across the radius of the simulation that made the data, when the data come from
    /// `sdt-hydro` (a resolution option of the data's setup; default none, as for real data).
    /// The inference extrapolates its estimates to this resolution (to the continuum when
    /// none) and forecasts at it.
    pub data_nr: Option<usize>,
}

impl Default for FlowSetup {
    fn default() -> Self {
        Self {
            radius: 1.0,
            height: 4.0,
            interface_height: None,
            gamma: 1.4,
            p0: None,
            interface_width: 4.0 / 256.0,
            cfl: 0.8,
            data_nr: None,
        }
    }
}

impl FlowSetup {
    /// The known setup of the data's simulation parameters: only the vessel, the gas, the
    /// interface profile, the solver's Courant number and its radial resolution `nr` are kept.
    /// `atwood`, `g`, `a0`/`ka0`, `t_end`, `time_unit`, `frames`, `seed` and `velocities` are
    /// dropped.
    ///
    /// # Errors
    /// [`InferError::Unsupported`] for planar or multimode runs (the forward model is the
    /// axisymmetric single mode).
    pub fn from_sim_params(p: &SimParams) -> Result<Self, InferError> {
        if p.geometry != Geometry::Cylindrical {
            return Err(InferError::Unsupported(
                "planar geometry: the forward model revolves (r, z) frames about the axis".into(),
            ));
        }
        if p.modes != 1 {
            return Err(InferError::Unsupported(format!(
                "modes = {}: the inferred amplitude is that of the single mode J0(k r)",
                p.modes
            )));
        }
        Ok(Self {
            radius: p.radius,
            height: p.height,
            interface_height: p.interface_height,
            gamma: p.gamma,
            p0: p.p0,
            interface_width: p.interface_cells * p.height / p.nz as f64,
            cfl: p.cfl,
            data_nr: Some(p.nr),
        })
    }

    /// Wavenumber of the single mode, j₁,₁/R.
    #[must_use]
    pub fn wavenumber(&self) -> f64 {
        sdt_hydro::bessel::J1_FIRST_ZERO / self.radius
    }

    /// Height of the unperturbed interface.
    #[must_use]
    pub fn interface_z(&self) -> f64 {
        self.interface_height.unwrap_or(0.5 * self.height)
    }

    /// Simulation parameters for a candidate at a fidelity, with `frames` frames from 0 to
    /// `t_end` (physical time).
    #[must_use]
    pub fn sim_params(
        &self,
        theta: &PhysParams,
        fidelity: Fidelity,
        t_end: f64,
        frames: usize,
    ) -> SimParams {
        let mut p = SimParams::new(theta.atwood, theta.g, t_end);
        p.ka0 = Some(theta.ka0);
        p.radius = self.radius;
        p.height = self.height;
        p.interface_height = self.interface_height;
        p.gamma = self.gamma;
        p.p0 = self.p0;
        p.cfl = self.cfl;
        p.nr = fidelity.nr;
        p.nz = fidelity.nz;
        p.frames = frames;
        p.time_unit = TimeUnit::Physical;
        let dz = self.height / fidelity.nz as f64;
        p.interface_cells = (self.interface_width / dz).clamp(0.25, 8.0);
        p
    }

    /// Checks the ranges (the solver checks the rest when a candidate is simulated).
    ///
    /// # Errors
    /// [`InferError::Param`] naming the field.
    pub fn validate(&self) -> Result<(), InferError> {
        for (name, v) in [
            ("radius", self.radius),
            ("height", self.height),
            ("interface_width", self.interface_width),
            ("cfl", self.cfl),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(InferError::param(name, v, "finite and > 0"));
            }
        }
        Ok(())
    }
}

/// One resolution of the forward model's flow solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fidelity {
    /// Cells across the radius.
    pub nr: usize,
    /// Cells along z.
    pub nz: usize,
}

impl Fidelity {
    /// `nr` cells across the radius and square cells along z.
    #[must_use]
    pub fn square(nr: usize, flow: &FlowSetup) -> Self {
        let nz = (nr as f64 * flow.height / flow.radius).round().max(4.0) as usize;
        Self { nr, nz }
    }
}

/// How the radiographs were made from the frames: the lift (volume grid, interpolation) and the
/// projection (geometry, detector, attenuation κ, noise model, blur, output quantity).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Acquisition {
    /// The `lift` stage's parameters.
    pub lift: LiftParams,
    /// The `project` stage's parameters. `seed` is ignored; `method` must be `auto`.
    pub project: ProjectParams,
}

impl Acquisition {
    /// The voxel grid of the lifted volumes.
    #[must_use]
    pub fn grid(&self, flow: &FlowSetup) -> VolumeGrid {
        let [nz, ny, nx] = self.lift.shape();
        VolumeGrid::covering(flow.radius, flow.height, nx, ny, nz)
    }

    /// The resolved geometry.
    ///
    /// # Errors
    /// Bad projection parameters.
    pub fn geometry(&self, flow: &FlowSetup) -> Result<sdt_xray::Geometry, InferError> {
        self.project
            .geometry(&self.grid(flow))
            .map_err(|e| InferError::param(e.parameter, e.value, e.allowed))
    }
}

/// Everything the inference may know besides the observed radiographs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnownSetup {
    /// The flow's setup.
    pub flow: FlowSetup,
    /// How frames became radiographs.
    pub acquisition: Acquisition,
}

impl KnownSetup {
    /// Checks the flow setup and the acquisition parameters.
    ///
    /// # Errors
    /// [`InferError::Param`] naming the field, or [`InferError::Unsupported`].
    pub fn validate(&self) -> Result<(), InferError> {
        self.flow.validate()?;
        self.acquisition
            .lift
            .validate()
            .map_err(|e| InferError::param(format!("lift.{}", e.parameter), e.value, e.allowed))?;
        self.acquisition.geometry(&self.flow)?;
        if self.acquisition.project.method != sdt_xray::Method::Auto {
            return Err(InferError::Unsupported(
                "project.method other than \"auto\": the forward model uses the exact projection \
                 of the lifted field"
                    .into(),
            ));
        }
        Ok(())
    }
}
