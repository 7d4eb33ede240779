//! Writing an artifact into a (temporary) directory.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use ndarray::ArrayViewD;
use serde::Serialize;
use serde_json::Value as Json;
use zarrs::filesystem::FilesystemStore;
use zarrs::group::GroupBuilder;

use super::digest::file_digest;
use super::digest::{array_hasher, hash_elements};
use super::error::{ioerr, zerr};
use super::store::{check_name, create_array, store_slabs};
use super::{
    AnyArray, ArrayRecord, ArtifactError, Elem, Provenance, array_digest, artifact_digest,
    store_array,
};
use crate::key::Digest;

/// The zstd level of every array an artifact stores. Level 1, not zstd's default 3: on a 128³
/// reconstruction (float32, 12.6 MB of chunks) it compresses 4.8 times faster (531 against
/// 111 MB/s) to 2% larger chunks (0.798 against 0.782 of the raw bytes). Floats of measured
/// data compress little at any level, and at level 3 the compression was a fifth of a 128³
/// `evaluate` (BENCHMARKS.md, "One malloc arena that keeps what it frees, and zstd level 1").
/// Digests are of the values, so the level changes no key. A release (`sdt release`) keeps
/// level 3: it is written once and read many times.
pub const ZSTD_LEVEL: i32 = 1;

/// Writes one artifact into a (temporary) directory.
pub struct ArtifactWriter {
    dir: PathBuf,
    store: Arc<FilesystemStore>,
    arrays: BTreeMap<String, ArrayRecord>,
    files: BTreeMap<String, Digest>,
    attrs: serde_json::Map<String, Json>,
    zstd_level: i32,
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
            zstd_level: ZSTD_LEVEL,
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

    /// Checks that `name` is a valid array name not yet written; returns the maker of its
    /// [`ArtifactError::BadArray`] errors.
    fn new_array(
        &self,
        name: &str,
    ) -> Result<impl Fn(String) -> ArtifactError + use<>, ArtifactError> {
        check_name(name)?;
        let written = self.arrays.contains_key(name);
        let (path, name) = (self.dir.display().to_string(), name.to_string());
        let bad = move |message: String| ArtifactError::BadArray {
            path: path.clone(),
            name: name.clone(),
            message,
        };
        if written {
            return Err(bad("written twice".into()));
        }
        Ok(bad)
    }

    /// Writes an array with dimension names and array-level attributes (units, descriptions).
    pub fn array_with_attrs<T: Elem>(
        &mut self,
        name: &str,
        dims: &[&str],
        data: ArrayViewD<'_, T>,
        attrs: serde_json::Map<String, Json>,
    ) -> Result<&mut Self, ArtifactError> {
        let bad = self.new_array(name)?;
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

    /// Starts an array of `shape` to be written in slabs along its first axis, in order
    /// ([`ArrayStream::push`]), so that an array larger than memory can be written piece by
    /// piece. The array is recorded, with the digest [`ArtifactWriter::array`] would give it,
    /// when every slab has been pushed ([`ArrayStream::finish`] with this writer). The stream
    /// does not borrow the writer, so that a stage can report progress while it writes.
    pub fn array_stream<T: Elem>(
        &self,
        name: &str,
        dims: &[&str],
        shape: &[usize],
    ) -> Result<ArrayStream<T>, ArtifactError> {
        let bad = self.new_array(name)?;
        if dims.len() != shape.len() || shape.is_empty() {
            return Err(bad(format!(
                "{} dimension names for {} axes (a stream needs at least one)",
                dims.len(),
                shape.len()
            )));
        }
        let shape: Vec<u64> = shape.iter().map(|&s| s as u64).collect();
        let dim_names: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
        let attrs = serde_json::Map::new();
        let hasher = array_hasher::<T>(name, &shape, &dim_names, &attrs);
        let path = format!("/{name}");
        let array = create_array::<T>(&self.store, &path, &shape, dims, attrs, self.zstd_level)
            .map_err(|(context, message)| ArtifactError::Zarr { context, message })?;
        Ok(ArrayStream {
            dir: self.dir.clone(),
            name: name.to_string(),
            path,
            array,
            hasher,
            shape,
            dims: dim_names,
            next: 0,
            _elem: std::marker::PhantomData,
        })
    }

    /// Writes an array of any stored type (see [`AnyArray`]) with array-level attributes.
    pub fn array_any(
        &mut self,
        name: &str,
        dims: &[&str],
        data: &AnyArray,
        attrs: serde_json::Map<String, Json>,
    ) -> Result<&mut Self, ArtifactError> {
        crate::with_any_array!(data, a => self.array_with_attrs(name, dims, a.view(), attrs))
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

/// An array being written slab by slab ([`ArtifactWriter::array_stream`]).
pub struct ArrayStream<T: Elem> {
    dir: PathBuf,
    name: String,
    path: String,
    array: zarrs::array::Array<FilesystemStore>,
    hasher: blake3::Hasher,
    shape: Vec<u64>,
    dims: Vec<String>,
    next: u64,
    _elem: std::marker::PhantomData<T>,
}

impl<T: Elem> ArrayStream<T> {
    fn bad(&self, message: String) -> ArtifactError {
        ArtifactError::BadArray {
            path: self.dir.display().to_string(),
            name: self.name.clone(),
            message,
        }
    }

    /// Writes the next slabs: `data`'s shape is the array's with any length along the first
    /// axis.
    pub fn push(&mut self, data: ArrayViewD<'_, T>) -> Result<(), ArtifactError> {
        let shape: Vec<u64> = data.shape().iter().map(|&s| s as u64).collect();
        if shape.len() != self.shape.len() || shape[1..] != self.shape[1..] {
            return Err(self.bad(format!(
                "a slab of shape {shape:?} does not fit an array of shape {:?}",
                self.shape
            )));
        }
        if self.next + shape[0] > self.shape[0] {
            return Err(self.bad(format!(
                "{} slabs past {} of {}",
                shape[0], self.next, self.shape[0]
            )));
        }
        if shape[0] == 0 {
            return Ok(());
        }
        let std = data.as_standard_layout();
        let slice = std.as_slice().expect("standard layout is contiguous");
        hash_elements(&mut self.hasher, slice);
        store_slabs(&self.array, &self.path, self.next, shape[0], slice)
            .map_err(|(context, message)| ArtifactError::Zarr { context, message })?;
        self.next += shape[0];
        Ok(())
    }

    /// Records the array in `writer` (the one that started it) once every slab has been
    /// pushed.
    pub fn finish(self, writer: &mut ArtifactWriter) -> Result<(), ArtifactError> {
        if writer.dir != self.dir {
            return Err(self.bad(format!(
                "finished in another artifact ({})",
                writer.dir.display()
            )));
        }
        if writer.arrays.contains_key(&self.name) {
            return Err(self.bad("written twice".into()));
        }
        if self.next != self.shape[0] {
            return Err(self.bad(format!(
                "{} of {} slabs were written",
                self.next, self.shape[0]
            )));
        }
        let digest = Digest::from_bytes(*self.hasher.finalize().as_bytes());
        writer.arrays.insert(
            self.name,
            ArrayRecord {
                dtype: T::NAME.into(),
                shape: self.shape,
                dims: self.dims,
                digest,
            },
        );
        Ok(())
    }
}
