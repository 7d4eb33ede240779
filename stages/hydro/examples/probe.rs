//! Development probe: runs one simulation from TOML given on the command line and prints diagnostics.
use sdt_hydro::{SimParams, simulate};

fn main() {
    let text = std::env::args().nth(1).expect("toml");
    let params: SimParams = toml::from_str(&text.replace(';', "\n")).expect("params");
    let t = std::time::Instant::now();
    let sim = simulate(&params, &mut |_| {}).expect("run");
    let wall = t.elapsed().as_secs_f64();
    let cells = (params.nr * params.nz) as f64;
    println!(
        "steps {} wall {:.3}s  {:.2} Mcell/s  sigma {:.4} fallback {}",
        sim.steps,
        wall,
        cells * sim.steps as f64 / wall / 1e6,
        sim.growth_rate,
        sim.fallback_cells
    );
    let m0 = sim.diagnostics[0].mass;
    let e0 = sim.diagnostics[0].energy;
    for d in &sim.diagnostics {
        println!(
            "t {:8.4} st {:6.3} amp {:+.5e} bub {:?} spk {:?} dm {:+.2e} de {:+.2e} ke {:.3e} vmax {:.3e} mach {:.3}",
            d.time,
            d.growth_time,
            d.amplitude,
            d.bubble_height.map(|x| (x * 1e4).round() / 1e4),
            d.spike_depth.map(|x| (x * 1e4).round() / 1e4),
            (d.mass - m0) / m0,
            (d.energy - e0) / e0,
            d.kinetic_energy,
            d.max_speed,
            d.max_mach
        );
    }
}
