//! Pipeline-facing parameters of the `project` stage.

use serde::{Deserialize, Serialize};

use crate::VolumeGrid;
use crate::error::ParamError;
use crate::geometry::{ConeBeam, Detector, Geometry, ParallelBeam, even_angles};

/// Which beam.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum GeometryKind {
    /// Parallel beam (default).
    #[default]
    Parallel,
    /// Cone beam.
    Cone,
}

/// Detector size and placement; every field defaults from the volume grid.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorSpec {
    /// Columns (default `nx`).
    #[schemars(range(min = 1, max = 65536))]
    pub nu: Option<usize>,
    /// Rows (default `nz`).
    #[schemars(range(min = 1, max = 65536))]
    pub nv: Option<usize>,
    /// Column pitch (default `dx`, times the magnification in cone beam).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub du: Option<f64>,
    /// Row pitch (default `dz`, times the magnification in cone beam).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub dv: Option<f64>,
    /// Shift along u (default 0).
    pub offset_u: f64,
    /// Shift along v (default 0).
    pub offset_v: f64,
    /// Height of the detector centre (default: the volume's z centre).
    pub v_centre: Option<f64>,
}

/// Detector noise model, applied after the line integrals.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "model", rename_all = "lowercase", deny_unknown_fields)]
pub enum NoiseModel {
    /// Noise-free (default).
    #[default]
    None,
    /// Photon counting: `N ~ Poisson(I0·e^{−p})`.
    Poisson {
        /// Unattenuated photons per pixel, > 0.
        #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 1e15))]
        i0: f64,
    },
    /// Additive Gaussian noise of standard deviation `sigma` on the output quantity.
    Gaussian {
        /// Standard deviation, ≥ 0.
        #[schemars(range(min = 0.0))]
        sigma: f64,
    },
}

/// What the projections hold.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Output {
    /// `p = ∫ μ dl` (default); with Poisson noise, `−ln(max(N, 1)/I0)`.
    #[default]
    LineIntegral,
    /// Beer–Lambert `I = I0·e^{−p}` (photon counts with Poisson noise; `I0 = 1` otherwise).
    Intensity,
}

/// How projections are computed.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The cheapest exact-enough path per frame (default): Abel / superposition / local ray march.
    #[default]
    Auto,
    /// Ray-march the whole lazy volume along every ray of every view (reference path).
    RayMarch,
    /// Materialise the voxels and apply the voxel projector (Joseph).
    Voxel,
}

/// Parameters of the `project` stage.
///
/// ```
/// use sdt_xray::{NoiseModel, ProjectParams};
/// let p: ProjectParams = serde_json::from_str(
///     r#"{"num_views": 36, "noise": {"model": "poisson", "i0": 10000}, "attenuation": 0.5}"#).unwrap();
/// assert_eq!(p.noise, NoiseModel::Poisson { i0: 1e4 });
/// p.validate().unwrap();
/// let bad = ProjectParams { num_views: 0, ..ProjectParams::default() };
/// assert_eq!(bad.validate().unwrap_err().to_string(),
///     "parameter `num_views` = 0 is out of range: allowed 1..=100000");
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ProjectParams {
    /// `"parallel"` (default) or `"cone"`.
    pub geometry: GeometryKind,
    /// Views evenly over 360° (default 72, allowed 1..=100000); ignored when `angles_deg` is set.
    #[schemars(range(min = 1, max = 100_000))]
    pub num_views: usize,
    /// Explicit view angles in degrees.
    pub angles_deg: Option<Vec<f64>>,
    /// Detector.
    pub detector: DetectorSpec,
    /// Cone beam: source to axis (default 4 × the volume's half width).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub source_distance: Option<f64>,
    /// Cone beam: axis to detector (default 2 × the volume's half width).
    #[schemars(range(min = 0.0))]
    pub detector_distance: Option<f64>,
    /// κ in μ = κ·ρ (default 1, allowed ≥ 0).
    #[schemars(range(min = 0.0))]
    pub attenuation: f64,
    /// Noise model (default none).
    pub noise: NoiseModel,
    /// Detector blur: Gaussian standard deviation in pixels, applied to intensities (default 0,
    /// allowed [0, 100]).
    #[schemars(range(min = 0.0, max = 100.0))]
    pub blur: f64,
    /// `"line_integral"` (default) or `"intensity"`.
    pub output: Output,
    /// Ray-march step in domain units (default: half the smallest voxel size).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub step: Option<f64>,
    /// `"auto"` (default), `"ray_march"` or `"voxel"`.
    pub method: Method,
    /// Extra seed mixed into the stage seed (default 0).
    pub seed: u64,
}

impl Default for ProjectParams {
    fn default() -> Self {
        Self {
            geometry: GeometryKind::Parallel,
            num_views: 72,
            angles_deg: None,
            detector: DetectorSpec::default(),
            source_distance: None,
            detector_distance: None,
            attenuation: 1.0,
            noise: NoiseModel::None,
            blur: 0.0,
            output: Output::LineIntegral,
            step: None,
            method: Method::Auto,
            seed: 0,
        }
    }
}

