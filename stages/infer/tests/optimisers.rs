//! The optimisers on analytic functions: they must find known minima, respect bounds, and
//! stop by their tolerance.

use sdt_infer::{LmOptions, NmOptions, Quadratic, levenberg_marquardt, nelder_mead};

/// Rosenbrock as least squares: r = (10(y − x²), 1 − x), f = ½|r|², minimum 0 at (1, 1).
fn rosenbrock(x: &[f64]) -> (f64, [f64; 2], [[f64; 2]; 2]) {
    let r = [10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]];
    let j = [[-20.0 * x[0], 10.0], [-1.0, 0.0]];
    (0.5 * (r[0] * r[0] + r[1] * r[1]), r, j)
}

fn local(x: &[f64]) -> Result<Quadratic, ()> {
    let (f, r, j) = rosenbrock(x);
    let gradient = (0..2)
        .map(|a| (0..2).map(|i| j[i][a] * r[i]).sum())
        .collect();
    let hessian = (0..4)
        .map(|k| (0..2).map(|i| j[i][k / 2] * j[i][k % 2]).sum())
        .collect();
    Ok(Quadratic {
        f,
        gradient,
        hessian,
    })
}

#[test]
fn levenberg_marquardt_finds_the_rosenbrock_minimum() {
    let opts = LmOptions {
        max_iterations: 100,
        ..LmOptions::default()
    };
    let m = levenberg_marquardt(
        &[-1.2, 1.0],
        &[-5.0, -5.0],
        &[5.0, 5.0],
        &[1e-10, 1e-10],
        &opts,
        local,
        |x| Ok::<_, ()>(rosenbrock(x).0),
    )
    .unwrap();
    assert!(m.converged, "{m:?}");
    assert!(
        (m.x[0] - 1.0).abs() < 1e-6 && (m.x[1] - 1.0).abs() < 1e-6,
        "{m:?}"
    );
    assert!(m.f < 1e-12);
    // Gauss–Newton converges fast: far fewer evaluations than a simplex needs.
    assert!(m.evaluations < 60, "{m:?}");
}

#[test]
fn levenberg_marquardt_stops_at_an_active_bound() {
    // The unconstrained minimum (1, 1) lies outside x ≤ 0.5: the solution is on the bound.
    let m = levenberg_marquardt(
        &[-1.2, 1.0],
        &[-5.0, -5.0],
        &[0.5, 5.0],
        &[1e-9, 1e-9],
        &LmOptions {
            max_iterations: 200,
            ..LmOptions::default()
        },
        local,
        |x| Ok::<_, ()>(rosenbrock(x).0),
    )
    .unwrap();
    assert!((m.x[0] - 0.5).abs() < 1e-9, "{m:?}");
    assert!((m.x[1] - 0.25).abs() < 1e-3, "{m:?}");
}

#[test]
fn nelder_mead_finds_the_rosenbrock_minimum() {
    let m = nelder_mead(
        &[-1.2, 1.0],
        &[0.5, 0.5],
        &[-5.0, -5.0],
        &[5.0, 5.0],
        &[1e-7, 1e-7],
        &NmOptions {
            max_evaluations: 2000,
        },
        |x| Ok::<_, ()>(rosenbrock(x).0),
    )
    .unwrap();
    assert!(m.converged, "{m:?}");
    assert!(
        (m.x[0] - 1.0).abs() < 1e-4 && (m.x[1] - 1.0).abs() < 1e-4,
        "{m:?}"
    );
}

#[test]
fn nelder_mead_minimises_a_shifted_quadratic_in_three_dimensions() {
    let target = [0.3, -2.0, 1.5];
    let f = |x: &[f64]| {
        Ok::<_, ()>(
            x.iter()
                .zip(target)
                .enumerate()
                .map(|(i, (a, b))| (i as f64 + 1.0) * (a - b).powi(2))
                .sum(),
        )
    };
    let m = nelder_mead(
        &[0.0; 3],
        &[1.0; 3],
        &[-10.0; 3],
        &[10.0; 3],
        &[1e-6; 3],
        &NmOptions {
            max_evaluations: 1000,
        },
        f,
    )
    .unwrap();
    for (x, t) in m.x.iter().zip(target) {
        assert!((x - t).abs() < 1e-5, "{m:?}");
    }
    // Infeasible points (+∞) are simply worse.
    let g = |x: &[f64]| {
        Ok::<_, ()>(if x[0] < 0.0 {
            f64::INFINITY
        } else {
            (x[0] - 1.0).powi(2)
        })
    };
    let m = nelder_mead(
        &[3.0],
        &[1.0],
        &[-5.0],
        &[5.0],
        &[1e-8],
        &NmOptions::default(),
        g,
    )
    .unwrap();
    assert!((m.x[0] - 1.0).abs() < 1e-3, "{m:?}");
}
