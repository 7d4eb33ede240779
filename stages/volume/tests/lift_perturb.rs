//! Lifting and perturbations: conservation, accuracy, determinism, locality, re-application.

use ndarray::Array3;
use sdt_volume::{
    FramePerturbation, Interpolation, LiftParams, LiftedSequence, PerturbParams, SphereParams,
    Variant, VariantSpec, lift, materialize_perturbed, perturb,
};

const R: f64 = 1.0;
const H: f64 = 2.0;

/// A Rayleigh–Taylor-like frame: heavy (1.5) above a J0-perturbed tanh interface, light (0.5) below.
fn rt_frames(nt: usize, nz: usize, nr: usize) -> (Array3<f32>, Vec<f64>, Vec<f64>) {
    let r: Vec<f64> = (0..nr).map(|j| (j as f64 + 0.5) * R / nr as f64).collect();
    let z: Vec<f64> = (0..nz).map(|k| (k as f64 + 0.5) * H / nz as f64).collect();
    let frames = Array3::from_shape_fn((nt, nz, nr), |(t, k, j)| {
        let a = 0.05 + 0.05 * t as f64;
        // J0(3.83 r) ≈ cos-like mode, written with its series to keep the test self-contained.
        let x = 3.8317 * r[j];
        let j0 = 1.0 - x * x / 4.0 + x.powi(4) / 64.0 - x.powi(6) / 2304.0 + x.powi(8) / 147_456.0;
        let eta = 1.0 + a * j0;
        (1.0 + 0.5 * ((z[k] - eta) / 0.08).tanh()) as f32
    });
    (frames, r, z)
}

fn frame_mass(frames: &Array3<f32>, t: usize, r: &[f64], nz: usize) -> f64 {
    let (dr, dz) = (R / r.len() as f64, H / nz as f64);
    let mut m = 0.0;
    for k in 0..nz {
        for (j, &rj) in r.iter().enumerate() {
            m += f64::from(frames[[t, k, j]]) * 2.0 * std::f64::consts::PI * rj * dr * dz;
        }
    }
    m
}

#[test]
fn lifting_preserves_the_r_weighted_integral() {
    let (nz, nr) = (64, 32);
    let (frames, r, z) = rt_frames(2, nz, nr);
    for interpolation in [Interpolation::Linear, Interpolation::Pchip] {
        let p = LiftParams {
            size: 64,
            interpolation,
            ..LiftParams::default()
        };
        let seq = lift(frames.view(), &r, &z, R, H, &p).unwrap();
        for t in 0..2 {
            let v = seq.materialize(t);
            let m3: f64 = v.iter().map(|&x| f64::from(x)).sum::<f64>() * seq.grid.voxel_volume();
            let m2 = frame_mass(&frames, t, &r, nz);
            let rel = (m3 - m2).abs() / m2;
            assert!(
                rel < 2e-3,
                "{interpolation:?} t = {t}: 3D {m3} vs frame {m2} ({rel})"
            );
        }
    }
}

#[test]
fn lifted_profile_interpolates_a_smooth_frame_accurately() {
    let f = |r: f64, z: f64| (-(r * r) / 0.3).exp() * (1.0 + 0.3 * z);
    let (nz, nr) = (24, 20);
    let r: Vec<f64> = (0..nr).map(|j| (j as f64 + 0.5) * R / nr as f64).collect();
    let z: Vec<f64> = (0..nz).map(|k| (k as f64 + 0.5) * H / nz as f64).collect();
    let frames = Array3::from_shape_fn((1, nz, nr), |(_, k, j)| f(r[j], z[k]) as f32);
    let mut errs = Vec::new();
    for interpolation in [Interpolation::Linear, Interpolation::Pchip] {
        let p = LiftParams {
            size: 32,
            interpolation,
            radial_oversample: 8,
            ..LiftParams::default()
        };
        let seq = lift(frames.view(), &r, &z, R, H, &p).unwrap();
        let prof = seq.profile(0);
        let mut err: f64 = 0.0;
        for k in 0..seq.grid.nz {
            // Inside the data range (beyond it the lift is flat by design).
            let zk = seq.grid.z_centre(k);
            if zk < z[0] || zk > z[nz - 1] {
                continue;
            }
            for rr in [0.1, 0.23, 0.41, 0.6, 0.77, 0.9] {
                err = err.max((prof.eval_row(k, rr) - f(rr, seq.grid.z_centre(k))).abs());
            }
        }
        errs.push(err);
    }
    assert!(errs[0] < 4e-3, "linear {}", errs[0]);
    assert!(
        errs[1] < 4e-4 && errs[1] < errs[0] / 3.0,
        "pchip {} vs linear {}",
        errs[1],
        errs[0]
    );
}

