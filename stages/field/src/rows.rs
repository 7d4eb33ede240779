//! Row-sparse ("lazy") Adam for latent codes: training steps only the rows of the sequences a
//! batch saw.
//!
//! Every latent parameter of a model has one row per sequence along its first axis. Burn's Adam
//! steps a whole tensor, so with dense Adam every sequence's codes get a gradient (zero for the
//! sequences a batch did not see), and their moments and values are updated every iteration:
//! the cost of an iteration grows with the number of training sequences although a batch holds
//! a few frames. Here the codes live on the host, a batch's rows are gathered into a module of
//! their own, and after the backward pass only those rows are stepped, each with its own step
//! count (Adam's bias corrections count the row's own steps). The arithmetic of a step is
//! burn's Adam's (same constants, same order of operations, in `f32`).
//!
//! This changes the optimiser's dynamics: under dense Adam a row's momentum keeps moving it on
//! iterations that do not see it. It is chosen (or not) by `physics.latent_updates`.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::prelude::*;

use crate::FieldError;
use crate::model::{param, to_vec};

const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;
const EPSILON: f32 = 1e-5;

/// One latent parameter on the host: values, Adam's moments and each row's step count.
#[derive(Debug, Clone, PartialEq)]
struct RowParam {
    id: ParamId,
    /// Shape of one row (the tensor's shape without its first axis).
    row_shape: Vec<usize>,
    row_len: usize,
    value: Vec<f32>,
    moment_1: Vec<f32>,
    moment_2: Vec<f32>,
    steps: Vec<u32>,
}

/// The latent codes of every training sequence with their row-sparse Adam state.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RowAdam {
    params: Vec<RowParam>,
}

struct Collect<'a> {
    out: &'a mut Vec<RowParam>,
    error: Option<FieldError>,
}

impl ModuleVisitor for Collect<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        let t = p.val();
        let dims = t.dims();
        match to_vec(t) {
            Ok(value) => {
                let rows = dims[0];
                let row_len = dims[1..].iter().product();
                self.out.push(RowParam {
                    id: p.id,
                    row_shape: dims[1..].to_vec(),
                    row_len,
                    moment_1: vec![0.0; value.len()],
                    moment_2: vec![0.0; value.len()],
                    steps: vec![0; rows],
                    value,
                });
            }
            Err(e) => self.error = Some(e),
        }
    }
}

/// Replaces every float parameter of a module by the given rows of the host values.
struct Gather<'a> {
    params: &'a [RowParam],
    rows: &'a [usize],
    device: Device,
}

impl Gather<'_> {
    fn find(&self, id: ParamId) -> &RowParam {
        self.params
            .iter()
            .find(|p| p.id == id)
            .expect("a module of the same type has the same parameters")
    }
}

impl ModuleMapper for Gather<'_> {
    fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let id = p.id;
        let rp = self.find(id);
        let mut data = Vec::with_capacity(self.rows.len() * rp.row_len);
        for &r in self.rows {
            data.extend_from_slice(&rp.value[r * rp.row_len..(r + 1) * rp.row_len]);
        }
        let mut shape = [0usize; D];
        shape[0] = self.rows.len();
        shape[1..].copy_from_slice(&rp.row_shape);
        let t = Tensor::<D>::from_data(TensorData::new(data, shape), &self.device);
        param(t, id.val())
    }
}

/// The gradients of a gathered module's parameters, on the host, by id.
struct Grads<'a> {
    grads: &'a GradientsParams,
    out: Vec<(ParamId, Option<Vec<f32>>)>,
    error: Option<FieldError>,
}

impl ModuleVisitor for Grads<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        let g = self.grads.get::<D>(p.id).map(to_vec).transpose();
        match g {
            Ok(g) => self.out.push((p.id, g)),
            Err(e) => self.error = Some(e),
        }
    }
}

impl RowAdam {
    /// The host copy of `latents` (every row), with fresh Adam state.
    pub(crate) fn new<L: Module>(latents: &L) -> Result<Self, FieldError> {
        let mut params = vec![];
        let mut c = Collect {
            out: &mut params,
            error: None,
        };
        latents.visit(&mut c);
        if let Some(e) = c.error {
            return Err(e);
        }
        Ok(Self { params })
    }

