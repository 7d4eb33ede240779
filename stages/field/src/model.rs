//! A trained model: configuration, layout, network and training latents, as bytes.
//!
//! Byte format (little endian): the magic `SDTFIELD`, a format version `u32`, then three
//! length-prefixed (`u64`) blocks: a JSON header, the network's burn record (burnpack), the latent
//! codes' burn record. Checkpoints append the two optimizers' burn records.

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::prelude::*;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::paper::{PaperLatents, PaperLayout, PaperNet};
use crate::physics::{PhysicsLatents, PhysicsLayout, PhysicsNet};
use crate::{FieldError, TrainConfig};

const MAGIC: &[u8; 8] = b"SDTFIELD";
const VERSION: u32 = 1;

/// The device the crate computes on: burn's Flex CPU backend with autodiff (or CUDA device 0
/// with the `cuda` feature and `SDT_FIELD_DEVICE=cuda`).
pub fn device() -> Device {
    #[cfg(feature = "cuda")]
    if std::env::var("SDT_FIELD_DEVICE").is_ok_and(|v| v == "cuda") {
        return Device::cuda(0).autodiff();
    }
    Device::flex().autodiff()
}

/// The layout of either model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "lowercase")]
pub enum Layout {
    /// Paper-parity MLP.
    Paper(PaperLayout),
    /// Physics-informed field.
    Default(PhysicsLayout),
}

/// Network and latents of either model.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one per model, moved rarely
pub enum Weights {
    /// Paper-parity MLP.
    Paper(PaperNet, PaperLatents),
    /// Physics-informed field.
    Default(PhysicsNet, PhysicsLatents),
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Header {
    pub config: TrainConfig,
    pub layout: Layout,
    pub sequence_ids: Vec<String>,
    pub peak: f64,
    pub iteration: usize,
    pub fingerprint: u64,
}

/// A trained field: the engine stores [`TrainedModel::to_bytes`] as an artifact.
#[derive(Debug, Clone)]
pub struct TrainedModel {
    /// The training configuration.
    pub config: TrainConfig,
    /// The model's sizes and constants.
    pub layout: Layout,
    /// Ids of the training sequences, in latent-row order.
    pub sequence_ids: Vec<String>,
    /// Projection peak used to normalise the losses.
    pub peak: f64,
    /// Iterations done.
    pub iteration: usize,
    /// Network and training latents.
    pub weights: Weights,
    pub(crate) fingerprint: u64,
}

fn push_block(out: &mut Vec<u8>, b: &[u8]) {
    out.extend_from_slice(&(b.len() as u64).to_le_bytes());
    out.extend_from_slice(b);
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

pub(crate) fn record_bytes<M: Module>(m: M) -> Result<Vec<u8>, FieldError> {
    let b = m
        .into_record()
        .into_bytes()
        .map_err(|e| FieldError::Checkpoint(e.to_string()))?;
    Ok(b.to_vec())
}

pub(crate) fn load_module<M: Module>(m: M, bytes: &[u8]) -> Result<M, FieldError> {
    let rec = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| FieldError::Checkpoint(e.to_string()))?;
    m.try_load_record(rec)
        .map_err(|e| FieldError::Checkpoint(e.to_string()))
}

/// The optimizer states saved with a checkpoint.
pub(crate) struct OptimState {
    pub net: ModuleOptimizer,
    pub lat: ModuleOptimizer,
}

impl Layout {
    /// Fresh weights of this layout for `n` latent rows (the modules records are loaded into).
    pub(crate) fn skeleton(&self, n: usize, device: &Device) -> Weights {
        self.fresh(n, &mut ChaCha8Rng::seed_from_u64(0), device)
    }

