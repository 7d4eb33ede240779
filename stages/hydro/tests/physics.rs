//! Physics tests: conservation, hydrostatic balance, linear growth, convergence order, symmetry,
//! nonlinear bubble velocity. Grids and end times are the smallest that keep each assertion
//! meaningful.

use sdt_hydro::diagnostics::fit_growth_rate;
use sdt_hydro::{Geometry, SimParams, Simulation, TimeUnit, simulate};

fn run(params: &SimParams) -> Simulation {
    simulate(params, &mut |_| {}).expect("simulation runs")
}

fn rt(geometry: Geometry, atwood: f64, t_end_growth: f64) -> SimParams {
    let mut p = SimParams::new(atwood, 1.0, t_end_growth);
    p.geometry = geometry;
    p.time_unit = TimeUnit::Growth;
    p
}

#[test]
fn mass_heavy_mass_and_energy_are_conserved_into_the_nonlinear_stage() {
    for geometry in [Geometry::Cylindrical, Geometry::Planar] {
        let mut p = rt(geometry, 0.7, 6.0);
        p.nr = 16;
        p.nz = 64;
        p.ka0 = Some(0.2);
        p.frames = 7;
        let sim = run(&p);
        let d0 = &sim.diagnostics[0];
        let last = sim.diagnostics.last().unwrap();
        // The run must actually be nonlinear for this to mean something.
        assert!(
            last.mixing_width.unwrap() > 0.5,
            "{geometry:?}: {:?}",
            last.mixing_width
        );
        for d in &sim.diagnostics {
            let dm = ((d.mass - d0.mass) / d0.mass).abs();
            let dh = ((d.heavy_mass - d0.heavy_mass) / d0.heavy_mass).abs();
            let de = ((d.energy - d0.energy) / d0.energy).abs();
            assert!(dm < 1e-12, "{geometry:?} t = {}: mass drift {dm:e}", d.time);
            assert!(
                dh < 1e-12,
                "{geometry:?} t = {}: heavy mass drift {dh:e}",
                d.time
            );
            assert!(
                de < 1e-12,
                "{geometry:?} t = {}: energy drift {de:e}",
                d.time
            );
        }
        // Potential energy has been released into kinetic energy.
        assert!(last.kinetic_energy > 1e-3 * d0.energy.abs() * 1e-3);
    }
}

#[test]
fn unperturbed_hydrostatic_column_stays_at_rest() {
    for geometry in [Geometry::Cylindrical, Geometry::Planar] {
        // A strong density jump and a sharp interface are the hardest case for well-balancing.
        let mut p = rt(geometry, 0.9, 10.0);
        p.nr = 16;
        p.nz = 96;
        p.ka0 = Some(0.0);
        p.frames = 6;
        p.interface_cells = 0.5;
        let sim = run(&p);
        assert!(
            sim.steps > 1000,
            "the test must run many steps: {}",
            sim.steps
        );
        for d in &sim.diagnostics {
            assert!(
                d.max_speed < 1e-8,
                "{geometry:?} t = {}: max |v| = {:e}",
                d.time,
                d.max_speed
            );
        }
    }
}

/// Growth rate measured from the frames (the fundamental-mode amplitude of the interface heights)
/// over the linear stage, relative to sqrt(A g k).
fn growth_ratio(geometry: Geometry) -> f64 {
    let mut p = rt(geometry, 0.5, 3.0);
    p.ka0 = Some(0.01);
    p.frames = 13;
    let lambda = 2.0 * std::f64::consts::PI / p.wavenumber();
    // 128 cells per wavelength; one wavelength of height so that the walls are far
    // (tanh(k H/2) = 0.996).
    match geometry {
        Geometry::Planar => {
            p.radius = 1.0;
            p.nr = 128;
        }
        Geometry::Cylindrical => {
            p.radius = 1.0;
            p.nr = (128.0 / lambda).round() as usize; // 78
        }
    }
    let dr = p.radius / p.nr as f64;
    p.nz = 128;
    p.height = 128.0 * dr;
    let sim = run(&p);
    let amps: Vec<f64> = sim.diagnostics.iter().map(|d| d.amplitude).collect();
    // Still linear at the end: k a < 0.25.
    assert!(amps.last().unwrap() * sim.wavenumber < 0.25);
    assert!(amps.last().unwrap() / amps[0] > 8.0, "{amps:?}");
    let sigma = fit_growth_rate(&sim.times, &amps, 3.0 * sim.growth_rate).unwrap();
    println!(
        "{geometry:?}: sigma / sqrt(A g k) = {}",
        sigma / sim.growth_rate
    );
    sigma / sim.growth_rate
}

