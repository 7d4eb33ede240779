//! Robustness and interface tests: extreme parameters, determinism across thread counts,
//! parameter validation, TOML names, output layout and progress reporting.

use sdt_hydro::{Geometry, HydroError, SimParams, Simulation, TimeUnit, simulate};

fn run(params: &SimParams) -> Result<Simulation, HydroError> {
    simulate(params, &mut |_| {})
}

fn assert_physical(sim: &Simulation, label: &str) {
    for (name, arr) in [
        ("density", &sim.density),
        ("heavy_fraction", &sim.heavy_fraction),
    ] {
        assert!(
            arr.iter().all(|v| v.is_finite()),
            "{label}: non-finite {name}"
        );
    }
    assert!(
        sim.density.iter().all(|&v| v > 0.0),
        "{label}: density <= 0"
    );
    for d in &sim.diagnostics {
        assert!(
            d.min_density > 0.0,
            "{label}: t = {} min density {}",
            d.time,
            d.min_density
        );
        assert!(
            d.min_pressure > 0.0,
            "{label}: t = {} min pressure {}",
            d.time,
            d.min_pressure
        );
        assert!(d.energy.is_finite() && d.mass.is_finite(), "{label}");
    }
}

/// Extreme parameters either run with positive, finite fields or are refused with an error that
/// names the parameter.
#[test]
fn stress_sweep_over_extreme_parameters() {
    let quarter = std::f64::consts::PI / 2.0; // k a0 for a0 = λ/4
    let mut cases: Vec<(String, SimParams)> = Vec::new();
    for geometry in [Geometry::Cylindrical, Geometry::Planar] {
        for atwood in [0.01, 0.5, 0.99] {
            for g in [0.01, 100.0] {
                for ka0 in [0.0, 0.3, quarter] {
                    let mut p = SimParams::new(atwood, g, 20.0);
                    p.geometry = geometry;
                    p.time_unit = TimeUnit::Growth;
                    p.ka0 = Some(ka0);
                    p.nr = 8;
                    p.nz = 32;
                    p.frames = 3;
                    cases.push((format!("{geometry:?} A={atwood} g={g} ka0={ka0}"), p));
                }
            }
        }
    }
    // Long physical end time at small g, a low-pressure case near the allowed limit, a sharp
    // interface at the largest Courant number, and a multimode perturbation.
    let mut p = SimParams::new(0.9, 0.01, 2000.0);
    p.nr = 8;
    p.nz = 32;
    p.frames = 3;
    p.ka0 = Some(quarter);
    cases.push(("long physical t_end".into(), p));
    let mut p = SimParams::new(0.9, 10.0, 20.0);
    p.time_unit = TimeUnit::Growth;
    p.p0 = Some(1.05 * p.rho_heavy() * p.g * 0.5 * p.height);
    p.ka0 = Some(1.0);
    p.nr = 12;
    p.nz = 48;
    p.frames = 3;
    cases.push(("p0 near its lower limit".into(), p));
    let mut p = SimParams::new(0.99, 100.0, 25.0);
    p.time_unit = TimeUnit::Growth;
    p.cfl = 0.9;
    p.interface_cells = 0.25;
    p.ka0 = Some(quarter);
    p.nr = 16;
    p.nz = 64;
    p.frames = 3;
    cases.push(("cfl 0.9, sharpest interface".into(), p));
    let mut p = SimParams::new(0.7, 2.0, 12.0);
    p.time_unit = TimeUnit::Growth;
    p.modes = 4;
    p.seed = 7;
    p.ka0 = Some(0.5);
    p.nr = 32;
    p.nz = 64;
    p.height = 2.0;
    p.frames = 3;
    cases.push(("multimode".into(), p));

    let mut refused = 0;
    for (label, p) in &cases {
        match run(p) {
            Ok(sim) => assert_physical(&sim, label),
            Err(HydroError::Param(e)) => {
                // Only a clear, named refusal is acceptable.
                assert!(
                    !e.parameter.is_empty() && !e.allowed.is_empty(),
                    "{label}: {e}"
                );
                let names = [
                    "a0", "ka0", "t_end", "p0", "atwood", "g", "nr", "nz", "frames",
                ];
                assert!(names.contains(&e.parameter.as_str()), "{label}: {e}");
                refused += 1;
            }
            Err(e) => panic!("{label}: {e}"),
        }
    }
    assert!(refused < cases.len() / 4, "too many refusals: {refused}");
}

