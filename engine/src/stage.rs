//! The one trait a stage kind implements, and what a running stage sees.
//!
//! A stage kind declares its name, its implementation version (bump it when its output for the
//! same inputs changes), its typed configuration (deserialised with `deny_unknown_fields`, so a
//! misspelt parameter is an error), its input slots and the arrays it writes, and `run`. Domain
//! crates know nothing of this trait: the application's adapters (sdt's `stages` module) turn a configuration into
//! a call of a domain crate and its result into an artifact.

use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value as Json;

use crate::artifact::{ArtifactReader, ArtifactWriter};
use crate::spec::value::PathSegment;

/// The type of artifact a stage kind writes: the name of its schema family (`frames`, `volume`,
/// …). Input slots accept artifact types, never kind names, so a new kind that writes an existing
/// type plugs into every slot that takes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ArtifactType(&'static str);

impl ArtifactType {
    /// The artifact type called `name`.
    pub const fn new(name: &'static str) -> Self {
        Self(name)
    }
    /// Its name.
    pub const fn name(&self) -> &'static str {
        self.0
    }
}

impl std::fmt::Display for ArtifactType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.0)
    }
}

impl Serialize for ArtifactType {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.0)
    }
}

/// How many artifacts an input slot takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arity {
    /// Exactly one (the matching node of the referenced stage).
    One,
    /// Any number (`"stage[*]"`: every node of the referenced stage).
    Many,
}

/// A declared input of a stage kind.
#[derive(Debug, Clone, Copy)]
pub struct InputSlot {
    /// The slot name used in `inputs = { NAME = "stage" }`.
    pub name: &'static str,
    /// One or many.
    pub arity: Arity,
    /// Whether the pipeline must bind it.
    pub required: bool,
    /// The artifact types it accepts (empty: any).
    pub accepts: &'static [ArtifactType],
    /// One line for `sdt kinds`.
    pub doc: &'static str,
}

/// A parameter that failed validation, named as the pipeline file names it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct ParamError {
    /// The parameter's TOML name (dotted for nested tables, e.g. `noise.i0`).
    pub parameter: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl ParamError {
    /// A parameter error.
    pub fn new(parameter: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            parameter: parameter.into(),
            message: message.into(),
        }
    }
}

/// An error from a stage's `run`. Which variant a stage returns decides whether a retry can help
/// ([`crate::exec::NodeError::is_transient`]): a failure or a bad parameter happens again with the
/// same inputs; an I/O failure may not.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// Writing or reading an artifact failed.
    #[error(transparent)]
    Artifact(#[from] crate::artifact::ArtifactError),
    /// The stage failed; the message says why (deterministic).
    #[error("{0}")]
    Failed(String),
    /// A parameter does not fit the data the stage received (deterministic): reported at the
    /// parameter in the pipeline file.
    #[error("parameter `{}`: {}", .0.parameter, .0.message)]
    BadParameter(ParamError),
    /// Reading or writing something outside the artifact failed (may be transient: a full disk,
    /// a network filesystem).
    #[error("{0}")]
    Io(String),
    /// The run was cancelled.
    #[error("cancelled")]
    Cancelled,
}

impl StageError {
    /// A failure with a message.
    pub fn failed(msg: impl std::fmt::Display) -> Self {
        Self::Failed(msg.to_string())
    }

    /// A bad parameter, named as the pipeline file names it (dotted for nested tables).
    pub fn bad_parameter(parameter: impl Into<String>, message: impl Into<String>) -> Self {
        Self::BadParameter(ParamError::new(parameter, message))
    }

    /// An I/O failure with context.
    pub fn io(context: impl std::fmt::Display, e: impl std::fmt::Display) -> Self {
        Self::Io(format!("{context}: {e}"))
    }
}

