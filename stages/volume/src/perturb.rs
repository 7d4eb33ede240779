//! Symmetry-broken variants of a lifted sequence: embedded spheres, smooth deformations,
//! correlated density noise — seeded, recorded (serde) and re-applicable.

mod materialize;

pub use materialize::materialize_perturbed;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{ParamError, VolumeError, check_positive, check_range};
use crate::lift::{LiftedSequence, ProfileView, Radial};

/// One kind of perturbation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// No perturbation (the symmetric family).
    Identity,
    /// Embedded high-density sphere(s).
    Sphere,
    /// A smooth random displacement of the material.
    Deformation,
    /// Correlated multiplicative density noise.
    Noise,
}

/// `variant = "sphere"` or `variant = ["sphere", "noise"]`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum VariantSpec {
    /// One variant.
    One(Variant),
    /// A combination (applied as deformation → noise → spheres, whatever the order written).
    Many(Vec<Variant>),
}

impl VariantSpec {
    /// True when `v` is requested.
    #[must_use]
    pub fn contains(&self, v: Variant) -> bool {
        match self {
            Self::One(x) => *x == v,
            Self::Many(xs) => xs.contains(&v),
        }
    }
}

/// Sphere parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SphereParams {
    /// Number of spheres per frame (default 1, allowed 1..=64).
    #[schemars(range(min = 1, max = 64))]
    pub count: usize,
    /// Radius as a fraction of the domain radius R (default 0.08, allowed (0, 0.5]).
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 0.5))]
    pub radius: f64,
    /// Density inside the sphere; it replaces the fluid's (default 3.0, allowed ≥ 0).
    #[schemars(range(min = 0.0))]
    pub density: f64,
    /// Fixed centre `[x, y, z]` in domain units; default: random in the mixing region.
    pub centre: Option<[f64; 3]>,
}

impl Default for SphereParams {
    fn default() -> Self {
        Self {
            count: 1,
            radius: 0.08,
            density: 3.0,
            centre: None,
        }
    }
}

/// Deformation parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DeformationParams {
    /// Largest displacement as a fraction of R (default 0.03, allowed (0, 0.5]).
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 0.5))]
    pub amplitude: f64,
    /// Shortest wavelength of the displacement field as a fraction of R (default 0.5, allowed
    /// [0.05, 100]); the field is band-limited below it.
    #[schemars(range(min = 0.05, max = 100.0))]
    pub min_wavelength: f64,
    /// Number of random Fourier modes (default 6, allowed 1..=64).
    #[schemars(range(min = 1, max = 64))]
    pub modes: usize,
    /// Radius of the support ball as a fraction of R, centred in the mixing region; `None`
    /// (default) deforms the whole domain.
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub support_radius: Option<f64>,
}

impl Default for DeformationParams {
    fn default() -> Self {
        Self {
            amplitude: 0.03,
            min_wavelength: 0.5,
            modes: 6,
            support_radius: None,
        }
    }
}

/// Correlated density-noise parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseParams {
    /// Relative standard deviation: `ρ' = ρ·(1 + amplitude·n)`, n of unit variance (default 0.05,
    /// allowed [0, 1]).
    #[schemars(range(min = 0.0, max = 1.0))]
    pub amplitude: f64,
    /// Correlation length as a fraction of R (default 0.1, allowed [0.01, 10]).
    #[schemars(range(min = 0.01, max = 10.0))]
    pub correlation_length: f64,
    /// Number of random Fourier modes (default 32, allowed 1..=512).
    #[schemars(range(min = 1, max = 512))]
    pub modes: usize,
    /// Radius of the support ball as a fraction of R, centred in the mixing region; `None`
    /// (default) covers the whole domain.
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub support_radius: Option<f64>,
}

impl Default for NoiseParams {
    fn default() -> Self {
        Self {
            amplitude: 0.05,
            correlation_length: 0.1,
            modes: 32,
            support_radius: None,
        }
    }
}