#[test]
fn stress_cases_beyond_the_limits_are_refused_by_name() {
    let mut p = SimParams::new(0.5, 1.0, 1.0);
    p.ka0 = Some(2.0); // more than a quarter wavelength
    assert_eq!(p.validate().unwrap_err().parameter, "ka0");
    let mut p = SimParams::new(0.5, 1.0, 1e9);
    p.nr = 64;
    p.nz = 256;
    assert_eq!(p.validate().unwrap_err().parameter, "t_end");
    let mut p = SimParams::new(0.5, 1.0, 1.0);
    p.p0 = Some(0.5 * p.rho_heavy() * p.g * 0.5 * p.height);
    assert_eq!(p.validate().unwrap_err().parameter, "p0");
}

fn frames_bits(sim: &Simulation) -> Vec<u32> {
    let mut bits: Vec<u32> = sim.density.iter().map(|v| v.to_bits()).collect();
    bits.extend(sim.heavy_fraction.iter().map(|v| v.to_bits()));
    for v in [&sim.velocity_r, &sim.velocity_z].into_iter().flatten() {
        bits.extend(v.iter().map(|x| x.to_bits()));
    }
    bits
}

#[test]
fn frames_are_bit_identical_across_thread_counts() {
    let mut p = SimParams::new(0.6, 1.0, 7.0);
    p.time_unit = TimeUnit::Growth;
    p.modes = 3;
    p.seed = 11;
    p.ka0 = Some(0.3);
    p.nr = 24;
    p.nz = 96;
    p.frames = 4;
    p.velocities = true;
    let run_in = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| run(&p).unwrap())
    };
    let one = run_in(1);
    let two = run_in(2);
    let three = run_in(3);
    assert!(
        one.diagnostics.last().unwrap().mixing_width.unwrap() > 0.3,
        "nonlinear"
    );
    assert_eq!(one.steps, two.steps);
    assert!(
        frames_bits(&one) == frames_bits(&two),
        "1 vs 2 threads differ"
    );
    assert!(
        frames_bits(&one) == frames_bits(&three),
        "1 vs 3 threads differ"
    );
    let d1 = serde_json::to_string(&one.diagnostics).unwrap();
    let d2 = serde_json::to_string(&two.diagnostics).unwrap();
    assert_eq!(d1, d2);
}

#[test]
fn validation_names_each_parameter() {
    let base = SimParams::new(0.5, 1.0, 1.0);
    base.validate().unwrap();
    type Change = Box<dyn Fn(&mut SimParams)>;
    let cases: Vec<(&str, Change)> = vec![
        ("atwood", Box::new(|p| p.atwood = 1.0)),
        ("atwood", Box::new(|p| p.atwood = 0.0)),
        ("atwood", Box::new(|p| p.atwood = f64::NAN)),
        ("g", Box::new(|p| p.g = 0.0)),
        ("g", Box::new(|p| p.g = -1.0)),
        ("a0", Box::new(|p| p.a0 = Some(-0.01))),
        ("a0", Box::new(|p| p.a0 = Some(1.0))),
        (
            "ka0",
            Box::new(|p| {
                p.a0 = Some(0.01);
                p.ka0 = Some(0.05);
            }),
        ),
        ("radius", Box::new(|p| p.radius = 0.0)),
        ("height", Box::new(|p| p.height = f64::INFINITY)),
        ("nr", Box::new(|p| p.nr = 2)),
        ("nr", Box::new(|p| p.nr = 10_000)),
        ("nz", Box::new(|p| p.nz = 3)),
        ("nz", Box::new(|p| p.nz = 8)),
        ("t_end", Box::new(|p| p.t_end = 0.0)),
        ("frames", Box::new(|p| p.frames = 1)),
        (
            "frames",
            Box::new(|p| {
                p.nr = 1024;
                p.nz = 4096;
                p.frames = 200;
            }),
        ),
        ("gamma", Box::new(|p| p.gamma = 1.0)),
        ("p0", Box::new(|p| p.p0 = Some(1.0))),
        ("modes", Box::new(|p| p.modes = 0)),
        ("modes", Box::new(|p| p.modes = 5)),
        ("cfl", Box::new(|p| p.cfl = 1.5)),
        (
            "interface_height",
            Box::new(|p| p.interface_height = Some(0.1)),
        ),
        ("interface_cells", Box::new(|p| p.interface_cells = 20.0)),
    ];
    for (name, change) in cases {
        let mut p = base.clone();
        change(&mut p);
        let err = p.validate().unwrap_err();
        assert_eq!(err.parameter, name, "{err}");
        let text = err.to_string();
        assert!(
            text.starts_with(&format!("parameter `{name}` = ")),
            "{text}"
        );
        assert!(text.contains("allowed"), "{text}");
        // simulate validates first
        match simulate(&p, &mut |_| {}) {
            Err(HydroError::Param(e)) => assert_eq!(e, err),
            other => panic!("{name}: expected a parameter error, got {other:?}"),
        }
    }
    let mut p = base;
    p.atwood = 1.2;
    assert_eq!(
        p.validate().unwrap_err().to_string(),
        "parameter `atwood` = 1.2 is out of range: allowed 0 < atwood < 1"
    );
}