/// A stage kind.
pub trait Stage: Send + Sync + 'static {
    /// Typed parameters (`#[serde(deny_unknown_fields)]`, defaults filled in). Its JSON schema
    /// (doc comments, defaults, `#[schemars(range(..))]`) is the kind's parameter reference
    /// (`sdt kinds KIND`, [`crate::kinds::parameters`]).
    type Config: DeserializeOwned + Serialize + schemars::JsonSchema + Send + Sync;
    /// The kind's name in pipeline files.
    const KIND: &'static str;
    /// The implementation version: part of every key, bumped when outputs change.
    const VERSION: u32;
    /// The types of artifact it can write (one for most kinds; the first is the default).
    const OUTPUTS: &'static [ArtifactType];
    /// The artifact schema version.
    const SCHEMA: u32 = 1;
    /// Whether the stage draws random numbers (then the node seed is part of its key).
    const SEEDED: bool = false;
    /// One line for `sdt kinds`.
    const SUMMARY: &'static str;
    /// Whether its artifact carries a `metrics` attribute that run records keep (for `sdt diff`).
    const METRICS: bool = false;
    /// Declared inputs.
    fn inputs(&self) -> &'static [InputSlot] {
        &[]
    }
    /// Names of the arrays it writes (checked after every run).
    fn outputs(&self) -> &'static [&'static str] {
        &[]
    }
    /// Which of [`Stage::OUTPUTS`] this configuration writes (default: the first). A kind whose
    /// configuration picks what it makes (`import`'s `layout`) overrides it.
    fn output(&self, _config: &Self::Config) -> ArtifactType {
        Self::OUTPUTS[0]
    }
    /// Checks ranges and combinations the type system cannot.
    fn validate(&self, _config: &Self::Config) -> Result<(), ParamError> {
        Ok(())
    }
    /// The implementation version of this configuration, the one its key holds: [`Stage::VERSION`]
    /// unless a change altered the outputs of some configurations only (`train`'s of one
    /// model), whose older version the others keep so that their cached artifacts stay valid.
    fn version_of(&self, _config: &Self::Config) -> u32 {
        Self::VERSION
    }
    /// Fills in what the parameters depend on outside the pipeline file, after validation and
    /// before the key is computed (e.g. `import` records the digest of the file it reads, so that
    /// editing the file changes the key).
    fn resolve(&self, _config: &mut Self::Config) -> Result<(), ParamError> {
        Ok(())
    }
    /// Computes the artifact.
    fn run(&self, config: &Self::Config, ctx: &mut StageContext<'_>) -> Result<(), StageError>;
}

/// One artifact bound to an input slot.
#[derive(Debug, Clone)]
pub struct BoundInput {
    /// The upstream node id.
    pub node: String,
    /// The upstream node's coordinates (axis → index).
    pub coords: Vec<(String, usize)>,
    /// The artifact.
    pub artifact: ArtifactReader,
}

/// What a running stage sees.
pub struct StageContext<'a> {
    /// The node id.
    pub node: &'a str,
    /// The node's coordinates (axis → index).
    pub coords: &'a [(String, usize)],
    /// The node's seed.
    pub seed: u64,
    /// Bound inputs by slot.
    pub inputs: &'a [(String, Vec<BoundInput>)],
    /// Where the artifact is written.
    pub output: &'a mut ArtifactWriter,
    scratch: PathBuf,
    progress: &'a (dyn Fn(f64, &str) + Sync),
    cancelled: &'a (dyn Fn() -> bool + Sync),
}

impl<'a> StageContext<'a> {
    /// Builds a context (used by the executor and by tests).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        node: &'a str,
        coords: &'a [(String, usize)],
        seed: u64,
        inputs: &'a [(String, Vec<BoundInput>)],
        output: &'a mut ArtifactWriter,
        scratch: PathBuf,
        progress: &'a (dyn Fn(f64, &str) + Sync),
        cancelled: &'a (dyn Fn() -> bool + Sync),
    ) -> Self {
        Self {
            node,
            coords,
            seed,
            inputs,
            output,
            scratch,
            progress,
            cancelled,
        }
    }

    /// The artifacts bound to `slot` (empty if unbound).
    pub fn inputs(&self, slot: &str) -> &'a [BoundInput] {
        self.inputs
            .iter()
            .find(|(s, _)| s == slot)
            .map_or(&[], |(_, v)| v.as_slice())
    }

    /// The single artifact bound to `slot`.
    pub fn input(&self, slot: &str) -> Result<&'a ArtifactReader, StageError> {
        match self.inputs(slot) {
            [one] => Ok(&one.artifact),
            [] => Err(StageError::failed(format!("input `{slot}` is not bound"))),
            many => Err(StageError::failed(format!(
                "input `{slot}` has {} artifacts, expected one",
                many.len()
            ))),
        }
    }

    /// The single artifact bound to `slot`, if bound.
    pub fn optional_input(&self, slot: &str) -> Option<&'a ArtifactReader> {
        self.inputs(slot).first().map(|b| &b.artifact)
    }

    /// A persistent directory for resumable state (checkpoints): it survives a crash of this
    /// node and is removed once its artifact is published.
    pub fn scratch_dir(&self) -> Result<&Path, StageError> {
        std::fs::create_dir_all(&self.scratch).map_err(|e| {
            StageError::io(
                format!("creating scratch dir {}", self.scratch.display()),
                e,
            )
        })?;
        Ok(&self.scratch)
    }

    /// Reports progress (fraction 0..=1 and a short message).
    pub fn progress(&self, fraction: f64, message: &str) {
        (self.progress)(fraction.clamp(0.0, 1.0), message);
    }

    /// Whether the run is being cancelled (long stages should check and return
    /// [`StageError::Cancelled`]).
    pub fn is_cancelled(&self) -> bool {
        (self.cancelled)()
    }
}

/// A configuration that did not deserialise or validate.
#[derive(Debug, Clone)]
pub struct ConfigError {
    /// Where in the parameters (empty: the whole table).
    pub path: Vec<PathSegment>,
    /// What is wrong.
    pub message: String,
}

