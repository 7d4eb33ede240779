//! View directions: which views carry the same information.
//!
//! In a parallel beam the views at θ and θ + 180° are the same line integrals mirrored, so a
//! direction is θ mod π; a cone beam's views at θ and θ + 180° differ (the rays diverge from
//! different sides), so its direction is θ mod 2π.

use sdt_xray::Geometry;

use crate::{ResidualMode, Sequence};

/// The direction of view `view` of `geometry`, in µrad modulo the geometry's period (π for
/// parallel beams, 2π for cone beams).
fn direction(geometry: &Geometry, view: usize) -> i64 {
    let period = if matches!(geometry, Geometry::Parallel(_)) {
        std::f64::consts::PI
    } else {
        std::f64::consts::TAU
    };
    let a = geometry.angles()[view].rem_euclid(period);
    let k = (a * 1e6).round() as i64;
    if k == (period * 1e6).round() as i64 {
        0
    } else {
        k
    }
}

/// Unique directions among `angles`: θ mod π for parallel beams, θ mod 2π for cone beams.
pub fn unique_directions(geometry: &Geometry, views: &[usize]) -> usize {
    let mut d: Vec<i64> = views.iter().map(|&v| direction(geometry, v)).collect();
    d.sort_unstable();
    d.dedup();
    d.len()
}

/// Whether view `view` looks along one of the directions of `views` (itself, or its mirror at
/// θ ± 180° in a parallel beam).
pub(crate) fn shares_direction(geometry: &Geometry, view: usize, views: &[usize]) -> bool {
    let d = direction(geometry, view);
    views.iter().any(|&v| direction(geometry, v) == d)
}

/// Whether fine-tuning `sequence` on `views` (per frame) fits the residual latent under `mode`.
pub fn fits_residual(mode: ResidualMode, sequence: &Sequence, views: &[Vec<usize>]) -> bool {
    match mode {
        ResidualMode::Fit => true,
        ResidualMode::Freeze => false,
        ResidualMode::Auto => views
            .iter()
            .filter(|v| !v.is_empty())
            .all(|v| unique_directions(&sequence.geometry, v) >= 2),
    }
}

/// `k` of `views` spread evenly through them (positions `⌊i·n/k⌋`, `i < k`): the first alone for
/// `k = 1`, all of them for `k ≥ n`. A split's fitting views are spread over the half-circle of
/// distinct directions, so a sparser fit keeps its views as far apart as the split allows (2 of
/// 0°, 20°, 45°, …, 155° are 0° and 90°) instead of bunching them at the start.
/// ```
/// assert_eq!(sdt_field::spread_views(&[0, 4, 9, 13, 18, 22, 27, 31], 4), vec![0, 9, 18, 27]);
/// assert_eq!(sdt_field::spread_views(&[0, 4, 9, 13, 18, 22, 27, 31], 2), vec![0, 18]);
/// assert_eq!(sdt_field::spread_views(&[3, 5], 1), vec![3]);
/// assert_eq!(sdt_field::spread_views(&[3, 5], 9), vec![3, 5]);
/// ```
pub fn spread_views(views: &[usize], k: usize) -> Vec<usize> {
    let n = views.len();
    if k >= n {
        return views.to_vec();
    }
    (0..k).map(|i| views[i * n / k]).collect()
}
