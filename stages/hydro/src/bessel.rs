//! Bessel functions J0, J1 and the zeros of J1, for the axisymmetric interface modes.
//!
//! J_n(x) = (1/2π) ∫₀^{2π} cos(nτ − x sin τ) dτ; the integrand is periodic and analytic, so the
//! trapezoid rule converges geometrically: with m points its error is of the size of J_{m−n}(x),
//! negligible once m exceeds 2|x| + n + 64.

use std::f64::consts::PI;

/// The first positive zero of J1, j₁,₁.
pub const J1_FIRST_ZERO: f64 = 3.831_705_970_207_512_3;

/// Bessel function of the first kind of integer order `n`.
#[must_use]
pub fn bessel_j(n: u32, x: f64) -> f64 {
    let m = 2 * x.abs().ceil() as usize + n as usize + 64;
    let h = 2.0 * PI / m as f64;
    let nf = f64::from(n);
    let mut sum = 0.0;
    for k in 0..m {
        let tau = k as f64 * h;
        sum += (nf * tau - x * tau.sin()).cos();
    }
    sum / m as f64
}

/// J0(x).
#[must_use]
pub fn j0(x: f64) -> f64 {
    bessel_j(0, x)
}

/// J1(x).
#[must_use]
pub fn j1(x: f64) -> f64 {
    bessel_j(1, x)
}

/// The `n`-th positive zero of J1 (n ≥ 1), by Newton's method from McMahon's expansion.
#[must_use]
pub fn j1_zero(n: usize) -> f64 {
    assert!(n >= 1, "zeros are numbered from 1");
    let beta = (n as f64 + 0.25) * PI;
    let mut x = beta - 3.0 / (8.0 * beta) + 36.0 / (384.0 * beta.powi(3));
    for _ in 0..20 {
        let f = j1(x);
        let df = j0(x) - f / x;
        let step = f / df;
        x -= step;
        if step.abs() < 1e-15 * x {
            break;
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        // Abramowitz & Stegun table values.
        assert!((j0(1.0) - 0.765_197_686_557_966_6).abs() < 1e-14);
        assert!((j1(1.0) - 0.440_050_585_744_933_5).abs() < 1e-14);
        assert!((j0(10.0) - (-0.245_935_764_451_348_3)).abs() < 1e-14);
        assert!(j0(2.404_825_557_695_773).abs() < 1e-14);
        assert!((j0(J1_FIRST_ZERO) - (-0.402_759_395_702_553)).abs() < 1e-13);
    }

    #[test]
    fn zeros_of_j1() {
        assert!((j1_zero(1) - J1_FIRST_ZERO).abs() < 1e-13);
        assert!((j1_zero(2) - 7.015_586_669_815_619).abs() < 1e-12);
        assert!((j1_zero(3) - 10.173_468_135_062_722).abs() < 1e-12);
        for n in [10, 40, 64] {
            let z = j1_zero(n);
            assert!(j1(z).abs() < 1e-13, "J1(j1_{n}) = {}", j1(z));
            // consecutive zeros are about π apart
            assert!((j1_zero(n + 1) - z - PI).abs() < 0.01);
        }
    }
}
