//! What is in a cache: its artifacts with their sizes (`sdt cache ls`), whether each still
//! matches its recorded digests (`sdt cache verify`), and which pipelines the node index knows.

use std::path::{Path, PathBuf};

use super::{Cache, IndexRecord, io, unescape_file_name};
use crate::Error;
use crate::artifact::{ArtifactReader, Provenance};
use crate::key::Key;

/// One published artifact, as `sdt cache ls` lists it.
#[derive(Debug, Clone)]
pub struct CachedArtifact {
    /// Its key.
    pub key: Key,
    /// Its directory.
    pub path: PathBuf,
    /// Bytes on disk.
    pub size_bytes: u64,
    /// Its provenance record, or why it cannot be read.
    pub provenance: Result<Provenance, String>,
}

/// One artifact that does not match what it records.
#[derive(Debug, Clone, PartialEq)]
pub struct DamagedArtifact {
    /// The key it is stored under.
    pub key: Key,
    /// Its directory.
    pub path: PathBuf,
    /// What is wrong, one line each.
    pub problems: Vec<String>,
}

/// The result of re-hashing every artifact.
#[derive(Debug, Clone, PartialEq)]
pub struct VerifyReport {
    /// Artifacts checked.
    pub checked: usize,
    /// Those that do not match.
    pub damaged: Vec<DamagedArtifact>,
}

impl VerifyReport {
    /// Whether every artifact matched.
    pub fn is_clean(&self) -> bool {
        self.damaged.is_empty()
    }
}

/// Bytes under `path` (0 for what cannot be read).
pub fn dir_size(path: &Path) -> u64 {
    let mut total = 0;
    if let Ok(rd) = std::fs::read_dir(path) {
        for e in rd.flatten() {
            let p = e.path();
            total += if p.is_dir() {
                dir_size(&p)
            } else {
                e.metadata().map_or(0, |m| m.len())
            };
        }
    }
    total
}

impl Cache {
    /// Every published artifact with its size and provenance, in key order.
    ///
    /// # Errors
    /// The cache cannot be listed (an unreadable artifact is listed with its error).
    pub fn list(&self) -> Result<Vec<CachedArtifact>, Error> {
        Ok(self
            .artifacts()?
            .into_iter()
            .map(|(key, path)| CachedArtifact {
                key,
                size_bytes: dir_size(&path),
                provenance: ArtifactReader::open(&path)
                    .map(|a| a.provenance().clone())
                    .map_err(|e| e.to_string()),
                path,
            })
            .collect())
    }

    /// Re-hashes every artifact: its arrays and files against its recorded digests, and its
    /// recorded key against the key it is stored under.
    ///
    /// # Errors
    /// The cache cannot be listed (a damaged artifact is a finding, not an error).
    pub fn verify(&self) -> Result<VerifyReport, Error> {
        let mut report = VerifyReport {
            checked: 0,
            damaged: Vec::new(),
        };
        for (key, path) in self.artifacts()? {
            report.checked += 1;
            let problems = match ArtifactReader::open(&path) {
                Ok(a) => {
                    let mut p = a.verify();
                    if a.provenance().key != key {
                        p.push(format!(
                            "stored under key {} but records key {}",
                            key.short(),
                            a.provenance().key.short()
                        ));
                    }
                    let recomputed = a.provenance().recipe.key();
                    if recomputed != key {
                        p.push(format!(
                            "its recorded kind, version, parameters, seed and inputs hash to key {}, not {}",
                            recomputed.short(),
                            key.short()
                        ));
                    }
                    p
                }
                Err(e) => vec![e.to_string()],
            };
            if !problems.is_empty() {
                report.damaged.push(DamagedArtifact {
                    key,
                    path,
                    problems,
                });
            }
        }
        Ok(report)
    }

    /// The pipelines the node index has records for, by name, sorted.
    ///
    /// # Errors
    /// The index cannot be listed.
    pub fn indexed_pipelines(&self) -> Result<Vec<String>, Error> {
        let dir = self.root.join("index");
        let mut out = Vec::new();
        for e in std::fs::read_dir(&dir).map_err(io(format!("listing {}", dir.display())))? {
            let p = e.map_err(io("listing the index"))?.path();
            if p.is_dir()
                && let Some(name) = p.file_name().and_then(|n| n.to_str())
                && let Some(name) = unescape_file_name(name)
            {
                out.push(name);
            }
        }
        out.sort();
        Ok(out)
    }

    /// Every node index record of `pipeline` (unreadable ones left out), by node id.
    ///
    /// # Errors
    /// The pipeline's index directory exists but cannot be listed.
    pub fn index_records(&self, pipeline: &str) -> Result<Vec<IndexRecord>, Error> {
        let dir = self.index_dir(pipeline);
        if !dir.is_dir() {
            return Ok(Vec::new());
        }
        let mut out = Vec::new();
        for e in std::fs::read_dir(&dir).map_err(io(format!("listing {}", dir.display())))? {
            let p = e.map_err(io("listing the index"))?.path();
            if p.extension().is_some_and(|x| x == "json")
                && let Ok(bytes) = std::fs::read(&p)
                && let Ok(rec) = serde_json::from_slice::<IndexRecord>(&bytes)
            {
                out.push(rec);
            }
        }
        out.sort_by(|a, b| a.node.cmp(&b.node));
        Ok(out)
    }
}
