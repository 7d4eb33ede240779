//! Grid materialisation of one perturbed frame: `materialize_perturbed` (separable phase tables)
//! against the point evaluator `FramePerturbation::density` averaged voxel by voxel, side by side.
//!
//! `cargo bench -p sdt-volume --bench materialize` prints, for 64³ and 128³ frames (lift defaults:
//! supersample 3, so 27 samples per touched voxel) and each variant at its default parameters,
//! the median wall time of both, the speed-up and the largest difference relative to the peak
//! density. `-- --sizes 64` or `-- --reps 5` narrow or lengthen the run; `-- --tables-only` skips
//! the direct path (for profiling the new one), `-- --variant noise` runs one variant.

#[path = "../tests/common/direct.rs"]
mod direct;

use std::time::Instant;

use ndarray::Array3;
use sdt_volume::{
    LiftParams, LiftedSequence, PerturbParams, Variant, VariantSpec, lift, materialize_perturbed,
    perturb,
};

/// Timings of one case: median wall time and mean process CPU time (all threads) per call, in ms.
struct Timing {
    wall_ms: f64,
    cpu_ms: f64,
}

/// Times `reps` calls after one warm-up (`reps = 0`: the warm-up alone), returning the last result.
fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (Timing, T) {
    let (c, s) = (cpu_seconds(), Instant::now());
    let mut out = f();
    if reps == 0 {
        let cpu_ms = cpu_ms(c, 1);
        let wall_ms = s.elapsed().as_secs_f64() * 1e3;
        return (Timing { wall_ms, cpu_ms }, out);
    }
    let c = cpu_seconds();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            out = f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let cpu_ms = cpu_ms(c, reps);
    t.sort_by(f64::total_cmp);
    let wall_ms = t[t.len() / 2];
    (Timing { wall_ms, cpu_ms }, out)
}

/// CPU seconds of this process so far (user + system, all threads), from `/proc/self/stat` in
/// clock ticks of 1/100 s (Linux's `USER_HZ`); `None` elsewhere.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// CPU ms per call since `since`, over `calls` calls (NaN where unknown).
fn cpu_ms(since: Option<f64>, calls: usize) -> f64 {
    since
        .zip(cpu_seconds())
        .map_or(f64::NAN, |(a, b)| (b - a) * 1e3 / calls as f64)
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
    let only = arg(&args, "--variant");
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
    println!(
        "| size | variant | direct: wall / CPU (ms) | tables: wall / CPU (ms) | speed-up (wall, CPU) | max |Δ| / peak | load |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|");
    for &n in &sizes {
        let seq = rt_sequence(n);
        for (name, v) in &variants {
            if only.as_ref().is_some_and(|o| o != name) {
                continue;
            }
            let params = PerturbParams {
                variant: VariantSpec::Many(v.clone()),
                ..PerturbParams::default()
            };
            let perts = perturb(&seq, &params, 7, 0).expect("valid parameters");
            let (new_t, new) = time(reps, || {
                materialize_perturbed(&seq, &perts, 0).expect("frame 0 exists")
            });
            if tables_only {
                println!(
                    "| {n}³ | {name} | – | {:.1} / {:.0} | – | – | {} |",
                    new_t.wall_ms,
                    new_t.cpu_ms,
                    load()
                );
                continue;
            }
            // The direct path costs seconds at 128³: a single call there.
            let direct_reps = if n >= 128 { 0 } else { reps };
            let (old_t, old) = time(direct_reps, || {
                direct::materialize_direct(&seq, &perts[0], 0)
            });
            let peak = old.iter().fold(0.0f64, |m, &x| m.max(f64::from(x).abs()));
            let dev = old
                .iter()
                .zip(&new)
                .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
                .fold(0.0, f64::max);
            println!(
                "| {n}³ | {name} | {:.1} / {:.0} | {:.1} / {:.0} | {:.1}×, {:.1}× | {:.1e} | {} |",
                old_t.wall_ms,
                old_t.cpu_ms,
                new_t.wall_ms,
                new_t.cpu_ms,
                old_t.wall_ms / new_t.wall_ms,
                old_t.cpu_ms / new_t.cpu_ms,
                dev / peak,
                load()
            );
        }
    }
}