fn small_seq(nt: usize) -> LiftedSequence {
    let (frames, r, z) = rt_frames(nt, 32, 16);
    lift(
        frames.view(),
        &r,
        &z,
        R,
        H,
        &LiftParams {
            size: 24,
            ..LiftParams::default()
        },
    )
    .unwrap()
}

fn params(variant: VariantSpec) -> PerturbParams {
    PerturbParams {
        variant,
        ..PerturbParams::default()
    }
}

#[test]
fn perturbations_are_deterministic_per_seed_sequence_and_frame() {
    let seq = small_seq(3);
    let all = VariantSpec::Many(vec![Variant::Sphere, Variant::Deformation, Variant::Noise]);
    for per_frame in [false, true] {
        let p = PerturbParams {
            per_frame,
            ..params(all.clone())
        };
        let a = perturb(&seq, &p, 11, 4).unwrap();
        let b = perturb(&seq, &p, 11, 4).unwrap();
        assert_eq!(
            serde_json::to_string(&a).unwrap(),
            serde_json::to_string(&b).unwrap()
        );
        assert_ne!(a, perturb(&seq, &p, 12, 4).unwrap(), "seed must matter");
        assert_ne!(a, perturb(&seq, &p, 11, 5).unwrap(), "sequence must matter");
        assert_eq!(a[0].frame, 0);
        if per_frame {
            assert_ne!(
                a[0].spheres, a[1].spheres,
                "per-frame draws differ between frames"
            );
        } else {
            assert_eq!(
                a[0].spheres, a[2].spheres,
                "per-sequence draws persist in time"
            );
        }
    }
    // Per frame, a frame's draw depends on its own index and data only, not on the others.
    let p = PerturbParams {
        per_frame: true,
        ..params(VariantSpec::One(Variant::Sphere))
    };
    let long = small_seq(3);
    let a = perturb(&long, &p, 1, 2).unwrap();
    let b = perturb(&small_seq(2), &p, 1, 2).unwrap();
    assert_eq!(a[1], b[1]);
}

#[test]
fn identity_changes_nothing() {
    let seq = small_seq(1);
    let perts = perturb(&seq, &PerturbParams::default(), 3, 0).unwrap();
    assert!(perts[0].is_identity());
    assert_eq!(
        materialize_perturbed(&seq, &perts, 0).unwrap(),
        seq.materialize(0)
    );
}

#[test]
fn spheres_sit_in_the_mixing_region_and_change_only_their_voxels() {
    let seq = small_seq(1);
    let p = PerturbParams {
        sphere: SphereParams {
            count: 2,
            radius: 0.12,
            density: 4.0,
            centre: None,
        },
        ..params(VariantSpec::One(Variant::Sphere))
    };
    let perts = perturb(&seq, &p, 5, 1).unwrap();
    let spheres = &perts[0].spheres;
    assert_eq!(spheres.len(), 2);
    let prof = seq.profile(0);
    for s in spheres {
        assert!(s.in_mixing_region);
        let rho = prof.eval(s.centre);
        assert!(
            rho > 0.55 && rho < 1.45,
            "centre density {rho} is not between the phases"
        );
        assert!(
            s.centre[0].hypot(s.centre[1]) + s.radius <= R + 1e-12,
            "sphere leaves the cylinder"
        );
    }
    let d = spheres[0].ball().dist2(spheres[1].centre).sqrt();
    assert!(d > 2.0 * spheres[0].radius, "spheres overlap");
    let base = seq.materialize(0);
    let pert = materialize_perturbed(&seq, &perts, 0).unwrap();
    let g = seq.grid;
    let mut changed = 0;
    for k in 0..g.nz {
        for j in 0..g.ny {
            for i in 0..g.nx {
                let c = [g.x_centre(i), g.y_centre(j), g.z_centre(k)];
                let near = spheres
                    .iter()
                    .any(|s| s.ball().dist2(c).sqrt() <= s.radius + g.dx.max(g.dz));
                let diff = pert[[k, j, i]] != base[[k, j, i]];
                if diff {
                    changed += 1;
                    assert!(near, "voxel ({k}, {j}, {i}) changed outside the spheres");
                }
                if spheres
                    .iter()
                    .any(|s| s.ball().dist2(c).sqrt() < s.radius - g.dx.max(g.dz))
                {
                    assert!((pert[[k, j, i]] - 4.0).abs() < 1e-6);
                }
            }
        }
    }
    assert!(changed > 0);
}

