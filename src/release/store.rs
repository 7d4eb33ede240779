//! A Zarr v3 hierarchy written once, then consolidated: groups with attributes, arrays with
//! dimension names, and the root `zarr.json` carrying every node's metadata inline
//! (`consolidated_metadata`, the form zarr-python's `open_consolidated` reads).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use ndarray::ArrayViewD;
use serde::Serialize;
use serde_json::{Map, Value as Json, json};
use zarrs::filesystem::FilesystemStore;

use crate::Error;
use crate::artifact::{Elem, array_digest, store_array};
use crate::key::Digest;

/// What the manifest says of one released array.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArrayEntry {
    /// Zarr data type name (`float32`, …).
    pub dtype: String,
    /// Shape.
    pub shape: Vec<u64>,
    /// Dimension names.
    pub dims: Vec<String>,
    /// [`array_digest`] of the released array under its own (last path component) name.
    pub digest: Digest,
    /// `copied`: the same digest as the array of the artifact it came from; `derived`: made by
    /// the release (tables, rebuilt voxels, reordered splits).
    pub origin: &'static str,
}

/// Writes the hierarchy under `root`.
pub struct StoreWriter {
    root: PathBuf,
    store: Arc<FilesystemStore>,
    arrays: BTreeMap<String, ArrayEntry>,
}

fn io(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> Error {
    let context = context.into();
    move |source| Error::Io { context, source }
}

fn zerr(context: &str, e: &dyn std::fmt::Display) -> Error {
    Error::Failed(format!("{context}: {e}"))
}

/// A node name that zarr-python, xarray and shells all take without quoting.
pub fn check_node_name(name: &str) -> Result<(), Error> {
    let ok = !name.is_empty()
        && !name.starts_with('.')
        && !name.starts_with("__")
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(())
    } else {
        Err(Error::Failed(format!(
            "`{name}` cannot name a Zarr node: use letters, digits, `_`, `-` and `.`"
        )))
    }
}

impl StoreWriter {
    /// Starts a hierarchy in `root` (created; it should be empty).
    pub fn create(root: &Path) -> Result<Self, Error> {
        std::fs::create_dir_all(root).map_err(io(format!("creating {}", root.display())))?;
        let store = Arc::new(
            FilesystemStore::new(root)
                .map_err(|e| zerr(&format!("opening store {}", root.display()), &e))?,
        );
        Ok(Self {
            root: root.to_path_buf(),
            store,
            arrays: BTreeMap::new(),
        })
    }

    /// Writes a group's metadata (`path` like `frames/params0`; its parents must be written too).
    pub fn group(&mut self, path: &str, attrs: Map<String, Json>) -> Result<(), Error> {
        for part in path.split('/') {
            check_node_name(part)?;
        }
        let dir = self.root.join(path);
        std::fs::create_dir_all(&dir).map_err(io(format!("creating {}", dir.display())))?;
        let meta = json!({ "zarr_format": 3, "node_type": "group", "attributes": attrs });
        std::fs::write(
            dir.join("zarr.json"),
            serde_json::to_vec_pretty(&meta).expect("json"),
        )
        .map_err(io(format!("writing {}/zarr.json", dir.display())))
    }