/// Parameters of the `perturb` stage.
///
/// ```
/// use sdt_volume::{PerturbParams, Variant};
/// let p: PerturbParams = serde_json::from_str(
///     r#"{"variant": ["sphere", "noise"], "sphere": {"radius": 0.1}, "seed": 7}"#).unwrap();
/// assert!(p.variant.contains(Variant::Noise));
/// p.validate().unwrap();
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbParams {
    /// Which perturbations (default `"identity"`).
    pub variant: VariantSpec,
    /// Sphere parameters.
    pub sphere: SphereParams,
    /// Deformation parameters.
    pub deformation: DeformationParams,
    /// Density-noise parameters.
    pub noise: NoiseParams,
    /// Draw new perturbations for every frame (`true`) or one per sequence, the same in every frame
    /// (`false`, default: a feature that persists in time).
    pub per_frame: bool,
    /// Fractional margin that defines the mixing region: density strictly between
    /// `ρ_min + m·Δ` and `ρ_max − m·Δ` of the frame (default 0.05, allowed [0, 0.5)).
    pub mixing_margin: f64,
    /// Extra seed mixed into the stage seed (default 0).
    pub seed: u64,
}

impl Default for PerturbParams {
    fn default() -> Self {
        Self {
            variant: VariantSpec::One(Variant::Identity),
            sphere: SphereParams::default(),
            deformation: DeformationParams::default(),
            noise: NoiseParams::default(),
            per_frame: false,
            mixing_margin: 0.05,
            seed: 0,
        }
    }
}

impl PerturbParams {
    /// Checks every field's range.
    ///
    /// # Errors
    /// A [`ParamError`] naming the first bad field (`sphere.radius`, …).
    pub fn validate(&self) -> Result<(), ParamError> {
        if let VariantSpec::Many(v) = &self.variant
            && v.is_empty()
        {
            return Err(ParamError::new(
                "variant",
                "[]",
                "\"identity\", \"sphere\", \"deformation\", \"noise\" or a non-empty list of them",
            ));
        }
        let s = &self.sphere;
        if !(1..=64).contains(&s.count) {
            return Err(ParamError::new("sphere.count", s.count, "1..=64"));
        }
        if !(s.radius.is_finite() && s.radius > 0.0 && s.radius <= 0.5) {
            return Err(ParamError::new("sphere.radius", s.radius, "(0, 0.5]"));
        }
        check_range("sphere.density", s.density, 0.0, f64::MAX, "finite and ≥ 0")?;
        if let Some(c) = s.centre
            && c.iter().any(|v| !v.is_finite())
        {
            return Err(ParamError::new(
                "sphere.centre",
                format!("{c:?}"),
                "finite [x, y, z]",
            ));
        }
        let d = &self.deformation;
        if !(d.amplitude.is_finite() && d.amplitude > 0.0 && d.amplitude <= 0.5) {
            return Err(ParamError::new(
                "deformation.amplitude",
                d.amplitude,
                "(0, 0.5]",
            ));
        }
        check_range(
            "deformation.min_wavelength",
            d.min_wavelength,
            0.05,
            100.0,
            "[0.05, 100]",
        )?;
        if !(1..=64).contains(&d.modes) {
            return Err(ParamError::new("deformation.modes", d.modes, "1..=64"));
        }
        if let Some(r) = d.support_radius {
            check_positive("deformation.support_radius", r)?;
        }
        let n = &self.noise;
        check_range("noise.amplitude", n.amplitude, 0.0, 1.0, "[0, 1]")?;
        check_range(
            "noise.correlation_length",
            n.correlation_length,
            0.01,
            10.0,
            "[0.01, 10]",
        )?;
        if !(1..=512).contains(&n.modes) {
            return Err(ParamError::new("noise.modes", n.modes, "1..=512"));
        }
        if let Some(r) = n.support_radius {
            check_positive("noise.support_radius", r)?;
        }
        if !(self.mixing_margin.is_finite() && (0.0..0.5).contains(&self.mixing_margin)) {
            return Err(ParamError::new(
                "mixing_margin",
                self.mixing_margin,
                "[0, 0.5)",
            ));
        }
        Ok(())
    }
}

/// A ball `|p − centre| ≤ radius` (a perturbation's support).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ball {
    /// Centre `[x, y, z]`.
    pub centre: [f64; 3],
    /// Radius.
    pub radius: f64,
}

impl Ball {
    /// Squared distance from the centre.
    #[inline]
    #[must_use]
    pub fn dist2(&self, p: [f64; 3]) -> f64 {
        (0..3).map(|a| (p[a] - self.centre[a]).powi(2)).sum()
    }

    /// True when `p` is inside (closed).
    #[inline]
    #[must_use]
    pub fn contains(&self, p: [f64; 3]) -> bool {
        self.dist2(p) <= self.radius * self.radius
    }

