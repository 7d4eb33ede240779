//! The finite-volume core: unsplit MUSCL-Hancock with HLLC fluxes, a well-balanced gravity
//! discretisation and a local positivity fallback.
//!
//! Layouts: the conserved state `u` holds `[ρ, m_r, m_z, E, ρX]` for interior cells, row by row,
//! each row as five contiguous arrays (`[j][v][i]`). The primitive state `w` holds
//! `[ρ, v_r, v_z, p, X]` with one ghost layer on every side (`[jg][v][ig]`, jg = j + 1).
//! A time step processes bands of rows in parallel; inside a band rows are pipelined so that the
//! face states of a row are predicted once and its update follows as soon as the flux through its
//! top face is known. Every cell's arithmetic is the same whatever the band partition, so results
//! are bit-identical for any number of threads.

// Index loops over the five variables read more clearly than iterator chains in these kernels.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;

use crate::grid::Grid;
use crate::riemann::{Gas, hll, hllc_row, wall_pressure};

/// Number of variables.
pub(crate) const NV: usize = 5;
const RHO: usize = 0;
const VR: usize = 1;
const VZ: usize = 2;
const P: usize = 3;
const X: usize = 4;

/// Monotonised-central limiter of two one-sided differences (branch-free, symmetric in its
/// arguments and odd, so mirror-image cells get mirror-image slopes bit for bit).
#[inline(always)]
fn mc(dl: f64, dr: f64) -> f64 {
    let m = fmin(fmin(2.0 * dl.abs(), 2.0 * dr.abs()), 0.5 * (dl + dr).abs());
    let s = m.copysign(dl);
    if dl * dr > 0.0 { s } else { 0.0 }
}

/// min without NaN handling, one instruction.
#[inline(always)]
fn fmin(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// Forces the portable (baseline x86-64) build of the kernels even where AVX2 is available.
/// Only for tests that check that both builds give the same bits.
#[doc(hidden)]
pub static PORTABLE_KERNELS: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);

/// Why a time step could not be taken.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepFailure {
    pub dt: f64,
}

/// Face states, fluxes and scratch of one row, each variable a contiguous run (`[v][i]`).
struct RowFaces {
    xm: Vec<f64>,
    xp: Vec<f64>,
    zm: Vec<f64>,
    zp: Vec<f64>,
    fr: Vec<f64>,
    rhs: Vec<f64>,
    pc: Vec<f64>,
    sr: Vec<f64>,
    sz: Vec<f64>,
    low: Vec<bool>,
}

impl RowFaces {
    fn new(nr: usize) -> Self {
        Self {
            xm: vec![0.0; NV * nr],
            xp: vec![0.0; NV * nr],
            zm: vec![0.0; NV * nr],
            zp: vec![0.0; NV * nr],
            fr: vec![0.0; NV * (nr + 1)],
            rhs: vec![0.0; NV * nr],
            pc: vec![0.0; nr],
            sr: vec![0.0; NV * nr],
            sz: vec![0.0; NV * nr],
            low: vec![false; nr],
        }
    }
}

/// The five per-variable runs of length `n` of `buf`.
fn split5(buf: &mut [f64], n: usize) -> [&mut [f64]; NV] {
    let mut it = buf.chunks_exact_mut(n);
    std::array::from_fn(|_| it.next().expect("five variables"))
}

/// The five per-variable runs of length `n` of `buf`, read-only.
fn view5(buf: &[f64], n: usize) -> [&[f64]; NV] {
    let mut it = buf.chunks_exact(n);
    std::array::from_fn(|_| it.next().expect("five variables"))
}

/// Read-only context of one step attempt.
struct Ctx<'a> {
    grid: &'a Grid,
    gas: Gas,
    g: f64,
    dt: f64,
    u: &'a [f64],
    w: &'a [f64],
    /// Low-order cells (positivity fallback), or `None` when there are none.
    mask: Option<&'a [u8]>,
}

/// What one band reports.
struct BandResult {
    rate: f64,
    bad: Vec<usize>,
    /// Cells of the band whose face states fell back to first order.
    low_cells: u64,
}

/// The evolving state of a simulation.
pub(crate) struct Solver {
    pub grid: Grid,
    pub gas: Gas,
    pub g: f64,
    pub cfl: f64,
    /// Conserved state, `[j][v][i]`.
    pub u: Vec<f64>,
    u_new: Vec<f64>,
    /// Primitive state with ghosts, `[jg][v][ig]`.
    pub w: Vec<f64>,
    w_new: Vec<f64>,
    mask: Vec<u8>,
    masked: bool,
    /// max over cells of (|v_r| + c)/Δr + (|v_z| + c)/Δz.
    rate: f64,
    /// Accepted steps.
    pub steps: u64,
    /// Cell-steps that used first-order face states (predicted states not positive, or cells
    /// flagged by a failed update).
    pub fallback_cells: u64,
    /// Step attempts redone because an update was not positive (with HLL and first-order states
    /// near the offending cells, or a halved time step).
    pub retries: u64,
}

