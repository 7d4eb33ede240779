//! The AVX2 and portable builds of the solver kernels give the same bits (own test binary, since
//! it switches a process-wide setting).

use sdt_hydro::{SimParams, TimeUnit, simulate, use_portable_kernels};

#[test]
fn portable_and_vectorised_kernels_agree_bit_for_bit() {
    let mut p = SimParams::new(0.7, 1.0, 6.0);
    p.time_unit = TimeUnit::Growth;
    p.ka0 = Some(0.3);
    p.modes = 2;
    p.nr = 16;
    p.nz = 64;
    p.frames = 3;
    p.velocities = true;
    let fast = simulate(&p, &mut |_| {}).unwrap();
    use_portable_kernels(true);
    let portable = simulate(&p, &mut |_| {}).unwrap();
    use_portable_kernels(false);
    assert!(
        fast.diagnostics.last().unwrap().mixing_width.unwrap() > 0.3,
        "nonlinear"
    );
    assert_eq!(fast.steps, portable.steps);
    let bits = |s: &sdt_hydro::Simulation| -> Vec<u32> {
        s.density
            .iter()
            .chain(s.heavy_fraction.iter())
            .chain(s.velocity_z.as_ref().unwrap().iter())
            .map(|v| v.to_bits())
            .collect()
    };
    assert!(bits(&fast) == bits(&portable));
}