    /// Smooth window: 1 at the centre, `cos²` taper to 0 at the radius, 0 outside.
    #[inline]
    #[must_use]
    pub fn window(&self, p: [f64; 3]) -> f64 {
        let d2 = self.dist2(p);
        if d2 >= self.radius * self.radius {
            0.0
        } else {
            let c = (0.5 * std::f64::consts::PI * d2.sqrt() / self.radius).cos();
            c * c
        }
    }
}

/// An embedded sphere whose density replaces the fluid's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sphere {
    /// Centre `[x, y, z]`.
    pub centre: [f64; 3],
    /// Radius.
    pub radius: f64,
    /// Density inside.
    pub density: f64,
    /// True when the centre was drawn from the mixing region (false: fixed, or the fallback to
    /// the whole domain when the frame has no mixing region).
    pub in_mixing_region: bool,
}

impl Sphere {
    /// The sphere as a ball.
    #[must_use]
    pub fn ball(&self) -> Ball {
        Ball {
            centre: self.centre,
            radius: self.radius,
        }
    }
}

/// A plane-wave mode `cos(k·p + phase)` with a vector amplitude.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mode {
    /// Wave vector.
    pub k: [f64; 3],
    /// Phase.
    pub phase: f64,
    /// Amplitude per component (displacement) or in `[0]` (scalar noise).
    pub amplitude: [f64; 3],
}

impl Mode {
    #[inline]
    fn cos(&self, p: [f64; 3]) -> f64 {
        (self.k[0] * p[0] + self.k[1] * p[1] + self.k[2] * p[2] + self.phase).cos()
    }
}

/// A smooth displacement `u(p) = w(p)·Σ a_m cos(k_m·p + φ_m)` with `|u| ≤ amplitude`; the
/// deformed density is `ρ(p − u(p))`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Deformation {
    /// Bound on `|u|`.
    pub amplitude: f64,
    /// The modes.
    pub modes: Vec<Mode>,
    /// Support (`None`: the whole domain).
    pub support: Option<Ball>,
}

impl Deformation {
    /// The displacement at `p`.
    #[must_use]
    pub fn displacement(&self, p: [f64; 3]) -> [f64; 3] {
        self.windowed(p, || self.mode_sum(p))
    }

    /// `Σ a_m cos(k_m·p + φ_m)`, unwindowed.
    #[inline]
    fn mode_sum(&self, p: [f64; 3]) -> [f64; 3] {
        let mut u = [0.0; 3];
        for m in &self.modes {
            let c = m.cos(p);
            for (ua, ma) in u.iter_mut().zip(m.amplitude) {
                *ua += ma * c;
            }
        }
        u
    }

    /// The displacement at `p` from its unwindowed mode sum `Σ a_m cos(k_m·p + φ_m)`, evaluated
    /// only where the window is non-zero.
    #[inline]
    fn windowed(&self, p: [f64; 3], mode_sum: impl FnOnce() -> [f64; 3]) -> [f64; 3] {
        let w = self.support.map_or(1.0, |b| b.window(p));
        if w == 0.0 {
            return [0.0; 3];
        }
        mode_sum().map(|v| v * w)
    }
}

/// Correlated noise `ρ' = ρ·max(0, 1 + w(p)·amplitude·n(p))`, `n = √(2/M) Σ cos(k_m·p + φ_m)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DensityNoise {
    /// Relative standard deviation.
    pub amplitude: f64,
    /// Correlation length.
    pub correlation_length: f64,
    /// The modes.
    pub modes: Vec<Mode>,
    /// Support (`None`: the whole domain).
    pub support: Option<Ball>,
}

impl DensityNoise {
    /// The factor multiplying the density at `p`.
    #[must_use]
    pub fn factor(&self, p: [f64; 3]) -> f64 {
        self.factor_from(p, || self.mode_sum(p))
    }

    /// `Σ cos(k_m·p + φ_m)`, unnormalised and unwindowed.
    #[inline]
    fn mode_sum(&self, p: [f64; 3]) -> f64 {
        self.modes.iter().map(|m| m.cos(p)).sum::<f64>()
    }

    /// The factor at `p` from the raw mode sum `Σ cos(k_m·p + φ_m)`, evaluated only where the
    /// window is non-zero.
    #[inline]
    fn factor_from(&self, p: [f64; 3], mode_sum: impl FnOnce() -> f64) -> f64 {
        let w = self.support.map_or(1.0, |b| b.window(p));
        if w == 0.0 {
            return 1.0;
        }
        let norm = (2.0 / self.modes.len() as f64).sqrt();
        let n: f64 = mode_sum() * norm;
        (1.0 + w * self.amplitude * n).max(0.0)
    }
}