impl Solver {
    /// A solver from interior primitive fields, each `[j][i]` of length nr·nz.
    pub fn new(grid: Grid, gamma: f64, g: f64, cfl: f64, prim: [&[f64]; NV]) -> Self {
        let (nr, nz) = (grid.nr, grid.nz);
        let nc = nr + 2;
        let gas = Gas::new(gamma);
        let mut w = vec![0.0; (nz + 2) * NV * nc];
        let mut u = vec![0.0; nz * NV * nr];
        for j in 0..nz {
            for i in 0..nr {
                let c = std::array::from_fn::<f64, NV, _>(|v| prim[v][j * nr + i]);
                for v in 0..NV {
                    w[(j + 1) * NV * nc + v * nc + i + 1] = c[v];
                }
                let cons = [
                    c[RHO],
                    c[RHO] * c[VR],
                    c[RHO] * c[VZ],
                    gas.energy(&c),
                    c[RHO] * c[X],
                ];
                for v in 0..NV {
                    u[j * NV * nr + v * nr + i] = cons[v];
                }
            }
        }
        let mut solver = Self {
            u_new: u.clone(),
            w_new: w.clone(),
            mask: vec![0; nr * nz],
            masked: false,
            rate: 0.0,
            steps: 0,
            fallback_cells: 0,
            retries: 0,
            grid,
            gas,
            g,
            cfl,
            u,
            w,
        };
        for jg in 1..=nz {
            let row = &mut solver.w[jg * NV * nc..(jg + 1) * NV * nc];
            fill_ghost_columns(row, nc);
        }
        fill_ghost_rows(&mut solver.w, nr, nz, 0.5 * g * solver.grid.dz);
        solver.rate = solver.max_rate();
        solver
    }

    fn max_rate(&self) -> f64 {
        let (nr, nz) = (self.grid.nr, self.grid.nz);
        let nc = nr + 2;
        let (idr, idz) = (1.0 / self.grid.dr, 1.0 / self.grid.dz);
        let mut rate = 0.0f64;
        for jg in 1..=nz {
            let row = &self.w[jg * NV * nc..];
            for ig in 1..=nr {
                let c = self.gas.sound_speed(row[ig], row[P * nc + ig]);
                rate = rate
                    .max((row[VR * nc + ig].abs() + c) * idr + (row[VZ * nc + ig].abs() + c) * idz);
            }
        }
        rate
    }

    /// Largest stable time step of the current state.
    pub fn stable_dt(&self) -> f64 {
        let gravity = (2.0 * self.grid.dz / self.g).sqrt();
        (self.cfl / self.rate).min(self.cfl * gravity)
    }

    /// Advances by one step of at most `dt_max`; returns the step taken.
    pub fn advance(&mut self, dt_max: f64) -> Result<f64, StepFailure> {
        let dt_cfl = self.stable_dt();
        let mut dt = if dt_max <= dt_cfl {
            dt_max
        } else if dt_max < 2.0 * dt_cfl {
            0.5 * dt_max
        } else {
            dt_cfl
        };
        if self.masked {
            self.mask.fill(0);
            self.masked = false;
        }
        let mut redo = 0;
        for _ in 0..40 {
            let (rate, bad, low) = self.try_step(dt);
            if bad.is_empty() {
                std::mem::swap(&mut self.u, &mut self.u_new);
                std::mem::swap(&mut self.w, &mut self.w_new);
                self.rate = rate;
                self.steps += 1;
                self.fallback_cells += low;
                return Ok(dt);
            }
            self.retries += 1;
            if redo < 3 {
                self.flag(&bad);
                redo += 1;
            } else {
                dt *= 0.5;
                redo = 0;
            }
        }
        Err(StepFailure { dt })
    }

    /// Marks the bad cells and their neighbours as low-order.
    fn flag(&mut self, bad: &[usize]) {
        let (nr, nz) = (self.grid.nr, self.grid.nz);
        for &c in bad {
            let (j, i) = (c / nr, c % nr);
            self.mask[c] = 1;
            if i > 0 {
                self.mask[c - 1] = 1;
            }
            if i + 1 < nr {
                self.mask[c + 1] = 1;
            }
            if j > 0 {
                self.mask[c - nr] = 1;
            }
            if j + 1 < nz {
                self.mask[c + nr] = 1;
            }
        }
        self.masked = true;
    }

    fn bands(&self) -> usize {
        let threads = rayon::current_num_threads().max(1);
        (2 * threads).min(self.grid.nz / 16).max(1)
    }

