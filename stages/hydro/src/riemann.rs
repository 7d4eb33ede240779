//! Approximate Riemann solvers in a face-normal frame.
//!
//! States are primitive `[ρ, u_n, u_t, p, X]` (density, normal and tangential velocity, pressure,
//! heavy mass fraction); fluxes are `[mass, normal momentum, tangential momentum, energy, ρX]`.
//! Both solvers are written so that mirroring the problem (swapping the states and negating the
//! normal velocity) negates the odd flux components bit for bit, which keeps symmetric flows
//! exactly symmetric.

/// Gas constants used by the solvers.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Gas {
    pub gamma: f64,
    /// 1/(γ − 1).
    pub inv_gm1: f64,
}

impl Gas {
    pub fn new(gamma: f64) -> Self {
        Self {
            gamma,
            inv_gm1: 1.0 / (gamma - 1.0),
        }
    }

    #[inline(always)]
    pub fn energy(&self, w: &[f64; 5]) -> f64 {
        w[3] * self.inv_gm1 + 0.5 * w[0] * (w[1] * w[1] + w[2] * w[2])
    }

    #[inline(always)]
    pub fn sound_speed(&self, rho: f64, p: f64) -> f64 {
        (self.gamma * p / rho).sqrt()
    }
}

#[inline(always)]
fn physical_flux(gas: &Gas, w: &[f64; 5]) -> [f64; 5] {
    let m = w[0] * w[1];
    let e = gas.energy(w);
    [m, m * w[1] + w[3], m * w[2], w[1] * (e + w[3]), m * w[4]]
}

/// Flux through the HLLC star state on side K (wave speed `s`, `d = ρ_K (s − u_K)`,
/// `inv_rho = 1/ρ_K`).
#[inline(always)]
fn star_flux(gas: &Gas, w: &[f64; 5], inv_rho: f64, s: f64, d: f64, s_star: f64) -> [f64; 5] {
    let rho_star = d / (s - s_star);
    let p_star = w[3] + d * (s_star - w[1]);
    let e_specific = w[3] * inv_rho * gas.inv_gm1 + 0.5 * (w[1] * w[1] + w[2] * w[2]);
    let e_star = rho_star * (e_specific + (s_star - w[1]) * (s_star + w[3] / d));
    let m = rho_star * s_star;
    [
        m,
        m * s_star + p_star,
        m * w[2],
        s_star * (e_star + p_star),
        m * w[4],
    ]
}

/// HLLC flux (Toro, Spruce and Speares 1994) with Davis wave-speed bounds, written without
/// branches so that a row of faces vectorises: the upwind side of the contact is selected, and its
/// outer wave speed is clamped at zero, which turns the star-state flux into the plain physical
/// flux of that side for supersonic faces. Resolves stationary contacts exactly: with equal
/// pressures and zero normal velocity the mass and energy fluxes are exactly zero and the momentum
/// flux is exactly the pressure.
#[inline(always)]
pub(crate) fn hllc(gas: &Gas, l: &[f64; 5], r: &[f64; 5]) -> [f64; 5] {
    let (il, ir) = (1.0 / l[0], 1.0 / r[0]);
    let cl = (gas.gamma * l[3] * il).sqrt();
    let cr = (gas.gamma * r[3] * ir).sqrt();
    let sl = fmin(l[1] - cl, r[1] - cr);
    let sr = fmax(l[1] + cl, r[1] + cr);
    let dl = l[0] * (sl - l[1]);
    let dr = r[0] * (sr - r[1]);
    let s_star = ((r[3] - l[3]) + (dl * l[1] - dr * r[1])) / (dl - dr);
    let left = s_star >= 0.0;
    let pick = |a: f64, b: f64| if left { a } else { b };
    let w = [
        pick(l[0], r[0]),
        pick(l[1], r[1]),
        pick(l[2], r[2]),
        pick(l[3], r[3]),
        pick(l[4], r[4]),
    ];
    let s = pick(fmin(sl, 0.0), fmax(sr, 0.0));
    star_flux(gas, &w, pick(il, ir), s, w[0] * (s - w[1]), s_star)
}