/// What was done to one frame: serialisable, and re-applicable with [`materialize_perturbed`] or
/// [`FramePerturbation::density`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FramePerturbation {
    /// Frame index.
    pub frame: usize,
    /// The seed of this frame's random stream.
    pub seed: u64,
    /// Embedded spheres (applied last).
    pub spheres: Vec<Sphere>,
    /// Deformation (applied first).
    pub deformation: Option<Deformation>,
    /// Density noise (applied after the deformation).
    pub noise: Option<DensityNoise>,
}

/// Where a perturbation can change the density.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Support {
    /// Nowhere.
    None,
    /// Within these balls only (see [`FramePerturbation::support_balls`]).
    Local,
    /// Anywhere in the material.
    Global,
}

impl FramePerturbation {
    /// The identity for frame `frame`.
    #[must_use]
    pub fn identity(frame: usize) -> Self {
        Self {
            frame,
            seed: 0,
            spheres: Vec::new(),
            deformation: None,
            noise: None,
        }
    }

    /// True when nothing is changed.
    #[must_use]
    pub fn is_identity(&self) -> bool {
        self.spheres.is_empty() && self.deformation.is_none() && self.noise.is_none()
    }

    /// True when only spheres are present (exact superposition of chords applies).
    #[must_use]
    pub fn spheres_only(&self) -> bool {
        !self.spheres.is_empty() && self.deformation.is_none() && self.noise.is_none()
    }

    /// Kind of support.
    #[must_use]
    pub fn support(&self) -> Support {
        if self.is_identity() {
            Support::None
        } else if self
            .deformation
            .as_ref()
            .is_some_and(|d| d.support.is_none())
            || self.noise.as_ref().is_some_and(|n| n.support.is_none())
        {
            Support::Global
        } else {
            Support::Local
        }
    }

    /// Balls outside which the density equals the base (meaningful for [`Support::Local`]).
    #[must_use]
    pub fn support_balls(&self) -> Vec<Ball> {
        let mut b: Vec<Ball> = self.spheres.iter().map(Sphere::ball).collect();
        b.extend(self.deformation.as_ref().and_then(|d| d.support));
        b.extend(self.noise.as_ref().and_then(|n| n.support));
        b
    }

    /// The perturbed density at `p` over the base profile `base`.
    #[must_use]
    pub fn density(&self, base: &ProfileView<'_>, p: [f64; 3]) -> f64 {
        let r = p[0].hypot(p[1]);
        self.compose(
            base,
            p,
            (r, base.radial(r)),
            base.z_weights(p[2]),
            |d| d.mode_sum(p),
            |n| n.mode_sum(p),
        )
    }

    /// The density at `p` given what a caller may have computed for many points at once: the
    /// radius `r = |(p_x, p_y)|` with its position among the profile's radial nodes
    /// ([`ProfileView::radial`]), the profile's z weights `zw` at `p_z`, and (called only where
    /// needed) the raw mode sums of the deformation and the noise at `p`. The one place where the
    /// perturbations are composed, shared by [`FramePerturbation::density`] and
    /// [`materialize_perturbed`].
    #[inline]
    fn compose(
        &self,
        base: &ProfileView<'_>,
        p: [f64; 3],
        (r, at): (f64, Radial),
        zw: Option<(usize, usize, f64)>,
        deformation_sum: impl FnOnce(&Deformation) -> [f64; 3],
        noise_sum: impl FnOnce(&DensityNoise) -> f64,
    ) -> f64 {
        for s in self.spheres.iter().rev() {
            if s.ball().contains(p) {
                return s.density;
            }
        }
        let (lo, hi) = (
            base.grid.z0,
            base.grid.z0 + base.grid.nz as f64 * base.grid.dz,
        );
        if r > base.radius() || !(lo..=hi).contains(&p[2]) {
            return 0.0;
        }
        let mut rho = match &self.deformation {
            Some(d) => {
                let u = d.windowed(p, || deformation_sum(d));
                if u == [0.0; 3] {
                    base.eval_at(zw, at)
                } else {
                    // Displaced sample point, kept inside the material so the walls stay put.
                    let q = [p[0] - u[0], p[1] - u[1], (p[2] - u[2]).clamp(lo, hi)];
                    base.eval_rz((q[0] * q[0] + q[1] * q[1]).sqrt().min(base.radius()), q[2])
                }
            }
            None => base.eval_at(zw, at),
        };
        if let Some(n) = &self.noise {
            rho *= n.factor_from(p, || noise_sum(n));
        }
        rho
    }
}