    /// One step of size `dt` into the `*_new` buffers: the largest wave rate of the new state, the
    /// cells (j·nr + i) whose density or pressure would not be positive and finite, and the number
    /// of cells that used first-order face states.
    fn try_step(&mut self, dt: f64) -> (f64, Vec<usize>, u64) {
        let (nr, nz) = (self.grid.nr, self.grid.nz);
        let nc = nr + 2;
        let bands = self.bands();
        let rows = nz.div_ceil(bands);
        let mut u_new = std::mem::take(&mut self.u_new);
        let mut w_new = std::mem::take(&mut self.w_new);
        let ctx = Ctx {
            grid: &self.grid,
            gas: self.gas,
            g: self.g,
            dt,
            u: &self.u,
            w: &self.w,
            mask: self.masked.then_some(&self.mask[..]),
        };
        let wrow = NV * nc;
        let results: Vec<BandResult> = {
            let interior = &mut w_new[wrow..(nz + 1) * wrow];
            u_new
                .par_chunks_mut(rows * NV * nr)
                .zip(interior.par_chunks_mut(rows * wrow))
                .enumerate()
                .map(|(b, (uc, wc))| {
                    let j0 = b * rows;
                    let j1 = (j0 + rows).min(nz);
                    ctx.band(j0, j1, uc, wc)
                })
                .collect()
        };
        let rate = results.iter().fold(0.0f64, |a, r| a.max(r.rate));
        let low: u64 = results.iter().map(|r| r.low_cells).sum();
        let bad: Vec<usize> = results.into_iter().flat_map(|r| r.bad).collect();
        fill_ghost_rows(&mut w_new, nr, nz, 0.5 * self.g * self.grid.dz);
        self.u_new = u_new;
        self.w_new = w_new;
        (rate, bad, low)
    }
}

/// Reflecting ghost columns (axis or wall at both sides): mirror with v_r negated.
fn fill_ghost_columns(row: &mut [f64], nc: usize) {
    let nr = nc - 2;
    for v in 0..NV {
        let s = if v == VR { -1.0 } else { 1.0 };
        row[v * nc] = s * row[v * nc + 1];
        row[v * nc + nr + 1] = s * row[v * nc + nr];
    }
}

/// Reflecting ghost rows with hydrostatic pressure extrapolation.
fn fill_ghost_rows(w: &mut [f64], nr: usize, nz: usize, hg: f64) {
    let nc = nr + 2;
    let wrow = NV * nc;
    for (ghost, inner, sign) in [(0, 1, 1.0), (nz + 1, nz, -1.0)] {
        for ig in 0..nc {
            let rho = w[inner * wrow + ig];
            let p = w[inner * wrow + P * nc + ig];
            for v in 0..NV {
                let val = w[inner * wrow + v * nc + ig];
                w[ghost * wrow + v * nc + ig] = match v {
                    VZ => -val,
                    P => p + sign * 2.0 * hg * rho,
                    _ => val,
                };
            }
        }
    }
}

