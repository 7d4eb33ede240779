//! What training and fine-tuning share: the optimisers, the loss of an iteration and one step,
//! for any [`FieldModel`].

use burn::module::ParamId;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::FieldError;
use crate::model::{FieldModel, Loss, Objective, Weights};
use crate::problem::Problem;
use crate::rows::RowAdam;

/// The Adam optimisers of network and latents (saved with a checkpoint).
pub(crate) struct OptimState {
    pub net: ModuleOptimizer,
    pub lat: ModuleOptimizer,
    /// The latents and their row-sparse Adam, when training steps only a batch's rows (then
    /// `lat` is unused).
    pub rows: Option<RowAdam>,
}

impl OptimState {
    /// Fresh Adam optimisers.
    pub(crate) fn new() -> Self {
        Self {
            net: AdamConfig::new().init(),
            lat: AdamConfig::new().init(),
            rows: None,
        }
    }
}

/// The loss of iteration `iteration` (its batch drawn from `seed` and `iteration` only, so a
/// resumed run draws the same batches).
#[allow(clippy::too_many_arguments)]
pub(crate) fn iteration_loss<M: FieldModel>(
    model: &M,
    ops: &M::Ops,
    weights: &Weights<M>,
    problem: &Problem,
    objective: &Objective,
    seed: u64,
    iteration: usize,
    device: &Device,
) -> Result<Loss, FieldError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(iteration as u64);
    model.loss(ops, weights, problem, objective, &mut rng, device)
}

/// One Adam step on the latents (and on the network unless `frozen`). The rank-3 latent
/// parameters named in `scaled` step at `lr_lat` times their factor (see [`step_scaled`]).
pub(crate) fn step<M: FieldModel>(
    weights: Weights<M>,
    loss: Tensor<1>,
    optim: &mut OptimState,
    lr_net: f64,
    lr_lat: f64,
    frozen: bool,
    scaled: &[(ParamId, f64)],
) -> Weights<M> {
    let mut grads = loss.backward();
    let Weights { net, latents } = weights;
    let gl = GradientsParams::from_module(&mut grads, &latents);
    let net = if frozen {
        net
    } else {
        let gn = GradientsParams::from_module(&mut grads, &net);
        optim.net.step(lr_net, net, gn)
    };
    Weights {
        net,
        latents: step_scaled(&mut optim.lat, lr_lat, latents, gl, scaled),
    }
}

/// One step of `optim` on `module` at rate `lr`, the rank-3 parameters named in `scaled` at
/// `lr` times their factor. burn's optimiser leaves a parameter without a gradient (and its
/// state) as it is, so stepping the scaled parameters' gradients apart is the same as one
/// optimiser per rate.
pub(crate) fn step_scaled<L: Module>(
    optim: &mut ModuleOptimizer,
    lr: f64,
    module: L,
    mut grads: GradientsParams,
    scaled: &[(ParamId, f64)],
) -> L {
    let parts: Vec<(GradientsParams, f64)> = scaled
        .iter()
        .filter_map(|&(id, factor)| {
            let g = grads.remove::<3>(id)?;
            let mut one = GradientsParams::new();
            one.register(id, g);
            Some((one, lr * factor))
        })
        .collect();
    let mut module = optim.step(lr, module, grads);
    for (g, rate) in parts {
        module = optim.step(rate, module, g);
    }
    module
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{device, param, to_vec};

    #[derive(Module, Debug)]
    struct Codes {
        a: burn::module::Param<Tensor<2>>,
        b: burn::module::Param<Tensor<3>>,
    }

    fn codes(device: &Device) -> Codes {
        let a: Vec<f32> = vec![0.5, -0.25, 1.0, 0.125, -2.0, 0.75];
        let b: Vec<f32> = (0..8).map(|i| 0.1 * i as f32 - 0.3).collect();
        Codes {
            a: param(Tensor::from_data(TensorData::new(a, [2, 3]), device), 1),
            b: param(Tensor::from_data(TensorData::new(b, [2, 2, 2]), device), 2),
        }
    }

    fn grads(m: &Codes, k: f32) -> GradientsParams {
        // A loss with a gradient of its own for every element, different at every step `k`.
        let la = (m.a.val() * m.a.val() * k).sum() + m.a.val().sum() * (1.0 - k);
        let lb = (m.b.val() * m.b.val() * m.b.val()).sum() * k + m.b.val().sum();
        let mut g = (la + lb).backward();
        GradientsParams::from_module(&mut g, m)
    }

    #[test]
    fn a_scaled_parameter_steps_as_its_own_optimiser_at_the_scaled_rate() {
        let device = device();
        let (lr, factor) = (0.1, 0.25);
        let mut opt: ModuleOptimizer = AdamConfig::new().init();
        let mut m = codes(&device);
        // References: every parameter at `lr`, and every parameter at `lr·factor`.
        let (mut opt_a, mut opt_b): (ModuleOptimizer, ModuleOptimizer) =
            (AdamConfig::new().init(), AdamConfig::new().init());
        let (mut ra, mut rb) = (codes(&device), codes(&device));
        for k in 0..5 {
            let k = 0.5 + k as f32;
            let g = grads(&m, k);
            m = step_scaled(
                &mut opt,
                lr,
                m,
                g,
                &[(burn::module::ParamId::from(2), factor)],
            );
            let g = grads(&ra, k);
            ra = opt_a.step(lr, ra, g);
            let g = grads(&rb, k);
            rb = opt_b.step(lr * factor, rb, g);
        }
        let close = |x: Vec<f32>, y: Vec<f32>| {
            x.iter()
                .zip(&y)
                .all(|(p, q)| (p - q).abs() <= 1e-6 * (1.0 + q.abs()))
        };
        let (a, b) = (to_vec(m.a.val()).unwrap(), to_vec(m.b.val()).unwrap());
        assert!(close(a.clone(), to_vec(ra.a.val()).unwrap()), "a: {a:?}");
        assert!(close(b.clone(), to_vec(rb.b.val()).unwrap()), "b: {b:?}");
        // And the scaled parameter did move, less than at the full rate.
        let (b0, bf) = (
            to_vec(codes(&device).b.val()).unwrap(),
            to_vec(ra.b.val()).unwrap(),
        );
        let moved: f32 = b.iter().zip(&b0).map(|(p, q)| (p - q).abs()).sum();
        let full: f32 = bf.iter().zip(&b0).map(|(p, q)| (p - q).abs()).sum();
        assert!(moved > 0.0 && moved < 0.5 * full, "{moved} against {full}");
    }
}