/// SplitMix64 step: mixes the stage seed, sequence and frame into a stream seed.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of frame `frame`'s stream (`None`: the per-sequence stream).
#[must_use]
pub fn stream_seed(seed: u64, sequence_id: u64, frame: Option<usize>) -> u64 {
    mix(mix(mix(seed) ^ sequence_id) ^ frame.map_or(u64::MAX, |f| f as u64))
}

/// True when the density at `(r, z)` of frame `base` lies strictly inside its two phases.
fn in_mixing_region(
    base: &ProfileView<'_>,
    range: (f64, f64),
    margin: f64,
    r: f64,
    z: f64,
) -> bool {
    let (lo, hi) = range;
    let d = hi - lo;
    if d <= 0.0 {
        return false;
    }
    let v = base.eval_rz(r, z);
    v > lo + margin * d && v < hi - margin * d
}

fn density_range(base: &ProfileView<'_>) -> (f64, f64) {
    base.values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(f64::from(v)), b.max(f64::from(v)))
        })
}

/// Draws a point uniformly in the cylinder shrunk by `inset` (radially and axially) and, where it
/// can within a bounded number of tries, inside the mixing region of any of `frames`.
fn draw_point(
    rng: &mut ChaCha8Rng,
    seq: &LiftedSequence,
    frames: &[usize],
    margin: f64,
    inset: f64,
) -> ([f64; 3], bool) {
    let g = seq.grid;
    let r_max = (seq.radius - inset).max(0.0);
    let (z_lo, z_hi) = (g.z0 + inset, g.z0 + g.nz as f64 * g.dz - inset);
    let (z_lo, z_hi) = if z_lo < z_hi {
        (z_lo, z_hi)
    } else {
        (g.z_mid(), g.z_mid())
    };
    let ranges: Vec<(f64, f64)> = frames
        .iter()
        .map(|&t| density_range(&seq.profile(t)))
        .collect();
    let mut candidate = [0.0; 3];
    for _ in 0..4096 {
        let rr = r_max * rng.random::<f64>().sqrt();
        let phi = 2.0 * std::f64::consts::PI * rng.random::<f64>();
        let z = z_lo + (z_hi - z_lo) * rng.random::<f64>();
        candidate = [rr * phi.cos(), rr * phi.sin(), z];
        if frames
            .iter()
            .zip(&ranges)
            .any(|(&t, &range)| in_mixing_region(&seq.profile(t), range, margin, rr, z))
        {
            return (candidate, true);
        }
    }
    (candidate, false)
}

/// Random unit vector.
fn direction(rng: &mut ChaCha8Rng) -> [f64; 3] {
    let z = 2.0 * rng.random::<f64>() - 1.0;
    let phi = 2.0 * std::f64::consts::PI * rng.random::<f64>();
    let s = (1.0 - z * z).max(0.0).sqrt();
    [s * phi.cos(), s * phi.sin(), z]
}

fn draw_deformation(
    rng: &mut ChaCha8Rng,
    p: &DeformationParams,
    seq: &LiftedSequence,
    frames: &[usize],
    margin: f64,
) -> Deformation {
    let r = seq.radius;
    let amplitude = p.amplitude * r;
    let k_max = 2.0 * std::f64::consts::PI / (p.min_wavelength * r);
    // Random vector amplitudes scaled so that Σ|a_m| = amplitude bounds |u|.
    let mut modes: Vec<Mode> = (0..p.modes)
        .map(|_| {
            let kd = direction(rng);
            let kmag = k_max * (0.25 + 0.75 * rng.random::<f64>());
            let ad = direction(rng);
            let w = 0.5 + rng.random::<f64>();
            Mode {
                k: kd.map(|v| v * kmag),
                phase: 2.0 * std::f64::consts::PI * rng.random::<f64>(),
                amplitude: ad.map(|v| v * w),
            }
        })
        .collect();
    let total: f64 = modes
        .iter()
        .map(|m| m.amplitude.iter().map(|a| a * a).sum::<f64>().sqrt())
        .sum();
    for m in &mut modes {
        m.amplitude = m.amplitude.map(|a| a * amplitude / total);
    }
    let support = p.support_radius.map(|s| Ball {
        centre: draw_point(rng, seq, frames, margin, 0.0).0,
        radius: s * r,
    });
    Deformation {
        amplitude,
        modes,
        support,
    }
}

