//! Projector benchmarks: a table of medians (see BENCHMARKS.md, section "volume and xray").
//!
//! Run: `cargo bench -p sdt-xray --bench projectors` (release, portable).

use std::time::Instant;

use sdt_xray::{
    Detector, Geometry, LinearOperator, ParallelBeam, VolumeGrid, VolumeProjector, even_angles,
};

fn median_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

fn main() {
    let n = 128;
    let grid = VolumeGrid::cube(n);
    let geometry = Geometry::Parallel(ParallelBeam {
        angles: even_angles(72),
        detector: Detector::matching(&grid),
    });
    let a = VolumeProjector::new(grid, &geometry).expect("geometry");
    let x: Vec<f32> = (0..grid.len()).map(|i| (i % 97) as f32 / 97.0).collect();
    let mut y = vec![0.0; a.range_len()];
    let fwd = median_ms(9, || a.forward(&x, &mut y));
    let mut xb = vec![0.0; a.domain_len()];
    let adj = median_ms(9, || a.adjoint(&y, &mut xb));
    println!("| parallel 128³ → 72×128² | forward {fwd:.1} ms | adjoint {adj:.1} ms |");
}