    /// Takes the values of `latents` (same rows, e.g. after detection placed inclusions),
    /// keeping the Adam state.
    pub(crate) fn reload<L: Module>(&mut self, latents: &L) -> Result<(), FieldError> {
        let fresh = Self::new(latents)?;
        for (p, f) in self.params.iter_mut().zip(fresh.params) {
            debug_assert_eq!(p.id, f.id);
            p.value = f.value;
        }
        Ok(())
    }

    /// `skeleton` (a module of this type with `rows.len()` rows) holding rows `rows`.
    pub(crate) fn gather<L: Module>(&self, skeleton: L, rows: &[usize], device: &Device) -> L {
        skeleton.map(&mut Gather {
            params: &self.params,
            rows,
            device: device.clone(),
        })
    }

    /// `skeleton` (a module of this type with every row) holding the current values.
    pub(crate) fn module<L: Module>(&self, skeleton: L, device: &Device) -> L {
        let rows: Vec<usize> = (0..self.params.first().map_or(0, |p| p.steps.len())).collect();
        self.gather(skeleton, &rows, device)
    }

    /// One Adam step at rate `lr` of rows `rows` from the gradients of `gathered` (the module
    /// [`RowAdam::gather`] made of those rows). A parameter without a gradient is not stepped.
    pub(crate) fn step<L: Module>(
        &mut self,
        gathered: &L,
        grads: &GradientsParams,
        rows: &[usize],
        lr: f64,
    ) -> Result<(), FieldError> {
        let mut g = Grads {
            grads,
            out: vec![],
            error: None,
        };
        gathered.visit(&mut g);
        if let Some(e) = g.error {
            return Err(e);
        }
        let lr = lr as f32;
        for (id, grad) in g.out {
            let Some(grad) = grad else { continue };
            let p = self
                .params
                .iter_mut()
                .find(|p| p.id == id)
                .expect("the gathered module has this type's parameters");
            let n = p.row_len;
            for (k, &r) in rows.iter().enumerate() {
                p.steps[r] += 1;
                let time = p.steps[r] as i32;
                let bc2 = (1.0 - BETA_2.powi(time)).sqrt();
                let combined = bc2 / (1.0 - BETA_1.powi(time));
                let eps = EPSILON * bc2;
                let range = r * n..(r + 1) * n;
                let gk = &grad[k * n..(k + 1) * n];
                let m = &mut p.moment_1[range.clone()];
                let v = &mut p.moment_2[range.clone()];
                let x = &mut p.value[range];
                for i in 0..n {
                    m[i] = m[i] * BETA_1 + gk[i] * (1.0 - BETA_1);
                    v[i] = v[i] * BETA_2 + gk[i] * gk[i] * (1.0 - BETA_2);
                    x[i] -= (m[i] * combined) / (v[i].sqrt() + eps) * lr;
                }
            }
        }
        Ok(())
    }

