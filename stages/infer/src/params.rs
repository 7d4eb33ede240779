//! The inferred parameters, their search box and the optimiser's coordinates.

use serde::{Deserialize, Serialize};

use crate::error::InferError;

/// Names of the inferred parameters, in coordinate order.
pub const PARAMETER_NAMES: [&str; 3] = ["atwood", "g", "ka0"];

/// The physical parameters of one Rayleigh–Taylor sequence that the inference estimates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PhysParams {
    /// Atwood number (ρ_h − ρ_l)/(ρ_h + ρ_l).
    pub atwood: f64,
    /// Gravitational acceleration (simulation units).
    pub g: f64,
    /// Dimensionless initial amplitude k·a0.
    pub ka0: f64,
}

impl PhysParams {
    /// Parameters from their three values.
    #[must_use]
    pub fn new(atwood: f64, g: f64, ka0: f64) -> Self {
        Self { atwood, g, ka0 }
    }

    /// Classical linear growth rate σ = sqrt(A g k) for wavenumber `k`.
    #[must_use]
    pub fn growth_rate(&self, wavenumber: f64) -> f64 {
        (self.atwood * self.g * wavenumber).sqrt()
    }

    /// The optimiser's coordinates `(A, ln g, ln k·a0)`.
    #[must_use]
    pub fn to_coords(&self) -> [f64; 3] {
        [self.atwood, self.g.ln(), self.ka0.ln()]
    }

    /// Parameters from coordinates `(A, ln g, ln k·a0)`.
    #[must_use]
    pub fn from_coords(x: &[f64]) -> Self {
        Self {
            atwood: x[0],
            g: x[1].exp(),
            ka0: x[2].exp(),
        }
    }

    /// The values in coordinate order `[atwood, g, ka0]`.
    #[must_use]
    pub fn values(&self) -> [f64; 3] {
        [self.atwood, self.g, self.ka0]
    }
}

/// The search box of the inference (inclusive).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Bounds {
    /// Atwood number range, inside (0, 1). Default [0.02, 0.98].
    pub atwood: [f64; 2],
    /// Gravity range, > 0. Default [0.05, 50].
    pub g: [f64; 2],
    /// k·a0 range, > 0. Default [0.002, 0.6].
    pub ka0: [f64; 2],
}

impl Default for Bounds {
    fn default() -> Self {
        Self {
            atwood: [0.02, 0.98],
            g: [0.05, 50.0],
            ka0: [0.002, 0.6],
        }
    }
}

impl Bounds {
    /// Checks that every range is ordered and inside the physical domain.
    ///
    /// # Errors
    /// [`InferError::Param`] naming the range.
    pub fn validate(&self) -> Result<(), InferError> {
        let ordered = |r: [f64; 2]| r[0].is_finite() && r[1].is_finite() && r[0] < r[1];
        if !(ordered(self.atwood) && self.atwood[0] > 0.0 && self.atwood[1] < 1.0) {
            return Err(InferError::param(
                "bounds.atwood",
                format!("{:?}", self.atwood),
                "0 < low < high < 1",
            ));
        }
        for (name, r) in [("bounds.g", self.g), ("bounds.ka0", self.ka0)] {
            if !(ordered(r) && r[0] > 0.0) {
                return Err(InferError::param(
                    name,
                    format!("{r:?}"),
                    "0 < low < high, finite",
                ));
            }
        }
        Ok(())
    }

    /// Lower and upper corners in coordinates `(A, ln g, ln k·a0)`.
    #[must_use]
    pub fn coords(&self) -> ([f64; 3], [f64; 3]) {
        (
            [self.atwood[0], self.g[0].ln(), self.ka0[0].ln()],
            [self.atwood[1], self.g[1].ln(), self.ka0[1].ln()],
        )
    }

    /// `x` clamped into the box (coordinates).
    #[must_use]
    pub fn clamp(&self, x: &[f64]) -> [f64; 3] {
        let (lo, hi) = self.coords();
        std::array::from_fn(|i| x[i].clamp(lo[i], hi[i]))
    }

    /// `p` clamped into the box.
    #[must_use]
    pub fn clamp_params(&self, p: PhysParams) -> PhysParams {
        PhysParams::from_coords(&self.clamp(&p.to_coords()))
    }
}
