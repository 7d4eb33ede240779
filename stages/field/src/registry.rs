//! The one place where a model's configuration name meets its implementation.
//!
//! Adding a model: a file implementing [`FieldModel`], a variant of [`ModelKind`] (its
//! `model = "…"` name; with a configuration section in [`crate::TrainConfig`] if it has
//! settings), and one arm in [`with_model`].

use crate::ModelKind;
use crate::model::FieldModel;
use crate::paper::PaperLayout;
use crate::physics::PhysicsLayout;

/// Something to do with a model whose type is known only at run time (training from a
/// configuration, loading bytes, fine-tuning, evaluating a stored model).
pub(crate) trait ModelFn {
    /// What it returns.
    type Output;
    /// Do it with model `M`.
    fn call<M: FieldModel>(self) -> Self::Output;
}

/// Run `f` with the model named `kind`.
pub(crate) fn with_model<F: ModelFn>(kind: ModelKind, f: F) -> F::Output {
    match kind {
        ModelKind::Paper => f.call::<PaperLayout>(),
        ModelKind::Default => f.call::<PhysicsLayout>(),
    }
}
