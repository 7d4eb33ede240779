//! The projector as a differentiable burn operation with a hand-written backward pass.
//!
//! `project(x, batch)` applies row `i`'s operator `Aᵢ` to row `i` of `x` (`[rows, domain]` →
//! `[rows, range]`). Its backward pass is not traced through burn's op graph: it applies the
//! exact adjoint `Aᵢᵀ` to the incoming gradient, so a projection of a 64³-equivalent parameter
//! set costs one sparse product forward and one backward, whatever the number of rays.

use std::sync::Arc;

use rayon::prelude::*;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::{
    Autodiff, Backend, Flex, TensorMetadata, backend_extension, tensor::FloatTensor,
};
use burn::tensor::{Tensor, TensorData, try_read_sync};

use crate::operator::SharedOperator;

/// One operator per row of a batch; all share domain and range lengths.
#[derive(Clone)]
pub struct OperatorBatch(pub Arc<[SharedOperator]>);

impl std::fmt::Debug for OperatorBatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "OperatorBatch({} operators)", self.0.len())
    }
}

impl OperatorBatch {
    /// A batch from a list of operators.
    ///
    /// # Panics
    /// If the list is empty or the operators disagree on their lengths.
    pub fn new(ops: Vec<SharedOperator>) -> Self {
        assert!(
            !ops.is_empty(),
            "an operator batch needs at least one operator"
        );
        let (d, r) = (ops[0].domain_len(), ops[0].range_len());
        assert!(
            ops.iter()
                .all(|o| o.domain_len() == d && o.range_len() == r),
            "operator lengths differ"
        );
        Self(ops.into())
    }
    fn apply(&self, input: &[f32], adjoint: bool) -> Vec<f32> {
        let (d, r) = (self.0[0].domain_len(), self.0[0].range_len());
        let (n_in, n_out) = if adjoint { (r, d) } else { (d, r) };
        let rows = input.len() / n_in;
        assert_eq!(rows, self.0.len(), "one operator per row");
        let mut out = vec![0.0f32; rows * n_out];
        // Rows in parallel: a single view's voxel projector is one task inside, so a frame's
        // views would otherwise run one at a time. Each row writes only its own output, so the
        // bytes do not depend on the thread count.
        out.par_chunks_mut(n_out)
            .zip(input.par_chunks(n_in))
            .zip(self.0.par_iter())
            .for_each(|((y, x), op)| {
                if adjoint {
                    op.adjoint(x, y)
                } else {
                    op.forward(x, y)
                }
            });
        out
    }
}

fn host_apply<B: Backend>(
    x: FloatTensor<B>,
    batch: &OperatorBatch,
    adjoint: bool,
) -> FloatTensor<B> {
    let device = x.device();
    let shape = x.shape();
    let data = try_read_sync(B::float_into_data(x))
        .expect("a CPU tensor reads synchronously")
        .expect("tensor data is readable");
    let input = data
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 data");
    let out = batch.apply(&input, adjoint);
    let cols = out.len() / shape[0];
    B::float_from_data(TensorData::new(out, [shape[0], cols]), &device)
}

/// Projection operations supplied to burn as a backend extension.
#[backend_extension(Flex, Autodiff)]
pub trait ProjectOps: Backend {
    /// `y[i] = Aᵢ x[i]` for each row `i`.
    fn ray_project(x: FloatTensor<Self>, batch: OperatorBatch) -> FloatTensor<Self> {
        host_apply::<Self>(x, &batch, false)
    }
    /// `x[i] = Aᵢᵀ y[i]` for each row `i`.
    fn ray_backproject(y: FloatTensor<Self>, batch: OperatorBatch) -> FloatTensor<Self> {
        host_apply::<Self>(y, &batch, true)
    }
}

impl ProjectOps for Flex {}

#[derive(Debug)]
struct ProjectBackward;

impl<B: Backend + ProjectOps> Backward<B, 1> for ProjectBackward {
    type State = OperatorBatch;

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let batch = ops.state;
        unary::<B, _>(ops.parents, ops.node, grads, |grad| {
            B::ray_backproject(grad, batch)
        });
    }
}

#[derive(Debug)]
struct BackprojectBackward;

impl<B: Backend + ProjectOps> Backward<B, 1> for BackprojectBackward {
    type State = OperatorBatch;

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let batch = ops.state;
        unary::<B, _>(ops.parents, ops.node, grads, |grad| {
            B::ray_project(grad, batch)
        });
    }
}

impl<B: Backend + ProjectOps, C: CheckpointStrategy> ProjectOps for Autodiff<B, C> {
    fn ray_project(x: FloatTensor<Self>, batch: OperatorBatch) -> FloatTensor<Self> {
        let guard = x.node();
        let out = B::ray_project(x.into_primitive(), batch.clone());
        match ProjectBackward
            .prepare::<C>([guard])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(batch, out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
    fn ray_backproject(y: FloatTensor<Self>, batch: OperatorBatch) -> FloatTensor<Self> {
        let guard = y.node();
        let out = B::ray_backproject(y.into_primitive(), batch.clone());
        match BackprojectBackward
            .prepare::<C>([guard])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(batch, out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

/// Differentiable projection of each row of `x` (`[rows, domain]`) by its operator.
pub fn project(x: Tensor<2>, batch: &OperatorBatch) -> Tensor<2> {
    Tensor::from_dispatch(<burn::backend::Dispatch as ProjectOps>::ray_project(
        x.into_dispatch(),
        batch.clone(),
    ))
}

/// Differentiable back-projection (the adjoint) of each row of `y` (`[rows, range]`).
pub fn backproject(y: Tensor<2>, batch: &OperatorBatch) -> Tensor<2> {
    Tensor::from_dispatch(<burn::backend::Dispatch as ProjectOps>::ray_backproject(
        y.into_dispatch(),
        batch.clone(),
    ))
}
