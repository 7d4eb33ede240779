//! A trained model: configuration, layout, network and training latents, as bytes.
//!
//! Byte format (little endian): the magic `SDTFIELD`, a format version `u32`, then three
//! length-prefixed (`u64`) blocks: a JSON header, the network's burn record (burnpack), the latent
//! codes' burn record. Checkpoints append the two optimizers' burn records. The header holds the
//! training configuration, the layout tagged with its model name (`{"model": "paper", …}`), the
//! sequence ids, the projection peak, the iterations done and the run's fingerprint.

use std::any::Any;
use std::io::Write;

use burn::tensor::Bytes;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::fit::OptimState;
use crate::model::{FieldModel, Weights, device, load_module, record_buffer};
use crate::registry::{ModelFn, with_model};
use crate::{FieldError, ModelKind, TrainConfig};

const MAGIC: &[u8; 8] = b"SDTFIELD";
const VERSION: u32 = 1;

/// A model with its weights: what [`TrainedModel`] holds, behind [`DynTrained`].
#[derive(Debug, Clone)]
pub(crate) struct Trained<M: FieldModel> {
    pub model: M,
    pub weights: Weights<M>,
}

/// What a [`TrainedModel`] needs of its model without knowing its type (object-safe; every
/// [`Trained`] is one). The algorithms get the type back with [`TrainedModel::trained`].
pub(crate) trait DynTrained: Send + Sync + std::fmt::Debug {
    fn kind(&self) -> ModelKind;
    fn clone_box(&self) -> Box<dyn DynTrained>;
    fn as_any(&self) -> &dyn Any;
    fn layout_any(&self) -> &dyn Any;
    fn layout_any_mut(&mut self) -> &mut dyn Any;
    fn layout_json(&self) -> serde_json::Value;
    fn encode(&self, header: &Header) -> Result<Vec<u8>, FieldError>;
}

impl<M: FieldModel> DynTrained for Trained<M> {
    fn kind(&self) -> ModelKind {
        M::KIND
    }
    fn clone_box(&self) -> Box<dyn DynTrained> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn layout_any(&self) -> &dyn Any {
        &self.model
    }
    fn layout_any_mut(&mut self) -> &mut dyn Any {
        &mut self.model
    }
    fn layout_json(&self) -> serde_json::Value {
        serde_json::to_value(Tagged {
            model: M::KIND,
            layout: &self.model,
        })
        .unwrap_or(serde_json::Value::Null)
    }
    fn encode(&self, header: &Header) -> Result<Vec<u8>, FieldError> {
        encode(header, self)
    }
}

/// The header's fields other than the layout.
#[derive(Debug, Clone)]
pub(crate) struct Header {
    pub config: TrainConfig,
    pub sequence_ids: Vec<String>,
    pub peak: f64,
    pub iteration: usize,
    pub fingerprint: u64,
}

/// A layout with its model name in front, as the header stores it.
#[derive(Serialize)]
struct Tagged<'a, M> {
    model: ModelKind,
    #[serde(flatten)]
    layout: &'a M,
}

#[derive(Serialize)]
struct HeaderOut<'a, M> {
    config: &'a TrainConfig,
    layout: Tagged<'a, M>,
    sequence_ids: &'a [String],
    peak: f64,
    iteration: usize,
    fingerprint: u64,
}

#[derive(Deserialize)]
struct HeaderIn {
    config: TrainConfig,
    layout: serde_json::Value,
    sequence_ids: Vec<String>,
    peak: f64,
    iteration: usize,
    fingerprint: u64,
}

/// A trained field: the engine stores [`TrainedModel::to_bytes`] as an artifact.
#[derive(Debug)]
pub struct TrainedModel {
    /// The training configuration.
    pub config: TrainConfig,
    /// Ids of the training sequences, in latent-row order.
    pub sequence_ids: Vec<String>,
    /// Projection peak used to normalise the losses.
    pub peak: f64,
    /// Iterations done.
    pub iteration: usize,
    pub(crate) fingerprint: u64,
    /// The model's layout, network and training latents.
    pub(crate) field: Box<dyn DynTrained>,
}

impl Clone for TrainedModel {
    fn clone(&self) -> Self {
        Self {
            config: self.config.clone(),
            sequence_ids: self.sequence_ids.clone(),
            peak: self.peak,
            iteration: self.iteration,
            fingerprint: self.fingerprint,
            field: self.field.clone_box(),
        }
    }
}

/// A block of model bytes: its length, then the bytes.
fn put_block(w: &mut impl Write, b: &[u8]) -> std::io::Result<()> {
    w.write_all(&(b.len() as u64).to_le_bytes())?;
    w.write_all(b)
}

fn take_block<'a>(bytes: &mut &'a [u8]) -> Result<&'a [u8], FieldError> {
    let err = || FieldError::Checkpoint("truncated model bytes".into());
    if bytes.len() < 8 {
        return Err(err());
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    if bytes.len() < 8 + n {
        return Err(err());
    }
    let b = &bytes[8..8 + n];
    *bytes = &bytes[8 + n..];
    Ok(b)
}

