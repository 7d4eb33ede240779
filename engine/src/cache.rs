//! The artifact cache: a directory of published artifacts keyed by [`Key`], plus the bookkeeping
//! that makes it safe to share between processes.
//!
//! ```text
//! CACHE/
//!   artifacts/ab/abcdef…/   published artifacts (Zarr v3 stores), one per key
//!   tmp/abcdef….PID.N/      artifacts being written; published by an atomic rename
//!   scratch/abcdef…/        a node's resumable working state (checkpoints), kept across crashes
//!   locks/ab/abcdef….lock   per-key advisory locks (flock: released when their process dies)
//!   index/PIPELINE/NODE.json  the last artifact made for each node id (for `sdt plan`'s reasons)
//!   runs/RUN.json           one record per `sdt run`
//!   gc.lock                 runs hold it shared, `sdt cache gc` exclusive
//! ```
//!
//! An artifact directory under `artifacts/` exists only once it is complete: writers fill a
//! directory under `tmp/` and rename it into place. A crash leaves at most a stale `tmp/` entry,
//! which the next writer of that key (holding its lock) or `sdt cache gc` removes.
//!
//! What is in a cache — artifacts with their sizes, their verification, the pipelines the index
//! knows — is listed by [`Cache::list`], [`Cache::verify`], [`Cache::indexed_pipelines`] and
//! [`Cache::index_records`]; deciding what to delete is [`crate::gc`]'s.

mod inventory;

pub use inventory::{CachedArtifact, DamagedArtifact, VerifyReport, dir_size};

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use crate::Error;
use crate::artifact::{ArtifactReader, KeyRecipe};
use crate::key::{Digest, Key};

/// A cache directory.
#[derive(Debug, Clone)]
pub struct Cache {
    root: PathBuf,
}

/// What the cache remembers of the last artifact made for a node id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IndexRecord {
    /// Node id.
    pub node: String,
    /// What the key was made of (the same record as the artifact's provenance).
    #[serde(flatten)]
    pub recipe: KeyRecipe,
    /// The key.
    pub key: Key,
    /// The output digest.
    pub digest: Digest,
}

/// A held per-key lock; released on drop or when the process dies.
#[derive(Debug)]
pub struct KeyLock {
    file: File,
}

impl Drop for KeyLock {
    fn drop(&mut self) {
        let _ = self.file.unlock();
    }
}

/// A shared or exclusive hold on the whole cache against garbage collection.
#[derive(Debug)]
pub struct GcGuard {
    file: File,
}

impl Drop for GcGuard {
    fn drop(&mut self) {
        let _ = self.file.unlock();
    }
}

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

