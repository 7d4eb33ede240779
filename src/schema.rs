//! Typed artifact schemas: one Rust type per artifact family that sdt's stage kinds write, each
//! with its writer and its reader. Stage adapters and the release exchange artifacts only through
//! these types; no code outside this module reads an attribute by its name.
//!
//! A family is an [`ArtifactType`] (what input slots accept, see
//! [`sdt_engine::stage::InputSlot::accepts`]), a serde struct of its content attributes (each
//! field one attribute of the Zarr group, under the field's name) and its arrays. Readers are
//! lazy: they parse the attributes when opened and read an array only when asked.
//!
//! | family | type | written by | arrays |
//! |---|---|---|---|
//! | [`frames`] | `frames` | `simulate`, `import` (`layout = "frames"`) | `density`, `heavy_fraction`, `velocity_r`, `velocity_z`, `r`, `z`, `time` |
//! | [`volume`] | `volume` | `lift`, `perturb`, `import` (`layout = "volumes"`) | `profile` or `volume`, `time` |
//! | [`projections`] | `projections` | `project` | `projections`, `projections_clean`, `angles`, `time` |
//! | [`split`] | `split` | `split` | `roles` |
//! | [`truth`] | `truth` | `truth` | `volume`, `time` |
//! | [`baseline`] | `baseline` | `baseline` | `reconstruction` |
//! | [`model`] | `model` | `train` | `iteration`, `loss`, `psnr`, `files/model.bin` |
//! | [`latents`] | `latents` | `finetune` | `iteration`, `psnr`, `ssim`, `files/latents_K.bin` |
//! | [`evaluation`] | `evaluation` | `evaluate` | `reconstruction`, `files/*` |
//! | [`inference`] | `inference` | `infer` | `forecast_density`, `forecast_profile`, `forecast_projections`, `time` |
//!
//! `docs/artifacts.md` documents every attribute; a test checks it against these types.

pub mod baseline;
pub mod common;
pub mod evaluation;
pub mod frames;
pub mod inference;
pub mod latents;
pub mod lenient;
pub mod model;
pub mod projections;
pub mod split;
pub mod truth;
pub mod volume;

pub use common::{ArtifactRef, FramesInfo, PhysicalParams, Region, SequenceRecord, sequence_id};
pub use sdt_engine::stage::ArtifactType;

/// One artifact family's attributes: the documented list of attribute names (for the docs test)
/// comes from its serde field names.
pub trait Attributes: serde::Serialize + serde::de::DeserializeOwned {
    /// The family's artifact type.
    const TYPE: ArtifactType;
    /// The family's arrays: (name, dtype, dims, whether always present).
    const ARRAYS: &'static [ArrayDoc];
}

/// What the docs say of one array of a family.
#[derive(Debug, Clone, Copy)]
pub struct ArrayDoc {
    /// Array name.
    pub name: &'static str,
    /// Stored type (`float32`, …).
    pub dtype: &'static str,
    /// Dimension names.
    pub dims: &'static [&'static str],
    /// Whether every artifact of the family has it.
    pub always: bool,
}

/// Every family's attribute names and arrays, for `docs/artifacts.md`'s test and `sdt kinds`.
pub fn families() -> Vec<(ArtifactType, Vec<String>, &'static [ArrayDoc])> {
    fn one<A: Attributes>() -> (ArtifactType, Vec<String>, &'static [ArrayDoc]) {
        (A::TYPE, common::field_names::<A>(), A::ARRAYS)
    }
    vec![
        one::<frames::FramesAttrs>(),
        one::<volume::VolumeAttrs>(),
        one::<projections::ProjectionsAttrs>(),
        one::<split::SplitAttrs>(),
        one::<truth::TruthAttrs>(),
        one::<baseline::BaselineAttrs>(),
        one::<model::ModelAttrs>(),
        one::<latents::LatentsAttrs>(),
        one::<evaluation::EvaluationAttrs>(),
        one::<inference::InferenceAttrs>(),
    ]
}