/// min without NaN handling (inputs are finite), so that it maps to one instruction.
#[inline(always)]
fn fmin(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// max without NaN handling (inputs are finite).
#[inline(always)]
fn fmax(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// HLLC fluxes of a row of faces; states and fluxes are given component by component
/// (`[ρ, u_n, u_t, p, X]` and `[mass, normal momentum, tangential momentum, energy, ρX]`).
#[inline(always)]
pub(crate) fn hllc_row(gas: &Gas, l: [&[f64]; 5], r: [&[f64]; 5], out: [&mut [f64]; 5]) {
    let n = out[0].len();
    let l = l.map(|s| &s[..n]);
    let r = r.map(|s| &s[..n]);
    let [o0, o1, o2, o3, o4] = out;
    let (o1, o2, o3, o4) = (&mut o1[..n], &mut o2[..n], &mut o3[..n], &mut o4[..n]);
    for i in 0..n {
        let f = hllc(
            gas,
            &[l[0][i], l[1][i], l[2][i], l[3][i], l[4][i]],
            &[r[0][i], r[1][i], r[2][i], r[3][i], r[4][i]],
        );
        o0[i] = f[0];
        o1[i] = f[1];
        o2[i] = f[2];
        o3[i] = f[3];
        o4[i] = f[4];
    }
}

/// HLL flux with Einfeldt's (Roe-averaged) wave-speed bounds: more diffusive than HLLC, but it
/// keeps density and pressure positive under the CFL condition. The fallback where HLLC fails.
pub(crate) fn hll(gas: &Gas, l: &[f64; 5], r: &[f64; 5]) -> [f64; 5] {
    let cl = gas.sound_speed(l[0], l[3]);
    let cr = gas.sound_speed(r[0], r[3]);
    let sql = l[0].sqrt();
    let sqr = r[0].sqrt();
    let inv = 1.0 / (sql + sqr);
    let u_roe = (sql * l[1] + sqr * r[1]) * inv;
    let h_l = (gas.energy(l) + l[3]) / l[0];
    let h_r = (gas.energy(r) + r[3]) / r[0];
    let h_roe = (sql * h_l + sqr * h_r) * inv;
    let v_roe = (sql * l[2] + sqr * r[2]) * inv;
    let c2 = (gas.gamma - 1.0) * (h_roe - 0.5 * (u_roe * u_roe + v_roe * v_roe));
    let c_roe = c2.max(0.0).sqrt();
    let sl = (l[1] - cl).min(u_roe - c_roe);
    let sr = (r[1] + cr).max(u_roe + c_roe);
    if sl >= 0.0 {
        return physical_flux(gas, l);
    }
    if sr <= 0.0 {
        return physical_flux(gas, r);
    }
    let fl = physical_flux(gas, l);
    let fr = physical_flux(gas, r);
    let ul = [l[0], l[0] * l[1], l[0] * l[2], gas.energy(l), l[0] * l[4]];
    let ur = [r[0], r[0] * r[1], r[0] * r[2], gas.energy(r), r[0] * r[4]];
    let inv_ds = 1.0 / (sr - sl);
    let mut f = [0.0; 5];
    for v in 0..5 {
        f[v] = (sr * fl[v] - sl * fr[v] + sl * sr * (ur[v] - ul[v])) * inv_ds;
    }
    f
}

/// Flux through a reflecting wall, given the face state on the fluid side with `w[1]` the
/// velocity towards the wall: only the normal momentum flux (the wall pressure) is non-zero, so
/// no mass, energy or heavy fluid crosses a wall. The wall pressure is that of the HLLC star
/// state of the state against its mirror image.
#[inline(always)]
pub(crate) fn wall_pressure(gas: &Gas, w: &[f64; 5]) -> f64 {
    let c = gas.sound_speed(w[0], w[3]);
    let un = w[1];
    (w[3] + w[0] * un * (un.abs() + un + c)).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mirror(w: &[f64; 5]) -> [f64; 5] {
        [w[0], -w[1], w[2], w[3], w[4]]
    }

    #[test]
    fn consistency_with_physical_flux() {
        let gas = Gas::new(1.4);
        // subsonic, and supersonic in both directions (the clamped-speed branch)
        for w in [
            [1.3, 0.2, -0.4, 2.5, 0.7],
            [0.9, 3.1, 0.3, 0.5, 0.2],
            [0.9, -3.1, 0.3, 0.5, 0.2],
        ] {
            let f = physical_flux(&gas, &w);
            for solver in [hllc, hll] {
                let g = solver(&gas, &w, &w);
                for v in 0..5 {
                    assert!(
                        (g[v] - f[v]).abs() < 1e-13 * (1.0 + f[v].abs()),
                        "{v}: {g:?} {f:?}"
                    );
                }
            }
        }
        // supersonic to the right: the flux is the left state's whatever the right state
        let l = [1.0, 4.0, 0.1, 1.0, 1.0];
        let r = [0.5, 3.5, 0.0, 0.8, 0.0];
        let (f, g) = (physical_flux(&gas, &l), hllc(&gas, &l, &r));
        for v in 0..5 {
            assert!(
                (g[v] - f[v]).abs() < 1e-13 * (1.0 + f[v].abs()),
                "{v}: {g:?} {f:?}"
            );
        }
    }

    #[test]
    fn stationary_contact_is_exact() {
        let gas = Gas::new(1.4);
        let l = [1.8, 0.0, 0.3, 7.0, 1.0];
        let r = [0.2, 0.0, -0.1, 7.0, 0.0];
        let f = hllc(&gas, &l, &r);
        assert_eq!(f[0], 0.0);
        assert_eq!(f[1], 7.0);
        assert_eq!(f[3], 0.0);
        assert_eq!(f[4], 0.0);
    }

    #[test]
    fn mirror_symmetry_is_bitwise() {
        let gas = Gas::new(5.0 / 3.0);
        let l = [1.7, 0.31, -0.2, 3.3, 0.9];
        let r = [0.4, -0.55, 0.12, 2.1, 0.05];
        for solver in [hllc, hll] {
            let f = solver(&gas, &l, &r);
            let g = solver(&gas, &mirror(&r), &mirror(&l));
            assert_eq!(f[0], -g[0]);
            assert_eq!(f[1], g[1]);
            assert_eq!(f[3], -g[3]);
        }
    }

    #[test]
    fn sod_mass_flux_is_between_bounds() {
        // Sod's problem: exact mass flux at x = 0 is about 0.3953 (ρ* u* with ρ* = 0.4263, u* = 0.9275).
        let gas = Gas::new(1.4);
        let l = [1.0, 0.0, 0.0, 1.0, 1.0];
        let r = [0.125, 0.0, 0.0, 0.1, 0.0];
        let f = hllc(&gas, &l, &r);
        assert!((f[0] - 0.395).abs() < 0.05, "{}", f[0]);
        let h = hll(&gas, &l, &r);
        assert!(h[0] > 0.2 && h[0] < 0.6);
    }

    #[test]
    fn wall_pressure_compresses_and_expands() {
        let gas = Gas::new(1.4);
        let at_rest = [1.0, 0.0, 0.0, 1.0, 0.0];
        assert_eq!(wall_pressure(&gas, &at_rest), 1.0);
        let towards = [1.0, 0.1, 0.0, 1.0, 0.0];
        let away = [1.0, -0.1, 0.0, 1.0, 0.0];
        assert!(wall_pressure(&gas, &towards) > 1.0);
        assert!(wall_pressure(&gas, &away) < 1.0);
    }
}