fn io(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> Error {
    let context = context.into();
    move |source| Error::Io { context, source }
}

/// Escapes a node id into a file name.
pub fn escape_file_name(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.') {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// The node id (or pipeline name) that [`escape_file_name`] made `name` from; `None` if `name`
/// is not such an escape.
pub fn unescape_file_name(name: &str) -> Option<String> {
    let mut bytes = Vec::with_capacity(name.len());
    let mut rest = name.as_bytes();
    while let Some((&b, tail)) = rest.split_first() {
        if b == b'%' {
            let hex = std::str::from_utf8(tail.get(..2)?).ok()?;
            bytes.push(u8::from_str_radix(hex, 16).ok()?);
            rest = &tail[2..];
        } else {
            bytes.push(b);
            rest = tail;
        }
    }
    String::from_utf8(bytes).ok()
}

impl Cache {
    /// Opens (creating if needed) the cache at `root`.
    pub fn open(root: &Path) -> Result<Self, Error> {
        for sub in ["artifacts", "tmp", "scratch", "locks", "index", "runs"] {
            std::fs::create_dir_all(root.join(sub)).map_err(io(format!(
                "creating cache directory {}",
                root.join(sub).display()
            )))?;
        }
        Ok(Self {
            root: root.to_path_buf(),
        })
    }

    /// The cache's root directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Where the artifact for `key` lives once published.
    pub fn artifact_dir(&self, key: &Key) -> PathBuf {
        let hex = key.to_hex();
        self.root.join("artifacts").join(&hex[..2]).join(hex)
    }

    /// Whether an artifact for `key` is published.
    pub fn contains(&self, key: &Key) -> bool {
        self.artifact_dir(key).join("zarr.json").is_file()
    }

    /// Opens the published artifact for `key`.
    pub fn open_artifact(&self, key: &Key) -> Result<ArtifactReader, Error> {
        Ok(ArtifactReader::open(&self.artifact_dir(key))?)
    }

    /// The digest of the published artifact for `key`, if there is one.
    pub fn digest_of(&self, key: &Key) -> Option<Digest> {
        if !self.contains(key) {
            return None;
        }
        // Read only the root metadata: cheaper than opening the store.
        let bytes = std::fs::read(self.artifact_dir(key).join("zarr.json")).ok()?;
        #[derive(Deserialize)]
        struct Meta {
            attributes: Attrs,
        }
        #[derive(Deserialize)]
        struct Attrs {
            sdt: Sdt,
        }
        #[derive(Deserialize)]
        struct Sdt {
            digest: Digest,
        }
        serde_json::from_slice::<Meta>(&bytes)
            .ok()
            .map(|m| m.attributes.sdt.digest)
    }

    fn lock_path(&self, key: &Key) -> PathBuf {
        let hex = key.to_hex();
        self.root
            .join("locks")
            .join(&hex[..2])
            .join(format!("{hex}.lock"))
    }

    /// Takes the lock for `key`, waiting (and calling `on_wait` once) while another process holds it.
    pub fn lock(&self, key: &Key, on_wait: impl FnOnce()) -> Result<KeyLock, Error> {
        let path = self.lock_path(key);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(io(format!("creating {}", parent.display())))?;
        }
        let file = File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(io(format!("opening lock {}", path.display())))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                on_wait();
                file.lock()
                    .map_err(io(format!("locking {}", path.display())))?;
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(io(format!("locking {}", path.display()))(e));
            }
        }
        Ok(KeyLock { file })
    }

    fn gc_file(&self) -> Result<File, Error> {
        let path = self.root.join("gc.lock");
        File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(io(format!("opening {}", path.display())))
    }

    /// Held by every run: garbage collection waits until no run is in progress.
    pub fn hold_against_gc(&self) -> Result<GcGuard, Error> {
        let file = self.gc_file()?;
        file.lock_shared().map_err(io("locking gc.lock (shared)"))?;
        Ok(GcGuard { file })
    }

    /// Held by garbage collection: no run is in progress while it is held.
    pub fn exclusive_for_gc(&self, on_wait: impl FnOnce()) -> Result<GcGuard, Error> {
        let file = self.gc_file()?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                on_wait();
                file.lock().map_err(io("locking gc.lock"))?;
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io("locking gc.lock")(e)),
        }
        Ok(GcGuard { file })
    }

    /// A fresh temporary directory for writing the artifact of `key`. Call with the key's lock
    /// held; stale temporary directories of the same key (from crashed writers) are removed.
    pub fn begin(&self, key: &Key) -> Result<PathBuf, Error> {
        let hex = key.to_hex();
        self.remove_stale_tmp(&hex)?;
        let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
        let dir = self
            .root
            .join("tmp")
            .join(format!("{hex}.{}.{n}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(io(format!("creating {}", dir.display())))?;
        Ok(dir)
    }

    fn remove_stale_tmp(&self, hex: &str) -> Result<(), Error> {
        let tmp = self.root.join("tmp");
        let prefix = format!("{hex}.");
        for entry in std::fs::read_dir(&tmp).map_err(io(format!("listing {}", tmp.display())))? {
            let entry = entry.map_err(io("listing tmp"))?;
            let name = entry.file_name();
            if name.to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
        Ok(())
    }

    /// Publishes a completed temporary directory as the artifact of `key` (atomic rename).
    pub fn publish(&self, tmp: &Path, key: &Key) -> Result<PathBuf, Error> {
        let dest = self.artifact_dir(key);
        if let Some(parent) = dest.parent() {
            std::fs::create_dir_all(parent)
                .map_err(io(format!("creating {}", parent.display())))?;
        }
        if self.contains(key) {
            // Someone published it first (possible only without the lock); keep theirs.
            let _ = std::fs::remove_dir_all(tmp);
            return Ok(dest);
        }
        std::fs::rename(tmp, &dest).map_err(io(format!(
            "publishing {} as {}",
            tmp.display(),
            dest.display()
        )))?;
        Ok(dest)
    }

    /// The persistent scratch directory of `key` (for checkpoints), created on demand.
    pub fn scratch_dir(&self, key: &Key) -> PathBuf {
        self.root.join("scratch").join(key.to_hex())
    }

    fn index_dir(&self, pipeline: &str) -> PathBuf {
        self.root.join("index").join(escape_file_name(pipeline))
    }

    fn index_path(&self, pipeline: &str, node: &str) -> PathBuf {
        self.index_dir(pipeline)
            .join(format!("{}.json", escape_file_name(node)))
    }

    /// The last artifact recorded for `node` of `pipeline`.
    pub fn read_index(&self, pipeline: &str, node: &str) -> Option<IndexRecord> {
        let bytes = std::fs::read(self.index_path(pipeline, node)).ok()?;
        serde_json::from_slice(&bytes).ok()
    }

    /// Records the artifact made (or found) for a node id, atomically.
    pub fn write_index(&self, pipeline: &str, rec: &IndexRecord) -> Result<(), Error> {
        let path = self.index_path(pipeline, &rec.node);
        if self.read_index(pipeline, &rec.node).as_ref() == Some(rec) {
            return Ok(());
        }
        write_atomic(
            &path,
            &serde_json::to_vec_pretty(rec).expect("index records serialise"),
        )
    }

    /// Every published artifact's key and directory.
    pub fn artifacts(&self) -> Result<Vec<(Key, PathBuf)>, Error> {
        let mut out = Vec::new();
        let base = self.root.join("artifacts");
        for shard in std::fs::read_dir(&base).map_err(io(format!("listing {}", base.display())))? {
            let shard = shard.map_err(io("listing artifacts"))?.path();
            if !shard.is_dir() {
                continue;
            }
            for e in
                std::fs::read_dir(&shard).map_err(io(format!("listing {}", shard.display())))?
            {
                let p = e.map_err(io("listing artifacts"))?.path();
                if let Some(k) = p
                    .file_name()
                    .and_then(|n| n.to_str())
                    .and_then(|n| n.parse::<Key>().ok())
                {
                    out.push((k, p));
                }
            }
        }
        out.sort();
        Ok(out)
    }

    /// The runs directory.
    pub fn runs_dir(&self) -> PathBuf {
        self.root.join("runs")
    }

    /// Removes a published artifact (garbage collection): renamed out of `artifacts/` first so
    /// that it never reads as present but incomplete.
    pub fn remove_artifact(&self, key: &Key) -> Result<(), Error> {
        let dir = self.artifact_dir(key);
        let trash =
            self.root
                .join("tmp")
                .join(format!("gc-{}.{}", key.to_hex(), std::process::id()));
        std::fs::rename(&dir, &trash).map_err(io(format!("removing {}", dir.display())))?;
        std::fs::remove_dir_all(&trash).map_err(io(format!("removing {}", trash.display())))?;
        let _ = std::fs::remove_dir_all(self.scratch_dir(key));
        Ok(())
    }

    /// Removes every temporary directory (call only with the gc lock held exclusively).
    pub fn clear_tmp(&self) -> Result<usize, Error> {
        let tmp = self.root.join("tmp");
        let mut n = 0;
        for e in std::fs::read_dir(&tmp).map_err(io("listing tmp"))? {
            let p = e.map_err(io("listing tmp"))?.path();
            if std::fs::remove_dir_all(&p).is_ok() || std::fs::remove_file(&p).is_ok() {
                n += 1;
            }
        }
        Ok(n)
    }
}

/// Writes a file atomically: a temporary sibling, then a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io(format!("creating {}", parent.display())))?;
    }
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = path.with_extension(format!("tmp.{}.{n}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(io(format!("writing {}", tmp.display())))?;
    std::fs::rename(&tmp, path).map_err(io(format!(
        "renaming {} to {}",
        tmp.display(),
        path.display()
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_node_ids() {
        assert_eq!(
            escape_file_name("sim[params=3,x=1]"),
            "sim%5Bparams%3D3%2Cx%3D1%5D"
        );
        for id in ["sim[params=3,x=1]", "quick", "a b/ü%", ""] {
            assert_eq!(
                unescape_file_name(&escape_file_name(id)).as_deref(),
                Some(id)
            );
        }
        assert_eq!(unescape_file_name("bad%4"), None, "a cut-off escape");
        assert_eq!(unescape_file_name("bad%zz"), None, "not hex");
    }

    #[test]
    fn lists_indexed_pipelines_and_their_records() {
        let tmp = tempfile::tempdir().unwrap();
        let cache = Cache::open(tmp.path()).unwrap();
        assert!(cache.indexed_pipelines().unwrap().is_empty());
        let rec = |node: &str, b: u8| IndexRecord {
            node: node.into(),
            recipe: KeyRecipe {
                kind: "k".into(),
                version: 1,
                schema: 1,
                params: serde_json::Value::Null,
                seed: None,
                inputs: std::collections::BTreeMap::new(),
            },
            key: Key::from_bytes([b; 32]),
            digest: Digest::from_bytes([b; 32]),
        };
        cache.write_index("p one", &rec("s[a=1]", 1)).unwrap();
        cache.write_index("p one", &rec("s[a=0]", 2)).unwrap();
        cache.write_index("q", &rec("t", 3)).unwrap();
        assert_eq!(cache.indexed_pipelines().unwrap(), ["p one", "q"]);
        let ids: Vec<String> = cache
            .index_records("p one")
            .unwrap()
            .into_iter()
            .map(|r| r.node)
            .collect();
        assert_eq!(ids, ["s[a=0]", "s[a=1]"]);
        assert!(cache.index_records("never").unwrap().is_empty());
    }

    #[test]
    fn lock_waits_for_the_holder() {
        let tmp = tempfile::tempdir().unwrap();
        let cache = Cache::open(tmp.path()).unwrap();
        let key = Key::from_bytes([3; 32]);
        let held = cache
            .lock(&key, || panic!("first lock must not wait"))
            .unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        let c2 = cache.clone();
        let t = std::thread::spawn(move || {
            let mut waited = false;
            let _l = c2.lock(&key, || waited = true).unwrap();
            tx.send(waited).unwrap();
        });
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(
            rx.try_recv().is_err(),
            "second lock must wait while the first is held"
        );
        drop(held);
        assert!(rx.recv().unwrap(), "second locker reports waiting");
        t.join().unwrap();
    }
}
