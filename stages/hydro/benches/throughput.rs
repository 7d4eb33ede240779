//! Throughput benchmark: cell-updates per second of the hydro solver on 1 and 2 threads (and with
//! the portable kernels), side by side with pyro2's compressible `rt` problem on the same planar
//! grid, runs interleaved so that machine noise hits every contender alike.
//!
//! ```text
//! cargo bench -p sdt-hydro --bench throughput                      # sdt only
//! SDT_PYRO_PYTHON=$HOME/.cache/sdt-py-hydro/bin/python \
//!   cargo bench -p sdt-hydro --bench throughput                    # with pyro2
//! ```
//! Environment: `SDT_BENCH_REPEATS` (default 5), `SDT_PYRO_STEPS` (default 150).

use std::process::Command;
use std::time::Instant;

use sdt_hydro::{Geometry, SimParams, simulate, use_portable_kernels};

/// pyro2's `rt` setup in sdt's conventions: width 1, height 3, A = 1/3, g = 1, 64 × 192 cells.
/// pyro2 has ρ = 1 and 2 and p = 8.5 at the interface; sdt has ρ = 2/3 and 4/3, so p0 = 8.5·2/3
/// gives the same sound speeds.
fn pyro_like(nx: usize, ny: usize, t_end: f64) -> SimParams {
    let mut p = SimParams::new(1.0 / 3.0, 1.0, t_end);
    p.geometry = Geometry::Planar;
    p.radius = 1.0;
    p.height = 3.0;
    p.nr = nx;
    p.nz = ny;
    p.p0 = Some(8.5 * 2.0 / 3.0);
    p.gamma = 1.4;
    p.ka0 = Some(0.05);
    p.frames = 2;
    p
}

/// CPU time (user + system, all threads) of this process in seconds, from /proc (Linux).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0) // USER_HZ is 100 on Linux
}

/// A measured rate: cell-updates per wall-clock second and per CPU second.
#[derive(Clone, Copy)]
struct Rate {
    wall: f64,
    cpu: f64,
}

/// Runs `params` in a pool of `threads` threads; returns the rate and the steps.
fn sdt_rate(params: &SimParams, threads: usize, portable: bool) -> (Rate, u64) {
    use_portable_kernels(portable);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    let cpu0 = cpu_seconds().unwrap_or(f64::NAN);
    let start = Instant::now();
    let sim = pool.install(|| simulate(params, &mut |_| {}).expect("run"));
    let secs = start.elapsed().as_secs_f64();
    let cpu = cpu_seconds().unwrap_or(f64::NAN) - cpu0;
    use_portable_kernels(false);
    let work = (params.nr * params.nz) as f64 * sim.steps as f64;
    (
        Rate {
            wall: work / secs,
            cpu: work / cpu,
        },
        sim.steps,
    )
}

fn pyro_rate(python: &str, nx: usize, ny: usize, steps: usize) -> Option<Rate> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/pyro2_rt.py");
    let out = Command::new(python)
        .arg(script)
        .args([nx.to_string(), ny.to_string(), steps.to_string()])
        .current_dir(std::env::temp_dir())
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().rev().find(|l| l.starts_with('{'))?;
    let v: serde_json::Value = serde_json::from_str(line).ok()?;
    Some(Rate {
        wall: v["cell_updates_per_s"].as_f64()?,
        cpu: v["cell_updates_per_cpu_s"].as_f64()?,
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() {
    let repeats: usize = std::env::var("SDT_BENCH_REPEATS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let pyro_steps: usize = std::env::var("SDT_PYRO_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(150);
    let python = std::env::var("SDT_PYRO_PYTHON").ok();
    let grids = [
        (64usize, 192usize, 1.0f64),
        (128, 384, 0.25),
        (256, 768, 0.05),
    ];
    println!(
        "# sdt-hydro throughput, {repeats} interleaved repeats, medians; Mcell-updates per wall-clock \
         second (and per CPU second of the process)"
    );
    for &(nx, ny, t_end) in &grids {
        let params = pyro_like(nx, ny, t_end);
        let contenders: Vec<(&str, usize, bool)> = vec![
            ("sdt 1 thread", 1, false),
            ("sdt 2 threads", 2, false),
            ("sdt 1 thread portable", 1, true),
        ];
        let mut rates: Vec<Vec<Rate>> = vec![Vec::new(); contenders.len() + 1];
        let mut steps = 0;
        for _ in 0..repeats {
            for (k, &(_, threads, portable)) in contenders.iter().enumerate() {
                let (r, s) = sdt_rate(&params, threads, portable);
                rates[k].push(r);
                steps = s;
            }
            if let (64, Some(py)) = (nx, python.as_deref())
                && let Some(r) = pyro_rate(py, nx, ny, pyro_steps)
            {
                rates[contenders.len()].push(r);
            }
        }
        let med = |v: &[Rate]| Rate {
            wall: median(v.iter().map(|r| r.wall).collect()),
            cpu: median(v.iter().map(|r| r.cpu).collect()),
        };
        println!("grid {nx} x {ny} ({steps} sdt steps per run)");
        let pyro = (!rates[contenders.len()].is_empty()).then(|| med(&rates[contenders.len()]));
        for (k, (name, _, _)) in contenders.iter().enumerate() {
            let m = med(&rates[k]);
            let ratio = pyro.map_or(String::new(), |p| {
                format!(
                    "  {:6.1}x pyro2 ({:6.1}x per CPU s)",
                    m.wall / p.wall,
                    m.cpu / p.cpu
                )
            });
            println!(
                "  {name:<24} {:8.2} ({:6.2}){ratio}",
                m.wall / 1e6,
                m.cpu / 1e6
            );
        }
        if let Some(p) = pyro {
            println!(
                "  {:<24} {:8.3} ({:6.3})  ({pyro_steps} steps per run)",
                "pyro2 compressible rt",
                p.wall / 1e6,
                p.cpu / 1e6
            );
        }
    }
}