fn draw_noise(
    rng: &mut ChaCha8Rng,
    p: &NoiseParams,
    seq: &LiftedSequence,
    frames: &[usize],
    margin: f64,
) -> DensityNoise {
    let ell = p.correlation_length * seq.radius;
    // Gaussian spectrum: k ~ N(0, 1/ℓ²) per component gives correlation exp(−d²/(2ℓ²)).
    let modes = (0..p.modes)
        .map(|_| {
            let mut k = [0.0; 3];
            for v in &mut k {
                let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
                *v = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos() / ell;
            }
            Mode {
                k,
                phase: 2.0 * std::f64::consts::PI * rng.random::<f64>(),
                amplitude: [1.0, 0.0, 0.0],
            }
        })
        .collect();
    let support = p.support_radius.map(|s| Ball {
        centre: draw_point(rng, seq, frames, margin, 0.0).0,
        radius: s * seq.radius,
    });
    DensityNoise {
        amplitude: p.amplitude,
        correlation_length: ell,
        modes,
        support,
    }
}

fn draw_spheres(
    rng: &mut ChaCha8Rng,
    p: &SphereParams,
    seq: &LiftedSequence,
    frames: &[usize],
    margin: f64,
) -> Vec<Sphere> {
    let radius = p.radius * seq.radius;
    let mut out: Vec<Sphere> = Vec::with_capacity(p.count);
    for _ in 0..p.count {
        if let Some(c) = p.centre {
            out.push(Sphere {
                centre: c,
                radius,
                density: p.density,
                in_mixing_region: false,
            });
            continue;
        }
        // Inside the material, not overlapping an earlier sphere (so chords superpose exactly).
        let mut best = None;
        for _ in 0..64 {
            let (c, mixing) = draw_point(rng, seq, frames, margin, radius);
            let s = Sphere {
                centre: c,
                radius,
                density: p.density,
                in_mixing_region: mixing,
            };
            if out
                .iter()
                .all(|o| o.ball().dist2(c).sqrt() > o.radius + radius)
            {
                best = Some(s);
                break;
            }
            best.get_or_insert(s);
        }
        out.extend(best);
    }
    out
}

/// Draws the perturbations of every frame of `seq`.
///
/// The random stream of frame `t` is seeded from `(seed ^ params.seed, sequence_id, t)` (or
/// `(…, sequence_id)` alone when `per_frame = false`), so results are deterministic per
/// (seed, sequence, frame) and independent of thread count and of other frames.
///
/// # Errors
/// Bad parameters.
pub fn perturb(
    seq: &LiftedSequence,
    params: &PerturbParams,
    seed: u64,
    sequence_id: u64,
) -> Result<Vec<FramePerturbation>, VolumeError> {
    params.validate()?;
    let nt = seq.num_frames();
    let all: Vec<usize> = (0..nt).collect();
    let stage_seed = seed ^ params.seed;
    let out = (0..nt)
        .into_par_iter()
        .map(|t| {
            let (stream, frames) = if params.per_frame {
                (stream_seed(stage_seed, sequence_id, Some(t)), vec![t])
            } else {
                (stream_seed(stage_seed, sequence_id, None), all.clone())
            };
            let v = &params.variant;
            let m = params.mixing_margin;
            // Draw in a fixed order so each kind's stream does not depend on the others' presence.
            let sub = |tag: u64| ChaCha8Rng::seed_from_u64(mix(stream ^ tag));
            let deformation = v
                .contains(Variant::Deformation)
                .then(|| draw_deformation(&mut sub(1), &params.deformation, seq, &frames, m));
            let noise = v
                .contains(Variant::Noise)
                .then(|| draw_noise(&mut sub(2), &params.noise, seq, &frames, m));
            let spheres = if v.contains(Variant::Sphere) {
                draw_spheres(&mut sub(3), &params.sphere, seq, &frames, m)
            } else {
                Vec::new()
            };
            FramePerturbation {
                frame: t,
                seed: stream,
                spheres,
                deformation,
                noise,
            }
        })
        .collect();
    Ok(out)
}
