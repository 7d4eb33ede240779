//! Acquisition geometry: detectors, parallel and cone beams, rays (see `docs/conventions.md`).

use serde::{Deserialize, Serialize};

use crate::VolumeGrid;
use crate::error::ParamError;

/// A flat detector: `nu` columns × `nv` rows of pixels `du × dv`.
///
/// Pixel centres: `u_c = (iu + 0.5 − nu/2)·du + offset_u`,
/// `v_c = v_centre + (iv + 0.5 − nv/2)·dv + offset_v`; `v_centre` defaults to the volume's z centre
/// (see [`Geometry::resolved`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Detector {
    /// Columns.
    pub nu: usize,
    /// Rows (along z).
    pub nv: usize,
    /// Column pitch.
    pub du: f64,
    /// Row pitch.
    pub dv: f64,
    /// Shift of the detector along u.
    #[serde(default)]
    pub offset_u: f64,
    /// Shift of the detector along v.
    #[serde(default)]
    pub offset_v: f64,
    /// Height of the detector centre (and of the cone source); `None` = the volume's z centre.
    #[serde(default)]
    pub v_centre: Option<f64>,
}

impl Detector {
    /// The detector whose pixels match the grid's voxels (`nu = nx`, `nv = nz`, `du = dx`, `dv = dz`).
    #[must_use]
    pub fn matching(grid: &VolumeGrid) -> Self {
        Self {
            nu: grid.nx,
            nv: grid.nz,
            du: grid.dx,
            dv: grid.dz,
            offset_u: 0.0,
            offset_v: 0.0,
            v_centre: Some(grid.z_mid()),
        }
    }

    /// u of column `iu`'s centre.
    #[inline]
    #[must_use]
    pub fn u_centre(&self, iu: usize) -> f64 {
        (iu as f64 + 0.5 - self.nu as f64 / 2.0) * self.du + self.offset_u
    }

    /// Height of row `iv`'s centre (with `v_centre` taken as 0 when unresolved).
    #[inline]
    #[must_use]
    pub fn v_pixel(&self, iv: usize) -> f64 {
        self.v_centre.unwrap_or(0.0) + self.v_offset(iv)
    }

    /// Row `iv`'s centre relative to `v_centre`.
    #[inline]
    #[must_use]
    pub fn v_offset(&self, iv: usize) -> f64 {
        (iv as f64 + 0.5 - self.nv as f64 / 2.0) * self.dv + self.offset_v
    }

    /// Number of pixels.
    #[must_use]
    pub fn len(&self) -> usize {
        self.nu * self.nv
    }

    /// True when the detector has no pixel.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks sizes and pitches.
    ///
    /// # Errors
    /// A [`ParamError`] naming the field (`detector.nu`, …).
    pub fn validate(&self) -> Result<(), ParamError> {
        for (name, n) in [("detector.nu", self.nu), ("detector.nv", self.nv)] {
            if !(1..=65536).contains(&n) {
                return Err(ParamError::new(name, n, "1..=65536"));
            }
        }
        for (name, d) in [("detector.du", self.du), ("detector.dv", self.dv)] {
            if !(d.is_finite() && d > 0.0) {
                return Err(ParamError::new(name, d, "finite and > 0"));
            }
        }
        for (name, d) in [
            ("detector.offset_u", self.offset_u),
            ("detector.offset_v", self.offset_v),
            ("detector.v_centre", self.v_centre.unwrap_or(0.0)),
        ] {
            if !d.is_finite() {
                return Err(ParamError::new(name, d, "finite"));
            }
        }
        Ok(())
    }
}

/// Parallel-beam geometry: rays along `d = (−sin θ, cos θ, 0)`, detector axis `e_u = (cos θ, sin θ, 0)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParallelBeam {
    /// View angles θ in radians.
    pub angles: Vec<f64>,
    /// The detector.
    pub detector: Detector,
}

/// Cone-beam geometry with a circular source orbit around the z axis.
///
/// The source sits at `c − source_distance·d`, the detector plane at `c + detector_distance·d`, `c`
/// the point on the axis at height `v_centre`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConeBeam {
    /// View angles θ in radians.
    pub angles: Vec<f64>,
    /// The detector (pixel pitch measured in the detector plane).
    pub detector: Detector,
    /// Source to rotation axis.
    pub source_distance: f64,
    /// Rotation axis to detector plane.
    pub detector_distance: f64,
}

impl ConeBeam {
    /// Magnification `(source_distance + detector_distance) / source_distance`.
    #[must_use]
    pub fn magnification(&self) -> f64 {
        (self.source_distance + self.detector_distance) / self.source_distance
    }
}

/// A projection geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Geometry {
    /// Parallel beam.
    Parallel(ParallelBeam),
    /// Cone beam.
    Cone(ConeBeam),
}

/// `n` angles evenly over 360°: `θ_k = 2πk/n` (radians).
#[must_use]
pub fn even_angles(n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| 2.0 * std::f64::consts::PI * k as f64 / n as f64)
        .collect()
}

