//! Fitted cases rendered without knowing the model's type: what evaluation needs of a model.
//!
//! Evaluation only renders, so it goes through two small object-safe traits rather than being
//! generic: [`BoundModel`] (a trained model with its operators, built once per evaluation) and
//! [`FittedField`] (one case's fitted latents on it).

use burn::prelude::*;
use ndarray::Array3;

use crate::finetune::fitted_weights;
use crate::model::{FieldModel, Inclusion, Weights, device};
use crate::registry::{ModelFn, with_model};
use crate::{FieldError, FinetuneResult, Sequence, TrainedModel};

/// A trained model bound to its operators.
pub(crate) trait BoundModel {
    /// The field of a fit on this model.
    fn fitted<'s>(&'s self, fit: &FinetuneResult) -> Result<Box<dyn FittedField + 's>, FieldError>;
}

/// One fitted case's field.
pub(crate) trait FittedField {
    /// The volume `[z, y, x]` at frame `frame` of a sequence with frame times `times`.
    fn volume(&self, times: &[f64], frame: usize) -> Result<Array3<f32>, FieldError>;
    /// Views `views` of frame `frame` of `seq`, `[views, nv, nu]`.
    fn views(
        &self,
        seq: &Sequence,
        frame: usize,
        views: &[usize],
    ) -> Result<Array3<f32>, FieldError>;
    /// The inclusions switched on.
    fn inclusions(&self) -> Vec<Inclusion>;
}

struct Bound<'a, M: FieldModel> {
    model: &'a TrainedModel,
    ops: M::Ops,
}

struct Fitted<'a, M: FieldModel> {
    model: &'a M,
    ops: &'a M::Ops,
    weights: Weights<M>,
    device: Device,
}

impl<M: FieldModel> BoundModel for Bound<'_, M> {
    fn fitted<'s>(&'s self, fit: &FinetuneResult) -> Result<Box<dyn FittedField + 's>, FieldError> {
        let (model, weights) = fitted_weights::<M>(self.model, fit)?;
        Ok(Box::new(Fitted {
            model,
            ops: &self.ops,
            weights,
            device: device(),
        }))
    }
}

impl<M: FieldModel> FittedField for Fitted<'_, M> {
    fn volume(&self, times: &[f64], frame: usize) -> Result<Array3<f32>, FieldError> {
        self.model
            .volume(self.ops, &self.weights, 0, times, frame, &self.device)
    }
    fn views(
        &self,
        seq: &Sequence,
        frame: usize,
        views: &[usize],
    ) -> Result<Array3<f32>, FieldError> {
        self.model
            .render_views(self.ops, &self.weights, seq, 0, frame, views, &self.device)
    }
    fn inclusions(&self) -> Vec<Inclusion> {
        self.model.inclusions(&self.weights.latents)
    }
}

struct Bind<'a>(&'a TrainedModel);

impl<'a> ModelFn for Bind<'a> {
    type Output = Result<Box<dyn BoundModel + 'a>, FieldError>;
    fn call<M: FieldModel>(self) -> Self::Output {
        let ops = self.0.trained::<M>()?.model.bind();
        Ok(Box::new(Bound::<M> { model: self.0, ops }))
    }
}

/// `model` bound to its operators.
pub(crate) fn bind(model: &TrainedModel) -> Result<Box<dyn BoundModel + '_>, FieldError> {
    with_model(model.kind(), Bind(model))
}
