//! The data misfit: photon statistics, the loss, and the symmetry mask.
//!
//! The misfit of a prediction is `½ Σ ρ(dᵢ)` over the kept pixels of every observed view, where
//! `dᵢ` is the per-pixel deviance (Poisson: `2[m − y + y ln(y/m)]` on photon counts, so the
//! misfit is the negative log-likelihood up to a constant; Gaussian: `((y − m)/σ)²`) and `ρ` the
//! loss ([`Loss`]).

use sdt_xray::{NoiseModel, Output, ProjectParams};
use serde::{Deserialize, Serialize};

use crate::error::InferError;

/// The loss applied to each pixel's deviance `d` (a squared, noise-normalised residual).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Loss {
    /// `ρ(d) = d`: the likelihood itself.
    #[default]
    Deviance,
    /// Huber on the deviance residual `r = ±√d`: `d` for `√d ≤ c`, `2c√d − c²` beyond.
    Huber {
        /// Threshold in standard deviations, > 0.
        #[schemars(extend("exclusiveMinimum" = 0.0))]
        c: f64,
    },
    /// Cauchy: `c² ln(1 + d/c²)`; large residuals lose their influence entirely.
    Cauchy {
        /// Scale in standard deviations, > 0.
        #[schemars(extend("exclusiveMinimum" = 0.0))]
        c: f64,
    },
}

impl Loss {
    /// `ρ(d)`.
    #[inline]
    #[must_use]
    pub fn rho(&self, d: f64) -> f64 {
        match *self {
            Self::Deviance => d,
            Self::Huber { c } => {
                if d <= c * c {
                    d
                } else {
                    2.0 * c * d.sqrt() - c * c
                }
            }
            Self::Cauchy { c } => c * c * (d / (c * c)).ln_1p(),
        }
    }

    /// `ρ'(d)`, the weight of the pixel in a Gauss–Newton step.
    #[inline]
    #[must_use]
    pub fn weight(&self, d: f64) -> f64 {
        match *self {
            Self::Deviance => 1.0,
            Self::Huber { c } => {
                if d <= c * c {
                    1.0
                } else {
                    c / d.sqrt()
                }
            }
            Self::Cauchy { c } => 1.0 / (1.0 + d / (c * c)),
        }
    }

    pub(crate) fn validate(&self) -> Result<(), InferError> {
        match *self {
            Self::Deviance => Ok(()),
            Self::Huber { c } | Self::Cauchy { c } if c.is_finite() && c > 0.0 => Ok(()),
            Self::Huber { c } | Self::Cauchy { c } => {
                Err(InferError::param("loss.c", c, "finite and > 0"))
            }
        }
    }
}

/// Flags pixels that an axisymmetric scene cannot explain, from the data alone.
///
/// A parallel (or centred cone) view of an axisymmetric scene is mirror-symmetric in u, so
/// `p(v, u) − p(v, −u)` is pure noise. A dense sphere off the axis breaks that: its footprint and
/// its mirror image are flagged where the 3 × 3 mean of the noise-normalised antisymmetric part
/// exceeds `threshold` (in standard deviations of that mean), then dilated by `dilate` pixels.
/// The mask depends on the observed images only, so the misfit stays one fixed function of the
/// parameters. It needs `offset_u = 0` (otherwise it is not applied), and cannot see a
/// perturbation centred on the axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SymmetryMask {
    /// Detection threshold in standard deviations (default 5).
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub threshold: f64,
    /// Dilation of the flagged pixels, in pixels (default 2).
    pub dilate: usize,
}

impl Default for SymmetryMask {
    fn default() -> Self {
        Self {
            threshold: 5.0,
            dilate: 2,
        }
    }
}

