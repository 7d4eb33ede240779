//! Projector benchmarks: prints tables of medians (recorded in BENCHMARKS.md, `## xray`).
//!
//! `cargo bench -p sdt-xray --bench projectors` prints every table. `-- project ARGS` is the mode
//! the ASTRA driver (`astra_compare.py`) uses: project a raw f32 `[z, y, x]` cube with the parallel
//! projector and write the sinogram `[view, v, u]`:
//! `-- project --n 128 --views 72 --input vol.f32 --output sino.f32 --reps 9`
//! (or `--angles 0,0.37,...` in radians). It prints the median wall time and the process CPU time
//! per call (all threads, from `/proc/self/stat`), which stays meaningful on a shared machine.

use std::time::Instant;

use ndarray::Array3;
use sdt_volume::{
    LiftParams, LiftedSequence, PerturbParams, SphereParams, Variant, VariantSpec, lift, perturb,
};
use sdt_xray::{
    ConeBeam, Detector, Geometry, LinearOperator, Method, ParallelBeam, ProjectParams,
    SceneProjector, VolumeGrid, VolumeProjector, even_angles,
};

fn median_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    f(); // warm-up
    let mut t: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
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

/// The load average over the last minute, as `uptime` prints it.
fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().map(str::to_owned))
        .unwrap_or_else(|| "?".into())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
}

fn arg<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

fn project_mode(args: &[String]) {
    let n: usize = arg(args, "--n").and_then(|v| v.parse().ok()).unwrap_or(128);
    let reps: usize = arg(args, "--reps")
        .and_then(|v| v.parse().ok())
        .unwrap_or(9);
    let angles = match arg(args, "--angles") {
        Some(a) => a
            .split(',')
            .map(|x| x.parse::<f64>().expect("angle in radians"))
            .collect(),
        None => even_angles(
            arg(args, "--views")
                .and_then(|v| v.parse().ok())
                .unwrap_or(72),
        ),
    };
    let grid = VolumeGrid::cube(n);
    let input = arg(args, "--input").expect("--input FILE");
    let bytes = std::fs::read(input).expect("read volume");
    assert_eq!(bytes.len(), grid.len() * 4, "volume must be {n}³ f32");
    let x: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let g = Geometry::Parallel(ParallelBeam {
        angles,
        detector: Detector::matching(&grid),
    });
    let a = VolumeProjector::new(grid, &g).expect("geometry");
    let mut y = vec![0.0; a.range_len()];
    a.forward(&x, &mut y); // warm-up, outside the CPU-time window
    let cpu0 = cpu_seconds();
    let ms = median_ms(reps, || a.forward(&x, &mut y));
    // median_ms calls the closure reps + 1 times.
    let cpu_ms = cpu0
        .zip(cpu_seconds())
        .map_or(f64::NAN, |(a, b)| (b - a) * 1e3 / (reps.max(1) + 1) as f64);
    if let Some(out) = arg(args, "--output") {
        let b: Vec<u8> = y.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(out, b).expect("write sinogram");
    }
    println!(
        "median_ms {ms:.3} cpu_ms {cpu_ms:.3} threads {}",
        rayon::current_num_threads()
    );
}

fn rt_sequence(size: usize) -> LiftedSequence {
    let (nz, nr) = (2 * size, size / 2);
    let (radius, height) = (1.0, 2.0);
    let r: Vec<f64> = (0..nr)
        .map(|j| (j as f64 + 0.5) * radius / nr as f64)
        .collect();
    let z: Vec<f64> = (0..nz)
        .map(|k| (k as f64 + 0.5) * height / nz as f64)
        .collect();
    let frames = Array3::from_shape_fn((1, nz, nr), |(_, k, j)| {
        let eta = 1.0 + 0.15 * (3.83 * r[j]).cos();
        (1.0 + 0.5 * ((z[k] - eta) / 0.08).tanh()) as f32
    });
    lift(
        frames.view(),
        &r,
        &z,
        radius,
        height,
        &LiftParams {
            size,
            ..LiftParams::default()
        },
    )
    .expect("lift")
}

