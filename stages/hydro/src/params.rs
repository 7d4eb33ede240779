//! Simulation parameters, their defaults, and validation with errors that name the parameter.

use serde::{Deserialize, Serialize};

use crate::bessel::J1_FIRST_ZERO;

/// Upper limit on the estimated memory of one simulation (state, scratch and frames), in bytes.
pub const MEMORY_LIMIT_BYTES: u64 = 4 << 30;
/// Largest number of cells in r (or x).
pub const MAX_NR: usize = 4096;
/// Largest number of cells in z.
pub const MAX_NZ: usize = 16384;
/// Smallest number of cells along either axis.
pub const MIN_CELLS: usize = 4;
/// Largest number of output frames.
pub const MAX_FRAMES: usize = 100_000;
/// Largest number of perturbation modes.
pub const MAX_MODES: usize = 64;
/// Largest estimated number of time steps (from the initial sound speed) that a run may take.
pub const MAX_STEPS: f64 = 5.0e7;
/// `a0` may be at most this fraction of the wavelength 2π/k.
pub const MAX_A0_WAVELENGTHS: f64 = 0.25;
/// `a0` may be at most this fraction of the distance from the interface to the top or bottom.
pub const MAX_A0_DEPTH_FRACTION: f64 = 0.5;

/// Geometry of the (r, z) plane.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Geometry {
    /// Axisymmetric (r, z): r-weighted fluxes, geometric pressure source, reflecting axis at r = 0.
    #[default]
    Cylindrical,
    /// Planar (x, z) slab, reflecting walls at x = 0 and x = `radius`.
    Planar,
}

/// Unit in which `t_end` is given.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum TimeUnit {
    /// Simulation time units.
    #[default]
    Physical,
    /// Linear e-folding times 1/σ with σ = sqrt(A g k): the same value reaches the same
    /// (incompressible) stage of growth for every atwood and g.
    Growth,
}

/// Parameters of one Rayleigh–Taylor simulation (the TOML table of a `simulate` stage).
///
/// `atwood`, `g` and `t_end` must be given; every other field has a default (see each field).
/// Give at most one of `a0` and `ka0`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SimParams {
    /// `"cylindrical"` (default) or `"planar"`.
    #[serde(default)]
    pub geometry: Geometry,
    /// Gravitational acceleration (along −z), 0 < g ≤ 1e6. Required.
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 1e6))]
    pub g: f64,
    /// Atwood number (ρ_h − ρ_l)/(ρ_h + ρ_l), 0 < atwood < 1. Required.
    #[schemars(extend("exclusiveMinimum" = 0.0, "exclusiveMaximum" = 1.0))]
    pub atwood: f64,
    /// Amplitude of the interface displacement (length units). Default: `ka0` = 0.05.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 0.0))]
    pub a0: Option<f64>,
    /// Dimensionless amplitude k·a0, an alternative to `a0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 0.0))]
    pub ka0: Option<f64>,
    /// Radius R of the cylinder (cylindrical) or width of the slab (planar). Default 1.
    #[serde(default = "default_radius")]
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 1e6))]
    pub radius: f64,
    /// Height of the domain, z ∈ [0, height]. Default 4.
    #[serde(default = "default_height")]
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 1e6))]
    pub height: f64,
    /// Cells across the radius (or width), 4 ≤ nr ≤ 4096. Default 32.
    #[serde(default = "default_nr")]
    #[schemars(range(min = 4, max = 4096))]
    pub nr: usize,
    /// Cells along z, 4 ≤ nz ≤ 16384. Default 128.
    #[serde(default = "default_nz")]
    #[schemars(range(min = 4, max = 16384))]
    pub nz: usize,
    /// End time, in the unit given by `time_unit`. Required.
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub t_end: f64,
    /// `"physical"` (default) or `"growth"` (t_end in units of 1/sqrt(A g k)).
    #[serde(default)]
    pub time_unit: TimeUnit,
    /// Number of output frames at uniformly spaced times from 0 to t_end inclusive, 2 ≤ frames ≤ 100000.
    /// Default 21.
    #[serde(default = "default_frames")]
    #[schemars(range(min = 2, max = 100_000))]
    pub frames: usize,
    /// Ratio of specific heats, 1 < gamma ≤ 3. Default 1.4.
    #[serde(default = "default_gamma")]
    #[schemars(extend("exclusiveMinimum" = 1.0, "maximum" = 3.0))]
    pub gamma: f64,
    /// Pressure at the initial interface height. Default: ρ_h·g·(10·R + height − interface height),
    /// so that the pressure at the top is 10·ρ_h·g·R (low Mach number). Must exceed
    /// ρ_h·g·(height − interface height) so that the top pressure is positive.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p0: Option<f64>,
    /// Number of perturbation modes, 1 ≤ modes ≤ min(64, nr/8). Default 1 (the single mode
    /// J0(k r) or cos(k x)). More modes get seeded random phases.
    #[serde(default = "default_modes")]
    #[schemars(range(min = 1, max = 64))]
    pub modes: usize,
    /// Seed of the random phases of a multimode perturbation. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// Also output the velocities v_r and v_z. Default false.
    #[serde(default)]
    pub velocities: bool,
    /// Courant number of the time step, summed over both directions, 0 < cfl ≤ 0.9. Default 0.8.
    #[serde(default = "default_cfl")]
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 0.9))]
    pub cfl: f64,
    /// Height of the unperturbed interface, between 10% and 90% of `height`. Default height/2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interface_height: Option<f64>,
    /// Half-width of the tanh interface profile in cells (Δz), 0.25 ≤ interface_cells ≤ 8.
    /// Default 1 (10–90% width about 2.2 cells).
    #[serde(default = "default_interface_cells")]
    #[schemars(range(min = 0.25, max = 8.0))]
    pub interface_cells: f64,
}

