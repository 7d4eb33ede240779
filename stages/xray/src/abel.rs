//! The Abel operator: an axisymmetric profile `[z, r]` to its parallel-beam projection `[v, u]`.

use rayon::prelude::*;

use crate::VolumeGrid;
use crate::error::XrayError;
use crate::geometry::Detector;
use crate::operator::LinearOperator;
use crate::parallel::{RowWeights, row_weights};

/// Exact line integrals of a piecewise-linear radial profile.
///
/// The profile has nodes `r_j = j·dr`, `j = 0..nr`, is linear between them and zero beyond
/// `R = (nr − 1)·dr`; its rows sit on the z centres of `grid` and are interpolated linearly in z
/// exactly as [`sdt_volume::ProfileView`] does. A parallel ray at distance `u` from the axis sees
/// `p(u) = 2∫_{|u|}^{R} f(r) r / √(r² − u²) dr`, which for a linear piece has a closed form, so the
/// operator is a dense `nu × nr` matrix `A` (the same for every view) and one interpolation from
/// rows to detector rows.
#[derive(Debug, Clone)]
pub struct AbelOperator {
    nz: usize,
    nr: usize,
    nu: usize,
    nv: usize,
    /// `A[u][j]`, row-major.
    a: Vec<f64>,
    rows: Vec<RowWeights>,
    /// For each profile row: the detector rows that read it, with their weights.
    readers: Vec<Vec<(usize, f32)>>,
}

/// `∫_a^b r/√(r²−u²) dr` and `∫_a^b r²/√(r²−u²) dr` for `u ≤ a ≤ b`.
fn segment_moments(a: f64, b: f64, u: f64) -> (f64, f64) {
    let sq = |r: f64| ((r - u) * (r + u)).max(0.0).sqrt();
    let (sa, sb) = (sq(a), sq(b));
    let i0 = sb - sa;
    let log_term = if u == 0.0 {
        0.0
    } else {
        u * u * ((b + sb) / (a + sa)).ln()
    };
    let i1 = 0.5 * (b * sb - a * sa + log_term);
    (i0, i1)
}

/// Row `u` of the Abel matrix for nodes `j·dr`, `j < nr`: `p(u) = Σ_j A[j]·f_j`.
#[must_use]
pub fn abel_row(u: f64, nr: usize, dr: f64) -> Vec<f64> {
    let u = u.abs();
    let mut row = vec![0.0; nr];
    for j in 0..nr.saturating_sub(1) {
        let (r0, r1) = (j as f64 * dr, (j + 1) as f64 * dr);
        if r1 <= u {
            continue;
        }
        let (i0, i1) = segment_moments(r0.max(u), r1, u);
        // f = f_j (r1 − r)/dr + f_{j+1} (r − r0)/dr on [r0, r1].
        row[j] += 2.0 * (r1 * i0 - i1) / dr;
        row[j + 1] += 2.0 * (i1 - r0 * i0) / dr;
    }
    row
}

impl AbelOperator {
    /// Profile rows on `grid`'s z centres with `nr` radial nodes of spacing `dr`, projected onto
    /// `detector` (`v_centre = None` means the grid's z centre).
    ///
    /// # Errors
    /// An invalid grid, detector or radial grid.
    pub fn new(
        grid: &VolumeGrid,
        nr: usize,
        dr: f64,
        detector: &Detector,
    ) -> Result<Self, XrayError> {
        grid.validate()?;
        detector.validate()?;
        if nr < 2 {
            return Err(crate::ParamError::new("radial nodes", nr, "≥ 2").into());
        }
        if !(dr.is_finite() && dr > 0.0) {
            return Err(crate::ParamError::new("dr", dr, "finite and > 0").into());
        }
        let mut det = detector.clone();
        det.v_centre = Some(det.v_centre.unwrap_or(grid.z_mid()));
        let a: Vec<f64> = (0..det.nu)
            .into_par_iter()
            .flat_map_iter(|iu| abel_row(det.u_centre(iu), nr, dr))
            .collect();
        let rows = row_weights(grid, (0..det.nv).map(|iv| det.v_pixel(iv)));
        let mut readers = vec![Vec::new(); grid.nz];
        for (iv, row) in rows.iter().enumerate() {
            if let Some((k0, k1, w0, w1)) = *row {
                readers[k0].push((iv, w0));
                readers[k1].push((iv, w1));
            }
        }
        Ok(Self {
            nz: grid.nz,
            nr,
            nu: det.nu,
            nv: det.nv,
            a,
            rows,
            readers,
        })
    }

    /// The matrix entry `A[iu][j]`.
    #[must_use]
    pub fn entry(&self, iu: usize, j: usize) -> f64 {
        self.a[iu * self.nr + j]
    }
}

impl LinearOperator for AbelOperator {
    fn domain_len(&self) -> usize {
        self.nz * self.nr
    }

    fn range_len(&self) -> usize {
        self.nv * self.nu
    }