fn max_rel(a: &[f32], b: &[f32]) -> f64 {
    let peak = b.iter().fold(0.0f64, |m, &v| m.max(f64::from(v).abs()));
    a.iter()
        .zip(b)
        .map(|(&x, &y)| f64::from(x - y).abs())
        .fold(0.0, f64::max)
        / peak
}

fn volume_tables() {
    let n = 128;
    let grid = VolumeGrid::cube(n);
    let x: Vec<f32> = (0..grid.len())
        .map(|i| ((i * 2_654_435_761) % 1000) as f32 / 1000.0)
        .collect();
    println!(
        "## volume projectors, {n}³ f32 → 72 views × {n}² (medians of rounds interleaving 2 and 1 threads; load {})\n",
        load()
    );
    println!("| case | threads | forward ms | adjoint ms |\n|---|---|---|---|");
    let par = Geometry::Parallel(ParallelBeam {
        angles: even_angles(72),
        detector: Detector::matching(&grid),
    });
    let cone = Geometry::Cone(ConeBeam {
        angles: even_angles(72),
        detector: Detector {
            nu: n,
            nv: n,
            du: 1.9,
            dv: 1.9,
            offset_u: 0.0,
            offset_v: 0.0,
            v_centre: None,
        },
        source_distance: 256.0,
        detector_distance: 128.0,
    });
    let pools = [(2, pool(2)), (1, pool(1))];
    for (name, g, rounds) in [("parallel", &par, 9), ("cone", &cone, 3)] {
        let a = VolumeProjector::new(grid, g).expect("geometry");
        let mut y = vec![0.0; a.range_len()];
        let mut xb = vec![0.0; a.domain_len()];
        let mut times = vec![(Vec::new(), Vec::new()); pools.len()];
        for round in 0..=rounds {
            for ((_, p), (f, b)) in pools.iter().zip(&mut times) {
                p.install(|| {
                    let t = Instant::now();
                    a.forward(&x, &mut y);
                    let tf = t.elapsed().as_secs_f64() * 1e3;
                    let t = Instant::now();
                    a.adjoint(&y, &mut xb);
                    let tb = t.elapsed().as_secs_f64() * 1e3;
                    if round > 0 {
                        // Round 0 warms up.
                        f.push(tf);
                        b.push(tb);
                    }
                });
            }
        }
        for ((threads, _), (f, b)) in pools.iter().zip(&mut times) {
            println!(
                "| {name} | {threads} | {:.1} | {:.1} |",
                median(f),
                median(b)
            );
        }
    }
    println!("\n(load after: {})\n", load());
}