#[test]
fn linear_growth_rate_planar_at_128_cells_per_wavelength() {
    let ratio = growth_ratio(Geometry::Planar);
    assert!(
        (0.93..=1.0).contains(&ratio),
        "sigma / sqrt(A g k) = {ratio}"
    );
}

#[test]
fn linear_growth_rate_axisymmetric_at_128_cells_per_wavelength() {
    let ratio = growth_ratio(Geometry::Cylindrical);
    assert!(
        (0.93..=1.0).contains(&ratio),
        "sigma / sqrt(A g k) = {ratio}"
    );
}

/// Volume-weighted L1 distance between a coarse frame and a fine one averaged onto it.
fn l1_to_finer(coarse: &Simulation, fine: &Simulation) -> f64 {
    let (nzc, nrc) = (coarse.z.len(), coarse.r.len());
    let rc = coarse.density.shape()[0] - 1;
    let rf = fine.density.shape()[0] - 1;
    let cyl = coarse.params.geometry == Geometry::Cylindrical;
    let mut num = 0.0;
    let mut den = 0.0;
    for j in 0..nzc {
        for i in 0..nrc {
            let mut avg = 0.0;
            let mut wsum = 0.0;
            for dj in 0..2 {
                for di in 0..2 {
                    let (jf, ifine) = (2 * j + dj, 2 * i + di);
                    let w = if cyl { fine.r[ifine] } else { 1.0 };
                    avg += w * f64::from(fine.density[(rf, jf, ifine)]);
                    wsum += w;
                }
            }
            let w = if cyl { coarse.r[i] } else { 1.0 };
            num += w * (f64::from(coarse.density[(rc, j, i)]) - avg / wsum).abs();
            den += w;
        }
    }
    num / den
}

#[test]
fn second_order_convergence_on_a_smooth_problem() {
    // A smooth single-mode problem: the tanh interface has a fixed physical width (0.08), so the
    // solution is smooth and resolution-independent; compare density at σt = 1.5 on 24², 48², 96².
    for geometry in [Geometry::Cylindrical, Geometry::Planar] {
        let sims: Vec<Simulation> = [24usize, 48, 96]
            .iter()
            .map(|&n| {
                let mut p = rt(geometry, 0.5, 1.5);
                p.ka0 = Some(0.05);
                p.height = 1.0;
                p.nr = n;
                p.nz = n;
                p.frames = 2;
                p.interface_cells = 0.08 * n as f64;
                run(&p)
            })
            .collect();
        let e1 = l1_to_finer(&sims[0], &sims[1]);
        let e2 = l1_to_finer(&sims[1], &sims[2]);
        let order = (e1 / e2).log2();
        println!("{geometry:?}: L1 errors {e1:e}, {e2:e}, order {order}");
        assert!(
            order >= 1.8,
            "{geometry:?}: errors {e1:e}, {e2:e}, order {order}"
        );
    }
}

