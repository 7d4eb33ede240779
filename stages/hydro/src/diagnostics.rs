//! Interface diagnostics of one `[z, r]` heavy-fraction frame, independent of the solver, so that
//! other crates can apply them to reconstructed (azimuthally averaged) volumes.
//!
//! The heavy fluid is on top: the heavy fraction goes from 0 at the bottom to 1 at the top.
//! The bubble is the highest point the light fluid reaches (the topmost 0.5 crossing over all
//! columns); the spike the lowest point of the heavy fluid (the lowest 0.5 crossing). Crossings are
//! linearly interpolated between cell centres.
//!
//! ```
//! use ndarray::Array2;
//! use sdt_hydro::diagnostics::interface_positions;
//! let z: Vec<f64> = (0..8).map(|j| j as f64 + 0.5).collect();
//! // A flat interface between z = 3.5 and 4.5, crossing 0.5 at z = 4.
//! let frame = Array2::from_shape_fn((8, 3), |(j, _)| if j >= 4 { 1.0f32 } else { 0.0 });
//! let pos = interface_positions(frame.view(), &z);
//! assert_eq!(pos.bubble, Some(4.0));
//! assert_eq!(pos.spike, Some(4.0));
//! assert_eq!(pos.mixing_width, Some(0.0));
//! ```

use ndarray::ArrayView2;
use serde::Serialize;

use crate::bessel::j0;
use crate::params::Geometry;

/// The 0.5 crossings of one column.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ColumnCrossings {
    /// Topmost crossing (the light fluid's highest point in this column).
    pub top: Option<f64>,
    /// Lowest crossing (the heavy fluid's lowest point in this column).
    pub bottom: Option<f64>,
}

/// Interface positions of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct InterfacePositions {
    /// Height of the bubble front: the topmost 0.5 crossing over all columns.
    pub bubble: Option<f64>,
    /// Height of the spike front: the lowest 0.5 crossing over all columns.
    pub spike: Option<f64>,
    /// `bubble − spike`.
    pub mixing_width: Option<f64>,
    /// Crossings of the first column (the axis in cylindrical geometry).
    pub axis: ColumnCrossings,
    /// Crossings of the last column (the wall).
    pub wall: ColumnCrossings,
}

fn crossing(z: &[f64], lo: usize, f_lo: f64, f_hi: f64) -> f64 {
    let t = (0.5 - f_lo) / (f_hi - f_lo);
    z[lo] + t * (z[lo + 1] - z[lo])
}

/// The 0.5 crossings of column `i` of `heavy` (`[z, r]`).
///
/// # Panics
/// If `z` does not have one entry per row.
pub fn column_crossings<T: Copy + Into<f64>>(
    heavy: ArrayView2<T>,
    z: &[f64],
    i: usize,
) -> ColumnCrossings {
    let nz = heavy.nrows();
    assert_eq!(z.len(), nz, "one z per row");
    let col = |j: usize| -> f64 { heavy[(j, i)].into() };
    let mut top = None;
    for j in (0..nz.saturating_sub(1)).rev() {
        let (lo, hi) = (col(j), col(j + 1));
        if lo < 0.5 && hi >= 0.5 {
            top = Some(crossing(z, j, lo, hi));
            break;
        }
    }
    let mut bottom = None;
    for j in 0..nz.saturating_sub(1) {
        let (lo, hi) = (col(j), col(j + 1));
        if lo < 0.5 && hi >= 0.5 {
            bottom = Some(crossing(z, j, lo, hi));
            break;
        }
    }
    ColumnCrossings { top, bottom }
}

/// Bubble and spike fronts and the mixing width of a `[z, r]` heavy-fraction frame with cell-centre
/// heights `z`.
///
/// # Panics
/// If `z` does not have one entry per row or the frame has no column.
pub fn interface_positions<T: Copy + Into<f64>>(
    heavy: ArrayView2<T>,
    z: &[f64],
) -> InterfacePositions {
    let nr = heavy.ncols();
    assert!(nr > 0, "a frame needs at least one column");
    let mut bubble: Option<f64> = None;
    let mut spike: Option<f64> = None;
    let mut first = None;
    let mut last = None;
    for i in 0..nr {
        let c = column_crossings(heavy, z, i);
        if let Some(t) = c.top {
            bubble = Some(bubble.map_or(t, |b| b.max(t)));
        }
        if let Some(b) = c.bottom {
            spike = Some(spike.map_or(b, |s| s.min(b)));
        }
        if i == 0 {
            first = Some(c);
        }
        if i + 1 == nr {
            last = Some(c);
        }
    }
    let (axis, wall) = (first.expect("nr > 0"), last.expect("nr > 0"));
    InterfacePositions {
        bubble,
        spike,
        mixing_width: bubble.zip(spike).map(|(b, s)| b - s),
        axis,
        wall,
    }
}