impl SymmetryMask {
    /// Pixels `[v, u]` to keep, given line integrals and their variances.
    #[must_use]
    pub fn keep(&self, p: &[f64], var: &[f64], nv: usize, nu: usize) -> Vec<bool> {
        let mirror = |u: usize| nu - 1 - u;
        let s: Vec<f64> = (0..nv * nu)
            .map(|i| {
                let (v, u) = (i / nu, i % nu);
                let j = v * nu + mirror(u);
                let den = (var[i] + var[j]).sqrt();
                if den > 0.0 { (p[i] - p[j]) / den } else { 0.0 }
            })
            .collect();
        let mut flagged = vec![false; nv * nu];
        for v in 0..nv {
            for u in 0..nu {
                let (mut sum, mut n) = (0.0, 0usize);
                for dv in v.saturating_sub(1)..=(v + 1).min(nv - 1) {
                    for du in u.saturating_sub(1)..=(u + 1).min(nu - 1) {
                        sum += s[dv * nu + du];
                        n += 1;
                    }
                }
                if sum.abs() / (n as f64).sqrt() > self.threshold {
                    flagged[v * nu + u] = true;
                }
            }
        }
        let d = self.dilate;
        let mut out = vec![true; nv * nu];
        for v in 0..nv {
            for u in 0..nu {
                if !flagged[v * nu + u] {
                    continue;
                }
                for dv in v.saturating_sub(d)..=(v + d).min(nv - 1) {
                    for du in u.saturating_sub(d)..=(u + d).min(nu - 1) {
                        out[dv * nu + du] = false;
                        out[dv * nu + mirror(du)] = false;
                    }
                }
            }
        }
        out
    }

    pub(crate) fn validate(&self) -> Result<(), InferError> {
        if self.threshold.is_finite() && self.threshold > 0.0 {
            Ok(())
        } else {
            Err(InferError::param(
                "symmetry_mask.threshold",
                self.threshold,
                "finite and > 0",
            ))
        }
    }
}

/// How a record relates to the line integrals: the detector's noise model and output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Stats {
    poisson: bool,
    /// I0 (Poisson) or 1.
    i0: f64,
    /// σ of the Gaussian noise (nominal when the data are noise-free).
    sigma: f64,
    output: Output,
    blur: f64,
}

impl Stats {
    /// The statistics of `project` records; `nominal_sigma` stands in for noise-free data.
    pub fn new(p: &ProjectParams, nominal_sigma: f64) -> Self {
        let (poisson, i0, sigma) = match p.noise {
            NoiseModel::Poisson { i0 } => (true, i0, 0.0),
            NoiseModel::Gaussian { sigma } if sigma > 0.0 => (false, 1.0, sigma),
            _ => (false, 1.0, nominal_sigma),
        };
        Self {
            poisson,
            i0,
            sigma,
            output: p.output,
            blur: p.blur,
        }
    }

    /// The line integral of a record.
    pub fn line_integral(self, r: f32) -> f64 {
        let r = f64::from(r);
        match self.output {
            Output::LineIntegral => r,
            Output::Intensity => {
                let floor = if self.poisson { 1.0 } else { 1e-12 * self.i0 };
                -(r.max(floor) / self.i0).ln()
            }
        }
    }

    /// The variance of a record's line integral (delta method).
    pub fn line_integral_variance(&self, r: f32) -> f64 {
        if self.poisson {
            let n = match self.output {
                Output::LineIntegral => self.i0 * (-f64::from(r)).exp(),
                Output::Intensity => f64::from(r),
            };
            1.0 / n.max(1.0)
        } else {
            match self.output {
                Output::LineIntegral => self.sigma * self.sigma,
                Output::Intensity => {
                    let i = f64::from(r).abs().max(1e-12);
                    (self.sigma / i).powi(2)
                }
            }
        }
    }

    /// The misfit's observed quantity of a record: counts (Poisson) or the record.
    pub fn observed(&self, r: f32) -> f32 {
        if self.poisson && self.output == Output::LineIntegral {
            (self.i0 * (-f64::from(r)).exp()) as f32
        } else {
            r
        }
    }

