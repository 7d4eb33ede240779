//! Classical reconstruction baselines reconstruct phantoms to stated accuracy.

mod common;

use common::run_in_pool;
use sdt_xray::{
    AbelInversion, AbelOperator, ConeBeam, Detector, Filter, Geometry, IterOptions, LinearOperator,
    ParallelBeam, VolumeGrid, VolumeProjector, cgls, even_angles, fbp, fdk, sart, sirt,
};

/// Three overlapping Gaussian blobs (smooth, non-negative, asymmetric).
fn phantom(grid: &VolumeGrid) -> Vec<f32> {
    let blobs = [
        ([3.0, -2.0, 0.5], 6.0, 1.0),
        ([-7.0, 5.0, -1.0], 4.0, 0.7),
        ([6.0, 7.0, 1.5], 3.0, 1.2),
    ];
    let mut v = vec![0.0f32; grid.len()];
    for k in 0..grid.nz {
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let p = [grid.x_centre(i), grid.y_centre(j), grid.z_centre(k)];
                let mut s = 0.0;
                for (c, sig, a) in blobs {
                    let d2: f64 = (0..3).map(|q| (p[q] - c[q]).powi(2)).sum();
                    s += a * (-d2 / (2.0 * sig * sig)).exp();
                }
                v[grid.index(k, j, i)] = s as f32;
            }
        }
    }
    v
}

fn rel_l2(a: &[f32], b: &[f32]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| f64::from(x - y).powi(2))
        .sum();
    let den: f64 = b.iter().map(|&y| f64::from(y).powi(2)).sum();
    (num / den).sqrt()
}

fn setup() -> (VolumeGrid, Geometry, Vec<f32>, Vec<f32>) {
    let grid = VolumeGrid {
        nx: 40,
        ny: 40,
        nz: 6,
        dx: 1.0,
        dy: 1.0,
        dz: 1.0,
        z0: -3.0,
    };
    let det = Detector {
        nu: 56,
        nv: 6,
        du: 1.0,
        dv: 1.0,
        offset_u: 0.0,
        offset_v: 0.0,
        v_centre: None,
    };
    let g = Geometry::Parallel(ParallelBeam {
        angles: even_angles(90),
        detector: det,
    });
    let x = phantom(&grid);
    let a = VolumeProjector::new(grid, &g).unwrap();
    let b = a.project(&x);
    (grid, g, x, b)
}

#[test]
fn fbp_reconstructs_a_smooth_phantom() {
    let (grid, g, x, b) = setup();
    let Geometry::Parallel(beam) = g.resolved(&grid) else {
        unreachable!()
    };
    let ram = fbp(&grid, &beam, &b, Filter::RamLak).unwrap();
    let e = rel_l2(&ram, &x);
    assert!(e < 0.04, "FBP Ram-Lak relative error {e}");
    let hann = fbp(&grid, &beam, &b, Filter::Hann).unwrap();
    let eh = rel_l2(&hann, &x);
    assert!(eh < 0.08, "FBP Hann relative error {eh}");
    // Without the ramp filter it is a blurred back-projection, far off: the filter matters.
    let bp = VolumeProjector::new(grid, &g).unwrap().backproject(&b);
    let scale: f64 = x.iter().map(|&v| f64::from(v)).sum::<f64>()
        / bp.iter().map(|&v| f64::from(v)).sum::<f64>();
    let bp: Vec<f32> = bp.iter().map(|&v| (f64::from(v) * scale) as f32).collect();
    assert!(rel_l2(&bp, &x) > 5.0 * e);
}

#[test]
fn sirt_sart_and_cgls_converge_on_the_same_operator() {
    let (grid, g, x, b) = setup();
    let a = VolumeProjector::new(grid, &g).unwrap();
    let (xs, hist) = sirt(
        &a,
        &b,
        None,
        IterOptions {
            iterations: 60,
            ..IterOptions::default()
        },
    );
    assert!(
        hist.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-6)),
        "SIRT residual must not increase"
    );
    let es = rel_l2(&xs, &x);
    assert!(es < 0.05, "SIRT error {es}");
    let (xc, hist) = cgls(&a, &b, 25);
    assert!(
        hist.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-6)),
        "CGLS residual must not increase"
    );
    assert!(hist.last().unwrap() < &(1e-2 * hist[0]));
    let ec = rel_l2(&xc, &x);
    assert!(ec < 0.03, "CGLS error {ec}");
    let xo = sart(
        &grid,
        &g,
        &b,
        10,
        IterOptions {
            iterations: 6,
            ..IterOptions::default()
        },
    )
    .unwrap();
    let eo = rel_l2(&xo, &x);
    assert!(eo < 0.05, "OS-SART error {eo}");
}

