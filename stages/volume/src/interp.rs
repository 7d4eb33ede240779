//! One-dimensional resampling (linear and monotone cubic), flat outside the data.

use serde::{Deserialize, Serialize};

/// How samples between data points are interpolated.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Interpolation {
    /// Piecewise linear between data points.
    Linear,
    /// Monotone piecewise cubic Hermite (Fritsch–Carlson): smooth, no overshoot at interfaces,
    /// so densities stay within the data's range.
    #[default]
    Pchip,
}

/// Resamples `(xs, ys)` at `out_x`; constant beyond the first and last data points.
///
/// `xs` must be strictly increasing and non-empty.
#[must_use]
pub fn resample(xs: &[f64], ys: &[f64], method: Interpolation, out_x: &[f64]) -> Vec<f64> {
    assert_eq!(xs.len(), ys.len());
    assert!(!xs.is_empty());
    let n = xs.len();
    let slopes = match method {
        Interpolation::Pchip if n > 2 => pchip_slopes(xs, ys),
        _ => Vec::new(),
    };
    out_x
        .iter()
        .map(|&x| {
            if n == 1 || x <= xs[0] {
                return ys[0];
            }
            if x >= xs[n - 1] {
                return ys[n - 1];
            }
            // First index with xs[i] > x; the interval is [i-1, i].
            let i = xs.partition_point(|&v| v <= x).clamp(1, n - 1);
            let (x0, x1, y0, y1) = (xs[i - 1], xs[i], ys[i - 1], ys[i]);
            let h = x1 - x0;
            let s = (x - x0) / h;
            if slopes.is_empty() {
                y0 + s * (y1 - y0)
            } else {
                let (m0, m1) = (slopes[i - 1], slopes[i]);
                let s2 = s * s;
                let s3 = s2 * s;
                (2.0 * s3 - 3.0 * s2 + 1.0) * y0
                    + (s3 - 2.0 * s2 + s) * h * m0
                    + (-2.0 * s3 + 3.0 * s2) * y1
                    + (s3 - s2) * h * m1
            }
        })
        .collect()
}

/// Fritsch–Carlson monotone slopes at each data point.
fn pchip_slopes(xs: &[f64], ys: &[f64]) -> Vec<f64> {
    let n = xs.len();
    let h: Vec<f64> = (0..n - 1).map(|i| xs[i + 1] - xs[i]).collect();
    let delta: Vec<f64> = (0..n - 1).map(|i| (ys[i + 1] - ys[i]) / h[i]).collect();
    let mut m = vec![0.0; n];
    for i in 1..n - 1 {
        if delta[i - 1] * delta[i] > 0.0 {
            let w1 = 2.0 * h[i] + h[i - 1];
            let w2 = h[i] + 2.0 * h[i - 1];
            m[i] = (w1 + w2) / (w1 / delta[i - 1] + w2 / delta[i]);
        }
    }
    // One-sided three-point ends, limited to keep monotonicity.
    let end = |h0: f64, h1: f64, d0: f64, d1: f64| {
        let s = ((2.0 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
        if s * d0 <= 0.0 {
            0.0
        } else if d0 * d1 <= 0.0 && s.abs() > 3.0 * d0.abs() {
            3.0 * d0
        } else {
            s
        }
    };
    m[0] = end(h[0], h[1], delta[0], delta[1]);
    m[n - 1] = end(h[n - 2], h[n - 3], delta[n - 2], delta[n - 3]);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_reproduces_lines_and_is_flat_outside() {
        let xs = [0.5, 1.5, 2.5];
        let ys = [1.0, 3.0, 5.0];
        let out = resample(&xs, &ys, Interpolation::Linear, &[0.0, 1.0, 2.0, 3.0]);
        assert_eq!(out, vec![1.0, 2.0, 4.0, 5.0]);
    }

    #[test]
    fn pchip_reproduces_data_cubic_accuracy_and_no_overshoot() {
        let xs: Vec<f64> = (0..20).map(|i| f64::from(i) * 0.1).collect();
        // A smooth monotone interface profile.
        let f = |x: f64| (3.0 * (x - 1.0)).tanh();
        let ys: Vec<f64> = xs.iter().map(|&x| f(x)).collect();
        let mid: Vec<f64> = xs.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
        let out = resample(&xs, &ys, Interpolation::Pchip, &mid);
        let lin = resample(&xs, &ys, Interpolation::Linear, &mid);
        let err = |v: &[f64]| {
            v.iter()
                .zip(&mid)
                .map(|(a, &x)| (a - f(x)).abs())
                .fold(0.0, f64::max)
        };
        assert!(
            err(&out) < 0.3 * err(&lin),
            "pchip {} linear {}",
            err(&out),
            err(&lin)
        );
        for (a, b) in resample(&xs, &ys, Interpolation::Pchip, &xs)
            .iter()
            .zip(&ys)
        {
            assert!((a - b).abs() < 1e-12);
        }
        // A step: no value outside [0, 1].
        let ys: Vec<f64> = xs
            .iter()
            .map(|&x| if x < 1.0 { 0.0 } else { 1.0 })
            .collect();
        let fine: Vec<f64> = (0..200).map(|i| f64::from(i) * 0.0095).collect();
        for v in resample(&xs, &ys, Interpolation::Pchip, &fine) {
            assert!((0.0..=1.0).contains(&v), "overshoot {v}");
        }
    }
}
