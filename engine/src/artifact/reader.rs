//! Reading a published artifact.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use ndarray::{ArrayD, IxDyn};
use serde_json::Value as Json;
use zarrs::array::Array;
use zarrs::filesystem::FilesystemStore;
use zarrs::group::Group;

use super::error::{ioerr, zerr};
use super::{ArrayRecord, ArtifactError, Elem, Provenance};
use crate::key::Digest;

/// Reads a published artifact.
#[derive(Clone)]
pub struct ArtifactReader {
    pub(super) dir: PathBuf,
    pub(super) store: Arc<FilesystemStore>,
    pub(super) attrs: serde_json::Map<String, Json>,
    pub(super) provenance: Provenance,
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
}