/// The bytes of `trained` under `header` (a checkpoint, with the optimizers' states, is
/// written by [`encode_to`]).
pub(crate) fn encode<M: FieldModel>(
    header: &Header,
    trained: &Trained<M>,
) -> Result<Vec<u8>, FieldError> {
    let mut out = Vec::new();
    encode_to(&mut out, header, trained, None)
        .map_err(|e| e.into_field_error(|source| FieldError::Checkpoint(source.to_string())))?;
    Ok(out)
}

/// What [`encode`] makes, written to `w` block by block: each part is made, written and
/// dropped before the next, so that a checkpoint never holds its parts and their concatenation
/// at once (at paper scale the latents are 1.8 GB and their Adam moments 3.6 GB, and a
/// checkpoint assembled in memory added 10 GB to the training's 7 GB).
pub(crate) fn encode_to<M: FieldModel>(
    w: &mut impl Write,
    header: &Header,
    trained: &Trained<M>,
    optim: Option<&OptimState>,
) -> Result<(), EncodeError> {
    w.write_all(MAGIC)?;
    w.write_all(&VERSION.to_le_bytes())?;
    let json = serde_json::to_vec(&HeaderOut {
        config: &header.config,
        layout: Tagged {
            model: M::KIND,
            layout: &trained.model,
        },
        sequence_ids: &header.sequence_ids,
        peak: header.peak,
        iteration: header.iteration,
        fingerprint: header.fingerprint,
    })
    .map_err(|e| FieldError::Checkpoint(e.to_string()))?;
    put_block(w, &json)?;
    put_block(w, &record_buffer(trained.weights.net.clone())?)?;
    put_block(w, &record_buffer(trained.weights.latents.clone())?)?;
    if let Some(o) = optim {
        let ck = |e: burn::store::RecordError| FieldError::Checkpoint(e.to_string());
        put_block(w, &o.net.into_bytes().map_err(ck)?)?;
        put_block(w, &o.lat.into_bytes().map_err(ck)?)?;
        if let Some(rows) = &o.rows {
            w.write_all(&(rows.state_len() as u64).to_le_bytes())?;
            rows.write_state(w)?;
        }
    }
    Ok(())
}

/// Why [`encode_to`] failed: making a part, or writing it.
#[derive(Debug)]
pub(crate) enum EncodeError {
    Field(FieldError),
    Io(std::io::Error),
}

impl EncodeError {
    /// The error as a [`FieldError`], a write error turned into one by `io`.
    pub(crate) fn into_field_error(
        self,
        io: impl FnOnce(std::io::Error) -> FieldError,
    ) -> FieldError {
        match self {
            EncodeError::Field(e) => e,
            EncodeError::Io(e) => io(e),
        }
    }
}

impl From<FieldError> for EncodeError {
    fn from(e: FieldError) -> Self {
        EncodeError::Field(e)
    }
}

impl From<std::io::Error> for EncodeError {
    fn from(e: std::io::Error) -> Self {
        EncodeError::Io(e)
    }
}

/// Model bytes split into their parts, the layout not yet typed.
pub(crate) struct Decoded<'a> {
    pub header: Header,
    pub kind: ModelKind,
    layout: serde_json::Value,
    net: &'a [u8],
    lat: &'a [u8],
    rest: &'a [u8],
}

/// Split model or checkpoint bytes.
pub(crate) fn decode(bytes: &[u8]) -> Result<Decoded<'_>, FieldError> {
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        return Err(FieldError::Checkpoint(
            "not an sdt-field model (bad magic)".into(),
        ));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version != VERSION {
        return Err(FieldError::Checkpoint(format!(
            "model format version {version}, expected {VERSION}"
        )));
    }
    let mut rest = &bytes[12..];
    let h: HeaderIn = serde_json::from_slice(take_block(&mut rest)?)
        .map_err(|e| FieldError::Checkpoint(format!("header: {e}")))?;
    let kind = h
        .layout
        .get("model")
        .cloned()
        .ok_or_else(|| FieldError::Checkpoint("header: the layout names no model".into()))
        .and_then(|m| {
            serde_json::from_value::<ModelKind>(m)
                .map_err(|e| FieldError::Checkpoint(format!("header: layout: {e}")))
        })?;
    let net = take_block(&mut rest)?;
    let lat = take_block(&mut rest)?;
    Ok(Decoded {
        header: Header {
            config: h.config,
            sequence_ids: h.sequence_ids,
            peak: h.peak,
            iteration: h.iteration,
            fingerprint: h.fingerprint,
        },
        kind,
        layout: h.layout,
        net,
        lat,
        rest,
    })
}

