//! Voxelising a perturbed frame on its grid.
//!
//! ## Design
//! A voxel is the mean of `supersample³` samples of [`FramePerturbation::density`] on a regular
//! sub-grid, so the deformation and noise fields are sums of plane waves evaluated on a tensor
//! grid of points. Their modes are separable: with `X_m(x) = e^{i k_x x}`, `Y_m(y) = e^{i k_y y}`
//! and `Z_m(z) = e^{i (k_z z + φ)}` tabulated once per axis (`modes × supersample × (nx + ny + nz)`
//! `sin_cos` calls in all), `cos(k_m·p + φ_m) = Re(X_m(x) · Y_m(y) Z_m(z))`: one complex product
//! per mode and (y, z) sample row, then two products per sample, in place of a `cos` per mode and
//! sample. This is the angle-addition identity, exact up to rounding (a few ulp of each mode's
//! value; the direct argument `k·p + φ` itself carries rounding of order `|k·p|·ε`), and the
//! modes are summed in the point evaluator's order. Everything else a sample needs (spheres, the
//! walls, the window, the displaced profile lookup) is the point evaluator's own code
//! (`FramePerturbation::compose`), with the radius `hypot(x, y)` of each sub-sample column
//! located on the profile once for all z, and the profile's z weights once per sample row; so
//! identity and sphere-only perturbations give the same bits as averaging `density` directly, and
//! the other variants agree to rounding (the `grid_matches_point_evaluation_for_every_variant`
//! test in `tests/materialize.rs` checks both).
//!
//! Under a global support every voxel is recomputed, so no base volume is built first.
//!
//! y rows are voxelised in parallel; each voxel depends only on its own samples, so results are
//! bit-identical whatever the thread count. Extra memory: the phase tables,
//! `16·modes·(supersample·(nx + ny + nz) + 8)` bytes, and about `32·supersample²·nx` bytes per
//! worker.

use ndarray::{Array3, ArrayViewMut1, Axis};
use rayon::prelude::*;

use super::{Ball, FramePerturbation, Mode, Support};
use crate::error::VolumeError;
use crate::lift::{LiftedSequence, ProfileView, Radial};

/// Voxelises frame `t` with its perturbation from `perts` (matched by `frame`; identity when
/// absent). Voxels that no support touches equal [`LiftedSequence::materialize`] exactly; touched
/// voxels average `supersample³` samples of [`FramePerturbation::density`] (evaluated with
/// separable phase tables, equal to the point evaluation up to rounding).
///
/// # Errors
/// A frame index out of range.
pub fn materialize_perturbed(
    seq: &LiftedSequence,
    perts: &[FramePerturbation],
    t: usize,
) -> Result<Array3<f32>, VolumeError> {
    seq.check_frame(t)?;
    let Some(pert) = perts
        .iter()
        .find(|p| p.frame == t)
        .filter(|p| !p.is_identity())
    else {
        return Ok(seq.materialize(t));
    };
    let base = seq.profile(t);
    let g = seq.grid;
    let s = seq.supersample;
    let balls = pert.support_balls();
    let global = pert.support() == Support::Global;
    // Every voxel is recomputed under a global support: no base volume to start from.
    let mut vol = if global {
        Array3::zeros(g.shape())
    } else {
        seq.materialize(t)
    };
    let xs = subsamples(g.nx, s, g.dx, |i| g.x_centre(i));
    let ys = subsamples(g.ny, s, g.dy, |j| g.y_centre(j));
    let zs = subsamples(g.nz, s, g.dz, |k| g.z_centre(k));
    let v = Voxeliser {
        pert,
        base,
        deformation: pert
            .deformation
            .as_ref()
            .map(|d| ModeField::new(&d.modes, |m| m.amplitude, [&xs, &ys, &zs])),
        // Unit amplitudes: `1·c` is exactly `c`, the point evaluator's plain sum.
        noise: pert
            .noise
            .as_ref()
            .map(|n| ModeField::new(&n.modes, |_| [1.0], [&xs, &ys, &zs])),
        balls,
        global,
        supersample: s,
        xs: &xs,
        ys: &ys,
        zs: &zs,
    };
    // By y rows (`rows` is `[z, x]`): a column's radii are computed once for all z.
    vol.axis_iter_mut(Axis(1))
        .into_par_iter()
        .enumerate()
        .for_each_init(
            || Scratch::new(g.nx, s),
            |sc, (j, mut rows)| {
                let mut columns_ready = false;
                for (k, row) in rows.outer_iter_mut().enumerate() {
                    if v.touch(sc, j, k) {
                        if !columns_ready {
                            v.columns(sc, j);
                            columns_ready = true;
                        }
                        v.voxelise(sc, j, k, row);
                    }
                }
            },
        );
    Ok(vol)
}

/// Everything a worker needs to voxelise rows of one perturbed frame.
struct Voxeliser<'a> {
    pert: &'a FramePerturbation,
    base: ProfileView<'a>,
    deformation: Option<ModeField<3>>,
    noise: Option<ModeField<1>>,
    balls: Vec<Ball>,
    global: bool,
    supersample: usize,
    /// Sub-sample coordinates per axis (`i·supersample + a`).
    xs: &'a [f64],
    ys: &'a [f64],
    zs: &'a [f64],
}

