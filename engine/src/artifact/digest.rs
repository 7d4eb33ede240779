//! Content digests of arrays, files and whole artifacts (see the module docs of
//! [`crate::artifact`]).

use std::collections::BTreeMap;

use serde_json::Value as Json;

use super::{ARTIFACT_FORMAT, ArrayRecord, Elem};
use crate::key::{Digest, canonical_bytes};

/// The digest of one array: blake3 over its name, data type, shape, dimension names, array
/// attributes and element bytes (little-endian, C order), as recorded in [`ArrayRecord::digest`].
pub fn array_digest<T: Elem>(
    name: &str,
    shape: &[u64],
    dims: &[String],
    attrs: &serde_json::Map<String, Json>,
    data: &[T],
) -> Digest {
    let mut h = array_hasher::<T>(name, shape, dims, attrs);
    hash_elements(&mut h, data);
    Digest::from_bytes(*h.finalize().as_bytes())
}

/// The hasher of [`array_digest`] after everything but the elements: feeding it the elements
/// in row-major order, in any number of pieces ([`hash_elements`]), gives the same digest.
pub(crate) fn array_hasher<T: Elem>(
    name: &str,
    shape: &[u64],
    dims: &[String],
    attrs: &serde_json::Map<String, Json>,
) -> blake3::Hasher {
    let mut h = blake3::Hasher::new();
    h.update(b"sdt-array\0");
    h.update(&(name.len() as u64).to_le_bytes());
    h.update(name.as_bytes());
    h.update(T::NAME.as_bytes());
    h.update(&(shape.len() as u64).to_le_bytes());
    for s in shape {
        h.update(&s.to_le_bytes());
    }
    for d in dims {
        h.update(&(d.len() as u64).to_le_bytes());
        h.update(d.as_bytes());
    }
    let a = canonical_bytes(&Json::Object(attrs.clone()));
    h.update(&(a.len() as u64).to_le_bytes());
    h.update(&a);
    h
}

pub(crate) fn hash_elements<T: Elem>(h: &mut blake3::Hasher, data: &[T]) {
    #[cfg(target_endian = "little")]
    {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        if bytes.len() > (1 << 20) {
            h.update_rayon(bytes);
        } else {
            h.update(bytes);
        }
    }
    #[cfg(target_endian = "big")]
    for x in data {
        let mut b = bytemuck::bytes_of(x).to_vec();
        b.reverse();
        h.update(&b);
    }
}

pub(crate) fn file_digest(name: &str, bytes: &[u8]) -> Digest {
    let mut h = blake3::Hasher::new();
    h.update(b"sdt-file\0");
    h.update(&(name.len() as u64).to_le_bytes());
    h.update(name.as_bytes());
    h.update(bytes);
    Digest::from_bytes(*h.finalize().as_bytes())
}

/// The artifact digest from its parts (see the module docs).
pub fn artifact_digest(
    attrs: &serde_json::Map<String, Json>,
    arrays: &BTreeMap<String, ArrayRecord>,
    files: &BTreeMap<String, Digest>,
) -> Digest {
    let mut h = blake3::Hasher::new();
    h.update(b"sdt-artifact\0");
    h.update(&ARTIFACT_FORMAT.to_le_bytes());
    let a = canonical_bytes(&Json::Object(attrs.clone()));
    h.update(&(a.len() as u64).to_le_bytes());
    h.update(&a);
    h.update(&(arrays.len() as u64).to_le_bytes());
    for (name, rec) in arrays {
        h.update(&(name.len() as u64).to_le_bytes());
        h.update(name.as_bytes());
        h.update(rec.digest.as_bytes());
    }
    h.update(&(files.len() as u64).to_le_bytes());
    for (name, d) in files {
        h.update(&(name.len() as u64).to_le_bytes());
        h.update(name.as_bytes());
        h.update(d.as_bytes());
    }
    Digest::from_bytes(*h.finalize().as_bytes())
}
