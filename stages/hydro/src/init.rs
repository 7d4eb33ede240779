//! The initial state: heavy fluid over light in discrete hydrostatic equilibrium, with the
//! interface displaced by one Bessel (or cosine) mode or a seeded multimode sum.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::bessel::{j0, j1_zero};
use crate::grid::Grid;
use crate::params::{Geometry, SimParams};

/// Interior primitive fields `[ρ, v_r, v_z, p, X]`, each `[j][i]`.
pub(crate) struct InitialState {
    pub fields: [Vec<f64>; 5],
}

/// The interface displacement η at each cell centre r_i, normalised so that max |η| = a0.
pub(crate) fn displacement(params: &SimParams, grid: &Grid) -> Vec<f64> {
    let a0 = params.amplitude();
    let nr = grid.nr;
    let modes = params.modes;
    let radius = params.radius;
    let mut phases = vec![0.0; modes];
    if modes > 1 {
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
        for p in &mut phases {
            *p = 2.0 * std::f64::consts::PI * rng.random::<f64>();
        }
    }
    // Evaluate on the cell centres and, for the normalisation, on a 4× finer sampling that
    // includes both ends.
    let shape = |r: f64| -> f64 {
        match params.geometry {
            Geometry::Cylindrical => (1..=modes)
                .map(|n| {
                    let weight = if modes == 1 { 1.0 } else { phases[n - 1].cos() };
                    weight * j0(j1_zero(n) * r / radius)
                })
                .sum(),
            Geometry::Planar => {
                // Measured from the centre so that mirror-image cells get bit-identical values.
                let xc = r - 0.5 * radius;
                (1..=modes)
                    .map(|n| {
                        let k = 2.0 * std::f64::consts::PI * n as f64 / radius;
                        if modes == 1 {
                            // cos(k x) = (−1)^n cos(k |x − W/2|)
                            let s = if n % 2 == 0 { 1.0 } else { -1.0 };
                            s * (k * xc.abs()).cos()
                        } else {
                            (k * r + phases[n - 1]).cos()
                        }
                    })
                    .sum()
            }
        }
    };
    let norm = if modes == 1 {
        1.0
    } else {
        let samples = 4 * nr;
        (0..=samples)
            .map(|s| shape(radius * s as f64 / samples as f64).abs())
            .fold(0.0f64, f64::max)
            .max(f64::MIN_POSITIVE)
    };
    (0..nr).map(|i| a0 * shape(grid.r[i]) / norm).collect()
}

/// ln cosh(s), accurate for large |s|.
fn log_cosh(s: f64) -> f64 {
    let a = s.abs();
    a + (-2.0 * a).exp().ln_1p() - std::f64::consts::LN_2
}

/// Cell average over [z_lo, z_hi] of the heavy volume fraction ½(1 + tanh((z − h)/δ)).
fn heavy_volume_fraction(z_lo: f64, z_hi: f64, h: f64, delta: f64) -> f64 {
    let s_lo = (z_lo - h) / delta;
    let s_hi = (z_hi - h) / delta;
    if s_lo > 18.0 {
        return 1.0;
    }
    if s_hi < -18.0 {
        return 0.0;
    }
    let avg = 0.5 + 0.5 * delta / (z_hi - z_lo) * (log_cosh(s_hi) - log_cosh(s_lo));
    avg.clamp(0.0, 1.0)
}

pub(crate) fn initial_state(params: &SimParams, grid: &Grid) -> InitialState {
    let (nr, nz) = (grid.nr, grid.nz);
    let eta = displacement(params, grid);
    let (rho_h, rho_l) = (params.rho_heavy(), params.rho_light());
    let z0 = params.interface_z();
    let p0 = params.pressure_at_interface();
    let g = params.g;
    let delta = params.interface_cells * grid.dz;
    let hg = 0.5 * g * grid.dz;
    let mut rho = vec![0.0; nr * nz];
    let mut x = vec![0.0; nr * nz];
    let mut p = vec![0.0; nr * nz];
    let j_anchor = ((z0 / grid.dz) as usize).min(nz - 1);
    for i in 0..nr {
        let h = z0 + eta[i];
        for j in 0..nz {
            let alpha =
                heavy_volume_fraction(j as f64 * grid.dz, (j + 1) as f64 * grid.dz, h, delta);
            let r = rho_l + (rho_h - rho_l) * alpha;
            rho[j * nr + i] = r;
            x[j * nr + i] = (alpha * rho_h / r).clamp(0.0, 1.0);
        }
        // Discrete hydrostatic balance p_{j+1} − p_j = −g Δz (ρ_j + ρ_{j+1})/2, the balance the
        // scheme preserves exactly, anchored at the interface height.
        let ja = j_anchor;
        p[ja * nr + i] = p0 - g * rho[ja * nr + i] * (grid.z[ja] - z0);
        for j in ja + 1..nz {
            p[j * nr + i] = p[(j - 1) * nr + i] - hg * (rho[(j - 1) * nr + i] + rho[j * nr + i]);
        }
        for j in (0..ja).rev() {
            p[j * nr + i] = p[(j + 1) * nr + i] + hg * (rho[j * nr + i] + rho[(j + 1) * nr + i]);
        }
    }
    InitialState {
        fields: [rho, vec![0.0; nr * nz], vec![0.0; nr * nz], p, x],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_cell_average_is_exact_on_symmetric_cells() {
        assert!((heavy_volume_fraction(-0.5, 0.5, 0.0, 0.3) - 0.5).abs() < 1e-15);
        assert_eq!(heavy_volume_fraction(10.0, 11.0, 0.0, 0.1), 1.0);
        assert_eq!(heavy_volume_fraction(-11.0, -10.0, 0.0, 0.1), 0.0);
        // Inventory: the sum of cell averages equals the exact integral.
        let (dz, h, delta) = (0.1, 0.537, 0.1);
        let sum: f64 = (0..40)
            .map(|j| heavy_volume_fraction(j as f64 * dz, (j + 1) as f64 * dz, h, delta) * dz)
            .sum();
        let exact = 2.0 + 0.5 * delta * (log_cosh((4.0 - h) / delta) - log_cosh(-h / delta));
        assert!((sum - exact).abs() < 1e-12, "{sum} vs {exact}");
        assert!((sum - (4.0 - h)).abs() < 2e-6);
    }

    #[test]
    fn single_bessel_mode_displaces_no_volume() {
        let mut params = SimParams::new(0.5, 1.0, 1.0);
        params.nr = 256;
        params.nz = 1024;
        let grid = Grid::new(
            params.geometry,
            params.nr,
            params.nz,
            params.radius,
            params.height,
        );
        let eta = displacement(&params, &grid);
        let volume: f64 = eta.iter().zip(&grid.r).map(|(e, r)| e * r).sum::<f64>() * grid.dr;
        let a0 = params.amplitude();
        assert!(volume.abs() < 1e-4 * a0, "{volume}");
        assert!((eta[0] - a0).abs() < 1e-4 * a0);
    }

    #[test]
    fn multimode_is_seeded_and_normalised() {
        let mut params = SimParams::new(0.5, 1.0, 1.0);
        params.nr = 64;
        params.nz = 256;
        params.modes = 6;
        let grid = Grid::new(
            params.geometry,
            params.nr,
            params.nz,
            params.radius,
            params.height,
        );
        let a = displacement(&params, &grid);
        let b = displacement(&params, &grid);
        assert_eq!(a, b);
        params.seed = 1;
        let c = displacement(&params, &grid);
        assert_ne!(a, c);
        let max = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(max <= params.amplitude() * (1.0 + 1e-12) && max > 0.8 * params.amplitude());
    }
}