fn default_radius() -> f64 {
    1.0
}
fn default_height() -> f64 {
    4.0
}
fn default_nr() -> usize {
    32
}
fn default_nz() -> usize {
    128
}
fn default_frames() -> usize {
    21
}
fn default_gamma() -> f64 {
    1.4
}
fn default_modes() -> usize {
    1
}
fn default_cfl() -> f64 {
    0.8
}
fn default_interface_cells() -> f64 {
    1.0
}

/// Default k·a0 when neither `a0` nor `ka0` is given.
pub const DEFAULT_KA0: f64 = 0.05;

/// A parameter outside its allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("parameter `{parameter}` = {value} is out of range: allowed {allowed}")]
pub struct ParamError {
    /// The TOML name of the parameter.
    pub parameter: String,
    /// The offending value, as text.
    pub value: String,
    /// The allowed range or values, as text.
    pub allowed: String,
}

impl ParamError {
    fn new(parameter: &str, value: impl std::fmt::Display, allowed: impl Into<String>) -> Self {
        Self {
            parameter: parameter.to_owned(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

impl SimParams {
    /// Parameters with every default, for the given Atwood number, gravity and end time.
    #[must_use]
    pub fn new(atwood: f64, g: f64, t_end: f64) -> Self {
        Self {
            geometry: Geometry::default(),
            g,
            atwood,
            a0: None,
            ka0: None,
            radius: default_radius(),
            height: default_height(),
            nr: default_nr(),
            nz: default_nz(),
            t_end,
            time_unit: TimeUnit::default(),
            frames: default_frames(),
            gamma: default_gamma(),
            p0: None,
            modes: default_modes(),
            seed: 0,
            velocities: false,
            cfl: default_cfl(),
            interface_height: None,
            interface_cells: default_interface_cells(),
        }
    }

    /// Heavy-fluid density 1 + A.
    #[must_use]
    pub fn rho_heavy(&self) -> f64 {
        1.0 + self.atwood
    }

    /// Light-fluid density 1 − A.
    #[must_use]
    pub fn rho_light(&self) -> f64 {
        1.0 - self.atwood
    }

    /// Wavenumber k of the fundamental mode: j₁,₁/R (cylindrical) or 2π/width (planar).
    #[must_use]
    pub fn wavenumber(&self) -> f64 {
        match self.geometry {
            Geometry::Cylindrical => J1_FIRST_ZERO / self.radius,
            Geometry::Planar => 2.0 * std::f64::consts::PI / self.radius,
        }
    }

    /// Classical linear growth rate σ = sqrt(A g k) of the fundamental mode.
    #[must_use]
    pub fn growth_rate(&self) -> f64 {
        (self.atwood * self.g * self.wavenumber()).sqrt()
    }

    /// The resolved amplitude a0 (from `a0`, `ka0`, or the default k·a0).
    #[must_use]
    pub fn amplitude(&self) -> f64 {
        match (self.a0, self.ka0) {
            (Some(a0), _) => a0,
            (None, Some(ka0)) => ka0 / self.wavenumber(),
            (None, None) => DEFAULT_KA0 / self.wavenumber(),
        }
    }

    /// Height of the unperturbed interface.
    #[must_use]
    pub fn interface_z(&self) -> f64 {
        self.interface_height.unwrap_or(0.5 * self.height)
    }

    /// The resolved pressure at the interface height.
    #[must_use]
    pub fn pressure_at_interface(&self) -> f64 {
        self.p0.unwrap_or_else(|| {
            self.rho_heavy() * self.g * (10.0 * self.radius + self.height - self.interface_z())
        })
    }

    /// End time in simulation time units.
    #[must_use]
    pub fn t_end_physical(&self) -> f64 {
        match self.time_unit {
            TimeUnit::Physical => self.t_end,
            TimeUnit::Growth => self.t_end / self.growth_rate(),
        }
    }

    /// Estimated peak memory of a run in bytes: state and scratch (about 21 f64 per cell) plus
    /// the f32 frames.
    #[must_use]
    pub fn estimated_memory(&self) -> u64 {
        let cells = ((self.nr + 2) * (self.nz + 2)) as u64;
        let arrays = if self.velocities { 4 } else { 2 };
        cells * 21 * 8 + (self.frames as u64) * (self.nr * self.nz) as u64 * 4 * arrays
    }

    /// Estimated number of time steps from the initial (largest) sound speed.
    #[must_use]
    pub fn estimated_steps(&self) -> f64 {
        let z0 = self.interface_z();
        let p_bottom = self.pressure_at_interface() + self.rho_light() * self.g * z0;
        let c = (self.gamma * p_bottom / self.rho_light()).sqrt();
        let dr = self.radius / self.nr as f64;
        let dz = self.height / self.nz as f64;
        let dt = self.cfl / (c / dr + c / dz);
        self.t_end_physical() / dt
    }

    /// Checks every parameter; the error names the first one out of range.
    ///
    /// # Errors
    /// A [`ParamError`] naming the TOML parameter, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        fn positive(name: &str, v: f64, max: f64) -> Result<(), ParamError> {
            if v.is_finite() && v > 0.0 && v <= max {
                Ok(())
            } else {
                Err(ParamError::new(name, v, format!("0 < {name} <= {max:e}")))
            }
        }
        positive("g", self.g, 1e6)?;
        if !(self.atwood.is_finite() && self.atwood > 0.0 && self.atwood < 1.0) {
            return Err(ParamError::new("atwood", self.atwood, "0 < atwood < 1"));
        }
        positive("radius", self.radius, 1e6)?;
        positive("height", self.height, 1e6)?;
        for (name, n, max) in [("nr", self.nr, MAX_NR), ("nz", self.nz, MAX_NZ)] {
            if !(MIN_CELLS..=max).contains(&n) {
                return Err(ParamError::new(
                    name,
                    n,
                    format!("{MIN_CELLS} <= {name} <= {max}"),
                ));
            }
        }
        let aspect = (self.height / self.nz as f64) / (self.radius / self.nr as f64);
        if !(0.2..=5.0).contains(&aspect) {
            return Err(ParamError::new(
                "nz",
                self.nz,
                format!(
                    "a cell aspect ratio dz/dr between 0.2 and 5 (here {aspect:.3}): \
                     nz between {:.0} and {:.0} for nr = {}",
                    (0.2 * self.height * self.nr as f64 / self.radius).ceil(),
                    (5.0 * self.height * self.nr as f64 / self.radius).floor(),
                    self.nr
                ),
            ));
        }
        if !(self.gamma.is_finite() && self.gamma > 1.0 && self.gamma <= 3.0) {
            return Err(ParamError::new("gamma", self.gamma, "1 < gamma <= 3"));
        }
        if !(self.cfl.is_finite() && self.cfl > 0.0 && self.cfl <= 0.9) {
            return Err(ParamError::new("cfl", self.cfl, "0 < cfl <= 0.9"));
        }
        if !(self.interface_cells.is_finite() && (0.25..=8.0).contains(&self.interface_cells)) {
            return Err(ParamError::new(
                "interface_cells",
                self.interface_cells,
                "0.25 <= interface_cells <= 8",
            ));
        }
        let z0 = self.interface_z();
        if !(z0.is_finite() && z0 >= 0.1 * self.height && z0 <= 0.9 * self.height) {
            return Err(ParamError::new(
                "interface_height",
                z0,
                format!(
                    "0.1·height <= interface_height <= 0.9·height ({} to {})",
                    0.1 * self.height,
                    0.9 * self.height
                ),
            ));
        }
        self.validate_amplitude(z0)?;
        let max_modes = MAX_MODES.min(self.nr / 8).max(1);
        if !(1..=max_modes).contains(&self.modes) {
            return Err(ParamError::new(
                "modes",
                self.modes,
                format!(
                    "1 <= modes <= {max_modes} (at most 64 and nr/8, for nr = {})",
                    self.nr
                ),
            ));
        }
        if !(self.frames >= 2 && self.frames <= MAX_FRAMES) {
            return Err(ParamError::new(
                "frames",
                self.frames,
                format!("2 <= frames <= {MAX_FRAMES}"),
            ));
        }
        let p_min = self.rho_heavy() * self.g * (self.height - z0);
        let p0 = self.pressure_at_interface();
        if !(p0.is_finite() && p0 > p_min) {
            return Err(ParamError::new(
                "p0",
                p0,
                format!(
                    "p0 > rho_heavy·g·(height − interface_height) = {p_min} (positive pressure at the top)"
                ),
            ));
        }
        if !(self.t_end.is_finite() && self.t_end > 0.0) {
            return Err(ParamError::new("t_end", self.t_end, "t_end > 0"));
        }
        let steps = self.estimated_steps();
        if steps > MAX_STEPS {
            return Err(ParamError::new(
                "t_end",
                self.t_end,
                format!(
                    "t_end such that the run takes at most {MAX_STEPS:e} time steps (estimated {steps:.3e}): \
                     at most {:.4e} here",
                    self.t_end * MAX_STEPS / steps
                ),
            ));
        }
        let mem = self.estimated_memory();
        if mem > MEMORY_LIMIT_BYTES {
            return Err(ParamError::new(
                "frames",
                self.frames,
                format!(
                    "an estimated memory of at most {} MiB (nr·nz·frames too large: estimated {} MiB)",
                    MEMORY_LIMIT_BYTES >> 20,
                    mem >> 20
                ),
            ));
        }
        Ok(())
    }

    fn validate_amplitude(&self, z0: f64) -> Result<(), ParamError> {
        let k = self.wavenumber();
        let (name, value, scale) = match (self.a0, self.ka0) {
            (Some(_), Some(ka0)) => {
                return Err(ParamError::new(
                    "ka0",
                    ka0,
                    "only one of `a0` and `ka0` (both are given)",
                ));
            }
            (Some(a0), None) => ("a0", a0, 1.0),
            (None, Some(ka0)) => ("ka0", ka0, k),
            (None, None) => return Ok(()),
        };
        let lambda = 2.0 * std::f64::consts::PI / k;
        let max_a0 =
            (MAX_A0_WAVELENGTHS * lambda).min(MAX_A0_DEPTH_FRACTION * z0.min(self.height - z0));
        let max = max_a0 * scale;
        if value.is_finite() && value >= 0.0 && value <= max {
            Ok(())
        } else {
            Err(ParamError::new(
                name,
                value,
                format!(
                    "0 <= {name} <= {max:.6} (a0 at most a quarter wavelength and half the distance \
                     from the interface to the top or bottom)"
                ),
            ))
        }
    }
}
