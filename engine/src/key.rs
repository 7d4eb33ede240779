//! Content keys and digests.
//!
//! Two kinds of 32-byte blake3 hashes flow through the engine and must never be confused:
//!
//! - a [`Key`] names a *computation*: the stage kind, its implementation version, its canonical
//!   parameters, its seed, the content digests of its inputs and the artifact schema version;
//! - a [`Digest`] names *content*: the bytes and content attributes of a published artifact.
//!
//! A node's key is made from the [`Digest`]s of its inputs, never from their keys, so a recomputed
//! artifact whose bytes did not change stops recomputation downstream (early cutoff).
//!
//! ## Canonical encoding
//! Parameters are hashed through [`canonical_bytes`], a small self-delimiting binary encoding of a
//! JSON value in which every object is written with its keys sorted by their UTF-8 bytes, every
//! number keeps its type (unsigned, signed or float, floats by their IEEE-754 bits) and every
//! string and container is length-prefixed. Two values encode to the same bytes exactly when they
//! are equal as typed JSON values, whatever the order in which their keys were written.

use std::fmt;
use std::marker::PhantomData;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Marker for the hash of a computation (see [`Key`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum KeyKind {}
/// Marker for the hash of artifact content (see [`Digest`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ContentKind {}

/// A typed 32-byte blake3 hash: `Hash<KeyKind>` and `Hash<ContentKind>` cannot be mixed up.
pub struct Hash<K> {
    bytes: [u8; 32],
    kind: PhantomData<K>,
}

/// The key of a node: what is computed, from what.
pub type Key = Hash<KeyKind>;
/// The digest of an artifact's content.
pub type Digest = Hash<ContentKind>;

impl<K> Hash<K> {
    /// Wraps raw hash bytes.
    pub const fn from_bytes(bytes: [u8; 32]) -> Self {
        Self {
            bytes,
            kind: PhantomData,
        }
    }
    /// The raw bytes.
    pub const fn as_bytes(&self) -> &[u8; 32] {
        &self.bytes
    }
    /// Full lowercase hex (64 characters).
    pub fn to_hex(&self) -> String {
        blake3::Hash::from_bytes(self.bytes).to_hex().to_string()
    }
    /// The first 12 hex characters, for display.
    pub fn short(&self) -> String {
        let mut s = self.to_hex();
        s.truncate(12);
        s
    }
}

impl<K> Clone for Hash<K> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<K> Copy for Hash<K> {}
impl<K> PartialEq for Hash<K> {
    fn eq(&self, other: &Self) -> bool {
        self.bytes == other.bytes
    }
}
impl<K> Eq for Hash<K> {}
impl<K> PartialOrd for Hash<K> {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl<K> Ord for Hash<K> {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.bytes.cmp(&other.bytes)
    }
}
impl<K> std::hash::Hash for Hash<K> {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.bytes.hash(state);
    }
}
impl<K> fmt::Debug for Hash<K> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.short())
    }
}
impl<K> fmt::Display for Hash<K> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_hex())
    }
}

/// A string that is not 64 hex characters.
#[derive(Debug, thiserror::Error)]
#[error("`{0}` is not a 64-character hex hash")]
pub struct ParseHashError(String);

impl<K> FromStr for Hash<K> {
    type Err = ParseHashError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        blake3::Hash::from_hex(s)
            .map(|h| Self::from_bytes(*h.as_bytes()))
            .map_err(|_| ParseHashError(s.to_string()))
    }
}
impl<K> Serialize for Hash<K> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_hex())
    }
}
impl<'de, K> Deserialize<'de> for Hash<K> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Version of the key recipe itself; bumping it invalidates every cached artifact.
pub const KEY_FORMAT: u32 = 1;

/// Everything that goes into a node's key, in one place.
#[derive(Debug, Clone)]
pub struct KeyInputs<'a> {
    /// The stage kind, e.g. `simulate`.
    pub kind: &'a str,
    /// The stage implementation's version (bumped when its semantics change).
    pub version: u32,
    /// The artifact schema version the stage writes.
    pub schema: u32,
    /// Canonical parameters (typed, defaults filled in).
    pub params: &'a serde_json::Value,
    /// The node's seed, for stages that draw random numbers.
    pub seed: Option<u64>,
    /// Input slots in sorted order, each with the digests of the artifacts bound to it, in order.
    pub inputs: &'a [(String, Vec<Digest>)],
}

impl KeyInputs<'_> {
    /// Hashes the inputs into a [`Key`].
    pub fn key(&self) -> Key {
        let mut h = blake3::Hasher::new();
        h.update(b"sdt-node-key\0");
        h.update(&KEY_FORMAT.to_le_bytes());
        put_str(&mut h, self.kind);
        h.update(&self.version.to_le_bytes());
        h.update(&self.schema.to_le_bytes());
        let params = canonical_bytes(self.params);
        h.update(&(params.len() as u64).to_le_bytes());
        h.update(&params);
        match self.seed {
            Some(s) => {
                h.update(&[1]);
                h.update(&s.to_le_bytes());
            }
            None => {
                h.update(&[0]);
            }
        }
        let mut slots: Vec<&(String, Vec<Digest>)> = self.inputs.iter().collect();
        slots.sort_by(|a, b| a.0.cmp(&b.0));
        h.update(&(slots.len() as u64).to_le_bytes());
        for (slot, digests) in slots {
            put_str(&mut h, slot);
            h.update(&(digests.len() as u64).to_le_bytes());
            for d in digests {
                h.update(d.as_bytes());
            }
        }
        Key::from_bytes(*h.finalize().as_bytes())
    }
}