/// The object-safe form of [`Stage`] the registry stores.
pub trait DynStage: Send + Sync {
    /// Kind name.
    fn kind(&self) -> &'static str;
    /// Implementation version (the latest; see [`DynStage::version_for`]).
    fn version(&self) -> u32;
    /// The implementation version of canonical parameters `params` ([`Stage::version_of`]).
    fn version_for(&self, params: &Json) -> u32;
    /// The types of artifact it can write.
    fn outputs_types(&self) -> &'static [ArtifactType];
    /// The type of artifact canonical parameters `params` make.
    fn output_of(&self, params: &Json) -> ArtifactType;
    /// Schema version.
    fn schema(&self) -> u32;
    /// Seeded.
    fn seeded(&self) -> bool;
    /// Summary.
    fn summary(&self) -> &'static str;
    /// Whether it reports metrics.
    fn reports_metrics(&self) -> bool;
    /// Inputs.
    fn inputs(&self) -> &'static [InputSlot];
    /// Outputs.
    fn outputs(&self) -> &'static [&'static str];
    /// The JSON schema (draft 2020-12) of its configuration, with every nested type under
    /// `$defs`: the source of its parameter reference ([`crate::kinds::parameters`]).
    fn config_schema(&self) -> Json;
    /// Deserialises, validates and re-serialises parameters into canonical form.
    fn canonicalize(&self, params: Json) -> Result<Json, ConfigError>;
    /// Runs on canonical parameters.
    fn run_json(&self, params: &Json, ctx: &mut StageContext<'_>) -> Result<(), StageError>;
}

fn path_of(p: &serde_path_to_error::Path) -> Vec<PathSegment> {
    p.iter()
        .filter_map(|seg| match seg {
            serde_path_to_error::Segment::Map { key } => Some(PathSegment::Key(key.clone())),
            serde_path_to_error::Segment::Seq { index } => Some(PathSegment::Index(*index)),
            serde_path_to_error::Segment::Enum { variant } => {
                Some(PathSegment::Key(variant.clone()))
            }
            serde_path_to_error::Segment::Unknown => None,
        })
        .collect()
}

/// Splits a dotted parameter name into a path.
pub fn dotted_path(name: &str) -> Vec<PathSegment> {
    if name.is_empty() {
        return Vec::new();
    }
    name.split('.')
        .map(|s| PathSegment::Key(s.to_string()))
        .collect()
}

impl<S: Stage> DynStage for S {
    fn kind(&self) -> &'static str {
        S::KIND
    }
    fn version(&self) -> u32 {
        S::VERSION
    }
    fn version_for(&self, params: &Json) -> u32 {
        serde_json::from_value::<S::Config>(params.clone())
            .map_or(S::VERSION, |c| Stage::version_of(self, &c))
    }
    fn outputs_types(&self) -> &'static [ArtifactType] {
        S::OUTPUTS
    }
    fn output_of(&self, params: &Json) -> ArtifactType {
        serde_json::from_value::<S::Config>(params.clone())
            .map_or(S::OUTPUTS[0], |c| Stage::output(self, &c))
    }
    fn schema(&self) -> u32 {
        S::SCHEMA
    }
    fn seeded(&self) -> bool {
        S::SEEDED
    }
    fn summary(&self) -> &'static str {
        S::SUMMARY
    }
    fn reports_metrics(&self) -> bool {
        S::METRICS
    }
    fn inputs(&self) -> &'static [InputSlot] {
        Stage::inputs(self)
    }
    fn outputs(&self) -> &'static [&'static str] {
        Stage::outputs(self)
    }
    fn config_schema(&self) -> Json {
        schemars::SchemaGenerator::new(schemars::generate::SchemaSettings::draft2020_12())
            .into_root_schema_for::<S::Config>()
            .to_value()
    }
    fn canonicalize(&self, params: Json) -> Result<Json, ConfigError> {
        let mut config: S::Config = serde_path_to_error::deserialize(params).map_err(|e| {
            let path = path_of(e.path());
            let mut message = e.into_inner().to_string();
            // serde_json appends " at line L column C" for text input; our input is a value.
            if let Some(i) = message.find(" at line ") {
                message.truncate(i);
            }
            ConfigError { path, message }
        })?;
        self.validate(&config).map_err(|e| ConfigError {
            path: dotted_path(&e.parameter),
            message: e.message,
        })?;
        self.resolve(&mut config).map_err(|e| ConfigError {
            path: dotted_path(&e.parameter),
            message: e.message,
        })?;
        serde_json::to_value(&config).map_err(|e| ConfigError {
            path: Vec::new(),
            message: e.to_string(),
        })
    }
    fn run_json(&self, params: &Json, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let config: S::Config = serde_json::from_value(params.clone()).map_err(|e| {
            StageError::failed(format!("canonical parameters do not deserialise: {e}"))
        })?;
        self.run(&config, ctx)
    }
}