    /// The prediction `m` of an image of line integrals `p` (`[v, u]`), in place.
    pub fn predict(&self, p: &mut [f64], nv: usize, nu: usize) {
        let intensity_space = self.poisson || self.output == Output::Intensity;
        if self.blur > 0.0 {
            let mut img: Vec<f32> = p.iter().map(|&x| (self.i0 * (-x).exp()) as f32).collect();
            sdt_xray::blur_image(&mut img, nv, nu, self.blur);
            for (m, &i) in p.iter_mut().zip(&img) {
                let i = f64::from(i).max(f64::MIN_POSITIVE);
                *m = if intensity_space {
                    i
                } else {
                    -(i / self.i0).ln()
                };
            }
        } else if intensity_space {
            for m in p.iter_mut() {
                *m = (self.i0 * (-*m).exp()).max(f64::MIN_POSITIVE);
            }
        }
    }

    /// The deviance of one pixel.
    #[inline]
    pub fn deviance(&self, y: f64, m: f64) -> f64 {
        if self.poisson {
            let t = if y > 0.0 { y * (y / m).ln() } else { 0.0 };
            (2.0 * (m - y + t)).max(0.0)
        } else {
            let r = (y - m) / self.sigma;
            r * r
        }
    }

    /// `∂(d/2)/∂m` and the Fisher curvature `E[∂²(d/2)/∂m²]` of one pixel.
    #[inline]
    pub fn gradient_curvature(&self, y: f64, m: f64) -> (f64, f64) {
        if self.poisson {
            (1.0 - y / m, 1.0 / m)
        } else {
            let s2 = self.sigma * self.sigma;
            ((m - y) / s2, 1.0 / s2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poisson_deviance_is_twice_the_log_likelihood_ratio() {
        let s = Stats::new(
            &ProjectParams {
                noise: NoiseModel::Poisson { i0: 1e4 },
                ..ProjectParams::default()
            },
            1.0,
        );
        let (y, m) = (120.0f64, 100.0f64);
        let ll = |mu: f64| y * mu.ln() - mu;
        assert!((s.deviance(y, m) - 2.0 * (ll(y) - ll(m))).abs() < 1e-9);
        assert_eq!(s.deviance(y, y), 0.0);
        // Gradient of d/2 by finite differences.
        let h = 1e-4;
        let fd = (s.deviance(y, m + h) - s.deviance(y, m - h)) / (4.0 * h);
        assert!((fd - s.gradient_curvature(y, m).0).abs() < 1e-6);
    }

    #[test]
    fn losses_agree_near_zero_and_bound_outliers() {
        for loss in [Loss::Huber { c: 3.0 }, Loss::Cauchy { c: 3.0 }] {
            assert!((loss.rho(0.01) - 0.01).abs() < 1e-4);
            assert!(loss.rho(1e6) < 0.01 * 1e6);
            let h = 1e-6;
            let fd = (loss.rho(20.0 + h) - loss.rho(20.0 - h)) / (2.0 * h);
            assert!((fd - loss.weight(20.0)).abs() < 1e-6);
        }
    }

    #[test]
    fn symmetry_mask_flags_an_off_axis_blob_and_its_mirror_only() {
        let (nv, nu) = (16, 32);
        let mut p = vec![1.0; nv * nu];
        for v in 6..9 {
            for u in 22..25 {
                p[v * nu + u] += 0.5;
            }
        }
        let var = vec![1e-4; nv * nu];
        let keep = SymmetryMask::default().keep(&p, &var, nv, nu);
        assert!(!keep[7 * nu + 23] && !keep[7 * nu + (nu - 1 - 23)]);
        assert!(keep[0] && keep[15 * nu + 16]);
        let kept = keep.iter().filter(|&&k| k).count();
        // 3 × 3 blob + 3×3 window spill, dilated by 2, mirrored: a small part of the image.
        assert!(kept > nv * nu - 2 * 11 * 11, "{kept}");
    }
}
