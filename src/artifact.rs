//! Artifacts: Zarr v3 stores with named arrays, content attributes, attached files and a
//! provenance record.
//!
//! An artifact is a directory that is a Zarr v3 group. Its root `zarr.json` carries two kinds of
//! attributes: the stage's *content* attributes (at the top level, e.g. `times`, `diagnostics`),
//! and `sdt`, the [`Provenance`] record (node, key, parameters, input digests, host, timings…).
//! Arrays are children of the root (`/density`, `/projections`), with `dimension_names` so that
//! xarray names their axes. Other files a stage attaches (figures) live under `files/`.
//!
//! ## Digest
//! The artifact's [`Digest`] covers exactly its content: every array's name, data type, shape,
//! dimension names, array attributes and element bytes (little-endian, C order), every attached
//! file's name and bytes, and the content attributes — never the provenance, which holds wall
//! times and host names. Two runs that compute the same thing therefore publish artifacts with
//! the same digest, which is what lets downstream nodes stay cached (early cutoff).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use ndarray::{ArrayD, ArrayViewD, IxDyn};
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;
use zarrs::array::{Array, ArrayBuilder, DataType};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::{Group, GroupBuilder};

use crate::key::{Digest, Key, canonical_bytes};

/// The artifact layout version, recorded in every artifact.
pub const ARTIFACT_FORMAT: u32 = 1;

/// Chunks are cut so that none is much larger than this many bytes.
const TARGET_CHUNK_BYTES: usize = 4 << 20;

