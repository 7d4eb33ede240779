//! Volume projectors and the Abel operator: adjoint identities, analytic line integrals,
//! symmetries, determinism.

mod common;

use common::run_in_pool;
use sdt_xray::{
    AbelAllViews, AbelOperator, ConeBeam, Detector, Geometry, LinearOperator, ParallelBeam, Ray,
    VolumeGrid, VolumeProjector, adjoint_mismatch,
};

/// Deterministic pseudo-random values in [0, 1).
fn noise(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect()
}

fn odd_detector() -> Detector {
    Detector {
        nu: 41,
        nv: 23,
        du: 0.83,
        dv: 1.27,
        offset_u: 0.31,
        offset_v: -0.7,
        v_centre: None,
    }
}

fn odd_angles() -> Vec<f64> {
    vec![0.0, 0.2, std::f64::consts::FRAC_PI_4, 1.3, 2.0, 3.9, 5.5]
}

fn odd_grid() -> VolumeGrid {
    VolumeGrid {
        nx: 30,
        ny: 26,
        nz: 21,
        dx: 1.1,
        dy: 0.9,
        dz: 1.05,
        z0: -9.0,
    }
}

#[test]
fn parallel_adjoint_identity() {
    let grid = odd_grid();
    let g = Geometry::Parallel(ParallelBeam {
        angles: odd_angles(),
        detector: odd_detector(),
    });
    let a = VolumeProjector::new(grid, &g).unwrap();
    let x = noise(a.domain_len(), 1);
    let y = noise(a.range_len(), 2);
    let m = adjoint_mismatch(&a, &x, &y);
    assert!(m < 1e-6, "mismatch {m}");
}

#[test]
fn parallel_adjoint_identity_with_mirrored_views() {
    // Views half a turn apart are copied as mirror images; the adjoint must fold them back.
    let grid = odd_grid();
    let pi = std::f64::consts::PI;
    let det = Detector {
        offset_u: 0.0,
        ..odd_detector()
    };
    let g = Geometry::Parallel(ParallelBeam {
        angles: vec![0.0, 1.0, pi, 1.0 + pi, 2.0, 1.0 - pi],
        detector: det,
    });
    let a = VolumeProjector::new(grid, &g).unwrap();
    let x = noise(a.domain_len(), 11);
    let y = noise(a.range_len(), 12);
    let m = adjoint_mismatch(&a, &x, &y);
    assert!(m < 1e-6, "mismatch {m}");
    let r1 = run_in_pool(1, || (a.project(&x), a.backproject(&y)));
    let r3 = run_in_pool(3, || (a.project(&x), a.backproject(&y)));
    assert!(r1 == r3, "differs across thread counts");
}

#[test]
fn cone_adjoint_identity() {
    let grid = odd_grid();
    let g = Geometry::Cone(ConeBeam {
        angles: odd_angles(),
        detector: odd_detector(),
        source_distance: 40.0,
        detector_distance: 25.0,
    });
    let a = VolumeProjector::new(grid, &g).unwrap();
    let x = noise(a.domain_len(), 3);
    let y = noise(a.range_len(), 4);
    let m = adjoint_mismatch(&a, &x, &y);
    assert!(m < 1e-6, "mismatch {m}");
}

#[test]
fn abel_adjoint_identity() {
    let grid = odd_grid();
    let abel = AbelOperator::new(&grid, 33, 0.5, &odd_detector()).unwrap();
    let x = noise(abel.domain_len(), 5);
    let y = noise(abel.range_len(), 6);
    assert!(adjoint_mismatch(&abel, &x, &y) < 1e-6);
    let all = AbelAllViews { abel, num_views: 5 };
    let y = noise(all.range_len(), 7);
    assert!(adjoint_mismatch(&all, &x, &y) < 1e-6);
}

#[test]
fn projectors_are_bit_identical_across_thread_counts() {
    let grid = odd_grid();
    for g in [
        Geometry::Parallel(ParallelBeam {
            angles: odd_angles(),
            detector: odd_detector(),
        }),
        Geometry::Cone(ConeBeam {
            angles: odd_angles(),
            detector: odd_detector(),
            source_distance: 40.0,
            detector_distance: 25.0,
        }),
    ] {
        let a = VolumeProjector::new(grid, &g).unwrap();
        let x = noise(a.domain_len(), 8);
        let y = noise(a.range_len(), 9);
        let r1 = run_in_pool(1, || (a.project(&x), a.backproject(&y)));
        let r3 = run_in_pool(3, || (a.project(&x), a.backproject(&y)));
        let r4 = run_in_pool(4, || (a.project(&x), a.backproject(&y)));
        assert!(
            r1.0 == r3.0 && r1.0 == r4.0,
            "forward differs across thread counts"
        );
        assert!(
            r1.1 == r3.1 && r1.1 == r4.1,
            "adjoint differs across thread counts"
        );
    }
}

