//! Grid materialisation against point evaluation: `materialize_perturbed` (separable phase
//! tables) must equal `FramePerturbation::density` averaged over the same sub-samples.

#[path = "common/direct.rs"]
mod direct;

use ndarray::Array3;
use sdt_volume::{
    LiftParams, LiftedSequence, PerturbParams, SphereParams, Variant, VariantSpec, lift,
    materialize_perturbed, perturb,
};

use direct::{materialize_base_direct, materialize_direct};

/// Allowed `max |fast − direct|` as a fraction of the peak density. Both paths sum the same modes
/// in the same order and differ only in how each `cos(k·p + φ)` is rounded (angle addition from
/// tabulated factors against `cos` of the rounded argument): about 1e-15 relative in each voxel's
/// f64 mean, which can move its f32 value by one rounding step, ≤ 2⁻²³·peak ≈ 1.2e-7·peak. 1e-6
/// leaves a margin of 8 such steps, while a wrong mode, phase, sign or sub-sample position moves
/// voxels by ≥ 1e-3 of the peak (noise amplitudes of 0.05–0.2, displacements of 0.05 R across an
/// interface of width 0.08 R).
const TOLERANCE: f64 = 1e-6;

/// A Rayleigh–Taylor-like lifted frame: heavy (1.5) above a cosine-perturbed tanh interface of
/// width 0.08, light (0.5) below, in a cylinder of radius 1 and height 2.
fn sequence(nx: usize, ny: usize, nz: usize, supersample: usize) -> LiftedSequence {
    let (fz, fr) = (24, 12);
    let r: Vec<f64> = (0..fr).map(|j| (j as f64 + 0.5) / fr as f64).collect();
    let z: Vec<f64> = (0..fz)
        .map(|k| 2.0 * (k as f64 + 0.5) / fz as f64)
        .collect();
    let frames = Array3::from_shape_fn((1, fz, fr), |(_, k, j)| {
        let eta = 1.0 + 0.08 * (std::f64::consts::PI * r[j]).cos();
        (1.0 + 0.5 * ((z[k] - eta) / 0.08).tanh()) as f32
    });
    let p = LiftParams {
        nx: Some(nx),
        ny: Some(ny),
        nz: Some(nz),
        supersample,
        ..LiftParams::default()
    };
    lift(frames.view(), &r, &z, 1.0, 2.0, &p).unwrap()
}

/// Every variant alone and in combination, with global and local supports.
fn cases() -> Vec<(&'static str, PerturbParams)> {
    use Variant::{Deformation, Identity, Noise, Sphere};
    let mut base = PerturbParams {
        sphere: SphereParams {
            count: 2,
            radius: 0.15,
            density: 3.0,
            centre: None,
        },
        ..PerturbParams::default()
    };
    base.deformation.amplitude = 0.05;
    base.noise.amplitude = 0.2;
    let with = |variant: Vec<Variant>, local: bool| {
        let mut p = PerturbParams {
            variant: VariantSpec::Many(variant),
            ..base.clone()
        };
        if local {
            p.deformation.support_radius = Some(0.4);
            p.noise.support_radius = Some(0.35);
        }
        p
    };
    vec![
        ("identity", with(vec![Identity], false)),
        ("sphere", with(vec![Sphere], false)),
        ("deformation", with(vec![Deformation], false)),
        ("deformation, local", with(vec![Deformation], true)),
        ("noise", with(vec![Noise], false)),
        ("noise, local", with(vec![Noise], true)),
        ("deformation + noise", with(vec![Deformation, Noise], false)),
        (
            "sphere + deformation + noise",
            with(vec![Sphere, Deformation, Noise], false),
        ),
        (
            "sphere + deformation + noise, local",
            with(vec![Sphere, Deformation, Noise], true),
        ),
        ("sphere + noise, local", with(vec![Sphere, Noise], true)),
    ]
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn grid_matches_point_evaluation_for_every_variant() {
    // A non-cubic grid with even sub-sampling, a cube with the default 3, and no sub-sampling.
    for (nx, ny, nz, ss) in [(12, 10, 14, 2), (16, 16, 16, 3), (10, 10, 10, 1)] {
        let seq = sequence(nx, ny, nz, ss);
        let plain = seq.materialize(0);
        assert_eq!(
            plain,
            materialize_base_direct(&seq, 0),
            "symmetric base changed bits"
        );
        assert_eq!(plain, in_pool(1, || seq.materialize(0)));
        for (name, params) in cases() {
            let perts = perturb(&seq, &params, 17, 3).unwrap();
            let one = in_pool(1, || materialize_perturbed(&seq, &perts, 0).unwrap());
            let two = in_pool(2, || materialize_perturbed(&seq, &perts, 0).unwrap());
            assert_eq!(
                one, two,
                "{name} on {nx}×{ny}×{nz}/{ss}: thread count changed bits"
            );
            let direct = materialize_direct(&seq, &perts[0], 0);
            let peak = direct
                .iter()
                .fold(0.0f64, |m, &v| m.max(f64::from(v).abs()));
            let dev = one
                .iter()
                .zip(&direct)
                .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
                .fold(0.0, f64::max);
            eprintln!(
                "{name:>36} {nx}×{ny}×{nz}/{ss}: max |fast − direct| / peak = {:.2e}",
                dev / peak
            );
            if perts[0].deformation.is_none() && perts[0].noise.is_none() {
                // Identity and spheres: the same operations, so the same bits.
                assert_eq!(
                    one, direct,
                    "{name} on {nx}×{ny}×{nz}/{ss} is not bit-identical"
                );
            } else {
                assert!(
                    dev <= TOLERANCE * peak,
                    "{name} on {nx}×{ny}×{nz}/{ss}: max |fast − direct| = {dev} (peak {peak})"
                );
            }
            if name != "identity" {
                let changed = one.iter().zip(&plain).filter(|(a, b)| a != b).count();
                assert!(changed > 0, "{name} on {nx}×{ny}×{nz}/{ss} changed nothing");
            }
        }
    }
}
