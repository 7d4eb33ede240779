//! Accuracy against cost: what a resolution buys.
//!
//! Two tables, printed as markdown:
//! 1. Linear growth rate σ measured from the frames (fit of a(t) = c₊e^{σt} + c₋e^{−σt} to the
//!    fundamental-mode amplitude, k·a0 = 0.01, σt ≤ 3, one wavelength of height) against
//!    sqrt(A g k), axisymmetric and planar, by cells per wavelength, with wall time.
//! 2. The production configuration (axisymmetric, A = 0.5, g = 1, R = 1, height 4, k·a0 = 0.05,
//!    run to σt = 5 — well into the nonlinear stage): L1 distance of the heavy fraction to a 4×
//!    finer reference (nr = 128) at σt = 2.5 and 5, bubble-height error at σt = 5, and wall time.
//!
//! ```text
//! cargo bench -p sdt-hydro --bench accuracy
//! ```
//! Environment: `SDT_BENCH_THREADS` (default 2).

use std::time::Instant;

use sdt_hydro::diagnostics::fit_growth_rate;
use sdt_hydro::{Geometry, SimParams, Simulation, TimeUnit, simulate};

fn timed(params: &SimParams, pool: &rayon::ThreadPool) -> (Simulation, f64) {
    let start = Instant::now();
    let sim = pool.install(|| simulate(params, &mut |_| {}).expect("run"));
    (sim, start.elapsed().as_secs_f64())
}

fn growth_row(geometry: Geometry, cells_per_wavelength: usize, pool: &rayon::ThreadPool) -> String {
    let mut p = SimParams::new(0.5, 1.0, 3.0);
    p.geometry = geometry;
    p.time_unit = TimeUnit::Growth;
    p.ka0 = Some(0.01);
    p.frames = 13;
    let lambda = 2.0 * std::f64::consts::PI / p.wavenumber();
    p.nr = (cells_per_wavelength as f64 * p.radius / lambda).round() as usize;
    let dr = p.radius / p.nr as f64;
    p.nz = cells_per_wavelength;
    p.height = p.nz as f64 * dr;
    let (sim, secs) = timed(&p, pool);
    let amps: Vec<f64> = sim.diagnostics.iter().map(|d| d.amplitude).collect();
    let sigma = fit_growth_rate(&sim.times, &amps, 3.0 * sim.growth_rate).expect("fit");
    let ratio = sigma / sim.growth_rate;
    format!(
        "| {geometry:?} | {cells_per_wavelength} | {} x {} | {ratio:.4} | {:+.1}% | {secs:.2} |",
        p.nr,
        p.nz,
        100.0 * (ratio - 1.0)
    )
}

/// Heavy fraction of frame `t` of `fine` averaged (r-weighted) onto the grid of `coarse`, and the
/// volume-weighted L1 distance.
fn l1_heavy(coarse: &Simulation, fine: &Simulation, t: usize) -> f64 {
    let f = fine.r.len() / coarse.r.len();
    let (nz, nr) = (coarse.z.len(), coarse.r.len());
    let mut num = 0.0;
    let mut den = 0.0;
    for j in 0..nz {
        for i in 0..nr {
            let mut avg = 0.0;
            let mut wsum = 0.0;
            for dj in 0..f {
                for di in 0..f {
                    let (jf, jr) = (f * j + dj, f * i + di);
                    let w = fine.r[jr];
                    avg += w * f64::from(fine.heavy_fraction[(t, jf, jr)]);
                    wsum += w;
                }
            }
            let w = coarse.r[i];
            num += w * (f64::from(coarse.heavy_fraction[(t, j, i)]) - avg / wsum).abs();
            den += w;
        }
    }
    num / den
}

fn production(nr: usize) -> SimParams {
    let mut p = SimParams::new(0.5, 1.0, 5.0);
    p.time_unit = TimeUnit::Growth;
    p.ka0 = Some(0.05);
    p.radius = 1.0;
    p.height = 4.0;
    p.nr = nr;
    p.nz = 4 * nr;
    p.frames = 21;
    p
}

fn main() {
    let threads: usize = std::env::var("SDT_BENCH_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    println!("# sdt-hydro accuracy against cost ({threads} threads)\n");
    println!(
        "| geometry | cells per wavelength | grid (nr x nz) | sigma / sqrt(A g k) | error | wall s |"
    );
    println!("|---|---|---|---|---|---|");
    for geometry in [Geometry::Cylindrical, Geometry::Planar] {
        for n in [16, 32, 64, 128] {
            println!("{}", growth_row(geometry, n, &pool));
        }
    }
    println!();
    let levels = [8usize, 16, 32, 64, 128];
    let runs: Vec<(Simulation, f64)> = levels
        .iter()
        .map(|&nr| timed(&production(nr), &pool))
        .collect();
    let mid = 10; // frame at σt = 2.5
    let last = runs[0].0.frames() - 1;
    let finest = &runs[levels.len() - 1].0;
    let ref_bubble = finest.diagnostics[last].bubble_height.expect("bubble");
    println!("Bubble height at σt = 5 on the finest grid (nr = 128): {ref_bubble:.4}\n");
    println!(
        "| nr x nz | cells per wavelength | L1(X) vs 4x finer, σt=2.5 | L1(X) vs 4x finer, σt=5 | bubble height vs nr=128, σt=5 | steps | wall s |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (k, &nr) in levels.iter().enumerate() {
        let (sim, secs) = &runs[k];
        let lambda_cells =
            nr as f64 * 2.0 * std::f64::consts::PI / sdt_hydro::bessel::J1_FIRST_ZERO;
        let bubble = sim.diagnostics[last].bubble_height.expect("bubble");
        let (l1_mid, l1_last) = match runs.get(k + 2) {
            Some((fine, _)) => (
                format!("{:.2e}", l1_heavy(sim, fine, mid)),
                format!("{:.2e}", l1_heavy(sim, fine, last)),
            ),
            None => ("-".into(), "-".into()),
        };
        println!(
            "| {nr} x {} | {lambda_cells:.0} | {l1_mid} | {l1_last} | {:+.1}% | {} | {secs:.2} |",
            4 * nr,
            100.0 * (bubble / ref_bubble - 1.0),
            sim.steps
        );
    }
}