#[test]
fn parallel_views_half_a_turn_apart_are_mirror_images() {
    let grid = VolumeGrid::cube(24);
    let angles = vec![
        0.3,
        0.3 + std::f64::consts::PI,
        1.1,
        1.1 + std::f64::consts::PI,
    ];
    let det = Detector {
        nu: 30,
        nv: 24,
        du: 1.0,
        dv: 1.0,
        offset_u: 0.0,
        offset_v: 0.0,
        v_centre: None,
    };
    let a = VolumeProjector::new(
        grid,
        &Geometry::Parallel(ParallelBeam {
            angles,
            detector: det,
        }),
    )
    .unwrap();
    let x = noise(grid.len(), 10);
    let y = a.project(&x);
    let view = |k: usize| &y[k * 30 * 24..(k + 1) * 30 * 24];
    let peak = y.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    for (a0, a1) in [(0, 1), (2, 3)] {
        for iv in 0..24 {
            for iu in 0..30 {
                let d = (view(a0)[iv * 30 + iu] - view(a1)[iv * 30 + 29 - iu]).abs();
                assert!(d <= 1e-5 * peak, "view {a0} vs {a1} at ({iv}, {iu}): {d}");
            }
        }
    }
    // And a view is not its own mirror for this asymmetric volume (the check can fail).
    let asym: f32 = (0..30)
        .map(|iu| (view(0)[12 * 30 + iu] - view(0)[12 * 30 + 29 - iu]).abs())
        .sum();
    assert!(asym > 1e-2 * peak);
}

// ---------------------------------------------------------------- analytic phantoms

/// A phantom with a voxeliser and an exact line integral.
trait Phantom {
    fn density(&self, p: [f64; 3]) -> f64;
    fn line_integral(&self, r: &Ray) -> f64;
    /// Sub-samples per voxel axis (1 = point sampling, for smooth phantoms).
    fn sub(&self) -> usize;
}

fn voxelize(grid: &VolumeGrid, ph: &dyn Phantom) -> Vec<f32> {
    let s = ph.sub();
    let mut out = vec![0.0f32; grid.len()];
    let off = |a: usize, d: f64| ((a as f64 + 0.5) / s as f64 - 0.5) * d;
    for k in 0..grid.nz {
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let mut acc = 0.0;
                for c in 0..s {
                    for b in 0..s {
                        for a in 0..s {
                            acc += ph.density([
                                grid.x_centre(i) + off(a, grid.dx),
                                grid.y_centre(j) + off(b, grid.dy),
                                grid.z_centre(k) + off(c, grid.dz),
                            ]);
                        }
                    }
                }
                out[grid.index(k, j, i)] = (acc / (s * s * s) as f64) as f32;
            }
        }
    }
    out
}

struct Gaussian {
    c: [f64; 3],
    sigma: f64,
}

impl Phantom for Gaussian {
    fn density(&self, p: [f64; 3]) -> f64 {
        let d2: f64 = (0..3).map(|a| (p[a] - self.c[a]).powi(2)).sum();
        (-d2 / (2.0 * self.sigma * self.sigma)).exp()
    }
    fn line_integral(&self, r: &Ray) -> f64 {
        let w: Vec<f64> = (0..3).map(|a| self.c[a] - r.origin[a]).collect();
        let t: f64 = (0..3).map(|a| w[a] * r.direction[a]).sum();
        let d2: f64 = (0..3).map(|a| (w[a] - t * r.direction[a]).powi(2)).sum();
        (2.0 * std::f64::consts::PI).sqrt()
            * self.sigma
            * (-d2 / (2.0 * self.sigma * self.sigma)).exp()
    }
    fn sub(&self) -> usize {
        1
    }
}

/// Ellipsoid with semi-axes `s` (a sphere when all equal).
struct Ellipsoid {
    c: [f64; 3],
    s: [f64; 3],
}

impl Phantom for Ellipsoid {
    fn density(&self, p: [f64; 3]) -> f64 {
        let q: f64 = (0..3)
            .map(|a| ((p[a] - self.c[a]) / self.s[a]).powi(2))
            .sum();
        if q <= 1.0 { 1.0 } else { 0.0 }
    }
    fn line_integral(&self, r: &Ray) -> f64 {
        let q0: Vec<f64> = (0..3)
            .map(|a| (r.origin[a] - self.c[a]) / self.s[a])
            .collect();
        let e: Vec<f64> = (0..3).map(|a| r.direction[a] / self.s[a]).collect();
        let ee: f64 = e.iter().map(|v| v * v).sum();
        let qe: f64 = (0..3).map(|a| q0[a] * e[a]).sum();
        let qq: f64 = q0.iter().map(|v| v * v).sum();
        let disc = qe * qe - ee * (qq - 1.0);
        if disc <= 0.0 {
            0.0
        } else {
            2.0 * disc.sqrt() / ee
        }
    }
    fn sub(&self) -> usize {
        6
    }
}

/// Cylinder along z: radius `a`, centre (cx, cy), z in [z1, z2].
struct Cylinder {
    cx: f64,
    cy: f64,
    a: f64,
    z1: f64,
    z2: f64,
}