    /// The Adam state (moments and step counts; the values are the checkpoint's latents).
    #[cfg(test)]
    pub(crate) fn state_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.state_len());
        self.write_state(&mut out)
            .expect("writing to a Vec does not fail");
        out
    }

    /// The length of [`RowAdam::write_state`]'s bytes.
    pub(crate) fn state_len(&self) -> usize {
        8 + self
            .params
            .iter()
            .map(|p| 24 + 4 * (p.moment_1.len() + p.moment_2.len() + p.steps.len()))
            .sum::<usize>()
    }

    /// The Adam state (moments and step counts; the values are the checkpoint's latents),
    /// written to `w` a slab at a time (never a copy of the moments in memory).
    pub(crate) fn write_state(&self, w: &mut impl std::io::Write) -> std::io::Result<()> {
        const SLAB: usize = 1 << 16;
        let mut buf = Vec::with_capacity(4 * SLAB);
        w.write_all(&(self.params.len() as u64).to_le_bytes())?;
        for p in &self.params {
            w.write_all(&p.id.val().to_le_bytes())?;
            w.write_all(&(p.moment_1.len() as u64).to_le_bytes())?;
            w.write_all(&(p.steps.len() as u64).to_le_bytes())?;
            for slab in p.moment_1.chunks(SLAB).chain(p.moment_2.chunks(SLAB)) {
                buf.clear();
                buf.extend(slab.iter().flat_map(|x| x.to_le_bytes()));
                w.write_all(&buf)?;
            }
            for slab in p.steps.chunks(SLAB) {
                buf.clear();
                buf.extend(slab.iter().flat_map(|s| s.to_le_bytes()));
                w.write_all(&buf)?;
            }
        }
        Ok(())
    }

    /// The state `bytes` (from [`RowAdam::state_bytes`]) loaded into this one (same module).
    pub(crate) fn load_state(&mut self, bytes: &[u8]) -> Result<(), FieldError> {
        let bad = |m: &str| FieldError::Checkpoint(format!("row-sparse optimiser state: {m}"));
        let mut rest = bytes;
        let mut take = |n: usize| -> Result<&[u8], FieldError> {
            if rest.len() < n {
                return Err(bad("truncated"));
            }
            let (a, b) = rest.split_at(n);
            rest = b;
            Ok(a)
        };
        let u64_of = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
        let count = u64_of(take(8)?) as usize;
        if count != self.params.len() {
            return Err(bad("another model's parameters"));
        }
        for p in &mut self.params {
            let id = u64_of(take(8)?);
            let len = u64_of(take(8)?) as usize;
            let rows = u64_of(take(8)?) as usize;
            if id != p.id.val() || len != p.value.len() || rows != p.steps.len() {
                return Err(bad("another model's parameters"));
            }
            let f = |b: &[u8]| {
                b.chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                    .collect::<Vec<f32>>()
            };
            p.moment_1 = f(take(4 * len)?);
            p.moment_2 = f(take(4 * len)?);
            p.steps = take(4 * rows)?
                .chunks_exact(4)
                .map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect();
        }
        if !rest.is_empty() {
            return Err(bad("trailing bytes"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::device;
    use burn::optim::{AdamConfig, ModuleOptimizer};

    #[derive(Module, Debug)]
    struct Codes {
        a: Param<Tensor<2>>,
        b: Param<Tensor<3>>,
    }

    fn codes(rows: usize, data: &[f32], device: &Device) -> Codes {
        let (na, nb) = (3, 4);
        let a: Vec<f32> = (0..rows * na).map(|i| data[i % data.len()]).collect();
        let b: Vec<f32> = (0..rows * nb)
            .map(|i| -data[(i * 7) % data.len()])
            .collect();
        Codes {
            a: param(Tensor::from_data(TensorData::new(a, [rows, na]), device), 1),
            b: param(
                Tensor::from_data(TensorData::new(b, [rows, 2, 2]), device),
                2,
            ),
        }
    }

    /// A loss whose gradient is not constant: `Σ w·x + Σ x²·w/2` over both parameters, with
    /// weights `w` per row (row `r` of the batch gets `weights[r]`).
    fn loss(c: &Codes, weights: &[f32], device: &Device) -> Tensor<1> {
        let rows = weights.len();
        let wa: Vec<f32> = (0..rows * 3)
            .map(|i| weights[i / 3] * (1.0 + (i % 3) as f32))
            .collect();
        let wb: Vec<f32> = (0..rows * 4)
            .map(|i| weights[i / 4] * (2.5 - (i % 4) as f32))
            .collect();
        let wa = Tensor::<2>::from_data(TensorData::new(wa, [rows, 3]), device);
        let wb = Tensor::<3>::from_data(TensorData::new(wb, [rows, 2, 2]), device);
        let a = c.a.val();
        let b = c.b.val();
        (a.clone() * wa.clone()).sum()
            + (a.square() * wa).sum() * 0.5
            + (b.clone() * wb.clone()).sum()
            + (b.square() * wb).sum() * 0.5
    }

    fn host(c: &Codes) -> Vec<f32> {
        let mut v = to_vec(c.a.val()).unwrap();
        v.extend(to_vec(c.b.val()).unwrap());
        v
    }

    /// Each row stepped by the row-sparse Adam is the row burn's Adam would make of it, stepped
    /// alone with the same gradients: its moments and bias corrections count its own steps.
    /// Rows a batch does not hold do not move.
    #[test]
    fn each_row_is_burns_adam_over_its_own_steps_and_untouched_rows_stay() {
        let device = device();
        let init = [0.3f32, -1.2, 0.7, 2.0, -0.1, 0.05, 1.5];
        let full = codes(3, &init, &device);
        let mut rows = RowAdam::new(&full).unwrap();
        // Batches of rows, each with its loss weight per row.
        let batches: [(&[usize], &[f32]); 4] = [
            (&[0, 2], &[1.0, -0.5]),
            (&[1], &[2.0]),
            (&[0, 1, 2], &[0.3, 0.7, 1.1]),
            (&[2], &[-1.5]),
        ];
        let lr = 0.05;
        for (batch, w) in batches {
            let before = host(&rows.module(codes(3, &init, &device), &device));
            let g = rows.gather(codes(batch.len(), &init, &device), batch, &device);
            let mut grads = loss(&g, w, &device).backward();
            let gp = GradientsParams::from_module(&mut grads, &g);
            rows.step(&g, &gp, batch, lr).unwrap();
            let after = host(&rows.module(codes(3, &init, &device), &device));
            for r in 0..3 {
                let held = batch.contains(&r);
                let idx = (r * 3..r * 3 + 3).chain(9 + r * 4..9 + r * 4 + 4);
                for i in idx {
                    assert_eq!(
                        before[i] == after[i],
                        !held,
                        "row {r}: moved = {held} expected"
                    );
                }
            }
        }
        // Each row alone through burn's Adam, with the same gradients in the same order.
        let result = host(&rows.module(codes(3, &init, &device), &device));
        for r in 0..3 {
            let full = codes(3, &init, &device);
            let mut one = RowAdam::new(&full).unwrap();
            let start = one.gather(codes(1, &init, &device), &[r], &device);
            let mut m = start;
            let mut opt: ModuleOptimizer = AdamConfig::new().init();
            for (batch, w) in batches {
                if let Some(k) = batch.iter().position(|&x| x == r) {
                    let mut grads = loss(&m, &w[k..=k], &device).backward();
                    let gp = GradientsParams::from_module(&mut grads, &m);
                    m = opt.step(lr, m, gp);
                }
            }
            let alone = host(&m);
            let mine: Vec<f32> = (r * 3..r * 3 + 3)
                .chain(9 + r * 4..9 + r * 4 + 4)
                .map(|i| result[i])
                .collect();
            for (x, y) in mine.iter().zip(&alone) {
                assert!(
                    (x - y).abs() <= 1e-6 * (1.0 + y.abs()),
                    "row {r}: {mine:?} against burn's {alone:?}"
                );
            }
            one.reload(&full).unwrap();
        }
    }

    #[test]
    fn the_state_round_trips_through_bytes_and_refuses_another_module() {
        let device = device();
        let full = codes(2, &[0.5, -0.25, 1.0], &device);
        let mut rows = RowAdam::new(&full).unwrap();
        let g = rows.gather(codes(1, &[0.0], &device), &[1], &device);
        let mut grads = loss(&g, &[1.0], &device).backward();
        let gp = GradientsParams::from_module(&mut grads, &g);
        rows.step(&g, &gp, &[1], 0.1).unwrap();
        let bytes = rows.state_bytes();
        // The checkpoint writes this length before the streamed state.
        assert_eq!(bytes.len(), rows.state_len());
        let mut back = RowAdam::new(&rows.module(codes(2, &[0.0], &device), &device)).unwrap();
        back.load_state(&bytes).unwrap();
        assert_eq!(back, rows);
        let mut other = RowAdam::new(&codes(3, &[0.0], &device)).unwrap();
        assert!(other.load_state(&bytes).is_err());
        assert!(back.load_state(&bytes[..bytes.len() - 1]).is_err());
    }
}
