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
use crate::riemann::{Gas, hll, hllc, wall_pressure};

/// Number of variables.
pub(crate) const NV: usize = 5;
const RHO: usize = 0;
const VR: usize = 1;
const VZ: usize = 2;
const P: usize = 3;
const X: usize = 4;

/// Monotonised-central limiter of two one-sided differences.
#[inline(always)]
fn mc(dl: f64, dr: f64) -> f64 {
    if dl * dr <= 0.0 {
        0.0
    } else {
        let m = (2.0 * dl.abs())
            .min(2.0 * dr.abs())
            .min(0.5 * (dl + dr).abs());
        m.copysign(dl)
    }
}

/// Why a time step could not be taken.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepFailure {
    pub dt: f64,
}

/// Face states and fluxes of one row.
struct RowFaces {
    xm: Vec<f64>,
    xp: Vec<f64>,
    zm: Vec<f64>,
    zp: Vec<f64>,
    fr: Vec<f64>,
    rhs: Vec<f64>,
    pc: Vec<f64>,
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
        }
    }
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
    /// Cell-steps that used the low-order fallback.
    pub fallback_cells: u64,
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
            let (rate, bad) = self.try_step(dt);
            if bad.is_empty() {
                std::mem::swap(&mut self.u, &mut self.u_new);
                std::mem::swap(&mut self.w, &mut self.w_new);
                self.rate = rate;
                self.steps += 1;
                if self.masked {
                    self.fallback_cells += self.mask.iter().filter(|&&m| m != 0).count() as u64;
                }
                return Ok(dt);
            }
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

    /// One step of size `dt` into the `*_new` buffers: the largest wave rate of the new state and
    /// the cells (j·nr + i) whose density or pressure would not be positive and finite.
    fn try_step(&mut self, dt: f64) -> (f64, Vec<usize>) {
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
        let bad: Vec<usize> = results.into_iter().flat_map(|r| r.bad).collect();
        fill_ghost_rows(&mut w_new, nr, nz, 0.5 * self.g * self.grid.dz);
        self.u_new = u_new;
        self.w_new = w_new;
        (rate, bad)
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
    fn band(&self, j0: usize, j1: usize, u_out: &mut [f64], w_out: &mut [f64]) -> BandResult {
        let nr = self.grid.nr;
        let nz = self.grid.nz;
        let nc = nr + 2;
        let mut cur = RowFaces::new(nr);
        let mut next = RowFaces::new(nr);
        let mut g_below = vec![0.0; NV * nr];
        let mut g_above = vec![0.0; NV * nr];
        let mut result = BandResult {
            rate: 0.0,
            bad: Vec::new(),
        };
        if j0 == 0 {
            self.predict_row(0, &mut cur, true);
            self.wall_z(&cur.zm, false, &mut g_below);
        } else {
            self.predict_row(j0 - 1, &mut next, false);
            self.predict_row(j0, &mut cur, true);
            self.z_flux(j0 - 1, &next.zp, &cur.zm, &mut g_below);
        }
        for j in j0..j1 {
            if j + 1 < nz {
                self.predict_row(j + 1, &mut next, j + 1 < j1);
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
    /// the r part of the update (flux divergence and geometric source).
    fn predict_row(&self, j: usize, out: &mut RowFaces, rhs: bool) {
        let grid = self.grid;
        let nr = grid.nr;
        let nc = nr + 2;
        let wrow = NV * nc;
        let wc = &self.w[(j + 1) * wrow..(j + 2) * wrow];
        let wb = &self.w[j * wrow..(j + 1) * wrow];
        let wt = &self.w[(j + 2) * wrow..(j + 3) * wrow];
        let dt = self.dt;
        let a = 0.5 * dt / grid.dr;
        let b = 0.5 * dt / grid.dz;
        let hg = 0.5 * self.g * grid.dz;
        let gamma = self.gas.gamma;
        let cyl = grid.cylindrical();
        for i in 0..nr {
            let ig = i + 1;
            let c: [f64; NV] = std::array::from_fn(|v| wc[v * nc + ig]);
            let hyd = hg * c[RHO];
            let mut good = !self.masked(j, i);
            if good {
                let mut sr = [0.0; NV];
                let mut sz = [0.0; NV];
                for v in 0..NV {
                    sr[v] = mc(c[v] - wc[v * nc + ig - 1], wc[v * nc + ig + 1] - c[v]);
                }
                for v in [RHO, VR, VZ, X] {
                    sz[v] = mc(c[v] - wb[v * nc + ig], wt[v * nc + ig] - c[v]);
                }
                // Pressure slope relative to the discrete hydrostatic profile: zero at rest.
                let (rb, rt) = (wb[ig], wt[ig]);
                sz[P] = mc(
                    (c[P] - wb[P * nc + ig]) + hg * (rb + c[RHO]),
                    (wt[P * nc + ig] - c[P]) + hg * (c[RHO] + rt),
                );
                let dpz = sz[P] - 2.0 * hyd;
                let [rho, vr, vz, p, x] = c;
                let inv_rho = 1.0 / rho;
                let geo = if cyl { 0.5 * dt * vr / grid.r[i] } else { 0.0 };
                let h = [
                    rho - a * (vr * sr[RHO] + rho * sr[VR])
                        - b * (vz * sz[RHO] + rho * sz[VZ])
                        - geo * rho,
                    vr - a * (vr * sr[VR] + sr[P] * inv_rho) - b * (vz * sz[VR]),
                    vz - a * (vr * sr[VZ]) - b * (vz * sz[VZ] + sz[P] * inv_rho),
                    p - a * (vr * sr[P] + gamma * p * sr[VR])
                        - b * (vz * dpz + gamma * p * sz[VZ])
                        - geo * gamma * p,
                    x - a * vr * sr[X] - b * vz * sz[X],
                ];
                let rho_min = (h[RHO] - 0.5 * sr[RHO].abs()).min(h[RHO] - 0.5 * sz[RHO].abs());
                let p_min = (h[P] - 0.5 * sr[P].abs()).min(h[P] - 0.5 * dpz.abs());
                if rho_min > 0.0 && p_min > 0.0 && (h[VR] + h[VZ] + h[X]).is_finite() {
                    for v in 0..NV {
                        out.xm[v * nr + i] = h[v] - 0.5 * sr[v];
                        out.xp[v * nr + i] = h[v] + 0.5 * sr[v];
                    }
                    for v in [RHO, VR, VZ, X] {
                        out.zm[v * nr + i] = h[v] - 0.5 * sz[v];
                        out.zp[v * nr + i] = h[v] + 0.5 * sz[v];
                    }
                    out.zm[P * nr + i] = h[P] - 0.5 * dpz;
                    out.zp[P * nr + i] = h[P] + 0.5 * dpz;
                    out.pc[i] = h[P];
                } else {
                    good = false;
                }
            }
            if !good {
                // Piecewise-constant states, keeping the hydrostatic pressure shift where positive.
                for v in 0..NV {
                    out.xm[v * nr + i] = c[v];
                    out.xp[v * nr + i] = c[v];
                    out.zm[v * nr + i] = c[v];
                    out.zp[v * nr + i] = c[v];
                }
                out.zm[P * nr + i] = c[P] + hyd;
                if c[P] - hyd > 0.0 {
                    out.zp[P * nr + i] = c[P] - hyd;
                }
                out.pc[i] = c[P];
            }
        }
        if rhs {
            self.r_fluxes(j, out);
        }
    }

    fn r_fluxes(&self, j: usize, out: &mut RowFaces) {
        let grid = self.grid;
        let nr = grid.nr;
        let gas = &self.gas;
        let fr = &mut out.fr;
        let nf = nr + 1;
        // Axis (zero area) or left wall.
        for v in 0..NV {
            fr[v * nf] = 0.0;
            fr[v * nf + nr] = 0.0;
        }
        if !grid.cylindrical() {
            let s: [f64; NV] = std::array::from_fn(|v| out.xm[v * nr]);
            fr[VR * nf] = wall_pressure(gas, &[s[RHO], -s[VR], s[VZ], s[P], s[X]]);
        }
        let s: [f64; NV] = std::array::from_fn(|v| out.xp[v * nr + nr - 1]);
        fr[VR * nf + nr] = wall_pressure(gas, &s);
        for f in 1..nr {
            let l: [f64; NV] = std::array::from_fn(|v| out.xp[v * nr + f - 1]);
            let r: [f64; NV] = std::array::from_fn(|v| out.xm[v * nr + f]);
            let flux = if self.mask.is_some() && (self.masked(j, f - 1) || self.masked(j, f)) {
                hll(gas, &l, &r)
            } else {
                hllc(gas, &l, &r)
            };
            for v in 0..NV {
                fr[v * nf + f] = flux[v];
            }
        }
        let rhs = &mut out.rhs;
        if grid.cylindrical() {
            for i in 0..nr {
                let (al, ar) = (grid.area[i], grid.area[i + 1]);
                let iv = grid.inv_vol[i];
                for v in 0..NV {
                    let (fl, fr_) = (fr[v * nf + i], fr[v * nf + i + 1]);
                    rhs[v * nr + i] = if v == VR {
                        // (1/r)∂(r(ρv²+p))/∂r − p/r, with p/r written as a flux difference so a
                        // uniform pressure gives exactly zero.
                        let pc = out.pc[i];
                        -(ar * (fr_ - pc) - al * (fl - pc)) * iv
                    } else {
                        -(ar * fr_ - al * fl) * iv
                    };
                }
            }
        } else {
            let idr = 1.0 / grid.dr;
            for v in 0..NV {
                for i in 0..nr {
                    rhs[v * nr + i] = -(fr[v * nf + i + 1] - fr[v * nf + i]) * idr;
                }
            }
        }
    }

    /// z fluxes through the faces between rows `j` and `j + 1`.
    fn z_flux(&self, j: usize, lo: &[f64], hi: &[f64], g: &mut [f64]) {
        let nr = self.grid.nr;
        let gas = &self.gas;
        for i in 0..nr {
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
            let f = if self.mask.is_some() && (self.masked(j, i) || self.masked(j + 1, i)) {
                hll(gas, &l, &r)
            } else {
                hllc(gas, &l, &r)
            };
            g[i] = f[0];
            g[VR * nr + i] = f[2];
            g[VZ * nr + i] = f[1];
            g[P * nr + i] = f[3];
            g[X * nr + i] = f[4];
        }
    }

    /// Flux through the bottom (`top == false`) or top wall from the adjacent face states.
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

    #[allow(clippy::too_many_arguments)]
    fn update_row(
        &self,
        j: usize,
        faces: &RowFaces,
        gb: &[f64],
        gt: &[f64],
        u_out: &mut [f64],
        w_out: &mut [f64],
        result: &mut BandResult,
    ) {
        let grid = self.grid;
        let nr = grid.nr;
        let nc = nr + 2;
        let u = &self.u[j * NV * nr..(j + 1) * NV * nr];
        let dt = self.dt;
        let g = self.g;
        let idz = 1.0 / grid.dz;
        let idr = 1.0 / grid.dr;
        let gm1 = self.gas.gamma - 1.0;
        let rhs = &faces.rhs;
        let mut rate = result.rate;
        for i in 0..nr {
            let k = |v: usize| v * nr + i;
            let rho0 = u[k(0)];
            let rho1 = rho0 + dt * (rhs[k(0)] - (gt[k(0)] - gb[k(0)]) * idz);
            let mr = u[k(1)] + dt * (rhs[k(1)] - (gt[k(1)] - gb[k(1)]) * idz);
            let mz =
                u[k(2)] + dt * (rhs[k(2)] - (gt[k(2)] - gb[k(2)]) * idz - g * 0.5 * (rho0 + rho1));
            let e = u[k(3)]
                + dt * (rhs[k(3)] - (gt[k(3)] - gb[k(3)]) * idz - g * 0.5 * (gt[k(0)] + gb[k(0)]));
            let s = u[k(4)] + dt * (rhs[k(4)] - (gt[k(4)] - gb[k(4)]) * idz);
            u_out[k(0)] = rho1;
            u_out[k(1)] = mr;
            u_out[k(2)] = mz;
            u_out[k(3)] = e;
            u_out[k(4)] = s;
            let inv = 1.0 / rho1;
            let vr = mr * inv;
            let vz = mz * inv;
            let p = gm1 * (e - 0.5 * (mr * vr + mz * vz));
            let x = s * inv;
            let ig = i + 1;
            w_out[ig] = rho1;
            w_out[VR * nc + ig] = vr;
            w_out[VZ * nc + ig] = vz;
            w_out[P * nc + ig] = p;
            w_out[X * nc + ig] = x;
            if rho1 > 0.0 && p > 0.0 && (vr + vz + x + p + rho1).is_finite() {
                let c = (self.gas.gamma * p * inv).sqrt();
                rate = rate.max((vr.abs() + c) * idr + (vz.abs() + c) * idz);
            } else {
                result.bad.push(j * nr + i);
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