fn put_str(h: &mut blake3::Hasher, s: &str) {
    h.update(&(s.len() as u64).to_le_bytes());
    h.update(s.as_bytes());
}

/// The canonical binary encoding of a JSON value (see the module docs).
pub fn canonical_bytes(v: &serde_json::Value) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    encode(v, &mut out);
    out
}

fn encode(v: &serde_json::Value, out: &mut Vec<u8>) {
    use serde_json::Value;
    match v {
        Value::Null => out.push(b'n'),
        Value::Bool(b) => {
            out.push(b'b');
            out.push(u8::from(*b));
        }
        Value::Number(n) => {
            if let Some(u) = n.as_u64() {
                out.push(b'u');
                out.extend_from_slice(&u.to_le_bytes());
            } else if let Some(i) = n.as_i64() {
                out.push(b'i');
                out.extend_from_slice(&i.to_le_bytes());
            } else {
                // serde_json numbers are finite; normalise -0.0 so that it equals 0.0.
                let f = n.as_f64().unwrap_or(0.0);
                let f = if f == 0.0 { 0.0 } else { f };
                out.push(b'f');
                out.extend_from_slice(&f.to_bits().to_le_bytes());
            }
        }
        Value::String(s) => {
            out.push(b's');
            out.extend_from_slice(&(s.len() as u64).to_le_bytes());
            out.extend_from_slice(s.as_bytes());
        }
        Value::Array(a) => {
            out.push(b'a');
            out.extend_from_slice(&(a.len() as u64).to_le_bytes());
            for x in a {
                encode(x, out);
            }
        }
        Value::Object(m) => {
            out.push(b'm');
            out.extend_from_slice(&(m.len() as u64).to_le_bytes());
            let mut entries: Vec<(&String, &Value)> = m.iter().collect();
            entries.sort_by(|a, b| a.0.as_bytes().cmp(b.0.as_bytes()));
            for (k, x) in entries {
                out.extend_from_slice(&(k.len() as u64).to_le_bytes());
                out.extend_from_slice(k.as_bytes());
                encode(x, out);
            }
        }
    }
}

/// blake3 of a JSON value's canonical encoding, as a content [`Digest`].
pub fn digest_json(v: &serde_json::Value) -> Digest {
    Digest::from_bytes(*blake3::hash(&canonical_bytes(v)).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn key_order_does_not_matter_but_values_and_types_do() {
        let a = json!({"a": 1, "b": [1.5, "x"], "c": {"y": true, "x": null}});
        let b: serde_json::Value =
            serde_json::from_str(r#"{"c": {"x": null, "y": true}, "b": [1.5, "x"], "a": 1}"#)
                .unwrap();
        assert_eq!(canonical_bytes(&a), canonical_bytes(&b));
        assert_ne!(
            canonical_bytes(&json!({"a": 1})),
            canonical_bytes(&json!({"a": 1.0}))
        );
        assert_ne!(
            canonical_bytes(&json!({"a": 1})),
            canonical_bytes(&json!({"a": 2}))
        );
        assert_ne!(
            canonical_bytes(&json!(["ab", "c"])),
            canonical_bytes(&json!(["a", "bc"]))
        );
        assert_eq!(canonical_bytes(&json!(0.0)), canonical_bytes(&json!(-0.0)));
    }

    #[test]
    fn key_changes_with_each_ingredient() {
        let p = json!({"n": 3});
        let d = Digest::from_bytes([7; 32]);
        let inputs = vec![("x".to_string(), vec![d])];
        let base = KeyInputs {
            kind: "k",
            version: 1,
            schema: 1,
            params: &p,
            seed: None,
            inputs: &inputs,
        };
        let k0 = base.key();
        assert_eq!(k0, base.clone().key());
        let p2 = json!({"n": 4});
        let other_inputs = vec![("x".to_string(), vec![Digest::from_bytes([8; 32])])];
        let variants = [
            KeyInputs {
                kind: "j",
                ..base.clone()
            },
            KeyInputs {
                version: 2,
                ..base.clone()
            },
            KeyInputs {
                schema: 2,
                ..base.clone()
            },
            KeyInputs {
                params: &p2,
                ..base.clone()
            },
            KeyInputs {
                seed: Some(0),
                ..base.clone()
            },
            KeyInputs {
                inputs: &other_inputs,
                ..base.clone()
            },
            KeyInputs {
                inputs: &[],
                ..base.clone()
            },
        ];
        for v in variants {
            assert_ne!(v.key(), k0, "{v:?}");
        }
    }

    #[test]
    fn hex_round_trip() {
        let k = Key::from_bytes([0xab; 32]);
        let parsed: Key = k.to_hex().parse().unwrap();
        assert_eq!(parsed, k);
        assert_eq!(k.short().len(), 12);
        assert!("zz".parse::<Key>().is_err());
    }
}