/// Interface height of each column from its heavy inventory, h = z_top − ∫ X dz (exact for a
/// sharp interface, smooth and sub-cell accurate for a diffuse one). `dz` is the cell height and
/// `z_top` the top of the domain.
#[must_use]
pub fn column_heights<T: Copy + Into<f64>>(heavy: ArrayView2<T>, dz: f64, z_top: f64) -> Vec<f64> {
    (0..heavy.ncols())
        .map(|i| {
            let inventory: f64 = heavy.column(i).iter().map(|&x| x.into()).sum();
            z_top - inventory * dz
        })
        .collect()
}

/// Amplitude of the fundamental mode in interface heights `h` at radii (or x) `r`: the weighted
/// least-squares fit h ≈ c + a·φ(r) with φ = J0(k r) and weight r (cylindrical) or φ = cos(k x)
/// (planar), so that a flat offset does not leak into the amplitude.
#[must_use]
pub fn mode_amplitude(h: &[f64], r: &[f64], geometry: Geometry, wavenumber: f64) -> f64 {
    let basis: Vec<(f64, f64)> = r
        .iter()
        .map(|&ri| match geometry {
            Geometry::Cylindrical => (j0(wavenumber * ri), ri),
            Geometry::Planar => ((wavenumber * ri).cos(), 1.0),
        })
        .collect();
    let wsum: f64 = basis.iter().map(|b| b.1).sum();
    let h_mean = h.iter().zip(&basis).map(|(hi, b)| hi * b.1).sum::<f64>() / wsum;
    let phi_mean = basis.iter().map(|b| b.0 * b.1).sum::<f64>() / wsum;
    let mut num = 0.0;
    let mut den = 0.0;
    for (&hi, &(phi, w)) in h.iter().zip(&basis) {
        num += w * (hi - h_mean) * (phi - phi_mean);
        den += w * (phi - phi_mean) * (phi - phi_mean);
    }
    num / den
}

/// Integral mixing width 6 ∫ X̄ (1 − X̄) dz of the horizontally averaged heavy fraction
/// (r-weighted in cylindrical geometry); equals the front-to-front width for a linear profile.
#[must_use]
pub fn integral_width<T: Copy + Into<f64>>(
    heavy: ArrayView2<T>,
    r: &[f64],
    geometry: Geometry,
    dz: f64,
) -> f64 {
    let weights: Vec<f64> = match geometry {
        Geometry::Cylindrical => r.to_vec(),
        Geometry::Planar => vec![1.0; r.len()],
    };
    let total: f64 = weights.iter().sum();
    heavy
        .rows()
        .into_iter()
        .map(|row| {
            let mean: f64 = row
                .iter()
                .zip(&weights)
                .map(|(&x, w)| x.into() * w)
                .sum::<f64>()
                / total;
            6.0 * mean * (1.0 - mean) * dz
        })
        .sum()
}