#[test]
fn fdk_reconstructs_near_the_mid_plane() {
    let grid = VolumeGrid {
        nx: 40,
        ny: 40,
        nz: 12,
        dx: 1.0,
        dy: 1.0,
        dz: 1.0,
        z0: -6.0,
    };
    let beam = ConeBeam {
        angles: even_angles(120),
        detector: Detector {
            nu: 72,
            nv: 20,
            du: 1.5,
            dv: 1.5,
            offset_u: 0.0,
            offset_v: 0.0,
            v_centre: None,
        },
        source_distance: 80.0,
        detector_distance: 40.0,
    };
    let g = Geometry::Cone(beam);
    let x = phantom(&grid);
    let b = VolumeProjector::new(grid, &g).unwrap().project(&x);
    let Geometry::Cone(beam) = g.resolved(&grid) else {
        unreachable!()
    };
    let r = fdk(&grid, &beam, &b, Filter::RamLak).unwrap();
    // The central slices (cone angle ≈ 0); the whole volume carries the usual FDK artefacts.
    let mid = 40 * 40;
    let (lo, hi) = (4 * mid, 8 * mid);
    let e = rel_l2(&r[lo..hi], &x[lo..hi]);
    println!("FDK mid {e}, all {}", rel_l2(&r, &x));
    assert!(e < 0.025, "FDK relative error {e}");
    assert!(rel_l2(&r, &x) < 0.1);
}

#[test]
fn abel_inversion_recovers_a_profile_from_one_noisy_view() {
    let grid = VolumeGrid {
        nx: 64,
        ny: 64,
        nz: 4,
        dx: 1.0 / 32.0,
        dy: 1.0 / 32.0,
        dz: 0.1,
        z0: 0.0,
    };
    let (nr, dr) = (33, 1.0 / 32.0);
    let det = Detector::matching(&grid);
    // Smooth profile with an interface: 1.5 inside r < 0.5, 0.5 outside, tanh blend.
    let prof: Vec<f32> = (0..grid.nz)
        .flat_map(|k| {
            (0..nr).map(move |j| {
                (1.0 + 0.5 * ((0.5 + 0.05 * k as f64 - j as f64 * dr) / 0.08).tanh()) as f32
            })
        })
        .collect();
    let abel = AbelOperator::new(&grid, nr, dr, &det).unwrap();
    let mut view = vec![0.0f32; abel.range_len()];
    abel.forward(&prof, &mut view);
    // 0.5 % Gaussian-like deterministic noise.
    let peak = view.iter().fold(0.0f32, |m, &v| m.max(v));
    let noisy: Vec<f32> = view
        .iter()
        .enumerate()
        .map(|(i, &v)| v + 0.005 * peak * (((i * 7919) % 1000) as f32 / 500.0 - 1.0))
        .collect();
    let inv = AbelInversion::new(&det, nr, dr, 1e-3).unwrap();
    let rec = inv.invert(&noisy).unwrap();
    let e = rel_l2(&rec, &prof);
    assert!(e < 0.03, "Abel inversion error {e}");
    let unreg = AbelInversion::new(&det, nr, dr, 0.0)
        .unwrap()
        .invert(&noisy)
        .unwrap();
    let eu = rel_l2(&unreg, &prof);
    assert!(e < eu, "regularisation helps with noise: {e} vs {eu}");
    let clean = inv.invert(&view).unwrap();
    assert!(rel_l2(&clean, &prof) < e + 1e-3);
    // `project` is the model `invert` inverts: the Abel operator's own projection of the
    // profile, and its unregularised inversion's projection matches the data it inverted up
    // to the noise (least squares), closer than the regularised one's.
    let projected = inv.project(&prof).unwrap();
    assert!(rel_l2(&projected, &view) < 1e-5, "project is A f");
    let misfit = |f: &[f32]| rel_l2(&inv.project(f).unwrap(), &noisy);
    assert!(misfit(&unreg) <= misfit(&rec) + 1e-6);
    assert!(inv.project(&prof[1..]).is_err());
}