#[test]
fn local_deformation_and_noise_change_nothing_outside_their_support() {
    let seq = small_seq(1);
    let mut p = params(VariantSpec::Many(vec![
        Variant::Deformation,
        Variant::Noise,
    ]));
    p.deformation.support_radius = Some(0.3);
    p.deformation.amplitude = 0.05;
    p.noise.support_radius = Some(0.25);
    p.noise.amplitude = 0.2;
    let perts = perturb(&seq, &p, 9, 0).unwrap();
    let balls = perts[0].support_balls();
    assert_eq!(balls.len(), 2);
    let base = seq.materialize(0);
    let pert = materialize_perturbed(&seq, &perts, 0).unwrap();
    let g = seq.grid;
    let mut inside_change = 0.0f32;
    for ((k, j, i), &v) in pert.indexed_iter() {
        let c = [g.x_centre(i), g.y_centre(j), g.z_centre(k)];
        let outside = balls
            .iter()
            .all(|b| b.dist2(c).sqrt() > b.radius + g.dx.max(g.dz));
        if outside {
            assert_eq!(
                v,
                base[[k, j, i]],
                "changed outside the supports at ({k}, {j}, {i})"
            );
        } else {
            inside_change = inside_change.max((v - base[[k, j, i]]).abs());
        }
    }
    assert!(
        inside_change > 1e-3,
        "the perturbation did nothing ({inside_change})"
    );
}

#[test]
fn deformation_is_bounded_and_noise_has_its_amplitude() {
    let seq = small_seq(1);
    let p = params(VariantSpec::Many(vec![
        Variant::Deformation,
        Variant::Noise,
    ]));
    let perts = perturb(&seq, &p, 2, 0).unwrap();
    let d = perts[0].deformation.as_ref().unwrap();
    let n = perts[0].noise.as_ref().unwrap();
    let (mut umax, mut sum, mut sum2, mut count) = (0.0f64, 0.0, 0.0, 0.0);
    for a in 0..40 {
        for b in 0..40 {
            for c in 0..10 {
                let pnt = [
                    -0.9 + 0.045 * f64::from(a),
                    -0.9 + 0.045 * f64::from(b),
                    0.1 + 0.18 * f64::from(c),
                ];
                let u = d.displacement(pnt);
                umax = umax.max((u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt());
                let f = n.factor(pnt) - 1.0;
                sum += f;
                sum2 += f * f;
                count += 1.0;
            }
        }
    }
    assert!(
        umax <= d.amplitude * (1.0 + 1e-12) && umax > 0.2 * d.amplitude,
        "max |u| = {umax}, bound {}",
        d.amplitude
    );
    let mean = sum / count;
    let sd = (sum2 / count - mean * mean).sqrt();
    assert!(mean.abs() < 0.3 * n.amplitude, "noise mean {mean}");
    assert!(
        (sd / n.amplitude - 1.0).abs() < 0.35,
        "noise sd {sd} vs {}",
        n.amplitude
    );
}

#[test]
fn descriptions_round_trip_and_reapply() {
    let seq = small_seq(2);
    let p = params(VariantSpec::Many(vec![Variant::Sphere, Variant::Noise]));
    let perts = perturb(&seq, &p, 21, 3).unwrap();
    let json = serde_json::to_string(&perts).unwrap();
    let back: Vec<FramePerturbation> = serde_json::from_str(&json).unwrap();
    assert_eq!(back, perts);
    for t in 0..2 {
        let a = materialize_perturbed(&seq, &perts, t).unwrap();
        let b = materialize_perturbed(&seq, &back, t).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, seq.materialize(t));
    }
    assert!(materialize_perturbed(&seq, &perts, 2).is_err());
}

#[test]
fn bad_parameters_are_named() {
    let mut p = PerturbParams::default();
    p.sphere.radius = 0.0;
    let e = p.validate().unwrap_err();
    assert_eq!(e.parameter, "sphere.radius");
    assert_eq!(
        e.to_string(),
        "parameter `sphere.radius` = 0 is out of range: allowed (0, 0.5]"
    );
    assert!(serde_json::from_str::<PerturbParams>(r#"{"variant": "spheres"}"#).is_err());
    assert!(
        serde_json::from_str::<PerturbParams>(r#"{"sphere": {"radius": 0.1, "colour": 1}}"#)
            .is_err()
    );
}