fn scene_tables() {
    let seq = rt_sequence(128);
    let dx = seq.grid.dx;
    println!(
        "## symmetric scene, 128³ lazy volume → 72 views × 128² (parallel beam, 2 threads; load {})\n",
        load()
    );
    println!("| path | ms | max rel. difference to Abel |\n|---|---|---|");
    let base = ProjectParams::default();
    let run = |p: &ProjectParams, reps: usize| {
        let sp = SceneProjector::new(&seq, p).expect("params");
        let mut out = None;
        let ms = median_ms(reps, || out = Some(sp.project(&[], 0).expect("project").0));
        (ms, out.expect("ran"))
    };
    let (abel_ms, abel) = run(&base, 9);
    let abel = abel.into_raw_vec_and_offset().0;
    println!("| Abel (auto) | {abel_ms:.1} | 0 |");
    let (vox_ms, vox) = run(
        &ProjectParams {
            method: Method::Voxel,
            ..base.clone()
        },
        3,
    );
    println!(
        "| materialise + Joseph (voxel) | {vox_ms:.1} | {:.2e} |",
        max_rel(&vox.into_raw_vec_and_offset().0, &abel)
    );
    let (rm_ms, rm) = run(
        &ProjectParams {
            method: Method::RayMarch,
            step: Some(dx / 2.0),
            ..base.clone()
        },
        1,
    );
    println!(
        "| full ray march, step dx/2 | {rm_ms:.0} | {:.2e} |",
        max_rel(&rm.into_raw_vec_and_offset().0, &abel)
    );
    let cone = ProjectParams {
        geometry: sdt_xray::GeometryKind::Cone,
        ..base.clone()
    };
    let (cone_ms, _) = run(&cone, 3);
    println!("| cone, profile march on one view (auto) | {cone_ms:.1} | – |");
    println!();

    println!(
        "## ray-march step vs error (64³ symmetric scene, 8 parallel views, against the exact Abel path; load {})\n",
        load()
    );
    let small = rt_sequence(64);
    let p8 = ProjectParams {
        num_views: 8,
        ..ProjectParams::default()
    };
    let abel_sp = SceneProjector::new(&small, &p8).expect("params");
    let mut exact = Vec::new();
    let abel_small_ms = median_ms(9, || {
        exact = abel_sp
            .project(&[], 0)
            .expect("project")
            .0
            .into_raw_vec_and_offset()
            .0;
    });
    println!("| step / dx | ms | × Abel time | max rel. error |\n|---|---|---|---|");
    println!("| Abel (exact) | {abel_small_ms:.2} | 1 | 0 |");
    for f in [2.0, 1.0, 0.5, 0.25, 0.125] {
        let p = ProjectParams {
            method: Method::RayMarch,
            step: Some(small.grid.dx * f),
            ..p8.clone()
        };
        let sp = SceneProjector::new(&small, &p).expect("params");
        let mut out = Vec::new();
        let ms = median_ms(3, || {
            out = sp
                .project(&[], 0)
                .expect("project")
                .0
                .into_raw_vec_and_offset()
                .0;
        });
        println!(
            "| {f} | {ms:.1} | {:.0} | {:.2e} |",
            ms / abel_small_ms,
            max_rel(&out, &exact)
        );
    }
    println!();

    println!("## perturbed scenes, 128³ → 72 views × 128² (parallel, 2 threads)\n");
    println!("| perturbation | path | ms |\n|---|---|---|");
    let cases: Vec<(&str, PerturbParams)> = vec![
        (
            "one sphere r = 0.08 R",
            PerturbParams {
                variant: VariantSpec::One(Variant::Sphere),
                ..PerturbParams::default()
            },
        ),
        (
            "three spheres",
            PerturbParams {
                variant: VariantSpec::One(Variant::Sphere),
                sphere: SphereParams {
                    count: 3,
                    ..SphereParams::default()
                },
                ..PerturbParams::default()
            },
        ),
        ("local deformation (support 0.3 R)", {
            let mut p = PerturbParams {
                variant: VariantSpec::One(Variant::Deformation),
                ..PerturbParams::default()
            };
            p.deformation.support_radius = Some(0.3);
            p
        }),
        (
            "global deformation + noise",
            PerturbParams {
                variant: VariantSpec::Many(vec![Variant::Deformation, Variant::Noise]),
                ..PerturbParams::default()
            },
        ),
    ];
    for (name, pp) in cases {
        let perts = perturb(&seq, &pp, 1, 0).expect("perturb");
        let sp = SceneProjector::new(&seq, &base).expect("params");
        let mut path = String::new();
        let reps = if name.starts_with("global") { 1 } else { 3 };
        let ms = median_ms(reps, || {
            let (_, rec) = sp.project(&perts, 0).expect("project");
            path = format!("{:?}", rec.frames[0].path);
        });
        println!("| {name} | {path} | {ms:.0} |");
    }
    println!();
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    if args.first().map(String::as_str) == Some("project") {
        project_mode(&args);
        return;
    }
    println!(
        "sdt-xray projector benchmarks ({} rayon threads available)\n",
        rayon::current_num_threads()
    );
    volume_tables();
    scene_tables();
}