impl Voxeliser<'_> {
    /// Marks the voxels of row `(j, k)` that a support touches; false when none is.
    fn touch(&self, sc: &mut Scratch, j: usize, k: usize) -> bool {
        let g = &self.base.grid;
        let (yc, zc) = (g.y_centre(j), g.z_centre(k));
        let half = [g.dx / 2.0, g.dy / 2.0, g.dz / 2.0];
        sc.touched.clear();
        sc.touched.extend((0..g.nx).map(|i| {
            self.global
                || self
                    .balls
                    .iter()
                    .any(|b| box_touches(b, [g.x_centre(i), yc, zc], half))
        }));
        sc.touched.contains(&true)
    }

    /// Radii of the sub-sample columns of y row `j` and where they fall on the profile.
    fn columns(&self, sc: &mut Scratch, j: usize) {
        let (w, s) = (self.xs.len(), self.supersample);
        for by in 0..s {
            let y = self.ys[j * s + by];
            for ((r, at), &x) in sc.radius[by * w..(by + 1) * w]
                .iter_mut()
                .zip(&mut sc.at[by * w..(by + 1) * w])
                .zip(self.xs)
            {
                *r = x.hypot(y);
                *at = self.base.radial(*r);
            }
        }
    }

    /// The touched voxels of row `(j, k)` into `row` (after [`Voxeliser::touch`] and
    /// [`Voxeliser::columns`]).
    fn voxelise(&self, sc: &mut Scratch, j: usize, k: usize, mut row: ArrayViewMut1<'_, f32>) {
        let (w, s) = (self.xs.len(), self.supersample);
        let i_lo = sc.touched.iter().position(|&v| v).unwrap_or(0);
        let i_hi = sc.touched.iter().rposition(|&v| v).map_or(i_lo, |i| i + 1);
        // Sub-samples lo..hi cover the voxels i_lo..i_hi.
        let (lo, hi) = (i_lo * s, i_hi * s);
        let acc = &mut sc.acc[i_lo..i_hi];
        acc.fill(0.0);
        // Samples in the point evaluator's order: z, then y, then x within a voxel.
        for cz in 0..s {
            let iz = k * s + cz;
            let z = self.zs[iz];
            let zw = self.base.z_weights(z);
            for by in 0..s {
                let iy = j * s + by;
                let y = self.ys[iy];
                if let Some(f) = &self.deformation {
                    f.row::<4>(iy, iz, lo..hi, &mut sc.phase, &mut sc.u);
                }
                if let Some(f) = &self.noise {
                    f.row::<8>(iy, iz, lo..hi, &mut sc.phase, &mut sc.n);
                }
                let radius = &sc.radius[by * w + lo..by * w + hi];
                let at = &sc.at[by * w + lo..by * w + hi];
                for (vi, a) in acc.iter_mut().enumerate() {
                    for ax in 0..s {
                        let o = vi * s + ax;
                        *a += self.pert.compose(
                            &self.base,
                            [self.xs[lo + o], y, z],
                            (radius[o], at[o]),
                            zw,
                            |_| [sc.u[0][o], sc.u[1][o], sc.u[2][o]],
                            |_| sc.n[0][o],
                        );
                    }
                }
            }
        }
        let norm = 1.0 / (s * s * s) as f64;
        for (i, &a) in (i_lo..i_hi).zip(acc.iter()) {
            if sc.touched[i] {
                row[i] = (a * norm) as f32;
            }
        }
    }
}

/// Sub-sample coordinates along one axis: sample `a` of cell `i` at
/// `centre(i) + ((a + 0.5)/s − 0.5)·d`, in order `i·s + a`.
fn subsamples(n: usize, s: usize, d: f64, centre: impl Fn(usize) -> f64) -> Vec<f64> {
    (0..n)
        .flat_map(|i| {
            let c = centre(i);
            (0..s).map(move |a| c + ((a as f64 + 0.5) / s as f64 - 0.5) * d)
        })
        .collect()
}

/// True when the voxel box of centre `c` and half-sizes `half` meets the ball.
fn box_touches(b: &Ball, c: [f64; 3], half: [f64; 3]) -> bool {
    let d2: f64 = (0..3)
        .map(|a| ((b.centre[a] - c[a]).abs() - half[a]).max(0.0).powi(2))
        .sum();
    d2 <= b.radius * b.radius
}

/// Widest block of samples that [`ModeField::row`] holds in registers.
const MAX_BLOCK: usize = 8;

/// `cos` and `sin` of one phase per mode and coordinate, `[mode · stride + i]`; each mode's row
/// is padded with [`MAX_BLOCK`] zero phases so that a block may run past the last coordinate.
struct PhaseTable {
    cos: Vec<f64>,
    sin: Vec<f64>,
    stride: usize,
}