/// Errors reading or writing an artifact.
#[derive(Debug, thiserror::Error)]
pub enum ArtifactError {
    /// A filesystem error.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A Zarr error.
    #[error("{context}: {message}")]
    Zarr {
        /// What was being done.
        context: String,
        /// The cause, as text (zarrs errors are not `Sync` in every version).
        message: String,
    },
    /// An array that the artifact does not have.
    #[error("artifact {path} has no array `{name}` (it has: {have})")]
    MissingArray {
        /// Artifact path.
        path: String,
        /// Requested array.
        name: String,
        /// Arrays it has.
        have: String,
    },
    /// An array of another type or shape than expected.
    #[error("array `{name}` in {path}: {message}")]
    BadArray {
        /// Artifact path.
        path: String,
        /// Array name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// Metadata that cannot be read.
    #[error("artifact {path} has unreadable sdt metadata: {message}")]
    BadMetadata {
        /// Artifact path.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A name that cannot be used for an array or file.
    #[error("invalid artifact entry name `{0}`: use letters, digits, `_`, `-` and `.`")]
    BadName(String),
}

fn zerr(context: impl Into<String>) -> impl FnOnce(&dyn std::fmt::Display) -> ArtifactError {
    let context = context.into();
    move |e| ArtifactError::Zarr {
        context,
        message: e.to_string(),
    }
}

fn ioerr(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> ArtifactError {
    let context = context.into();
    move |source| ArtifactError::Io { context, source }
}

/// Element types that artifacts store.
pub trait Elem:
    zarrs::array::Element + zarrs::array::ElementOwned + bytemuck::Pod + Send + Sync + 'static
{
    /// The Zarr data type name (`float32`, …).
    const NAME: &'static str;
    /// The Zarr data type.
    fn data_type() -> DataType;
    /// The fill value.
    fn fill() -> zarrs::array::builder::ArrayBuilderFillValue;
}

macro_rules! elem {
    ($t:ty, $name:literal, $dt:ident, $zero:expr) => {
        impl Elem for $t {
            const NAME: &'static str = $name;
            fn data_type() -> DataType {
                zarrs::array::data_type::$dt()
            }
            fn fill() -> zarrs::array::builder::ArrayBuilderFillValue {
                let z: $t = $zero;
                z.into()
            }
        }
    };
}
elem!(f32, "float32", float32, 0.0);
elem!(f64, "float64", float64, 0.0);
elem!(i64, "int64", int64, 0);
elem!(u32, "uint32", uint32, 0);
elem!(u8, "uint8", uint8, 0);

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

/// The provenance record stored as the `sdt` attribute of every artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Artifact layout version.
    pub format: u32,
    /// The node id, e.g. `simulate[params=3]`.
    pub node: String,
    /// The pipeline's name.
    pub pipeline: String,
    /// The stage kind.
    pub kind: String,
    /// The stage implementation version.
    pub version: u32,
    /// The artifact schema version.
    pub schema: u32,
    /// The node's key.
    pub key: Key,
    /// The content digest.
    pub digest: Digest,
    /// Canonical parameters.
    pub params: Json,
    /// The node's seed, for seeded stages.
    pub seed: Option<u64>,
    /// Input slot → bound artifacts.
    pub inputs: BTreeMap<String, Vec<InputRecord>>,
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

/// Writes one artifact into a (temporary) directory.
pub struct ArtifactWriter {
    dir: PathBuf,
    store: Arc<FilesystemStore>,
    arrays: BTreeMap<String, ArrayRecord>,
    files: BTreeMap<String, Digest>,
    attrs: serde_json::Map<String, Json>,
    zstd_level: i32,
}

fn check_name(name: &str) -> Result<(), ArtifactError> {
    let ok = !name.is_empty()
        && name != "files"
        && name != "sdt"
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(())
    } else {
        Err(ArtifactError::BadName(name.to_string()))
    }
}

/// Writes one array at `path` of `store` the way every sdt artifact and release stores arrays:
/// [`chunk_shape`] chunks, zstd at `zstd_level`, dimension names, attributes, no zarrs-specific
/// metadata. An error is `(what was being done, the cause)`.
pub fn store_array<T: Elem>(
    store: &Arc<FilesystemStore>,
    path: &str,
    shape: &[u64],
    dims: &[&str],
    data: &[T],
    attrs: serde_json::Map<String, Json>,
    zstd_level: i32,
) -> Result<(), (String, String)> {
    let fail = |what: &str| {
        let context = format!("{what} {}", path.trim_start_matches('/'));
        move |e: &dyn std::fmt::Display| (context, e.to_string())
    };
    let chunks = chunk_shape(shape, std::mem::size_of::<T>());
    let mut builder = ArrayBuilder::new(shape.to_vec(), chunks, T::data_type(), T::fill());
    builder
        .bytes_to_bytes_codecs(vec![Arc::new(zarrs::array::codec::ZstdCodec::new(
            zstd_level, false,
        ))])
        .dimension_names(Some(dims.to_vec()))
        .attributes(attrs);
    let array = builder
        .build(store.clone(), path)
        .map_err(|e| fail("creating array")(&e))?;
    let opts = zarrs::array::ArrayMetadataOptions::default().with_include_zarrs_metadata(false);
    array
        .store_metadata_opt(&opts)
        .map_err(|e| fail("writing metadata of")(&e))?;
    if !data.is_empty() {
        array
            .store_array_subset(&array.subset_all(), data)
            .map_err(|e| fail("writing array")(&e))?;
    }
    Ok(())
}

/// Chunk shape: whole trailing axes, leading axes cut until a chunk is about
/// `TARGET_CHUNK_BYTES` (4 MiB).
pub fn chunk_shape(shape: &[u64], elem_bytes: usize) -> Vec<u64> {
    let mut chunk: Vec<u64> = shape.iter().map(|&s| s.max(1)).collect();
    let bytes = |c: &[u64]| c.iter().product::<u64>() as usize * elem_bytes;
    for axis in 0..chunk.len() {
        while chunk[axis] > 1 && bytes(&chunk) > TARGET_CHUNK_BYTES {
            chunk[axis] = chunk[axis].div_ceil(2);
        }
    }
    chunk
}

/// The digest of one array: blake3 over its name, data type, shape, dimension names, array
/// attributes and element bytes (little-endian, C order), as recorded in [`ArrayRecord::digest`].
pub fn array_digest<T: Elem>(
    name: &str,
    shape: &[u64],
    dims: &[String],
    attrs: &serde_json::Map<String, Json>,
    data: &[T],
) -> Digest {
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
    hash_elements(&mut h, data);
    Digest::from_bytes(*h.finalize().as_bytes())
}

fn hash_elements<T: Elem>(h: &mut blake3::Hasher, data: &[T]) {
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

fn file_digest(name: &str, bytes: &[u8]) -> Digest {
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

impl ArtifactWriter {
    /// Starts an artifact in `dir` (created if missing; it should be empty).
    pub fn create(dir: &Path) -> Result<Self, ArtifactError> {
        std::fs::create_dir_all(dir).map_err(ioerr(format!("creating {}", dir.display())))?;
        let store = Arc::new(
            FilesystemStore::new(dir)
                .map_err(|e| zerr(format!("opening store {}", dir.display()))(&e))?,
        );
        Ok(Self {
            dir: dir.to_path_buf(),
            store,
            arrays: BTreeMap::new(),
            files: BTreeMap::new(),
            attrs: serde_json::Map::new(),
            zstd_level: 3,
        })
    }

    /// The directory being written.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes an array with dimension names (one per axis).
    pub fn array<T: Elem>(
        &mut self,
        name: &str,
        dims: &[&str],
        data: ArrayViewD<'_, T>,
    ) -> Result<&mut Self, ArtifactError> {
        self.array_with_attrs(name, dims, data, serde_json::Map::new())
    }

    /// Writes an array with dimension names and array-level attributes (units, descriptions).
    pub fn array_with_attrs<T: Elem>(
        &mut self,
        name: &str,
        dims: &[&str],
        data: ArrayViewD<'_, T>,
        attrs: serde_json::Map<String, Json>,
    ) -> Result<&mut Self, ArtifactError> {
        check_name(name)?;
        let bad = |message: String| ArtifactError::BadArray {
            path: self.dir.display().to_string(),
            name: name.to_string(),
            message,
        };
        if self.arrays.contains_key(name) {
            return Err(bad("written twice".into()));
        }
        if dims.len() != data.ndim() {
            return Err(bad(format!(
                "{} dimension names for {} axes",
                dims.len(),
                data.ndim()
            )));
        }
        let shape: Vec<u64> = data.shape().iter().map(|&s| s as u64).collect();
        let std = data.as_standard_layout();
        let slice = std.as_slice().expect("standard layout is contiguous");
        let dim_names: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
        let digest = array_digest(name, &shape, &dim_names, &attrs, slice);

        store_array(
            &self.store,
            &format!("/{name}"),
            &shape,
            dims,
            slice,
            attrs,
            self.zstd_level,
        )
        .map_err(|(context, message)| ArtifactError::Zarr { context, message })?;
        self.arrays.insert(
            name.to_string(),
            ArrayRecord {
                dtype: T::NAME.into(),
                shape,
                dims: dim_names,
                digest,
            },
        );
        Ok(self)
    }

    /// Sets a content attribute (part of the digest).
    pub fn attr(&mut self, key: &str, value: impl Serialize) -> Result<&mut Self, ArtifactError> {
        let v = serde_json::to_value(value).map_err(|e| ArtifactError::BadMetadata {
            path: self.dir.display().to_string(),
            message: e.to_string(),
        })?;
        if key == "sdt" {
            return Err(ArtifactError::BadName(key.into()));
        }
        self.attrs.insert(key.to_string(), v);
        Ok(self)
    }

    /// Attaches a file (a figure, a report) under `files/NAME`.
    pub fn file(&mut self, name: &str, bytes: &[u8]) -> Result<&mut Self, ArtifactError> {
        if name.is_empty()
            || name.starts_with('.')
            || !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
        {
            return Err(ArtifactError::BadName(name.to_string()));
        }
        let dir = self.dir.join("files");
        std::fs::create_dir_all(&dir).map_err(ioerr("creating files/"))?;
        std::fs::write(dir.join(name), bytes).map_err(ioerr(format!("writing files/{name}")))?;
        self.files
            .insert(name.to_string(), file_digest(name, bytes));
        Ok(self)
    }

    /// The names of the arrays written so far.
    pub fn array_names(&self) -> impl Iterator<Item = &str> {
        self.arrays.keys().map(String::as_str)
    }

    /// The content digest of what has been written.
    pub fn digest(&self) -> Digest {
        artifact_digest(&self.attrs, &self.arrays, &self.files)
    }

    /// Writes the root group metadata with provenance, completing the store. `fill` receives the
    /// arrays, files and digest and returns the full provenance record.
    pub fn finish(
        self,
        fill: impl FnOnce(
            &BTreeMap<String, ArrayRecord>,
            &BTreeMap<String, Digest>,
            Digest,
        ) -> Provenance,
    ) -> Result<Provenance, ArtifactError> {
        let digest = self.digest();
        let prov = fill(&self.arrays, &self.files, digest);
        let mut attrs = self.attrs.clone();
        attrs.insert(
            "sdt".into(),
            serde_json::to_value(&prov).map_err(|e| ArtifactError::BadMetadata {
                path: self.dir.display().to_string(),
                message: e.to_string(),
            })?,
        );
        let group = GroupBuilder::new()
            .attributes(attrs)
            .build(self.store.clone(), "/")
            .map_err(|e| zerr("creating root group")(&e))?;
        group
            .store_metadata()
            .map_err(|e| zerr("writing root group metadata")(&e))?;
        Ok(prov)
    }
}

/// Reads a published artifact.
#[derive(Clone)]
pub struct ArtifactReader {
    dir: PathBuf,
    store: Arc<FilesystemStore>,
    attrs: serde_json::Map<String, Json>,
    provenance: Provenance,
}

impl std::fmt::Debug for ArtifactReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArtifactReader")
            .field("dir", &self.dir)
            .field("node", &self.provenance.node)
            .finish()
    }
}

impl ArtifactReader {
    /// Opens the artifact in `dir`.
    pub fn open(dir: &Path) -> Result<Self, ArtifactError> {
        let path = dir.display().to_string();
        let store = Arc::new(
            FilesystemStore::new(dir).map_err(|e| zerr(format!("opening store {path}"))(&e))?,
        );
        let group =
            Group::open(store.clone(), "/").map_err(|e| zerr(format!("opening {path}"))(&e))?;
        let mut attrs = group.attributes().clone();
        let sdt = attrs
            .remove("sdt")
            .ok_or_else(|| ArtifactError::BadMetadata {
                path: path.clone(),
                message: "no `sdt` attribute".into(),
            })?;
        let provenance: Provenance =
            serde_json::from_value(sdt).map_err(|e| ArtifactError::BadMetadata {
                path: path.clone(),
                message: e.to_string(),
            })?;
        Ok(Self {
            dir: dir.to_path_buf(),
            store,
            attrs,
            provenance,
        })
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
    /// The provenance record.
    pub fn provenance(&self) -> &Provenance {
        &self.provenance
    }
    /// The content digest recorded at publication.
    pub fn digest(&self) -> Digest {
        self.provenance.digest
    }
    /// Content attributes.
    pub fn attrs(&self) -> &serde_json::Map<String, Json> {
        &self.attrs
    }
    /// One content attribute, deserialised.
    pub fn attr<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T, ArtifactError> {
        let v = self
            .attrs
            .get(key)
            .ok_or_else(|| ArtifactError::BadMetadata {
                path: self.dir.display().to_string(),
                message: format!("no attribute `{key}`"),
            })?;
        serde_json::from_value(v.clone()).map_err(|e| ArtifactError::BadMetadata {
            path: self.dir.display().to_string(),
            message: format!("attribute `{key}`: {e}"),
        })
    }
    /// Whether it has an array called `name`.
    pub fn has_array(&self, name: &str) -> bool {
        self.provenance.arrays.contains_key(name)
    }
    /// The record of an array.
    pub fn array_record(&self, name: &str) -> Result<&ArrayRecord, ArtifactError> {
        self.provenance
            .arrays
            .get(name)
            .ok_or_else(|| ArtifactError::MissingArray {
                path: self.dir.display().to_string(),
                name: name.to_string(),
                have: self
                    .provenance
                    .arrays
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    fn open_array<T: Elem>(&self, name: &str) -> Result<Array<FilesystemStore>, ArtifactError> {
        let rec = self.array_record(name)?;
        if rec.dtype != T::NAME {
            return Err(ArtifactError::BadArray {
                path: self.dir.display().to_string(),
                name: name.into(),
                message: format!("is {}, not {}", rec.dtype, T::NAME),
            });
        }
        Array::open(self.store.clone(), &format!("/{name}"))
            .map_err(|e| zerr(format!("opening array {name}"))(&e))
    }

    /// Reads a whole array.
    pub fn read<T: Elem>(&self, name: &str) -> Result<ArrayD<T>, ArtifactError> {
        let array = self.open_array::<T>(name)?;
        let shape: Vec<usize> = array.shape().iter().map(|&s| s as usize).collect();
        if shape.iter().product::<usize>() == 0 {
            return Ok(ArrayD::from_shape_vec(IxDyn(&shape), Vec::new()).expect("empty"));
        }
        let v: Vec<T> = array
            .retrieve_array_subset(&array.subset_all())
            .map_err(|e| zerr(format!("reading array {name}"))(&e))?;
        ArrayD::from_shape_vec(IxDyn(&shape), v).map_err(|e| ArtifactError::BadArray {
            path: self.dir.display().to_string(),
            name: name.into(),
            message: e.to_string(),
        })
    }

    /// Reads the part of an array given by one index range per axis.
    pub fn read_subset<T: Elem>(
        &self,
        name: &str,
        ranges: &[std::ops::Range<u64>],
    ) -> Result<ArrayD<T>, ArtifactError> {
        let array = self.open_array::<T>(name)?;
        if ranges.len() != array.shape().len()
            || ranges
                .iter()
                .zip(array.shape())
                .any(|(r, &s)| r.end > s || r.start > r.end)
        {
            return Err(ArtifactError::BadArray {
                path: self.dir.display().to_string(),
                name: name.into(),
                message: format!("subset {ranges:?} is outside shape {:?}", array.shape()),
            });
        }
        let shape: Vec<usize> = ranges.iter().map(|r| (r.end - r.start) as usize).collect();
        let subset = zarrs::array::ArraySubset::new_with_ranges(ranges);
        let v: Vec<T> = array
            .retrieve_array_subset(&subset)
            .map_err(|e| zerr(format!("reading array {name}"))(&e))?;
        ArrayD::from_shape_vec(IxDyn(&shape), v).map_err(|e| ArtifactError::BadArray {
            path: self.dir.display().to_string(),
            name: name.into(),
            message: e.to_string(),
        })
    }

    /// An attached file's bytes.
    pub fn file(&self, name: &str) -> Result<Vec<u8>, ArtifactError> {
        std::fs::read(self.dir.join("files").join(name)).map_err(ioerr(format!(
            "reading files/{name} of {}",
            self.dir.display()
        )))
    }

    /// Array-level attributes.
    pub fn array_attrs(&self, name: &str) -> Result<serde_json::Map<String, Json>, ArtifactError> {
        self.array_record(name)?;
        let meta = std::fs::read(self.dir.join(name).join("zarr.json"))
            .map_err(ioerr(format!("reading {name}/zarr.json")))?;
        let v: Json = serde_json::from_slice(&meta).map_err(|e| ArtifactError::BadMetadata {
            path: self.dir.display().to_string(),
            message: e.to_string(),
        })?;
        let mut attrs = v
            .get("attributes")
            .and_then(Json::as_object)
            .cloned()
            .unwrap_or_default();
        // Written by zarrs itself in some configurations; not part of the content.
        attrs.remove("_zarrs");
        Ok(attrs)
    }

    /// Re-reads every array and file and recomputes every digest. Returns what does not match.
    pub fn verify(&self) -> Vec<String> {
        let mut problems = Vec::new();
        let mut arrays = BTreeMap::new();
        for (name, rec) in &self.provenance.arrays {
            let attrs = match self.array_attrs(name) {
                Ok(a) => a,
                Err(e) => {
                    problems.push(e.to_string());
                    continue;
                }
            };
            let d = match rec.dtype.as_str() {
                "float32" => self.read::<f32>(name).map(|a| {
                    array_digest(
                        name,
                        &rec.shape,
                        &rec.dims,
                        &attrs,
                        a.as_slice().expect("std"),
                    )
                }),
                "float64" => self.read::<f64>(name).map(|a| {
                    array_digest(
                        name,
                        &rec.shape,
                        &rec.dims,
                        &attrs,
                        a.as_slice().expect("std"),
                    )
                }),
                "int64" => self.read::<i64>(name).map(|a| {
                    array_digest(
                        name,
                        &rec.shape,
                        &rec.dims,
                        &attrs,
                        a.as_slice().expect("std"),
                    )
                }),
                "uint32" => self.read::<u32>(name).map(|a| {
                    array_digest(
                        name,
                        &rec.shape,
                        &rec.dims,
                        &attrs,
                        a.as_slice().expect("std"),
                    )
                }),
                "uint8" => self.read::<u8>(name).map(|a| {
                    array_digest(
                        name,
                        &rec.shape,
                        &rec.dims,
                        &attrs,
                        a.as_slice().expect("std"),
                    )
                }),
                other => {
                    problems.push(format!("array `{name}` has unknown type {other}"));
                    continue;
                }
            };
            match d {
                Ok(d) if d == rec.digest => {}
                Ok(d) => problems.push(format!(
                    "array `{name}` digest {} does not match recorded {}",
                    d.short(),
                    rec.digest.short()
                )),
                Err(e) => problems.push(e.to_string()),
            }
            arrays.insert(name.clone(), rec.clone());
        }
        for (name, rec) in &self.provenance.files {
            match self.file(name) {
                Ok(b) if file_digest(name, &b) == *rec => {}
                Ok(_) => problems.push(format!("file `{name}` does not match its recorded digest")),
                Err(e) => problems.push(e.to_string()),
            }
        }
        let d = artifact_digest(&self.attrs, &self.provenance.arrays, &self.provenance.files);
        if d != self.provenance.digest {
            problems.push(format!(
                "content digest {} does not match recorded {}",
                d.short(),
                self.provenance.digest.short()
            ));
        }
        problems
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prov(
        arrays: &BTreeMap<String, ArrayRecord>,
        files: &BTreeMap<String, Digest>,
        digest: Digest,
    ) -> Provenance {
        Provenance {
            format: ARTIFACT_FORMAT,
            node: "n".into(),
            pipeline: "p".into(),
            kind: "k".into(),
            version: 1,
            schema: 1,
            key: Key::from_bytes([1; 32]),
            digest,
            params: Json::Null,
            seed: None,
            inputs: BTreeMap::new(),
            arrays: arrays.clone(),
            files: files.clone(),
            sdt_version: "0".into(),
            wall_seconds: 0.0,
            threads: 1,
            host: "h".into(),
            started: String::new(),
            finished: String::new(),
        }
    }

    fn write(dir: &Path, scale: f32) -> Provenance {
        let mut w = ArtifactWriter::create(dir).unwrap();
        let a = ndarray::Array3::<f32>::from_shape_fn((3, 4, 5), |(t, z, r)| {
            scale * (t * 100 + z * 10 + r) as f32
        });
        w.array("density", &["t", "z", "r"], a.view().into_dyn())
            .unwrap();
        w.array(
            "times",
            &["t"],
            ndarray::arr1(&[0.0f64, 0.5, 1.0]).view().into_dyn(),
        )
        .unwrap();
        w.attr("note", "hello").unwrap();
        w.file("fig.png", b"not really a png").unwrap();
        w.finish(prov).unwrap()
    }

    #[test]
    fn round_trip_and_digest_is_content_only() {
        let tmp = tempfile::tempdir().unwrap();
        let p1 = write(&tmp.path().join("a"), 1.0);
        let p2 = write(&tmp.path().join("b"), 1.0);
        let p3 = write(&tmp.path().join("c"), 2.0);
        assert_eq!(p1.digest, p2.digest);
        assert_ne!(p1.digest, p3.digest);
        let r = ArtifactReader::open(&tmp.path().join("a")).unwrap();
        let d: ArrayD<f32> = r.read("density").unwrap();
        assert_eq!(d.shape(), [3, 4, 5]);
        assert_eq!(d[[2, 3, 4]], 234.0);
        let s: ArrayD<f32> = r.read_subset("density", &[1..2, 0..4, 2..4]).unwrap();
        assert_eq!(s.shape(), [1, 4, 2]);
        assert_eq!(s[[0, 1, 0]], 112.0);
        assert_eq!(r.attr::<String>("note").unwrap(), "hello");
        assert_eq!(r.file("fig.png").unwrap(), b"not really a png");
        assert!(r.verify().is_empty(), "{:?}", r.verify());
        assert!(r.read::<f64>("density").is_err());
        assert!(r.read::<f32>("nope").is_err());
    }

    #[test]
    fn verify_catches_changed_bytes() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("a");
        write(&dir, 1.0);
        std::fs::write(dir.join("files").join("fig.png"), b"tampered").unwrap();
        let r = ArtifactReader::open(&dir).unwrap();
        let problems = r.verify();
        assert_eq!(problems.len(), 1, "{problems:?}");
        // Corrupt a chunk of an array too.
        let chunk = walk(&dir.join("density"))
            .into_iter()
            .find(|p| p.components().any(|c| c.as_os_str() == "c"))
            .unwrap();
        std::fs::write(&chunk, b"garbage").unwrap();
        let problems = ArtifactReader::open(&dir).unwrap().verify();
        assert!(
            problems.iter().any(|p| p.contains("density")),
            "{problems:?}"
        );
    }

    fn walk(dir: &Path) -> Vec<PathBuf> {
        let mut out = Vec::new();
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                out.extend(walk(&p))
            } else {
                out.push(p)
            }
        }
        out
    }

    #[test]
    fn chunks_stay_near_the_target() {
        assert_eq!(chunk_shape(&[20, 72, 128, 128], 4), vec![1, 36, 128, 128]);
        assert_eq!(chunk_shape(&[3, 4], 4), vec![3, 4]);
        assert_eq!(chunk_shape(&[0], 4), vec![1]);
    }
}
