//! Small synthetic Rayleigh–Taylor-like sequences projected with `sdt-xray`.
#![allow(dead_code)]

use ndarray::{Array2, Array3, Array4, s};
use sdt_field::{Noise, PhysicalParams, Region, Sequence};
use sdt_volume::LiftedSequence;
use sdt_xray::{
    Detector, Geometry, LinearOperator, ParallelBeam, VolumeGrid, VolumeProjector, even_angles,
};

/// Profiles `[t, z, r]` of a single-mode interface: heavy (1 + A) above `z_i + a(t)·cos(πr/R)`.
pub fn profiles(grid: &VolumeGrid, nr: usize, atwood: f64, amp: f64, times: &[f64]) -> Array3<f32> {
    let radius = 1.0;
    let dr = radius / (nr - 1) as f64;
    Array3::from_shape_fn((times.len(), grid.nz, nr), |(t, k, j)| {
        let z = grid.z_centre(k);
        let r = j as f64 * dr;
        let a = amp * (1.5 * times[t]).exp();
        let eta = 1.0 + a * (std::f64::consts::PI * r / radius).cos();
        (1.0 + atwood * ((z - eta) / 0.08).tanh()) as f32
    })
}

/// A sequence of `times.len()` frames on an `n × n × n` grid (R = 1, height 2), `views` parallel
/// views over 360°, all marked usable; returns it with its ground-truth volumes `[t, z, y, x]`.
pub fn sequence(
    id: &str,
    n: usize,
    atwood: f64,
    amp: f64,
    times: &[f64],
    views: usize,
    sphere: Option<[f64; 3]>,
) -> (Sequence, Array4<f32>) {
    let grid = VolumeGrid::covering(1.0, 2.0, n, n, n);
    let nr = n / 2 + 1;
    let prof = profiles(&grid, nr, atwood, amp, times);
    let lifted = LiftedSequence::from_profiles(grid, prof, 1.0, 2).unwrap();
    let geometry = Geometry::Parallel(ParallelBeam {
        angles: even_angles(views),
        detector: Detector::matching(&grid),
    });
    let proj = VolumeProjector::new(grid, &geometry).unwrap();
    let [nvw, nv, nu] = geometry.shape();
    let mut vols = Array4::<f32>::zeros((times.len(), n, n, n));
    let mut projections = Array4::<f32>::zeros((times.len(), nvw, nv, nu));
    for t in 0..times.len() {
        let mut v = lifted.materialize(t);
        if let Some(c) = sphere {
            for ((k, j, i), val) in v.indexed_iter_mut() {
                let p = [grid.x_centre(i), grid.y_centre(j), grid.z_centre(k)];
                let d2: f64 = (0..3).map(|a| (p[a] - c[a]).powi(2)).sum();
                if d2 < 0.2f64.powi(2) {
                    *val += 1.0;
                }
            }
        }
        let mut y = vec![0.0f32; proj.range_len()];
        proj.forward(v.as_slice().unwrap(), &mut y);
        projections
            .slice_mut(s![t, .., .., ..])
            .assign(&Array3::from_shape_vec((nvw, nv, nu), y).unwrap());
        vols.slice_mut(s![t, .., .., ..]).assign(&v);
    }
    let seq = Sequence {
        id: id.into(),
        params: PhysicalParams {
            gravity: 1.0,
            atwood,
            amplitude: amp,
        },
        times: times.to_vec(),
        geometry,
        grid,
        radius: 1.0,
        attenuation: 1.0,
        interface_height: 1.0,
        projections,
        usable: Array2::from_elem((times.len(), nvw), true),
        regions: sphere
            .map(|c| {
                vec![Region {
                    centre: c,
                    radius: 0.2,
                }]
            })
            .unwrap_or_default(),
        noise: Noise::default(),
    };
    (seq, vols)
}

/// Keep only the first `k` views usable.
pub fn restrict(mut s: Sequence, k: usize) -> Sequence {
    for ((_, v), u) in s.usable.indexed_iter_mut() {
        *u = v < k;
    }
    s
}