impl PhaseTable {
    fn new(modes: &[Mode], coords: &[f64], pad: usize, phase: impl Fn(&Mode, f64) -> f64) -> Self {
        let stride = coords.len() + pad;
        let n = modes.len() * stride;
        let (mut cos, mut sin) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for m in modes {
            for &c in coords {
                let (sv, cv) = phase(m, c).sin_cos();
                cos.push(cv);
                sin.push(sv);
            }
            cos.extend(std::iter::repeat_n(1.0, pad));
            sin.extend(std::iter::repeat_n(0.0, pad));
        }
        Self { cos, sin, stride }
    }

    /// `(cos, sin)` of mode `m` at coordinate `i`.
    #[inline]
    fn at(&self, m: usize, i: usize) -> (f64, f64) {
        let o = m * self.stride + i;
        (self.cos[o], self.sin[o])
    }

    /// `B` consecutive `cos` and `sin` of mode `m` from coordinate `i` (into the padding).
    #[inline]
    fn block<const B: usize>(&self, m: usize, i: usize) -> (&[f64; B], &[f64; B]) {
        let o = m * self.stride + i;
        let cos = self.cos[o..o + B].try_into().expect("B values");
        let sin = self.sin[o..o + B].try_into().expect("B values");
        (cos, sin)
    }
}

/// `Σ_m a_m cos(k_m·p + φ_m)` (`C` components per amplitude) on the sub-sample grid.
struct ModeField<const C: usize> {
    amplitudes: Vec<[f64; C]>,
    x: PhaseTable,
    y: PhaseTable,
    /// Carries the phases φ_m.
    z: PhaseTable,
}

impl<const C: usize> ModeField<C> {
    fn new(
        modes: &[Mode],
        amplitude: impl Fn(&Mode) -> [f64; C],
        [xs, ys, zs]: [&[f64]; 3],
    ) -> Self {
        Self {
            amplitudes: modes.iter().map(amplitude).collect(),
            x: PhaseTable::new(modes, xs, MAX_BLOCK, |m, x| m.k[0] * x),
            y: PhaseTable::new(modes, ys, 0, |m, y| m.k[1] * y),
            z: PhaseTable::new(modes, zs, 0, |m, z| m.k[2] * z + m.phase),
        }
    }

    /// The field at the x samples `cols` of sample row `(iy, iz)` into `out[c][0..cols.len()]`,
    /// using `phase` as scratch. Blocks of `B ≤ MAX_BLOCK` samples stay in registers while the
    /// modes are added, in order, as the point evaluator adds them.
    fn row<const B: usize>(
        &self,
        iy: usize,
        iz: usize,
        cols: std::ops::Range<usize>,
        phase: &mut Vec<(f64, f64)>,
        out: &mut [Vec<f64>; C],
    ) {
        const { assert!(B <= MAX_BLOCK) };
        // Y·Z for this row: e^{i (k_y y + k_z z + φ)}.
        phase.clear();
        phase.extend((0..self.amplitudes.len()).map(|m| {
            let ((yc, ys), (zc, zs)) = (self.y.at(m, iy), self.z.at(m, iz));
            (yc * zc - ys * zs, ys * zc + yc * zs)
        }));
        for start in cols.clone().step_by(B) {
            let mut acc = [[0.0; B]; C];
            for (m, (&(pr, pi), a)) in phase.iter().zip(&self.amplitudes).enumerate() {
                let (xc, xs) = self.x.block::<B>(m, start);
                for l in 0..B {
                    let c = xc[l] * pr - xs[l] * pi;
                    for (acc, &am) in acc.iter_mut().zip(a) {
                        acc[l] += am * c;
                    }
                }
            }
            let (o, n) = (start - cols.start, B.min(cols.end - start));
            for (out, acc) in out.iter_mut().zip(&acc) {
                if n == B {
                    // A fixed length, so moves rather than a call to `memmove`.
                    out[o..o + B].copy_from_slice(acc);
                } else {
                    out[o..o + n].copy_from_slice(&acc[..n]);
                }
            }
        }
    }
}

/// One worker's buffers, sized for a full row of sub-samples.
struct Scratch {
    /// Which voxels of the current row a support touches.
    touched: Vec<bool>,
    /// Column radii `[by][x sample]` of the current y row, and where they fall on the profile.
    radius: Vec<f64>,
    at: Vec<Radial>,
    /// Per-voxel sample sums of the current row.
    acc: Vec<f64>,
    /// Row phases per mode.
    phase: Vec<(f64, f64)>,
    /// Deformation mode sums per component.
    u: [Vec<f64>; 3],
    /// Noise mode sums.
    n: [Vec<f64>; 1],
}

impl Scratch {
    fn new(nx: usize, s: usize) -> Self {
        let w = nx * s;
        Self {
            touched: Vec::with_capacity(nx),
            radius: vec![0.0; s * w],
            at: vec![Radial::Outside; s * w],
            acc: vec![0.0; nx],
            phase: Vec::new(),
            u: std::array::from_fn(|_| vec![0.0; w]),
            n: [vec![0.0; w]],
        }
    }
}