/// Growth rate σ of amplitudes a(t) in the linear regime, fitted by least squares to
/// a(t) = c₊ e^{σt} + c₋ e^{−σt} (a displaced interface at rest grows as a0 cosh σt; this form
/// also absorbs a velocity seed). The search covers 0 < σ ≤ `max_rate`; `None` with fewer than
/// three samples.
#[must_use]
pub fn fit_growth_rate(times: &[f64], amplitudes: &[f64], max_rate: f64) -> Option<f64> {
    if times.len() < 3 || times.len() != amplitudes.len() || max_rate.is_nan() || max_rate <= 0.0 {
        return None;
    }
    let residual = |s: f64| -> f64 {
        let (mut pp, mut pm, mut mm, mut pa, mut ma) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (&t, &a) in times.iter().zip(amplitudes) {
            let (ep, em) = ((s * t).exp(), (-s * t).exp());
            pp += ep * ep;
            pm += ep * em;
            mm += em * em;
            pa += ep * a;
            ma += em * a;
        }
        let det = pp * mm - pm * pm;
        let cp = (pa * mm - ma * pm) / det;
        let cm = (pp * ma - pm * pa) / det;
        times
            .iter()
            .zip(amplitudes)
            .map(|(&t, &a)| {
                let e = a - cp * (s * t).exp() - cm * (-s * t).exp();
                e * e
            })
            .sum()
    };
    let n = 400;
    let (mut best, mut best_r) = (max_rate, f64::INFINITY);
    for k in 1..=n {
        let s = max_rate * k as f64 / n as f64;
        let r = residual(s);
        if r < best_r {
            best_r = r;
            best = s;
        }
    }
    // Golden-section refinement around the best grid point.
    let h = max_rate / n as f64;
    let (mut lo, mut hi) = ((best - h).max(1e-3 * h), (best + h).min(max_rate));
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..80 {
        let a = hi - phi * (hi - lo);
        let b = lo + phi * (hi - lo);
        if residual(a) < residual(b) {
            hi = b;
        } else {
            lo = a;
        }
    }
    Some(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    #[test]
    fn finds_bubble_and_spike_of_a_tilted_interface() {
        let nz = 40;
        let nr = 10;
        let z: Vec<f64> = (0..nz).map(|j| (j as f64 + 0.5) * 0.1).collect();
        // interface at h(i) = 2.0 − 0.05 i, sharp.
        let frame = Array2::from_shape_fn((nz, nr), |(j, i)| {
            let h = 2.0 - 0.05 * i as f64;
            f32::from(u8::from(z[j] > h))
        });
        let pos = interface_positions(frame.view(), &z);
        let (b, s) = (pos.bubble.unwrap(), pos.spike.unwrap());
        assert!((b - 2.0).abs() <= 0.05 + 1e-12, "{b}");
        assert!((s - 1.55).abs() <= 0.05 + 1e-12, "{s}");
        assert!(pos.axis.top.unwrap() >= pos.wall.top.unwrap());
        let h = column_heights(frame.view(), 0.1, 4.0);
        for (i, hi) in h.iter().enumerate() {
            let exact = 2.0 - 0.05 * i as f64;
            assert!((hi - exact).abs() <= 0.1, "{i}: {hi}");
        }
    }

    #[test]
    fn interpolates_crossings_and_handles_all_light() {
        let z = [0.5, 1.5, 2.5];
        let frame = Array2::from_shape_vec((3, 1), vec![0.0f32, 0.25, 1.0]).unwrap();
        let pos = interface_positions(frame.view(), &z);
        assert!((pos.bubble.unwrap() - (1.5 + 1.0 / 3.0)).abs() < 1e-12);
        let light = Array2::<f32>::zeros((3, 2));
        let pos = interface_positions(light.view(), &z);
        assert_eq!(pos.bubble, None);
        assert_eq!(pos.mixing_width, None);
    }

    #[test]
    fn mode_amplitude_recovers_a_cosine() {
        let n = 64;
        let r: Vec<f64> = (0..n).map(|i| (i as f64 + 0.5) / n as f64).collect();
        let k = 2.0 * std::f64::consts::PI;
        let h: Vec<f64> = r.iter().map(|x| 2.0 + 0.3 * (k * x).cos()).collect();
        let a = mode_amplitude(&h, &r, Geometry::Planar, k);
        assert!((a - 0.3).abs() < 1e-12, "{a}");
    }

    #[test]
    fn fits_cosh_growth() {
        let times: Vec<f64> = (0..12).map(|k| 0.25 * k as f64).collect();
        let amps: Vec<f64> = times.iter().map(|t| 0.01 * (1.7 * t).cosh()).collect();
        let s = fit_growth_rate(&times, &amps, 10.0).unwrap();
        assert!((s - 1.7).abs() < 1e-6, "{s}");
        let amps: Vec<f64> = times.iter().map(|t| 0.01 * (0.9 * t).exp()).collect();
        let s = fit_growth_rate(&times, &amps, 10.0).unwrap();
        assert!((s - 0.9).abs() < 1e-6, "{s}");
    }

    #[test]
    fn integral_width_of_a_linear_profile() {
        let nz = 1000;
        let dz = 0.01;
        // linear ramp from 0 to 1 between z = 4 and z = 6 (width 2)
        let frame = Array2::from_shape_fn((nz, 3), |(j, _)| {
            let z = (j as f64 + 0.5) * dz;
            ((z - 4.0) / 2.0).clamp(0.0, 1.0)
        });
        let w = integral_width(frame.view(), &[0.1, 0.2, 0.3], Geometry::Cylindrical, dz);
        assert!((w - 2.0).abs() < 1e-3, "{w}");
    }
}
