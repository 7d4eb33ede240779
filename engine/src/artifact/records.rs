//! What an artifact records about itself: its arrays, its inputs, and the provenance record.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use crate::key::{Digest, Key};

/// What the provenance says of one array.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArrayRecord {
    /// Zarr data type name.
    pub dtype: String,
    /// Shape.
    pub shape: Vec<u64>,
    /// Dimension names.
    pub dims: Vec<String>,
    /// blake3 of name, type, shape, dims, attributes and bytes.
    pub digest: Digest,
}

/// One input artifact, as recorded in provenance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputRecord {
    /// The upstream node id.
    pub node: String,
    /// Its artifact's digest.
    pub digest: Digest,
}

/// A node's key ingredients as recorded: the node index and every artifact's provenance hold
/// this one record (flattened: the same JSON fields as before), and [`KeyRecipe::key`] hashes
/// it with the one recipe of [`crate::key::KeyInputs`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyRecipe {
    /// The stage kind.
    pub kind: String,
    /// The stage implementation version.
    pub version: u32,
    /// The artifact schema version.
    pub schema: u32,
    /// Canonical parameters.
    pub params: Json,
    /// The node's seed, for seeded stages.
    pub seed: Option<u64>,
    /// Input slot → bound artifacts.
    pub inputs: BTreeMap<String, Vec<InputRecord>>,
}

impl KeyRecipe {
    /// The key these ingredients hash to.
    pub fn key(&self) -> Key {
        let inputs: Vec<(String, Vec<Digest>)> = self
            .inputs
            .iter()
            .map(|(slot, v)| (slot.clone(), v.iter().map(|r| r.digest).collect()))
            .collect();
        crate::key::KeyInputs {
            kind: &self.kind,
            version: self.version,
            schema: self.schema,
            params: &self.params,
            seed: self.seed,
            inputs: &inputs,
        }
        .key()
    }
}

/// The provenance record stored as the `sdt` attribute of every artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Artifact layout version.
    pub format: u32,
    /// The node id, e.g. `simulate[params=3]`.
    pub node: String,
    /// The pipeline's name.
    pub pipeline: String,
    /// What the key was made of.
    #[serde(flatten)]
    pub recipe: KeyRecipe,
    /// The node's key.
    pub key: Key,
    /// The content digest.
    pub digest: Digest,
    /// Arrays.
    pub arrays: BTreeMap<String, ArrayRecord>,
    /// Attached files and their digests.
    pub files: BTreeMap<String, Digest>,
    /// The sdt version that made it.
    pub sdt_version: String,
    /// Seconds the stage ran.
    pub wall_seconds: f64,
    /// Threads available to it.
    pub threads: usize,
    /// Host name.
    pub host: String,
    /// Start time, RFC 3339.
    pub started: String,
    /// End time, RFC 3339.
    pub finished: String,
}
