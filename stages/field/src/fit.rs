//! What training and fine-tuning share: the optimisers, the loss of an iteration and one step,
//! for any [`FieldModel`].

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

/// One Adam step on the latents (and on the network unless `frozen`).
pub(crate) fn step<M: FieldModel>(
    weights: Weights<M>,
    loss: Tensor<1>,
    optim: &mut OptimState,
    lr_net: f64,
    lr_lat: f64,
    frozen: bool,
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
        latents: optim.lat.step(lr_lat, latents, gl),
    }
}