/// The ridge enters the normal equations as `s·ridge·I` (`s = tr(AᵀA)/nr`): the inversion of a
/// row satisfies `(AᵀA + s(λDᵀD + ridge·I)) f = Aᵀp`, and a larger ridge shrinks the solution.
#[test]
fn abel_inversion_with_a_ridge_solves_its_normal_equations() {
    let (nr, dr) = (17, 1.0 / 16.0);
    let det = Detector::matching(&VolumeGrid {
        nx: 40,
        ny: 40,
        nz: 1,
        dx: 1.0 / 16.0,
        dy: 1.0 / 16.0,
        dz: 0.1,
        z0: 0.0,
    });
    let a: Vec<Vec<f64>> = (0..det.nu)
        .map(|iu| sdt_xray::abel_row(det.u_centre(iu), nr, dr))
        .collect();
    let p: Vec<f32> = (0..det.nu)
        .map(|i| (0.3 + (i as f32 * 0.37).sin()).abs())
        .collect();
    let (lambda, ridge) = (1e-3, 0.2);
    let mut scale = 0.0;
    for row in &a {
        scale += row.iter().map(|v| v * v).sum::<f64>();
    }
    scale /= nr as f64;
    let f = AbelInversion::with_ridge(&det, nr, dr, lambda, ridge)
        .unwrap()
        .invert(&p)
        .unwrap();
    let f: Vec<f64> = f.iter().map(|&v| f64::from(v)).collect();
    let af: Vec<f64> = a
        .iter()
        .map(|row| row.iter().zip(&f).map(|(x, y)| x * y).sum())
        .collect();
    let mut worst: f64 = 0.0;
    let mut size: f64 = 0.0;
    for j in 0..nr {
        let atr: f64 = a
            .iter()
            .zip(&af)
            .zip(&p)
            .map(|((row, &q), &pv)| row[j] * (q - f64::from(pv)))
            .sum();
        let mut d = 0.0;
        if j > 0 {
            d += f[j] - f[j - 1];
        }
        if j + 1 < nr {
            d += f[j] - f[j + 1];
        }
        let g = atr + scale * (lambda * d + ridge * f[j]);
        let atp: f64 = a
            .iter()
            .zip(&p)
            .map(|(row, &pv)| row[j] * f64::from(pv))
            .sum();
        worst = worst.max(g.abs());
        size = size.max(atp.abs());
    }
    assert!(
        worst < 1e-5 * size,
        "normal equations off by {worst} (scale {size})"
    );
    let norm = |v: &[f32]| v.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>().sqrt();
    let f0 = AbelInversion::new(&det, nr, dr, lambda)
        .unwrap()
        .invert(&p)
        .unwrap();
    let zero = AbelInversion::with_ridge(&det, nr, dr, lambda, 0.0)
        .unwrap()
        .invert(&p)
        .unwrap();
    assert_eq!(f0, zero, "no ridge is `new`");
    let big = AbelInversion::with_ridge(&det, nr, dr, lambda, 5.0)
        .unwrap()
        .invert(&p)
        .unwrap();
    let fr: Vec<f32> = f.iter().map(|&v| v as f32).collect();
    assert!(norm(&big) < norm(&fr) && norm(&fr) < norm(&f0));
    assert!(AbelInversion::with_ridge(&det, nr, dr, lambda, -1.0).is_err());
}

/// The `baseline` stage's artifacts must not depend on the thread count: every reduction in
/// the iterative solvers sums in an order fixed by the data, not by the work splitting.
#[test]
fn iterative_baselines_are_bit_identical_across_thread_counts() {
    let (grid, g, _, b) = setup();
    let a = VolumeProjector::new(grid, &g).unwrap();
    let solve = || {
        let c = cgls(&a, &b, 12);
        let s = sirt(
            &a,
            &b,
            None,
            IterOptions {
                iterations: 12,
                ..IterOptions::default()
            },
        );
        (c, s)
    };
    let one = run_in_pool(1, solve);
    for threads in [2, 3, 4] {
        let other = run_in_pool(threads, solve);
        assert!(
            one.0 == other.0,
            "CGLS differs between 1 and {threads} threads"
        );
        assert!(
            one.1 == other.1,
            "SIRT differs between 1 and {threads} threads"
        );
    }
}
