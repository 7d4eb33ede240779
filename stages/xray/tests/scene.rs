//! The scene projector: Abel and superposition paths against ray marching and analytic chords,
//! noise statistics, records, determinism.

mod common;

use common::run_in_pool;
use ndarray::Array3;
use sdt_volume::{
    LiftParams, LiftedSequence, PerturbParams, SphereParams, Variant, VariantSpec, lift, perturb,
};
use sdt_xray::{
    GeometryKind, Method, NoiseModel, Output, ProjectParams, ProjectionPath, ProjectionRecord,
    apply_detector, project_scene,
};

const R: f64 = 1.0;
const H: f64 = 2.0;

fn rt_seq(nt: usize, size: usize) -> LiftedSequence {
    let (nz, nr) = (32, 16);
    let r: Vec<f64> = (0..nr).map(|j| (j as f64 + 0.5) * R / nr as f64).collect();
    let z: Vec<f64> = (0..nz).map(|k| (k as f64 + 0.5) * H / nz as f64).collect();
    let frames = Array3::from_shape_fn((nt, nz, nr), |(t, k, j)| {
        let eta = 1.0 + (0.1 + 0.1 * t as f64) * (3.83 * r[j]).cos();
        (1.0 + 0.5 * ((z[k] - eta) / 0.1).tanh()) as f32
    });
    lift(
        frames.view(),
        &r,
        &z,
        R,
        H,
        &LiftParams {
            size,
            ..LiftParams::default()
        },
    )
    .unwrap()
}

fn uniform_seq(size: usize, rho: f32) -> LiftedSequence {
    let r: Vec<f64> = (0..8).map(|j| (j as f64 + 0.5) / 8.0).collect();
    let z: Vec<f64> = (0..8).map(|k| (k as f64 + 0.5) * H / 8.0).collect();
    let frames = Array3::from_elem((1, 8, 8), rho);
    lift(
        frames.view(),
        &r,
        &z,
        R,
        H,
        &LiftParams {
            size,
            ..LiftParams::default()
        },
    )
    .unwrap()
}

fn max_rel(a: &[f32], b: &[f32]) -> f64 {
    let peak = b.iter().fold(0.0f64, |m, &v| m.max(f64::from(v).abs()));
    a.iter()
        .zip(b)
        .map(|(&x, &y)| f64::from(x - y).abs())
        .fold(0.0, f64::max)
        / peak
}

#[test]
fn abel_path_agrees_with_ray_marching_the_lifted_volume() {
    let seq = rt_seq(2, 32);
    let p = ProjectParams {
        num_views: 6,
        angles_deg: Some(vec![0.0, 17.0, 45.0, 200.0]),
        ..ProjectParams::default()
    };
    let (abel, rec) = project_scene(&seq, &[], &p, 1).unwrap();
    assert!(
        rec.frames
            .iter()
            .all(|f| f.path == ProjectionPath::Abel && f.marched_segments == 0)
    );
    let dx = seq.grid.dx;
    let march = ProjectParams {
        method: Method::RayMarch,
        step: Some(dx / 16.0),
        ..p.clone()
    };
    let (rm, rec) = project_scene(&seq, &[], &march, 1).unwrap();
    assert!(
        rec.frames
            .iter()
            .all(|f| f.path == ProjectionPath::RayMarch)
    );
    let e = max_rel(abel.as_slice().unwrap(), rm.as_slice().unwrap());
    assert!(e < 1e-4, "Abel vs ray march: {e}");
    // One projection serves every angle.
    let v0 = abel.slice(ndarray::s![1, 0, .., ..]);
    for view in 1..4 {
        assert_eq!(abel.slice(ndarray::s![1, view, .., ..]), v0);
    }
    // And the voxel path (materialise + Joseph) agrees to discretisation accuracy.
    let vox = ProjectParams {
        method: Method::Voxel,
        ..p
    };
    let (vx, _) = project_scene(&seq, &[], &vox, 1).unwrap();
    let (a, b) = (vx.as_slice().unwrap(), abel.as_slice().unwrap());
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| f64::from(x - y).powi(2))
        .sum();
    let den: f64 = b.iter().map(|&y| f64::from(y).powi(2)).sum();
    let e = (num / den).sqrt();
    assert!(e < 2e-2, "voxel vs Abel (relative L2): {e}");
}