impl Ctx<'_> {
    /// One band of rows, with the kernels compiled for AVX2 where the CPU has it. Both builds
    /// perform the same IEEE operations (Rust never contracts to FMA), so they give the same bits.
    fn band(&self, j0: usize, j1: usize, u_out: &mut [f64], w_out: &mut [f64]) -> BandResult {
        #[cfg(target_arch = "x86_64")]
        if !PORTABLE_KERNELS.load(std::sync::atomic::Ordering::Relaxed)
            && std::arch::is_x86_feature_detected!("avx2")
        {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { self.band_avx2(j0, j1, u_out, w_out) };
        }
        self.band_kernel(j0, j1, u_out, w_out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn band_avx2(&self, j0: usize, j1: usize, u_out: &mut [f64], w_out: &mut [f64]) -> BandResult {
        self.band_kernel(j0, j1, u_out, w_out)
    }

    #[inline(always)]
    fn band_kernel(
        &self,
        j0: usize,
        j1: usize,
        u_out: &mut [f64],
        w_out: &mut [f64],
    ) -> BandResult {
        let nr = self.grid.nr;
        let nz = self.grid.nz;
        let nc = nr + 2;
        let mut cur = RowFaces::new(nr);
        let mut next = RowFaces::new(nr);
        let mut g_below = vec![0.0; NV * nr];
        let mut g_above = vec![0.0; NV * nr];
        let mut rates = vec![0.0; nr];
        let mut result = BandResult {
            rate: 0.0,
            bad: Vec::new(),
            low_cells: 0,
        };
        if j0 == 0 {
            result.low_cells += self.predict_row(0, &mut cur, true);
            self.wall_z(&cur.zm, false, &mut g_below);
        } else {
            self.predict_row(j0 - 1, &mut next, false);
            result.low_cells += self.predict_row(j0, &mut cur, true);
            self.z_flux(j0 - 1, &next.zp, &cur.zm, &mut g_below);
        }
        for j in j0..j1 {
            if j + 1 < nz {
                let own = j + 1 < j1;
                let low = self.predict_row(j + 1, &mut next, own);
                if own {
                    result.low_cells += low;
                }
                self.z_flux(j, &cur.zp, &next.zm, &mut g_above);
            } else {
                self.wall_z(&cur.zp, true, &mut g_above);
            }
            let lj = j - j0;
            self.update_row(
                j,
                &cur,
                &g_below,
                &g_above,
                &mut u_out[lj * NV * nr..(lj + 1) * NV * nr],
                &mut w_out[lj * NV * nc..(lj + 1) * NV * nc],
                &mut rates,
                &mut result,
            );
            std::mem::swap(&mut cur, &mut next);
            std::mem::swap(&mut g_below, &mut g_above);
        }
        result
    }

    #[inline(always)]
    fn masked(&self, j: usize, i: usize) -> bool {
        self.mask.is_some_and(|m| m[j * self.grid.nr + i] != 0)
    }

    /// Slopes, half-step prediction and face states of row `j`; with `rhs`, also the r fluxes and
    /// the r part of the update (flux divergence and geometric source). The loops run over the
    /// row, one variable at a time where possible, without branches, so that they vectorise.
    #[inline(always)]
    fn predict_row(&self, j: usize, out: &mut RowFaces, rhs: bool) -> u64 {
        let grid = self.grid;
        let nr = grid.nr;
        let nc = nr + 2;
        let wrow = NV * nc;
        // Run of variable v in ghost-indexed row jg, starting at ghost column `off`.
        let run = |jg: usize, v: usize, off: usize| &self.w[jg * wrow + v * nc + off..][..nr];
        let dt = self.dt;
        let a = 0.5 * dt / grid.dr;
        let b = 0.5 * dt / grid.dz;
        let hg = 0.5 * self.g * grid.dz;
        let gamma = self.gas.gamma;
        let half_dt = 0.5 * dt;
        {
            let sr = split5(&mut out.sr, nr);
            for (v, s) in sr.into_iter().enumerate() {
                let (l, c, r) = (run(j + 1, v, 0), run(j + 1, v, 1), run(j + 1, v, 2));
                for i in 0..nr {
                    s[i] = mc(c[i] - l[i], r[i] - c[i]);
                }
            }
            let sz = split5(&mut out.sz, nr);
            for (v, s) in sz.into_iter().enumerate() {
                let (bl, c, ab) = (run(j, v, 1), run(j + 1, v, 1), run(j + 2, v, 1));
                if v == P {
                    // Pressure slope relative to the discrete hydrostatic profile: zero at rest.
                    let (rb, rc, ra) = (run(j, RHO, 1), run(j + 1, RHO, 1), run(j + 2, RHO, 1));
                    for i in 0..nr {
                        s[i] = mc(
                            (c[i] - bl[i]) + hg * (rb[i] + rc[i]),
                            (ab[i] - c[i]) + hg * (rc[i] + ra[i]),
                        );
                    }
                } else {
                    for i in 0..nr {
                        s[i] = mc(c[i] - bl[i], ab[i] - c[i]);
                    }
                }
            }
        }
        let c = [
            run(j + 1, RHO, 1),
            run(j + 1, VR, 1),
            run(j + 1, VZ, 1),
            run(j + 1, P, 1),
            run(j + 1, X, 1),
        ];
        let inv_r = &grid.inv_r[..nr];
        // Half-step prediction at the cell centres (kept in `xm` for the moment); the z pressure
        // slope is replaced by the full pressure difference across the cell.
        {
            let sr = view5(&out.sr, nr);
            let [sz0, sz1, sz2, sz3, sz4] = split5(&mut out.sz, nr);
            let h5 = split5(&mut out.xm, nr);
            let pc = &mut out.pc[..nr];
            for i in 0..nr {
                let (rho, vr, vz, p, x) = (c[RHO][i], c[VR][i], c[VZ][i], c[P][i], c[X][i]);
                let s_r = [sr[0][i], sr[1][i], sr[2][i], sr[3][i], sr[4][i]];
                let s_z = [sz0[i], sz1[i], sz2[i], sz3[i], sz4[i]];
                let dpz = s_z[P] - 2.0 * (hg * rho);
                let inv_rho = 1.0 / rho;
                let geo = half_dt * vr * inv_r[i];
                h5[RHO][i] = rho
                    - a * (vr * s_r[RHO] + rho * s_r[VR])
                    - b * (vz * s_z[RHO] + rho * s_z[VZ])
                    - geo * rho;
                h5[VR][i] = vr - a * (vr * s_r[VR] + s_r[P] * inv_rho) - b * (vz * s_z[VR]);
                h5[VZ][i] = vz - a * (vr * s_r[VZ]) - b * (vz * s_z[VZ] + s_z[P] * inv_rho);
                let ph = p
                    - a * (vr * s_r[P] + gamma * p * s_r[VR])
                    - b * (vz * dpz + gamma * p * s_z[VZ])
                    - geo * gamma * p;
                h5[P][i] = ph;
                h5[X][i] = x - a * vr * s_r[X] - b * vz * s_z[X];
                pc[i] = ph;
                sz3[i] = dpz;
            }
        }
        // Face states, one variable at a time.
        {
            let sr = view5(&out.sr, nr);
            let sz = view5(&out.sz, nr);
            let xm = split5(&mut out.xm, nr);
            let xp = split5(&mut out.xp, nr);
            let zm = split5(&mut out.zm, nr);
            let zp = split5(&mut out.zp, nr);
            for (v, (((xm, xp), zm), zp)) in xm.into_iter().zip(xp).zip(zm).zip(zp).enumerate() {
                let (sr, sz) = (sr[v], sz[v]);
                for i in 0..nr {
                    let h = xm[i];
                    xm[i] = h - 0.5 * sr[i];
                    xp[i] = h + 0.5 * sr[i];
                    zm[i] = h - 0.5 * sz[i];
                    zp[i] = h + 0.5 * sz[i];
                }
            }
        }
        // Cells whose predicted face states are not positive and finite.
        {
            let (xm, xp, zm, zp) = (
                view5(&out.xm, nr),
                view5(&out.xp, nr),
                view5(&out.zm, nr),
                view5(&out.zp, nr),
            );
            let low = &mut out.low[..nr];
            for i in 0..nr {
                let rho_min = fmin(fmin(xm[RHO][i], xp[RHO][i]), fmin(zm[RHO][i], zp[RHO][i]));
                let p_min = fmin(fmin(xm[P][i], xp[P][i]), fmin(zm[P][i], zp[P][i]));
                let finite = (xm[VR][i] + zp[VZ][i] + xp[X][i]).abs() < f64::INFINITY;
                low[i] = !(rho_min > 0.0 && p_min > 0.0 && finite);
            }
        }
        if let Some(mask) = self.mask {
            for (l, &m) in out.low.iter_mut().zip(&mask[j * nr..(j + 1) * nr]) {
                *l |= m != 0;
            }
        }
        for i in 0..nr {
            if out.low[i] {
                // Piecewise-constant states, keeping the hydrostatic pressure shift where positive.
                let cv: [f64; NV] = std::array::from_fn(|v| c[v][i]);
                let hyd = hg * cv[RHO];
                for v in 0..NV {
                    out.xm[v * nr + i] = cv[v];
                    out.xp[v * nr + i] = cv[v];
                    out.zm[v * nr + i] = cv[v];
                    out.zp[v * nr + i] = cv[v];
                }
                out.zm[P * nr + i] = cv[P] + hyd;
                if cv[P] - hyd > 0.0 {
                    out.zp[P * nr + i] = cv[P] - hyd;
                }
                out.pc[i] = cv[P];
            }
        }
        if rhs {
            self.r_fluxes(j, out);
        }
        out.low.iter().filter(|&&l| l).count() as u64
    }

    #[inline(always)]
    fn r_fluxes(&self, j: usize, out: &mut RowFaces) {
        let grid = self.grid;
        let nr = grid.nr;
        let nf = nr + 1;
        let gas = &self.gas;
        {
            let xm = view5(&out.xm, nr);
            let xp = view5(&out.xp, nr);
            let fr = split5(&mut out.fr, nf);
            let [f0, f1, f2, f3, f4] = fr;
            hllc_row(
                gas,
                xp.map(|s| &s[..nr - 1]),
                xm.map(|s| &s[1..]),
                [
                    &mut f0[1..nr],
                    &mut f1[1..nr],
                    &mut f2[1..nr],
                    &mut f3[1..nr],
                    &mut f4[1..nr],
                ],
            );
            // Axis (zero area) or left wall, and the outer wall: only a pressure.
            for f in [&mut *f0, &mut *f2, &mut *f3, &mut *f4] {
                f[0] = 0.0;
                f[nr] = 0.0;
            }
            f1[0] = if grid.cylindrical() {
                0.0
            } else {
                wall_pressure(
                    gas,
                    &[xm[RHO][0], -xm[VR][0], xm[VZ][0], xm[P][0], xm[X][0]],
                )
            };
            let e = nr - 1;
            f1[nr] = wall_pressure(gas, &[xp[RHO][e], xp[VR][e], xp[VZ][e], xp[P][e], xp[X][e]]);
        }
        if self.mask.is_some() {
            for f in 1..nr {
                if out.low[f - 1] || out.low[f] {
                    let l: [f64; NV] = std::array::from_fn(|v| out.xp[v * nr + f - 1]);
                    let r: [f64; NV] = std::array::from_fn(|v| out.xm[v * nr + f]);
                    if self.masked(j, f - 1) || self.masked(j, f) {
                        let flux = hll(gas, &l, &r);
                        for v in 0..NV {
                            out.fr[v * nf + f] = flux[v];
                        }
                    }
                }
            }
        }
        let fr = view5(&out.fr, nf);
        let rhs = split5(&mut out.rhs, nr);
        if grid.cylindrical() {
            let area = &grid.area[..nf];
            let iv = &grid.inv_vol[..nr];
            let pc = &out.pc[..nr];
            for (v, r) in rhs.into_iter().enumerate() {
                let f = fr[v];
                if v == VR {
                    // (1/r)∂(r(ρv²+p))/∂r − p/r, with p/r written as a flux difference so a
                    // uniform pressure gives exactly zero.
                    for i in 0..nr {
                        r[i] =
                            -(area[i + 1] * (f[i + 1] - pc[i]) - area[i] * (f[i] - pc[i])) * iv[i];
                    }
                } else {
                    for i in 0..nr {
                        r[i] = -(area[i + 1] * f[i + 1] - area[i] * f[i]) * iv[i];
                    }
                }
            }
        } else {
            let idr = 1.0 / grid.dr;
            for (v, r) in rhs.into_iter().enumerate() {
                let f = fr[v];
                for i in 0..nr {
                    r[i] = -(f[i + 1] - f[i]) * idr;
                }
            }
        }
    }

    /// z fluxes through the faces between rows `j` and `j + 1`.
    #[inline(always)]
    fn z_flux(&self, j: usize, lo: &[f64], hi: &[f64], g: &mut [f64]) {
        let nr = self.grid.nr;
        let gas = &self.gas;
        let lo5 = view5(lo, nr);
        let hi5 = view5(hi, nr);
        let [g0, g1, g2, g3, g4] = split5(g, nr);
        // Normal = z: states [ρ, v_z, v_r, p, X], fluxes [mass, m_z, m_r, E, ρX].
        hllc_row(
            gas,
            [lo5[RHO], lo5[VZ], lo5[VR], lo5[P], lo5[X]],
            [hi5[RHO], hi5[VZ], hi5[VR], hi5[P], hi5[X]],
            [g0, g2, g1, g3, g4],
        );
        if self.mask.is_some() {
            for i in 0..nr {
                if self.masked(j, i) || self.masked(j + 1, i) {
                    let l = [
                        lo[i],
                        lo[VZ * nr + i],
                        lo[VR * nr + i],
                        lo[P * nr + i],
                        lo[X * nr + i],
                    ];
                    let r = [
                        hi[i],
                        hi[VZ * nr + i],
                        hi[VR * nr + i],
                        hi[P * nr + i],
                        hi[X * nr + i],
                    ];
                    let f = hll(gas, &l, &r);
                    g[i] = f[0];
                    g[VR * nr + i] = f[2];
                    g[VZ * nr + i] = f[1];
                    g[P * nr + i] = f[3];
                    g[X * nr + i] = f[4];
                }
            }
        }
    }

    /// Flux through the bottom (`top == false`) or top wall from the adjacent face states.
    #[inline(always)]
    fn wall_z(&self, faces: &[f64], top: bool, g: &mut [f64]) {
        let nr = self.grid.nr;
        g.fill(0.0);
        let sign = if top { 1.0 } else { -1.0 };
        for i in 0..nr {
            let s = [
                faces[i],
                sign * faces[VZ * nr + i],
                faces[VR * nr + i],
                faces[P * nr + i],
                faces[X * nr + i],
            ];
            g[VZ * nr + i] = wall_pressure(&self.gas, &s);
        }
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn update_row(
        &self,
        j: usize,
        faces: &RowFaces,
        gb: &[f64],
        gt: &[f64],
        u_out: &mut [f64],
        w_out: &mut [f64],
        scratch: &mut [f64],
        result: &mut BandResult,
    ) {
        let grid = self.grid;
        let nr = grid.nr;
        let nc = nr + 2;
        let u = view5(&self.u[j * NV * nr..(j + 1) * NV * nr], nr);
        let dt = self.dt;
        let g = self.g;
        let idz = 1.0 / grid.dz;
        let idr = 1.0 / grid.dr;
        let gm1 = self.gas.gamma - 1.0;
        let gamma = self.gas.gamma;
        let rhs = view5(&faces.rhs, nr);
        let gb = view5(gb, nr);
        let gt = view5(gt, nr);
        let (gtm, gbm) = (gt[0], gb[0]);
        let un = split5(u_out, nr);
        let [wn0, wn1, wn2, wn3, wn4] = split5(w_out, nc);
        let (wn0, wn1, wn2, wn3, wn4) = (
            &mut wn0[1..=nr],
            &mut wn1[1..=nr],
            &mut wn2[1..=nr],
            &mut wn3[1..=nr],
            &mut wn4[1..=nr],
        );
        let mut rate = result.rate;
        let mut any_bad = false;
        let rates = &mut scratch[..nr];
        // Conservative update, one variable at a time (the sources need ρ and the mass fluxes).
        let mut un = un;
        for v in [0, 1, 3, 4] {
            let (u, un, rhs, gt, gb) = (u[v], &mut *un[v], rhs[v], gt[v], gb[v]);
            if v == 3 {
                let (gt0, gb0) = (gtm, gbm);
                for i in 0..nr {
                    let div = rhs[i] - (gt[i] - gb[i]) * idz;
                    un[i] = u[i] + dt * (div - g * 0.5 * (gt0[i] + gb0[i]));
                }
            } else {
                for i in 0..nr {
                    un[i] = u[i] + dt * (rhs[i] - (gt[i] - gb[i]) * idz);
                }
            }
        }
        {
            let [un0, _, un2, ..] = &mut un;
            let (rho0, rho1, un2) = (u[0], &**un0, &mut **un2);
            let (u2, rhs2, gt2, gb2) = (u[2], rhs[2], gt[2], gb[2]);
            for i in 0..nr {
                let div = rhs2[i] - (gt2[i] - gb2[i]) * idz;
                un2[i] = u2[i] + dt * (div - g * 0.5 * (rho0[i] + rho1[i]));
            }
        }
        for i in 0..nr {
            let (rho1, mr, mz, e, s) = (un[0][i], un[1][i], un[2][i], un[3][i], un[4][i]);
            let inv = 1.0 / rho1;
            let vr = mr * inv;
            let vz = mz * inv;
            let p = gm1 * (e - 0.5 * (mr * vr + mz * vz));
            let x = s * inv;
            wn0[i] = rho1;
            wn1[i] = vr;
            wn2[i] = vz;
            wn3[i] = p;
            wn4[i] = x;
            let ok = rho1 > 0.0 && p > 0.0 && (vr + vz + x + p + rho1).abs() < f64::INFINITY;
            any_bad |= !ok;
            let c = (gamma * p.max(0.0) * inv).sqrt();
            rates[i] = (vr.abs() + c) * idr + (vz.abs() + c) * idz;
        }
        // The max-reduction in its own loop, so that the update loop above vectorises, with four
        // independent lanes (max is exact, so the result does not depend on the order).
        let mut lanes = [rate; 4];
        let chunks = rates.chunks_exact(4);
        for &r in chunks.remainder() {
            rate = if r > rate { r } else { rate };
        }
        for ch in chunks {
            for k in 0..4 {
                lanes[k] = if ch[k] > lanes[k] { ch[k] } else { lanes[k] };
            }
        }
        for l in lanes {
            rate = if l > rate { l } else { rate };
        }
        if any_bad {
            for i in 0..nr {
                let (rho1, p) = (wn0[i], wn3[i]);
                let ok = rho1 > 0.0
                    && p > 0.0
                    && (wn1[i] + wn2[i] + wn4[i] + p + rho1).abs() < f64::INFINITY;
                if !ok {
                    result.bad.push(j * nr + i);
                }
            }
        }
        result.rate = rate;
        fill_ghost_columns(w_out, nc);
    }
}

/// Neumaier-compensated sum in a fixed order.
pub(crate) fn neumaier(values: impl IntoIterator<Item = f64>) -> f64 {
    let mut sum = 0.0f64;
    let mut comp = 0.0f64;
    for v in values {
        let t = sum + v;
        if sum.abs() >= v.abs() {
            comp += (sum - t) + v;
        } else {
            comp += (v - t) + sum;
        }
        sum = t;
    }
    sum + comp
}

/// Integrals of the current state.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Totals {
    pub mass: f64,
    pub energy: f64,
    pub kinetic: f64,
    pub heavy_mass: f64,
    pub min_density: f64,
    pub min_pressure: f64,
    pub max_mach: f64,
    pub max_speed: f64,
}

impl Solver {
    /// Mass, total energy (internal + kinetic + gravitational ρ g z) and extremes, summed in a
    /// fixed order.
    pub fn totals(&self) -> Totals {
        let grid = &self.grid;
        let (nr, nz) = (grid.nr, grid.nz);
        let nc = nr + 2;
        let mut mass = Vec::with_capacity(nr * nz);
        let mut energy = Vec::with_capacity(nr * nz);
        let mut kinetic = Vec::with_capacity(nr * nz);
        let mut heavy = Vec::with_capacity(nr * nz);
        let (mut min_density, mut min_pressure) = (f64::INFINITY, f64::INFINITY);
        let (mut max_mach, mut max_speed) = (0.0f64, 0.0f64);
        for j in 0..nz {
            let u = &self.u[j * NV * nr..];
            let w = &self.w[(j + 1) * NV * nc..];
            for i in 0..nr {
                let vol = grid.cell_volume[i];
                let rho = u[i];
                let ke = 0.5 * (u[nr + i] * u[nr + i] + u[2 * nr + i] * u[2 * nr + i]) / rho;
                mass.push(rho * vol);
                energy.push((u[3 * nr + i] + rho * self.g * grid.z[j]) * vol);
                kinetic.push(ke * vol);
                heavy.push(u[4 * nr + i] * vol);
                let p = w[P * nc + i + 1];
                min_density = min_density.min(rho);
                min_pressure = min_pressure.min(p);
                let speed = w[VR * nc + i + 1].hypot(w[VZ * nc + i + 1]);
                max_speed = max_speed.max(speed);
                max_mach = max_mach.max(speed / self.gas.sound_speed(rho, p));
            }
        }
        Totals {
            mass: neumaier(mass),
            energy: neumaier(energy),
            kinetic: neumaier(kinetic),
            heavy_mass: neumaier(heavy),
            min_density,
            min_pressure,
            max_mach,
            max_speed,
        }
    }

    /// Primitive variable `v` of interior cell (j, i).
    #[inline]
    pub fn prim(&self, v: usize, j: usize, i: usize) -> f64 {
        let nc = self.grid.nr + 2;
        self.w[(j + 1) * NV * nc + v * nc + i + 1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Geometry;

    /// Two slabs flying apart at Mach 50 into a near-vacuum: the second-order update would make
    /// density or pressure negative; the fallback keeps both positive, conserves mass, and stays
    /// local (cells far from the gap keep the high-order update).
    #[test]
    fn positivity_fallback_on_a_near_vacuum_rarefaction() {
        for geometry in [Geometry::Planar, Geometry::Cylindrical] {
            let (nr, nz) = (64, 8);
            let grid = Grid::new(geometry, nr, nz, 1.0, 0.125);
            let n = nr * nz;
            let rho = vec![1.0; n];
            let p = vec![1e-8; n];
            let x = vec![0.5; n];
            let vz = vec![0.0; n];
            let vr: Vec<f64> = (0..n)
                .map(|c| if c % nr < nr / 2 { -2.0 } else { 2.0 })
                .collect();
            let mut solver = Solver::new(grid, 1.4, 1e-9, 0.8, [&rho, &vr, &vz, &p, &x]);
            let m0 = solver.totals().mass;
            let mut t = 0.0;
            while t < 0.3 {
                t += solver.advance(0.3 - t).expect("positivity kept");
                let totals = solver.totals();
                assert!(
                    totals.min_density > 0.0 && totals.min_pressure > 0.0,
                    "{geometry:?} t = {t}"
                );
                assert!(((totals.mass - m0) / m0).abs() < 1e-12, "{geometry:?} mass");
            }
            assert!(
                solver.fallback_cells > 0,
                "{geometry:?}: the fallback was not exercised"
            );
            println!(
                "{geometry:?}: {} fallback cell-steps, {} retries",
                solver.fallback_cells, solver.retries
            );
            let cell_steps = (nr * nz) as u64 * solver.steps;
            assert!(
                solver.fallback_cells * 4 < cell_steps,
                "{geometry:?}: fallback not local ({} of {cell_steps})",
                solver.fallback_cells
            );
        }
    }

    /// With a Courant number far beyond stability the update goes negative: the step is redone
    /// with HLL and first-order states near the bad cells and then with halved time steps, and
    /// still ends positive and conservative.
    #[test]
    fn failed_updates_are_redone_with_smaller_steps() {
        let (nr, nz) = (32, 8);
        let grid = Grid::new(Geometry::Planar, nr, nz, 1.0, 0.25);
        let n = nr * nz;
        let rho: Vec<f64> = (0..n)
            .map(|c| if c % nr < nr / 2 { 1.0 } else { 0.01 })
            .collect();
        let p: Vec<f64> = (0..n)
            .map(|c| if c % nr < nr / 2 { 1.0 } else { 1e-3 })
            .collect();
        let zero = vec![0.0; n];
        let x = vec![1.0; n];
        let mut solver = Solver::new(grid, 1.4, 1e-9, 6.0, [&rho, &zero, &zero, &p, &x]);
        let m0 = solver.totals().mass;
        let mut t = 0.0;
        while t < 0.05 {
            t += solver.advance(0.05 - t).expect("recovers by halving");
            let totals = solver.totals();
            assert!(
                totals.min_density > 0.0 && totals.min_pressure > 0.0,
                "t = {t}"
            );
            assert!(((totals.mass - m0) / m0).abs() < 1e-12);
        }
        assert!(solver.retries > 0, "the redo path was not exercised");
    }
}