    /// Freshly initialised weights for `n` latent rows.
    pub(crate) fn fresh(&self, n: usize, rng: &mut ChaCha8Rng, device: &Device) -> Weights {
        let mut rng = rng;
        match self {
            Layout::Paper(l) => Weights::Paper(
                l.init_net(&mut rng, device),
                l.init_latents(n, &mut rng, device),
            ),
            Layout::Default(l) => Weights::Default(
                l.init_net(&mut rng, device),
                l.init_latents(n, &mut rng, device),
            ),
        }
    }
}

impl Weights {
    pub(crate) fn bytes(&self) -> Result<(Vec<u8>, Vec<u8>), FieldError> {
        Ok(match self {
            Weights::Paper(n, l) => (record_bytes(n.clone())?, record_bytes(l.clone())?),
            Weights::Default(n, l) => (record_bytes(n.clone())?, record_bytes(l.clone())?),
        })
    }
    pub(crate) fn load(self, net: &[u8], lat: &[u8]) -> Result<Self, FieldError> {
        Ok(match self {
            Weights::Paper(n, l) => Weights::Paper(load_module(n, net)?, load_module(l, lat)?),
            Weights::Default(n, l) => Weights::Default(load_module(n, net)?, load_module(l, lat)?),
        })
    }
}

impl TrainedModel {
    fn header(&self) -> Header {
        Header {
            config: self.config.clone(),
            layout: self.layout.clone(),
            sequence_ids: self.sequence_ids.clone(),
            peak: self.peak,
            iteration: self.iteration,
            fingerprint: self.fingerprint,
        }
    }

    pub(crate) fn encode(&self, optim: Option<&OptimState>) -> Result<Vec<u8>, FieldError> {
        let mut out = Vec::new();
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        let header = serde_json::to_vec(&self.header())
            .map_err(|e| FieldError::Checkpoint(e.to_string()))?;
        push_block(&mut out, &header);
        let (n, l) = self.weights.bytes()?;
        push_block(&mut out, &n);
        push_block(&mut out, &l);
        if let Some(o) = optim {
            let ck = |e: burn::store::RecordError| FieldError::Checkpoint(e.to_string());
            push_block(&mut out, &o.net.into_bytes().map_err(ck)?);
            push_block(&mut out, &o.lat.into_bytes().map_err(ck)?);
        }
        Ok(out)
    }

    pub(crate) fn decode(
        bytes: &[u8],
        optim: Option<OptimState>,
    ) -> Result<(Self, Option<OptimState>), FieldError> {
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
        let header: Header = serde_json::from_slice(take_block(&mut rest)?)
            .map_err(|e| FieldError::Checkpoint(format!("header: {e}")))?;
        let net = take_block(&mut rest)?;
        let lat = take_block(&mut rest)?;
        let weights = header
            .layout
            .skeleton(header.sequence_ids.len(), &device())
            .load(net, lat)?;
        let optim = match optim {
            Some(o) if !rest.is_empty() => {
                let ck = |e: burn::store::RecordError| FieldError::Checkpoint(e.to_string());
                let n = take_block(&mut rest)?;
                let l = take_block(&mut rest)?;
                Some(OptimState {
                    net: o
                        .net
                        .from_bytes(Bytes::from_bytes_vec(n.to_vec()))
                        .map_err(ck)?,
                    lat: o
                        .lat
                        .from_bytes(Bytes::from_bytes_vec(l.to_vec()))
                        .map_err(ck)?,
                })
            }
            _ => None,
        };
        let model = TrainedModel {
            config: header.config,
            layout: header.layout,
            sequence_ids: header.sequence_ids,
            peak: header.peak,
            iteration: header.iteration,
            weights,
            fingerprint: header.fingerprint,
        };
        Ok((model, optim))
    }

    /// Serialise (burn records of the network and latents, plus a JSON header).
    ///
    /// # Errors
    /// [`FieldError::Checkpoint`] if a record cannot be written.
    pub fn to_bytes(&self) -> Result<Vec<u8>, FieldError> {
        self.encode(None)
    }

    /// Load a model written by [`TrainedModel::to_bytes`] (or a checkpoint).
    ///
    /// # Errors
    /// [`FieldError::Checkpoint`] for bytes that are not a model of this format.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, FieldError> {
        Ok(Self::decode(bytes, None)?.0)
    }
}

/// A trainable parameter with a fixed id, so that records (and thus artifacts) are bit-identical
/// across runs (burn's default ids are random).
pub(crate) fn param<const D: usize>(t: Tensor<D>, id: u64) -> burn::module::Param<Tensor<D>> {
    let mut p = burn::module::Param::from_tensor(t);
    p.id = burn::module::ParamId::from(id);
    p
}