#[test]
fn toml_names_defaults_and_unknown_fields() {
    let p: SimParams = toml::from_str(
        r#"
        geometry = "planar"
        g = 2.0
        atwood = 0.33
        ka0 = 0.05
        radius = 0.5
        height = 2.0
        nr = 16
        nz = 64
        t_end = 6.0
        time_unit = "growth"
        frames = 25
        gamma = 1.6666666666666667
        p0 = 40.0
        modes = 2
        seed = 3
        velocities = true
        cfl = 0.5
        "#,
    )
    .unwrap();
    assert_eq!(p.geometry, Geometry::Planar);
    assert_eq!(p.time_unit, TimeUnit::Growth);
    assert_eq!((p.nr, p.nz, p.frames, p.modes, p.seed), (16, 64, 25, 2, 3));
    assert!((p.amplitude() * p.wavenumber() - 0.05).abs() < 1e-15);
    p.validate().unwrap();
    // Round trip.
    let text = toml::to_string(&p).unwrap();
    let q: SimParams = toml::from_str(&text).unwrap();
    assert_eq!(p, q);
    // Defaults for everything but atwood, g and t_end.
    let d: SimParams = toml::from_str("atwood = 0.5\ng = 1.0\nt_end = 2.0").unwrap();
    assert_eq!(d, SimParams::new(0.5, 1.0, 2.0));
    d.validate().unwrap();
    assert!(toml::from_str::<SimParams>("atwood = 0.5\ng = 1.0").is_err());
    let err = toml::from_str::<SimParams>("atwood = 0.5\ng = 1.0\nt_end = 1.0\ngravity = 2.0")
        .unwrap_err()
        .to_string();
    assert!(err.contains("gravity"), "{err}");
    assert!(
        toml::from_str::<SimParams>("atwood=0.5\ng=1.0\nt_end=1.0\ngeometry=\"spherical\"")
            .is_err()
    );
}

#[test]
fn output_layout_times_and_progress() {
    let mut p = SimParams::new(0.5, 1.0, 2.0);
    p.nr = 8;
    p.nz = 24;
    p.height = 3.0;
    p.frames = 5;
    p.velocities = true;
    let mut seen = Vec::new();
    let sim = simulate(&p, &mut |f| seen.push(f)).unwrap();
    assert_eq!(sim.density.shape(), &[5, 24, 8]);
    assert_eq!(sim.heavy_fraction.shape(), &[5, 24, 8]);
    assert_eq!(sim.velocity_r.as_ref().unwrap().shape(), &[5, 24, 8]);
    assert_eq!(sim.times, vec![0.0, 0.5, 1.0, 1.5, 2.0]);
    assert_eq!(sim.diagnostics.len(), 5);
    for (d, t) in sim.diagnostics.iter().zip(&sim.times) {
        assert_eq!(d.time, *t);
    }
    // cell centres and domain edges
    assert!((sim.r[0] - 1.0 / 16.0).abs() < 1e-15 && (sim.r[7] - 15.0 / 16.0).abs() < 1e-15);
    assert!(
        (sim.z[0] - 1.0 / 16.0).abs() < 1e-15 && (sim.z[23] - (3.0 - 1.0 / 16.0)).abs() < 1e-15
    );
    // heavy on top, light below, densities as in the conventions
    assert!((f64::from(sim.density[(0, 23, 0)]) - 1.5).abs() < 1e-6);
    assert!((f64::from(sim.density[(0, 0, 0)]) - 0.5).abs() < 1e-6);
    assert_eq!((sim.rho_heavy, sim.rho_light), (1.5, 0.5));
    // progress: starts at 0, ends at 1, never decreases
    assert_eq!(seen.first(), Some(&0.0));
    assert_eq!(seen.last(), Some(&1.0));
    assert!(seen.windows(2).all(|w| w[1] >= w[0]), "{seen:?}");
    // attributes carry the parameters and diagnostics
    let attrs = sim.attributes();
    assert_eq!(attrs["params"]["atwood"], 0.5);
    assert_eq!(attrs["diagnostics"].as_array().unwrap().len(), 5);
    // the unperturbed default mode puts the bubble on the axis
    let last = sim.diagnostics.last().unwrap();
    assert!(last.axis_top.unwrap() > last.wall_top.unwrap());
    // no velocities unless asked for
    p.velocities = false;
    let sim = simulate(&p, &mut |_| {}).unwrap();
    assert!(sim.velocity_r.is_none() && sim.velocity_z.is_none());
}
