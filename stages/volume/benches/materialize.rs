//! Grid materialisation of one perturbed frame: `materialize_perturbed` (separable phase tables)
//! against the point evaluator `FramePerturbation::density` averaged voxel by voxel, side by side.
//!
//! `cargo bench -p sdt-volume --bench materialize` prints, for 64³ and 128³ frames (lift defaults:
//! supersample 3, so 27 samples per touched voxel) and each variant at its default parameters,
//! the median wall time of both, the speed-up and the largest difference relative to the peak
//! density. `-- --sizes 64` or `-- --reps 5` narrow or lengthen the run; `-- --tables-only` skips
//! the direct path (for profiling the new one).

#[path = "../tests/common/direct.rs"]
mod direct;

use std::time::Instant;

use ndarray::Array3;
use sdt_volume::{
    LiftParams, LiftedSequence, PerturbParams, Variant, VariantSpec, lift, materialize_perturbed,
    perturb,
};

/// Median wall time in ms of `reps` calls after one warm-up (`reps = 0`: the warm-up alone), and
/// the last result.
fn median_ms<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let s = Instant::now();
    let mut out = f();
    if reps == 0 {
        return (s.elapsed().as_secs_f64() * 1e3, out);
    }
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            out = f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], out)
}

/// The load average over the last minute, as `uptime` prints it.
fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().map(str::to_owned))
        .unwrap_or_else(|| "?".into())
}

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .cloned()
}

/// A lifted Rayleigh–Taylor-like frame (tanh interface of width 0.08 R on a cosine-perturbed
/// surface, densities 0.5 and 1.5) on an `n³` grid, lift defaults.
fn rt_sequence(n: usize) -> LiftedSequence {
    let (nz, nr) = (2 * n, n / 2);
    let r: Vec<f64> = (0..nr).map(|j| (j as f64 + 0.5) / nr as f64).collect();
    let z: Vec<f64> = (0..nz)
        .map(|k| 2.0 * (k as f64 + 0.5) / nz as f64)
        .collect();
    let frames = Array3::from_shape_fn((1, nz, nr), |(_, k, j)| {
        let eta = 1.0 + 0.08 * (std::f64::consts::PI * r[j]).cos();
        (1.0 + 0.5 * ((z[k] - eta) / 0.08).tanh()) as f32
    });
    let p = LiftParams {
        size: n,
        ..LiftParams::default()
    };
    lift(frames.view(), &r, &z, 1.0, 2.0, &p).expect("valid frame")
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let sizes: Vec<usize> = arg(&args, "--sizes").map_or(vec![64, 128], |s| {
        s.split(',').map(|v| v.parse().expect("size")).collect()
    });
    let reps: usize = arg(&args, "--reps").map_or(3, |v| v.parse().expect("reps"));
    let tables_only = args.iter().any(|a| a == "--tables-only");
    use Variant::{Deformation, Identity, Noise, Sphere};
    let variants: [(&str, Vec<Variant>); 6] = [
        ("identity", vec![Identity]),
        ("sphere", vec![Sphere]),
        ("deformation", vec![Deformation]),
        ("noise", vec![Noise]),
        ("deformation + noise", vec![Deformation, Noise]),
        ("all three", vec![Sphere, Deformation, Noise]),
    ];
    println!(
        "materialise one frame, {} threads, median of {reps} (load {} at start)",
        rayon::current_num_threads(),
        load()
    );
    println!("| size | variant | direct (ms) | tables (ms) | speed-up | max |Δ| / peak | load |");
    println!("|---|---|---:|---:|---:|---:|---:|");
    for &n in &sizes {
        let seq = rt_sequence(n);
        for (name, v) in &variants {
            let params = PerturbParams {
                variant: VariantSpec::Many(v.clone()),
                ..PerturbParams::default()
            };
            let perts = perturb(&seq, &params, 7, 0).expect("valid parameters");
            let (new_ms, new) = median_ms(reps, || {
                materialize_perturbed(&seq, &perts, 0).expect("frame 0 exists")
            });
            if tables_only {
                println!("| {n}³ | {name} | – | {new_ms:.1} | – | – | {} |", load());
                continue;
            }
            // The direct path costs seconds at 128³: a single call there.
            let direct_reps = if n >= 128 { 0 } else { reps };
            let (old_ms, old) = median_ms(direct_reps, || {
                direct::materialize_direct(&seq, &perts[0], 0)
            });
            let peak = old.iter().fold(0.0f64, |m, &x| m.max(f64::from(x).abs()));
            let dev = old
                .iter()
                .zip(&new)
                .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
                .fold(0.0, f64::max);
            println!(
                "| {n}³ | {name} | {old_ms:.1} | {new_ms:.1} | {:.1}× | {:.1e} | {} |",
                old_ms / new_ms,
                dev / peak,
                load()
            );
        }
    }
}