/// Chord of a ball along a line at distance `d` from its centre.
fn chord(radius: f64, d: f64) -> f64 {
    if d < radius {
        2.0 * (radius * radius - d * d).sqrt()
    } else {
        0.0
    }
}

#[test]
fn sphere_superposition_matches_the_analytic_chord() {
    let seq = uniform_seq(32, 1.0);
    let centre = [0.31, -0.22, 1.13];
    let sp = PerturbParams {
        variant: VariantSpec::One(Variant::Sphere),
        sphere: SphereParams {
            count: 1,
            radius: 0.2,
            density: 3.5,
            centre: Some(centre),
        },
        ..PerturbParams::default()
    };
    let perts = perturb(&seq, &sp, 0, 0).unwrap();
    for kind in [GeometryKind::Parallel, GeometryKind::Cone] {
        let p = ProjectParams {
            geometry: kind,
            angles_deg: Some(vec![0.0, 33.0, 90.0, 251.0]),
            attenuation: 0.7,
            ..ProjectParams::default()
        };
        let (y, rec) = project_scene(&seq, &perts, &p, 0).unwrap();
        assert_eq!(rec.frames[0].path, ProjectionPath::Superposition);
        let g = &rec.geometry;
        let d = g.detector();
        let (mut worst, mut peak) = (0.0f64, 0.0f64);
        for view in 0..g.num_views() {
            for iv in 0..d.nv {
                for iu in 0..d.nu {
                    let r = g.ray(view, iv, iu);
                    let cyl = r.clip_cylinder(R, 0.0, H).map_or(0.0, |(a, b)| b - a);
                    let w: Vec<f64> = (0..3).map(|a| centre[a] - r.origin[a]).collect();
                    let t: f64 = (0..3).map(|a| w[a] * r.direction[a]).sum();
                    let dist = (0..3)
                        .map(|a| (w[a] - t * r.direction[a]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    let exact = 0.7 * (cyl + (3.5 - 1.0) * chord(0.2, dist));
                    let got = f64::from(y[[0, view, iv, iu]]);
                    worst = worst.max((got - exact).abs());
                    peak = peak.max(exact);
                }
            }
        }
        assert!(worst < 1e-5 * peak, "{kind:?}: worst {worst}, peak {peak}");
    }
}

#[test]
fn local_ray_march_agrees_with_full_ray_march() {
    let seq = rt_seq(1, 24);
    let mut pp = PerturbParams {
        variant: VariantSpec::Many(vec![Variant::Deformation, Variant::Noise]),
        ..PerturbParams::default()
    };
    pp.deformation.support_radius = Some(0.4);
    pp.noise.support_radius = Some(0.3);
    pp.noise.correlation_length = 0.3;
    pp.deformation.amplitude = 0.05;
    let perts = perturb(&seq, &pp, 4, 2).unwrap();
    let step = seq.grid.dx / 8.0;
    let p = ProjectParams {
        angles_deg: Some(vec![10.0, 100.0]),
        step: Some(step),
        ..ProjectParams::default()
    };
    let (auto, rec) = project_scene(&seq, &perts, &p, 0).unwrap();
    assert_eq!(rec.frames[0].path, ProjectionPath::LocalRayMarch);
    let (full, _) = project_scene(
        &seq,
        &perts,
        &ProjectParams {
            method: Method::RayMarch,
            ..p.clone()
        },
        0,
    )
    .unwrap();
    let e = max_rel(auto.as_slice().unwrap(), full.as_slice().unwrap());
    assert!(e < 1e-4, "local vs full ray march: {e}");
    // The perturbation is visible, and the two views now differ.
    let (sym, _) = project_scene(&seq, &[], &p, 0).unwrap();
    let visible = max_rel(auto.as_slice().unwrap(), sym.as_slice().unwrap());
    println!("perturbation visibility {visible}, local vs full {e}");
    assert!(
        visible > 20.0 * e,
        "perturbation {visible} vs agreement {e}"
    );
    assert_ne!(
        auto.slice(ndarray::s![0, 0, .., ..]),
        auto.slice(ndarray::s![0, 1, .., ..])
    );
}

#[test]
fn poisson_noise_has_poisson_statistics() {
    let (nv, nu, views) = (100, 100, 4);
    let p = 0.5f32;
    let mut y = vec![p; views * nv * nu];
    let i0 = 1000.0;
    let rec = apply_detector(
        &mut y,
        nv,
        nu,
        NoiseModel::Poisson { i0 },
        0.0,
        Output::Intensity,
        42,
    );
    let lambda = i0 * (-f64::from(p)).exp();
    let n = y.len() as f64;
    let mean = y.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = y
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / (n - 1.0);
    assert!(
        (mean - lambda).abs() < 4.0 * (lambda / n).sqrt(),
        "mean {mean} vs {lambda}"
    );
    // Var of the sample variance ≈ 2λ²/n for large λ: allow 5 standard errors.
    assert!(
        (var - lambda).abs() < 5.0 * lambda * (2.0 / n).sqrt(),
        "variance {var} vs {lambda}"
    );
    assert!((rec.mean_counts - mean).abs() < 1e-9 * mean);
    assert!(y.iter().all(|v| v.fract() == 0.0), "counts are integers");
    // Deterministic per seed, different across seeds.
    let mut y2 = vec![p; views * nv * nu];
    apply_detector(
        &mut y2,
        nv,
        nu,
        NoiseModel::Poisson { i0 },
        0.0,
        Output::Intensity,
        42,
    );
    assert_eq!(y, y2);
    let mut y3 = vec![p; views * nv * nu];
    apply_detector(
        &mut y3,
        nv,
        nu,
        NoiseModel::Poisson { i0 },
        0.0,
        Output::Intensity,
        43,
    );
    assert_ne!(y, y3);
    // Line integrals: −ln(N/I0) is unbiased to O(1/λ).
    let mut li = vec![p; views * nv * nu];
    apply_detector(
        &mut li,
        nv,
        nu,
        NoiseModel::Poisson { i0 },
        0.0,
        Output::LineIntegral,
        7,
    );
    let m = li.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    assert!((m - f64::from(p)).abs() < 2e-3, "mean line integral {m}");
}

#[test]
fn gaussian_noise_and_blur() {
    let (nv, nu) = (64, 64);
    let mut y = vec![1.0f32; 2 * nv * nu];
    apply_detector(
        &mut y,
        nv,
        nu,
        NoiseModel::Gaussian { sigma: 0.1 },
        0.0,
        Output::LineIntegral,
        3,
    );
    let n = y.len() as f64;
    let mean = y.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let sd = (y
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    assert!(
        (mean - 1.0).abs() < 5.0 * 0.1 / n.sqrt() && (sd - 0.1).abs() < 0.005,
        "mean {mean} sd {sd}"
    );
    // Blur of a point: total transmitted intensity is kept, the peak spreads.
    let mut img = vec![0.0f32; nv * nu];
    img[32 * nu + 32] = 1.0;
    sdt_xray::blur_image(&mut img, nv, nu, 2.0);
    let total: f32 = img.iter().sum();
    assert!((total - 1.0).abs() < 1e-5);
    assert!(img[32 * nu + 32] < 0.05 && img[32 * nu + 34] > 0.0);
    let second: f64 = (0..nu)
        .map(|iu| f64::from(img[32 * nu + iu]) * ((iu as f64 - 32.0).powi(2)))
        .sum::<f64>()
        / (0..nu).map(|iu| f64::from(img[32 * nu + iu])).sum::<f64>();
    assert!((second - 4.0).abs() < 0.05, "blur variance {second}");
}

#[test]
fn records_serialise_and_runs_are_deterministic() {
    let seq = rt_seq(2, 16);
    let pp = PerturbParams {
        variant: VariantSpec::One(Variant::Sphere),
        ..PerturbParams::default()
    };
    let perts = perturb(&seq, &pp, 1, 1).unwrap();
    let p = ProjectParams {
        num_views: 8,
        noise: NoiseModel::Poisson { i0: 500.0 },
        blur: 0.7,
        ..ProjectParams::default()
    };
    let run = |threads| run_in_pool(threads, || project_scene(&seq, &perts, &p, 9).unwrap());
    let (a, rec) = run(1);
    let (b, _) = run(3);
    assert_eq!(a, b);
    assert_eq!(a.dim(), (2, 8, 16, 16));
    let json = serde_json::to_string(&rec).unwrap();
    let back: ProjectionRecord = serde_json::from_str(&json).unwrap();
    assert_eq!(back, rec);
    assert_eq!(rec.angles_deg.len(), 8);
    assert!((rec.angles_deg[1] - 45.0).abs() < 1e-12);
    assert!(
        rec.frames
            .iter()
            .all(|f| f.noise.as_ref().is_some_and(|n| n.mean_counts > 0.0))
    );
    let (c, _) = project_scene(&seq, &perts, &p, 10).unwrap();
    assert_ne!(a, c, "the seed must change the noise");
}

#[test]
fn bad_parameters_are_named() {
    let e = ProjectParams {
        blur: -1.0,
        ..ProjectParams::default()
    }
    .validate()
    .unwrap_err();
    assert_eq!(e.parameter, "blur");
    let e = ProjectParams {
        noise: NoiseModel::Poisson { i0: 0.0 },
        ..ProjectParams::default()
    }
    .validate()
    .unwrap_err();
    assert_eq!(e.parameter, "noise.i0");
    let e = ProjectParams {
        angles_deg: Some(vec![]),
        ..ProjectParams::default()
    }
    .validate()
    .unwrap_err();
    assert_eq!(e.parameter, "angles_deg");
    assert!(serde_json::from_str::<ProjectParams>(r#"{"num_view": 3}"#).is_err());
    assert!(serde_json::from_str::<ProjectParams>(r#"{"noise": {"model": "poisson"}}"#).is_err());
    let seq = rt_seq(1, 8);
    let perts = vec![sdt_volume::FramePerturbation::identity(3)];
    assert!(project_scene(&seq, &perts, &ProjectParams::default(), 0).is_err());
}

#[test]
fn global_perturbations_take_the_delta_voxel_path_and_agree_with_ray_marching() {
    let seq = rt_seq(1, 32);
    let mut pp = PerturbParams {
        variant: VariantSpec::Many(vec![Variant::Deformation, Variant::Noise]),
        ..PerturbParams::default()
    };
    pp.noise.correlation_length = 0.3;
    pp.noise.amplitude = 0.1;
    let perts = perturb(&seq, &pp, 8, 0).unwrap();
    let p = ProjectParams {
        angles_deg: Some(vec![0.0, 71.0]),
        ..ProjectParams::default()
    };
    let (auto, rec) = project_scene(&seq, &perts, &p, 0).unwrap();
    assert_eq!(rec.frames[0].path, ProjectionPath::DeltaVoxel);
    let fine = ProjectParams {
        method: Method::RayMarch,
        step: Some(seq.grid.dx / 8.0),
        ..p.clone()
    };
    let (full, _) = project_scene(&seq, &perts, &fine, 0).unwrap();
    let (sym, _) = project_scene(&seq, &[], &p, 0).unwrap();
    let e = max_rel(auto.as_slice().unwrap(), full.as_slice().unwrap());
    let visible = max_rel(full.as_slice().unwrap(), sym.as_slice().unwrap());
    println!("delta-voxel vs ray march {e}, perturbation {visible}");
    assert!(
        e < 4e-3 && visible > 10.0 * e,
        "delta-voxel vs ray march {e}, perturbation {visible}"
    );
}