    fn forward(&self, x: &[f32], y: &mut [f32]) {
        assert_eq!(x.len(), self.domain_len());
        assert_eq!(y.len(), self.range_len());
        let (nr, nu) = (self.nr, self.nu);
        // Rows → their projections F[k][u] (only rows some detector row reads).
        let mut f = vec![0.0f64; self.nz * nu];
        f.par_chunks_mut(nu).enumerate().for_each(|(k, fk)| {
            if self.readers[k].is_empty() {
                return;
            }
            let xr = &x[k * nr..(k + 1) * nr];
            for (iu, out) in fk.iter_mut().enumerate() {
                let ar = &self.a[iu * nr..(iu + 1) * nr];
                *out = ar.iter().zip(xr).map(|(&a, &v)| a * f64::from(v)).sum();
            }
        });
        y.par_chunks_mut(nu)
            .enumerate()
            .for_each(|(iv, yr)| match self.rows[iv] {
                Some((k0, k1, w0, w1)) => {
                    for (iu, out) in yr.iter_mut().enumerate() {
                        *out = (f64::from(w0) * f[k0 * nu + iu] + f64::from(w1) * f[k1 * nu + iu])
                            as f32;
                    }
                }
                None => yr.fill(0.0),
            });
    }

    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        assert_eq!(x.len(), self.domain_len());
        assert_eq!(y.len(), self.range_len());
        let (nr, nu) = (self.nr, self.nu);
        x.par_chunks_mut(nr).enumerate().for_each(|(k, xr)| {
            // G[u] = Σ over detector rows reading row k.
            let mut gk = vec![0.0f64; nu];
            for &(iv, w) in &self.readers[k] {
                for (g, &v) in gk.iter_mut().zip(&y[iv * nu..(iv + 1) * nu]) {
                    *g += f64::from(w) * f64::from(v);
                }
            }
            let mut acc = vec![0.0f64; nr];
            for (iu, &g) in gk.iter().enumerate() {
                if g != 0.0 {
                    for (a, &m) in acc.iter_mut().zip(&self.a[iu * nr..(iu + 1) * nr]) {
                        *a += m * g;
                    }
                }
            }
            for (o, a) in xr.iter_mut().zip(acc) {
                *o = a as f32;
            }
        });
    }
}

/// An axisymmetric profile `[z, r]` to all `num_views` parallel views `[view, v, u]`.
///
/// The rotation axis is the symmetry axis, so every view equals the single Abel projection: the
/// forward copies it and the adjoint sums the views (in view order) before the Abel adjoint.
#[derive(Debug, Clone)]
pub struct AbelAllViews {
    /// The single-view operator.
    pub abel: AbelOperator,
    /// Number of views.
    pub num_views: usize,
}

impl LinearOperator for AbelAllViews {
    fn domain_len(&self) -> usize {
        self.abel.domain_len()
    }

    fn range_len(&self) -> usize {
        self.num_views * self.abel.range_len()
    }

    fn forward(&self, x: &[f32], y: &mut [f32]) {
        let m = self.abel.range_len();
        let (first, rest) = y.split_at_mut(m);
        self.abel.forward(x, first);
        rest.par_chunks_mut(m)
            .for_each(|c| c.copy_from_slice(first));
    }

    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        let m = self.abel.range_len();
        let mut sum = vec![0.0f32; m];
        sum.par_iter_mut().enumerate().for_each(|(i, s)| {
            *s = (0..self.num_views)
                .map(|v| f64::from(y[v * m + i]))
                .sum::<f64>() as f32;
        });
        self.abel.adjoint(&sum, x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_disk_has_chord_lengths() {
        let (nr, dr) = (11, 0.1);
        for &u in &[0.0, 0.3, 0.77, 0.999, 1.2] {
            let s: f64 = abel_row(u, nr, dr).iter().sum();
            let exact = if u < 1.0 {
                2.0 * (1.0 - u * u).sqrt()
            } else {
                0.0
            };
            assert!((s - exact).abs() < 1e-12, "u = {u}: {s} vs {exact}");
        }
    }

    #[test]
    fn linear_cone_profile_is_exact() {
        // f(r) = 1 − r on [0, 1]: p(u) = 2[√(1−u²) − ½(√(1−u²) + u² ln((1+√(1−u²))/u))].
        let nr = 7;
        let dr = 1.0 / 6.0;
        let f: Vec<f64> = (0..nr).map(|j| 1.0 - j as f64 * dr).collect();
        for &u in &[0.05, 0.4, 0.9] {
            let p: f64 = abel_row(u, nr, dr).iter().zip(&f).map(|(a, b)| a * b).sum();
            let s = (1.0f64 - u * u).sqrt();
            let exact = 2.0 * s - (s + u * u * ((1.0 + s) / u).ln());
            assert!((p - exact).abs() < 1e-12, "u = {u}: {p} vs {exact}");
        }
    }
}