impl Phantom for Cylinder {
    fn density(&self, p: [f64; 3]) -> f64 {
        let inside = (p[0] - self.cx).powi(2) + (p[1] - self.cy).powi(2) <= self.a * self.a
            && p[2] >= self.z1
            && p[2] <= self.z2;
        if inside { 1.0 } else { 0.0 }
    }
    fn line_integral(&self, r: &Ray) -> f64 {
        let shifted = Ray {
            origin: [r.origin[0] - self.cx, r.origin[1] - self.cy, r.origin[2]],
            direction: r.direction,
        };
        shifted
            .clip_cylinder(self.a, self.z1, self.z2)
            .map_or(0.0, |(t0, t1)| t1 - t0)
    }
    fn sub(&self) -> usize {
        6
    }
}

/// Relative L2 error of the projections of a voxelised phantom against its exact line integrals.
fn projection_error(grid: &VolumeGrid, geometry: &Geometry, ph: &dyn Phantom) -> f64 {
    let a = VolumeProjector::new(*grid, geometry).unwrap();
    let y = a.project(&voxelize(grid, ph));
    let g = geometry.resolved(grid);
    let d = g.detector();
    let (mut num, mut den) = (0.0, 0.0);
    for view in 0..g.num_views() {
        for iv in 0..d.nv {
            for iu in 0..d.nu {
                let exact = ph.line_integral(&g.ray(view, iv, iu));
                let got = f64::from(y[(view * d.nv + iv) * d.nu + iu]);
                num += (got - exact).powi(2);
                den += exact * exact;
            }
        }
    }
    (num / den).sqrt()
}

fn parallel_64() -> (VolumeGrid, Geometry) {
    let grid = VolumeGrid::cube(64);
    // The same five views as `astra_compare.py`.
    let angles = vec![0.0, 0.37, std::f64::consts::FRAC_PI_4, 1.2, 2.9];
    (
        grid,
        Geometry::Parallel(ParallelBeam {
            angles,
            detector: Detector::matching(&grid),
        }),
    )
}

fn cone_64() -> (VolumeGrid, Geometry) {
    let grid = VolumeGrid::cube(64);
    let det = Detector {
        nu: 80,
        nv: 80,
        du: 1.5,
        dv: 1.5,
        offset_u: 0.0,
        offset_v: 0.0,
        v_centre: None,
    };
    let angles = vec![0.0, 0.37, std::f64::consts::FRAC_PI_4, 2.9];
    (
        grid,
        Geometry::Cone(ConeBeam {
            angles,
            detector: det,
            source_distance: 150.0,
            detector_distance: 100.0,
        }),
    )
}

// Bounds: each is sdt's measured error rounded up; BENCHMARKS.md lists ASTRA's error on the same
// volumes (stages/xray/benches/astra_compare.py), which these bounds do not exceed.

#[test]
fn gaussian_blob_matches_its_line_integrals() {
    let ph = Gaussian {
        c: [3.2, -4.1, 1.7],
        sigma: 9.0,
    };
    let (grid, g) = parallel_64();
    let e = projection_error(&grid, &g, &ph);
    println!("gaussian parallel: {e}");
    assert!(e < 1.421e-3, "parallel: {e}");
    // A view 180° from another is computed as its mirror image: it is as accurate.
    let single = |angles: Vec<f64>| {
        let g = Geometry::Parallel(ParallelBeam {
            angles,
            detector: Detector::matching(&grid),
        });
        projection_error(&grid, &g, &ph)
    };
    let (one, pair) = (
        single(vec![0.37]),
        single(vec![0.37, 0.37 + std::f64::consts::PI]),
    );
    assert!(
        (one - pair).abs() < 1e-3 * one,
        "mirrored view: {pair} vs {one}"
    );
    let (grid, g) = cone_64();
    let e = projection_error(&grid, &g, &ph);
    println!("gaussian cone: {e}");
    assert!(e < 2.5e-3, "cone: {e}");
}

#[test]
fn sphere_ellipsoid_cylinder_match_their_line_integrals() {
    let (grid, g) = parallel_64();
    let sphere = Ellipsoid {
        c: [2.3, -3.1, 1.4],
        s: [17.0; 3],
    };
    let ellipsoid = Ellipsoid {
        c: [-1.5, 2.0, 0.6],
        s: [20.0, 12.0, 16.0],
    };
    let cylinder = Cylinder {
        cx: 1.7,
        cy: -2.2,
        a: 14.0,
        z1: -18.3,
        z2: 20.6,
    };
    for (name, ph, bound) in [
        ("sphere", &sphere as &dyn Phantom, 1.92e-2),
        ("ellipsoid", &ellipsoid, 2.01e-2),
        ("cylinder", &cylinder, 7.75e-2),
    ] {
        let e = projection_error(&grid, &g, ph);
        println!("{name}: {e}");
        assert!(e < bound, "{name}: {e}");
    }
    let (grid, g) = cone_64();
    let e = projection_error(&grid, &g, &sphere);
    println!("cone sphere: {e}");
    assert!(e < 2.4e-2, "cone sphere: {e}");
}