fn positive(name: &str, v: Option<f64>) -> Result<(), ParamError> {
    match v {
        Some(x) if !(x.is_finite() && x > 0.0) => Err(ParamError::new(name, x, "finite and > 0")),
        _ => Ok(()),
    }
}

impl ProjectParams {
    /// Checks every field's range.
    ///
    /// # Errors
    /// A [`ParamError`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ParamError> {
        match &self.angles_deg {
            Some(a) if a.is_empty() || a.len() > 100_000 => {
                return Err(ParamError::new(
                    "angles_deg",
                    format!("a list of {}", a.len()),
                    "1 to 100000 angles",
                ));
            }
            Some(a) => {
                if let Some(x) = a.iter().find(|x| !x.is_finite()) {
                    return Err(ParamError::new("angles_deg", x, "finite angles in degrees"));
                }
            }
            None if !(1..=100_000).contains(&self.num_views) => {
                return Err(ParamError::new("num_views", self.num_views, "1..=100000"));
            }
            None => {}
        }
        let d = &self.detector;
        for (name, n) in [("detector.nu", d.nu), ("detector.nv", d.nv)] {
            if let Some(n) = n
                && !(1..=65536).contains(&n)
            {
                return Err(ParamError::new(name, n, "1..=65536"));
            }
        }
        positive("detector.du", d.du)?;
        positive("detector.dv", d.dv)?;
        for (name, x) in [
            ("detector.offset_u", d.offset_u),
            ("detector.offset_v", d.offset_v),
            ("detector.v_centre", d.v_centre.unwrap_or(0.0)),
        ] {
            if !x.is_finite() {
                return Err(ParamError::new(name, x, "finite"));
            }
        }
        positive("source_distance", self.source_distance)?;
        if let Some(x) = self.detector_distance
            && !(x.is_finite() && x >= 0.0)
        {
            return Err(ParamError::new("detector_distance", x, "finite and ≥ 0"));
        }
        if !(self.attenuation.is_finite() && self.attenuation >= 0.0) {
            return Err(ParamError::new(
                "attenuation",
                self.attenuation,
                "finite and ≥ 0",
            ));
        }
        match self.noise {
            NoiseModel::Poisson { i0 } if !(i0.is_finite() && i0 > 0.0 && i0 <= 1e15) => {
                return Err(ParamError::new("noise.i0", i0, "(0, 1e15]"));
            }
            NoiseModel::Gaussian { sigma } if !(sigma.is_finite() && sigma >= 0.0) => {
                return Err(ParamError::new("noise.sigma", sigma, "finite and ≥ 0"));
            }
            _ => {}
        }
        if !(self.blur.is_finite() && (0.0..=100.0).contains(&self.blur)) {
            return Err(ParamError::new("blur", self.blur, "[0, 100] pixels"));
        }
        positive("step", self.step)?;
        Ok(())
    }

    /// View angles in radians.
    #[must_use]
    pub fn angles(&self) -> Vec<f64> {
        match &self.angles_deg {
            Some(a) => a.iter().map(|d| d.to_radians()).collect(),
            None => even_angles(self.num_views),
        }
    }

    /// The geometry on `grid` (resolved: `v_centre` set).
    ///
    /// # Errors
    /// Bad parameters.
    pub fn geometry(&self, grid: &VolumeGrid) -> Result<Geometry, ParamError> {
        self.validate()?;
        let half = grid.nx as f64 * grid.dx / 2.0;
        let d = &self.detector;
        let (sd, dd) = (
            self.source_distance.unwrap_or(4.0 * half),
            self.detector_distance.unwrap_or(2.0 * half),
        );
        let mag = match self.geometry {
            GeometryKind::Parallel => 1.0,
            GeometryKind::Cone => (sd + dd) / sd,
        };
        // The near side of the cylinder is magnified more: widen the default pitch a little.
        let widen = match self.geometry {
            GeometryKind::Parallel => 1.0,
            GeometryKind::Cone => sd / (sd - half).max(0.5 * sd),
        };
        let detector = Detector {
            nu: d.nu.unwrap_or(grid.nx),
            nv: d.nv.unwrap_or(grid.nz),
            du: d.du.unwrap_or(grid.dx * mag * widen),
            dv: d.dv.unwrap_or(grid.dz * mag * widen),
            offset_u: d.offset_u,
            offset_v: d.offset_v,
            v_centre: Some(d.v_centre.unwrap_or(grid.z_mid())),
        };
        let angles = self.angles();
        let g = match self.geometry {
            GeometryKind::Parallel => Geometry::Parallel(ParallelBeam { angles, detector }),
            GeometryKind::Cone => Geometry::Cone(ConeBeam {
                angles,
                detector,
                source_distance: sd,
                detector_distance: dd,
            }),
        };
        g.validate()?;
        Ok(g)
    }

    /// The ray-march step on `grid`.
    #[must_use]
    pub fn step_on(&self, grid: &VolumeGrid) -> f64 {
        self.step.unwrap_or(0.5 * grid.dx.min(grid.dy).min(grid.dz))
    }
}