    /// Writes an array at `path` with dimension names and attributes; `origin` as in
    /// [`ArrayEntry`].
    pub fn array<T: Elem>(
        &mut self,
        path: &str,
        dims: &[&str],
        data: ArrayViewD<'_, T>,
        attrs: Map<String, Json>,
        origin: &'static str,
    ) -> Result<&ArrayEntry, Error> {
        let name = path.rsplit('/').next().unwrap_or(path);
        for part in path.split('/') {
            check_node_name(part)?;
        }
        if self.arrays.contains_key(path) {
            return Err(Error::Failed(format!("array {path} written twice")));
        }
        if dims.len() != data.ndim() {
            return Err(Error::Failed(format!(
                "array {path}: {} dimension names for {} axes",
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
            &format!("/{path}"),
            &shape,
            dims,
            slice,
            attrs,
            3,
        )
        .map_err(|(context, message)| Error::Failed(format!("{context}: {message}")))?;
        self.arrays.insert(
            path.to_string(),
            ArrayEntry {
                dtype: T::NAME.into(),
                shape,
                dims: dim_names,
                digest,
                origin,
            },
        );
        Ok(&self.arrays[path])
    }

    /// Changes the recorded origin of an array already written.
    pub fn set_origin(&mut self, path: &str, origin: &'static str) {
        if let Some(e) = self.arrays.get_mut(path) {
            e.origin = origin;
        }
    }

    /// Writes the root group with `attrs` and every other node's metadata consolidated into it.
    /// Returns the arrays written, by path.
    pub fn finish(self, attrs: Map<String, Json>) -> Result<BTreeMap<String, ArrayEntry>, Error> {
        let mut nodes = Vec::new();
        collect_metadata(&self.root, &self.root, &mut nodes)?;
        // zarr-python's order: shallower first, then by name.
        nodes.sort_by(|a, b| {
            (a.0.matches('/').count(), &a.0).cmp(&(b.0.matches('/').count(), &b.0))
        });
        let mut metadata = Map::new();
        for (path, meta) in nodes {
            metadata.insert(path, meta);
        }
        let root = json!({
            "zarr_format": 3,
            "node_type": "group",
            "attributes": attrs,
            "consolidated_metadata": { "kind": "inline", "must_understand": false, "metadata": metadata },
        });
        std::fs::write(
            self.root.join("zarr.json"),
            serde_json::to_vec_pretty(&root).expect("json"),
        )
        .map_err(io(format!("writing {}/zarr.json", self.root.display())))?;
        Ok(self.arrays)
    }
}

/// Every `zarr.json` below `base` (not `base`'s own), by path relative to `base`.
fn collect_metadata(base: &Path, dir: &Path, out: &mut Vec<(String, Json)>) -> Result<(), Error> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io(format!("listing {}", dir.display())))?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()
        .map_err(io(format!("listing {}", dir.display())))?;
    entries.sort();
    for p in entries {
        if !p.is_dir() {
            continue;
        }
        let meta = p.join("zarr.json");
        if !meta.is_file() {
            // A chunk directory (`c/…`) of an array.
            continue;
        }
        let bytes = std::fs::read(&meta).map_err(io(format!("reading {}", meta.display())))?;
        let v: Json = serde_json::from_slice(&bytes)
            .map_err(|e| Error::Failed(format!("{}: {e}", meta.display())))?;
        let rel = p
            .strip_prefix(base)
            .expect("below base")
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join("/");
        let is_group = v.get("node_type").and_then(Json::as_str) == Some("group");
        out.push((rel, v));
        if is_group {
            collect_metadata(base, &p, out)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consolidates_every_node_and_digests_match_artifacts() {
        let tmp = tempfile::tempdir().unwrap();
        let mut w = StoreWriter::create(tmp.path()).unwrap();
        w.group("a", Map::new()).unwrap();
        w.group("a/b", [("x".to_string(), json!(1))].into_iter().collect())
            .unwrap();
        let data = ndarray::Array2::<f32>::from_shape_fn((3, 4), |(i, j)| (i * 4 + j) as f32);
        let e = w
            .array(
                "a/b/v",
                &["t", "r"],
                data.view().into_dyn(),
                Map::new(),
                "derived",
            )
            .unwrap()
            .clone();
        // The digest is the artifact recipe under the array's own name, not its path.
        let dims = ["t".to_string(), "r".to_string()];
        let expect = array_digest("v", &[3, 4], &dims, &Map::new(), data.as_slice().unwrap());
        assert_eq!(e.digest, expect);
        let arrays = w.finish(Map::new()).unwrap();
        assert_eq!(arrays["a/b/v"], e);
        let root: Json =
            serde_json::from_slice(&std::fs::read(tmp.path().join("zarr.json")).unwrap()).unwrap();
        let meta = root["consolidated_metadata"]["metadata"]
            .as_object()
            .unwrap();
        let keys: Vec<&str> = meta.keys().map(String::as_str).collect();
        assert!(keys.contains(&"a") && keys.contains(&"a/b") && keys.contains(&"a/b/v"));
        assert_eq!(keys.len(), 3, "{keys:?}");
        assert_eq!(meta["a/b/v"]["dimension_names"], json!(["t", "r"]));
        assert_eq!(meta["a/b"]["attributes"]["x"], json!(1));
        // zarrs reads it back through the consolidated metadata.
        let store = Arc::new(FilesystemStore::new(tmp.path()).unwrap());
        let g = zarrs::group::Group::open(store.clone(), "/").unwrap();
        assert!(g.consolidated_metadata().is_some());
        let a = zarrs::array::Array::open(store, "/a/b/v").unwrap();
        let back: Vec<f32> = a.retrieve_array_subset(&a.subset_all()).unwrap();
        assert_eq!(back, data.into_raw_vec_and_offset().0);
    }

    #[test]
    fn rejects_awkward_names() {
        assert!(check_node_name("params0_variant1").is_ok());
        for bad in ["", ".x", "__x", "a=b", "a,b", "a b"] {
            assert!(check_node_name(bad).is_err(), "{bad}");
        }
    }
}