/// The scheme is mirror-symmetric bit for bit (symmetric limiter, Riemann solvers that negate
/// exactly under mirroring, an initial state evaluated at |x − W/2|), so a symmetric mode stays
/// exactly symmetric far into the nonlinear stage, where round-off asymmetry would otherwise grow.
#[test]
fn planar_single_mode_stays_mirror_symmetric() {
    let mut p = rt(Geometry::Planar, 0.5, 7.0);
    p.nr = 32;
    p.nz = 96;
    p.height = 3.0;
    p.ka0 = Some(0.2);
    p.frames = 8;
    p.velocities = true;
    let sim = run(&p);
    let last = sim.diagnostics.last().unwrap();
    assert!(last.mixing_width.unwrap() > 0.5, "must be nonlinear");
    let nr = p.nr;
    let vr = sim.velocity_r.as_ref().unwrap();
    for t in 0..sim.times.len() {
        for j in 0..p.nz {
            for i in 0..nr / 2 {
                let m = nr - 1 - i;
                assert_eq!(
                    sim.heavy_fraction[(t, j, i)].to_bits(),
                    sim.heavy_fraction[(t, j, m)].to_bits(),
                    "X at frame {t}, row {j}, column {i}"
                );
                assert_eq!(
                    sim.density[(t, j, i)].to_bits(),
                    sim.density[(t, j, m)].to_bits()
                );
                // equal and opposite (as values: +0 and −0 are both at rest)
                assert_eq!(vr[(t, j, i)], -vr[(t, j, m)]);
            }
        }
    }
}

/// Mean bubble velocity over the frames where the bubble height lies in [lo, hi] wavelengths.
fn bubble_velocity(sim: &Simulation, lo: f64, hi: f64) -> f64 {
    let lambda = 2.0 * std::f64::consts::PI / sim.wavenumber;
    let pts: Vec<(f64, f64)> = sim
        .diagnostics
        .iter()
        .filter_map(|d| d.bubble_height.map(|h| (d.time, h)))
        .filter(|&(_, h)| h >= lo * lambda && h <= hi * lambda)
        .collect();
    assert!(pts.len() >= 4, "too few frames in the window: {pts:?}");
    // least-squares slope
    let n = pts.len() as f64;
    let (mt, mh) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let num: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - mh)).sum();
    let den: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    num / den
}

fn goncharov(p: &SimParams, c: f64) -> f64 {
    let a = p.atwood;
    (2.0 * a * p.g / ((1.0 + a) * c * p.wavenumber())).sqrt()
}

/// Planar, A = 0.5, 48 cells per wavelength: the mean bubble velocity once the bubble has risen
/// 0.3–0.6 wavelengths (after the overshoot of the saturation stage, before the bubble feels the
/// top wall or secondary roll-ups re-accelerate it).
#[test]
fn late_bubble_velocity_matches_goncharov_planar() {
    let mut p = rt(Geometry::Planar, 0.5, 8.5);
    p.nr = 48;
    p.nz = 192;
    p.height = 4.0;
    p.ka0 = Some(0.1);
    p.frames = 35;
    let sim = run(&p);
    let u = bubble_velocity(&sim, 0.3, 0.6);
    let ub = goncharov(&p, 3.0);
    println!("planar: U = {u}, Goncharov {ub}, ratio {}", u / ub);
    assert!(
        (u / ub - 1.0).abs() < 0.1,
        "U = {u}, Goncharov {ub}, ratio {}",
        u / ub
    );
}

/// Axisymmetric, A = 0.8, 32 cells across R (52 per wavelength): the mean bubble velocity once
/// the bubble has risen 0.6–0.95 wavelengths. (At A = 0.5 vortex rings keep the axisymmetric bubble
/// 10–20% above the potential-flow value at this stage; nearer A = 1 the model applies.)
#[test]
fn late_bubble_velocity_matches_goncharov_axisymmetric() {
    let mut p = rt(Geometry::Cylindrical, 0.8, 8.0);
    p.nr = 32;
    p.nz = 192;
    p.height = 6.0;
    p.ka0 = Some(0.1);
    p.frames = 33;
    let sim = run(&p);
    let u = bubble_velocity(&sim, 0.6, 0.95);
    let ub = goncharov(&p, 1.0);
    println!("axisymmetric: U = {u}, Goncharov {ub}, ratio {}", u / ub);
    assert!(
        (u / ub - 1.0).abs() < 0.1,
        "U = {u}, Goncharov {ub}, ratio {}",
        u / ub
    );
}