/// A ray `origin + t·direction` (`direction` unit length).
///
/// Parallel rays have their origin on the plane through the axis perpendicular to the ray (so the
/// useful `t` range is negative and positive); cone rays start at the source (`t ≥ 0`). Use
/// [`Ray::clip_grid`] or [`Ray::clip_cylinder`] for the range that meets the material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// A point on the ray.
    pub origin: [f64; 3],
    /// Unit direction.
    pub direction: [f64; 3],
}

impl Ray {
    /// The point at parameter `t`.
    #[inline]
    #[must_use]
    pub fn at(&self, t: f64) -> [f64; 3] {
        [
            self.origin[0] + t * self.direction[0],
            self.origin[1] + t * self.direction[1],
            self.origin[2] + t * self.direction[2],
        ]
    }

    /// The `t` interval inside the box `[lo, hi]`, or `None` when the ray misses it.
    #[must_use]
    pub fn clip_box(&self, lo: [f64; 3], hi: [f64; 3]) -> Option<(f64, f64)> {
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for a in 0..3 {
            let (o, d) = (self.origin[a], self.direction[a]);
            if d == 0.0 {
                if o < lo[a] || o > hi[a] {
                    return None;
                }
            } else {
                let (ta, tb) = ((lo[a] - o) / d, (hi[a] - o) / d);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        (t0 < t1).then_some((t0, t1))
    }

    /// The `t` interval inside the grid's bounding box.
    #[must_use]
    pub fn clip_grid(&self, grid: &VolumeGrid) -> Option<(f64, f64)> {
        self.clip_box(grid.lower(), grid.upper())
    }

    /// The `t` interval inside the cylinder `x² + y² ≤ radius²`, `z ∈ [z_lo, z_hi]`.
    #[must_use]
    pub fn clip_cylinder(&self, radius: f64, z_lo: f64, z_hi: f64) -> Option<(f64, f64)> {
        let [ox, oy, _] = self.origin;
        let [dx, dy, _] = self.direction;
        let a = dx * dx + dy * dy;
        let (mut t0, mut t1) = if a == 0.0 {
            if ox * ox + oy * oy > radius * radius {
                return None;
            }
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            // Closest approach and half chord, written to avoid cancellation.
            let tc = -(ox * dx + oy * dy) / a;
            let (px, py) = (ox + tc * dx, oy + tc * dy);
            let h2 = (radius * radius - (px * px + py * py)) / a;
            if h2 <= 0.0 {
                return None;
            }
            let h = h2.sqrt();
            (tc - h, tc + h)
        };
        let (o, d) = (self.origin[2], self.direction[2]);
        if d == 0.0 {
            if o < z_lo || o > z_hi {
                return None;
            }
        } else {
            let (ta, tb) = ((z_lo - o) / d, (z_hi - o) / d);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        (t0 < t1).then_some((t0, t1))
    }
}

impl Geometry {
    /// The view angles (radians).
    #[must_use]
    pub fn angles(&self) -> &[f64] {
        match self {
            Self::Parallel(p) => &p.angles,
            Self::Cone(c) => &c.angles,
        }
    }

    /// The detector.
    #[must_use]
    pub fn detector(&self) -> &Detector {
        match self {
            Self::Parallel(p) => &p.detector,
            Self::Cone(c) => &c.detector,
        }
    }

    fn detector_mut(&mut self) -> &mut Detector {
        match self {
            Self::Parallel(p) => &mut p.detector,
            Self::Cone(c) => &mut c.detector,
        }
    }

    /// Number of views.
    #[must_use]
    pub fn num_views(&self) -> usize {
        self.angles().len()
    }

    /// Shape of one frame's projections `[view, v, u]`.
    #[must_use]
    pub fn shape(&self) -> [usize; 3] {
        let d = self.detector();
        [self.num_views(), d.nv, d.nu]
    }

    /// A copy with `detector.v_centre` set to the grid's z centre where it was `None`.
    ///
    /// Projectors resolve their geometry this way; call it before [`Geometry::ray`] when you want
    /// the same rays as a projector built on `grid`.
    #[must_use]
    pub fn resolved(&self, grid: &VolumeGrid) -> Self {
        let mut g = self.clone();
        let d = g.detector_mut();
        d.v_centre = Some(d.v_centre.unwrap_or(grid.z_mid()));
        g
    }

    /// The ray through the centre of pixel `(iv, iu)` of view `view`.
    ///
    /// # Panics
    /// If `view` is out of range.
    #[must_use]
    pub fn ray(&self, view: usize, iv: usize, iu: usize) -> Ray {
        let theta = self.angles()[view];
        let (s, c) = theta.sin_cos();
        let det = self.detector();
        let u = det.u_centre(iu);
        match self {
            Self::Parallel(_) => Ray {
                origin: [u * c, u * s, det.v_pixel(iv)],
                direction: [-s, c, 0.0],
            },
            Self::Cone(cb) => {
                let vc = det.v_centre.unwrap_or(0.0);
                let source = [cb.source_distance * s, -cb.source_distance * c, vc];
                let pixel = [
                    -cb.detector_distance * s + u * c,
                    cb.detector_distance * c + u * s,
                    vc + det.v_offset(iv),
                ];
                let d = [
                    pixel[0] - source[0],
                    pixel[1] - source[1],
                    pixel[2] - source[2],
                ];
                let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                Ray {
                    origin: source,
                    direction: [d[0] / n, d[1] / n, d[2] / n],
                }
            }
        }
    }

    /// Checks the detector, the angles and the distances.
    ///
    /// # Errors
    /// A [`ParamError`] naming the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.detector().validate()?;
        let n = self.num_views();
        if !(1..=100_000).contains(&n) {
            return Err(ParamError::new("num_views", n, "1..=100000"));
        }
        if let Some(a) = self.angles().iter().find(|a| !a.is_finite()) {
            return Err(ParamError::new("angles_deg", a, "finite"));
        }
        if let Self::Cone(c) = self {
            if !(c.source_distance.is_finite() && c.source_distance > 0.0) {
                return Err(ParamError::new(
                    "source_distance",
                    c.source_distance,
                    "finite and > 0",
                ));
            }
            if !(c.detector_distance.is_finite() && c.detector_distance >= 0.0) {
                return Err(ParamError::new(
                    "detector_distance",
                    c.detector_distance,
                    "finite and ≥ 0",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det() -> Detector {
        Detector {
            nu: 4,
            nv: 2,
            du: 0.5,
            dv: 1.0,
            offset_u: 0.0,
            offset_v: 0.0,
            v_centre: Some(1.0),
        }
    }

    #[test]
    fn parallel_ray_follows_the_convention() {
        let g = Geometry::Parallel(ParallelBeam {
            angles: vec![0.0, std::f64::consts::FRAC_PI_2],
            detector: det(),
        });
        let r = g.ray(0, 0, 3);
        // θ = 0: rays along +y, u = x.
        assert_eq!(r.direction, [-0.0, 1.0, 0.0]);
        assert!((r.origin[0] - 0.75).abs() < 1e-15 && (r.origin[2] - 0.5).abs() < 1e-15);
        let r = g.ray(1, 1, 3);
        assert!((r.direction[0] + 1.0).abs() < 1e-15);
        assert!((r.origin[1] - 0.75).abs() < 1e-15 && (r.origin[2] - 1.5).abs() < 1e-15);
    }

    #[test]
    fn cone_ray_goes_from_source_to_pixel() {
        let g = Geometry::Cone(ConeBeam {
            angles: vec![0.3],
            detector: det(),
            source_distance: 5.0,
            detector_distance: 3.0,
        });
        let r = g.ray(0, 1, 2);
        let (s, c) = 0.3f64.sin_cos();
        assert!((r.origin[0] - 5.0 * s).abs() < 1e-12 && (r.origin[1] + 5.0 * c).abs() < 1e-12);
        let n: f64 = r.direction.iter().map(|d| d * d).sum();
        assert!((n - 1.0).abs() < 1e-12);
        // The pixel lies on the ray at distance |pixel − source|.
        let pixel = [-3.0 * s + 0.25 * c, 3.0 * c + 0.25 * s, 1.5];
        let t = ((pixel[0] - r.origin[0]).powi(2)
            + (pixel[1] - r.origin[1]).powi(2)
            + (pixel[2] - r.origin[2]).powi(2))
        .sqrt();
        let p = r.at(t);
        for a in 0..3 {
            assert!((p[a] - pixel[a]).abs() < 1e-12);
        }
    }

    #[test]
    fn clipping() {
        let r = Ray {
            origin: [0.5, -10.0, 0.0],
            direction: [0.0, 1.0, 0.0],
        };
        let (t0, t1) = r.clip_cylinder(1.0, -1.0, 1.0).unwrap();
        let half = (1.0f64 - 0.25).sqrt();
        assert!((t0 - (10.0 - half)).abs() < 1e-12 && (t1 - (10.0 + half)).abs() < 1e-12);
        let (t0, t1) = r.clip_box([-1.0; 3], [1.0; 3]).unwrap();
        assert!((t0 - 9.0).abs() < 1e-12 && (t1 - 11.0).abs() < 1e-12);
        assert!(r.clip_cylinder(1.0, 0.5, 1.0).is_none());
        assert!(r.clip_cylinder(0.4, -1.0, 1.0).is_none());
    }

    #[test]
    fn serde_round_trip_and_validation() {
        let g = Geometry::Cone(ConeBeam {
            angles: even_angles(3),
            detector: det(),
            source_distance: 5.0,
            detector_distance: 3.0,
        });
        let s = serde_json::to_string(&g).unwrap();
        assert!(s.contains(r#""kind":"cone""#));
        assert_eq!(serde_json::from_str::<Geometry>(&s).unwrap(), g);
        let mut bad = g.clone();
        if let Geometry::Cone(c) = &mut bad {
            c.source_distance = 0.0;
        }
        assert_eq!(bad.validate().unwrap_err().parameter, "source_distance");
    }
}