impl Decoded<'_> {
    /// The model, typed.
    pub(crate) fn load<M: FieldModel>(&self) -> Result<Trained<M>, FieldError> {
        if self.kind != M::KIND {
            return Err(FieldError::Checkpoint(format!(
                "a `{:?}` model, expected `{:?}`",
                self.kind,
                M::KIND
            )));
        }
        let model: M = serde_json::from_value(self.layout.clone())
            .map_err(|e| FieldError::Checkpoint(format!("header: layout: {e}")))?;
        let skeleton = model.init(
            self.header.sequence_ids.len(),
            &mut ChaCha8Rng::seed_from_u64(0),
            &device(),
        );
        let weights = Weights {
            net: load_module(skeleton.net, self.net)?,
            latents: load_module(skeleton.latents, self.lat)?,
        };
        Ok(Trained { model, weights })
    }

    /// The optimizers' states of a checkpoint loaded into `fresh` (`None` for model bytes). A
    /// `fresh` state with row-sparse latents takes their Adam state from the checkpoint, which
    /// must have one (and one without must not).
    pub(crate) fn optim(&self, fresh: OptimState) -> Result<Option<OptimState>, FieldError> {
        if self.rest.is_empty() {
            return Ok(None);
        }
        let ck = |e: burn::store::RecordError| FieldError::Checkpoint(e.to_string());
        let mut rest = self.rest;
        let n = take_block(&mut rest)?;
        let l = take_block(&mut rest)?;
        let mut rows = fresh.rows;
        match (&mut rows, rest.is_empty()) {
            (Some(r), false) => r.load_state(take_block(&mut rest)?)?,
            (None, true) => {}
            _ => {
                return Err(FieldError::Checkpoint(
                    "a checkpoint of another latent update (`physics.latent_updates`)".into(),
                ));
            }
        }
        Ok(Some(OptimState {
            rows,
            net: fresh
                .net
                .from_bytes(Bytes::from_bytes_vec(n.to_vec()))
                .map_err(ck)?,
            lat: fresh
                .lat
                .from_bytes(Bytes::from_bytes_vec(l.to_vec()))
                .map_err(ck)?,
        }))
    }
}

struct Load<'a, 'b>(&'a Decoded<'b>);

impl ModelFn for Load<'_, '_> {
    type Output = Result<Box<dyn DynTrained>, FieldError>;
    fn call<M: FieldModel>(self) -> Self::Output {
        Ok(Box::new(self.0.load::<M>()?))
    }
}

impl TrainedModel {
    pub(crate) fn new<M: FieldModel>(header: Header, trained: Trained<M>) -> Self {
        Self {
            config: header.config,
            sequence_ids: header.sequence_ids,
            peak: header.peak,
            iteration: header.iteration,
            fingerprint: header.fingerprint,
            field: Box::new(trained),
        }
    }

    pub(crate) fn header(&self) -> Header {
        Header {
            config: self.config.clone(),
            sequence_ids: self.sequence_ids.clone(),
            peak: self.peak,
            iteration: self.iteration,
            fingerprint: self.fingerprint,
        }
    }

    /// The model with its type (`M` is the type [`crate::registry`] maps [`Self::kind`] to).
    pub(crate) fn trained<M: FieldModel>(&self) -> Result<&Trained<M>, FieldError> {
        self.field
            .as_any()
            .downcast_ref::<Trained<M>>()
            .ok_or_else(|| {
                FieldError::Checkpoint(format!(
                    "a `{:?}` model, expected `{:?}`",
                    self.field.kind(),
                    M::KIND
                ))
            })
    }

    /// Which model this is.
    pub fn kind(&self) -> ModelKind {
        self.field.kind()
    }

    /// The layout as its header stores it: `{"model": "paper" | "default", …}` with the
    /// model's sizes and constants.
    pub fn layout_json(&self) -> serde_json::Value {
        self.field.layout_json()
    }

    /// The layout, if it is an `L` ([`crate::paper::PaperLayout`] or
    /// [`crate::physics::PhysicsLayout`]).
    pub fn layout<L: 'static>(&self) -> Option<&L> {
        self.field.layout_any().downcast_ref()
    }

    /// The layout, mutably, if it is an `L` (e.g. to render a paper model with more samples).
    pub fn layout_mut<L: 'static>(&mut self) -> Option<&mut L> {
        self.field.layout_any_mut().downcast_mut()
    }

    /// Serialise (burn records of the network and latents, plus a JSON header).
    ///
    /// # Errors
    /// [`FieldError::Checkpoint`] if a record cannot be written.
    pub fn to_bytes(&self) -> Result<Vec<u8>, FieldError> {
        self.field.encode(&self.header())
    }

    /// Load a model written by [`TrainedModel::to_bytes`] (or a checkpoint).
    ///
    /// # Errors
    /// [`FieldError::Checkpoint`] for bytes that are not a model of this format.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, FieldError> {
        let d = decode(bytes)?;
        let field = with_model(d.kind, Load(&d))?;
        Ok(Self {
            config: d.header.config,
            sequence_ids: d.header.sequence_ids,
            peak: d.header.peak,
            iteration: d.header.iteration,
            fingerprint: d.header.fingerprint,
            field,
        })
    }
}
