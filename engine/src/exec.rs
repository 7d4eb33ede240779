//! Executing one node: lock its key, bind its inputs, run its stage into a temporary artifact,
//! publish it atomically. The local executor and `sdt exec-node` (on a Slurm worker) both call
//! [`execute_node`], so a node computes the same artifact wherever it runs.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

mod failure;

pub use failure::NodeError;

use crate::artifact::{
    ARTIFACT_FORMAT, ArtifactReader, ArtifactWriter, InputRecord, KeyRecipe, Provenance,
};
use crate::cache::{Cache, IndexRecord};
use crate::key::{Digest, Key};
use crate::plan::{NodeIdx, Plan};
use crate::stage::{BoundInput, StageContext};

/// The environment variable naming a file to which every node that actually runs its stage
/// appends `NODE_ID KEY` (one line, one `write`), across processes. Tests read it.
pub const EXEC_LOG_ENV: &str = "SDT_EXEC_LOG";

/// How a node ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Its stage ran and its artifact was published.
    Ran,
    /// Its artifact was already in the cache.
    Cached,
    /// Its stage failed.
    Failed,
    /// It was not run (an input failed, or the run stopped first).
    Skipped,
}

/// A node that finished.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Ran or cached.
    pub status: Status,
    /// Its artifact's digest.
    pub digest: Digest,
    /// Seconds spent (0 for cached).
    pub seconds: f64,
}

/// Shared state of one run.
pub struct Engine {
    /// The plan.
    pub plan: Arc<Plan>,
    /// The cache.
    pub cache: Cache,
    /// Set when the run is being cancelled.
    pub cancel: Arc<AtomicBool>,
}

/// Something that shows a node's progress.
pub trait ProgressSink: Send + Sync {
    /// A node started running its stage.
    fn started(&self, node: &str);
    /// Progress of a running node.
    fn update(&self, node: &str, fraction: f64, message: &str);
    /// A node finished (any way).
    fn finished(&self, node: &str);
    /// A message to print above the bars.
    fn println(&self, line: &str);
}

/// A progress sink that shows nothing.
pub struct NoProgress;
impl ProgressSink for NoProgress {
    fn started(&self, _: &str) {}
    fn update(&self, _: &str, _: f64, _: &str) {}
    fn finished(&self, _: &str) {}
    fn println(&self, _: &str) {}
}

fn now() -> String {
    jiff::Timestamp::now().to_string()
}

fn log_execution(node: &str, key: &Key) {
    if let Ok(path) = std::env::var(EXEC_LOG_ENV)
        && let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
    {
        let _ = f.write_all(format!("{node} {}\n", key.to_hex()).as_bytes());
    }
}

/// Runs node `n` under `key`, its inputs being the artifacts of `input_keys` (slot → upstream
/// nodes and their keys). Returns `Cached` if the artifact exists or appears while waiting for
/// the key's lock (another process computed it).
pub fn execute_node(
    engine: &Engine,
    n: NodeIdx,
    key: Key,
    input_keys: &[(String, Vec<(NodeIdx, Key)>)],
    progress: &dyn ProgressSink,
) -> Result<Outcome, NodeError> {
    let plan = &engine.plan;
    let node = &plan.nodes[n];
    let stage = plan.stage_of(n);
    let cache = &engine.cache;
    let span =
        tracing::info_span!("node", id = %node.id, kind = stage.kind.kind(), key = %key.short());
    let _entered = span.enter();
    if let Some(digest) = cache.digest_of(&key) {
        tracing::info!("cache hit");
        return Ok(Outcome {
            status: Status::Cached,
            digest,
            seconds: 0.0,
        });
    }
    let _lock = cache
        .lock(&key, || {
            progress.println(&format!(
                "{}: waiting for another sdt process computing key {}",
                node.id,
                key.short()
            ));
            tracing::info!(node = %node.id, key = %key.short(), "waiting for the key's lock");
        })
        .map_err(|e| NodeError::io(format!("locking key {}", key.short()), e))?;
    if let Some(digest) = cache.digest_of(&key) {
        tracing::info!("cache hit after waiting: another process computed it");
        return Ok(Outcome {
            status: Status::Cached,
            digest,
            seconds: 0.0,
        });
    }
    tracing::info!("cache miss: running");

    // Bind inputs.
    let mut bound: Vec<(String, Vec<BoundInput>)> = Vec::with_capacity(input_keys.len());
    let mut records: BTreeMap<String, Vec<InputRecord>> = BTreeMap::new();
    for (slot, ups) in input_keys {
        let mut v = Vec::with_capacity(ups.len());
        for &(u, ukey) in ups {
            let artifact = ArtifactReader::open(&cache.artifact_dir(&ukey)).map_err(|e| {
                NodeError::io(format!("input `{slot}` from {}", plan.nodes[u].id), e)
            })?;
            records.entry(slot.clone()).or_default().push(InputRecord {
                node: plan.nodes[u].id.clone(),
                digest: artifact.digest(),
            });
            v.push(BoundInput {
                node: plan.nodes[u].id.clone(),
                coords: plan.named_coords(u),
                artifact,
            });
        }
        bound.push((slot.clone(), v));
    }

    let tmp = cache
        .begin(&key)
        .map_err(|e| NodeError::io("starting the artifact", e))?;
    let started = now();
    let t0 = Instant::now();
    progress.started(&node.id);
    log_execution(&node.id, &key);
    // The key's ingredients as recorded, from the artifacts actually bound: they must hash to
    // the key the node runs under (one recipe for the key, the index and the provenance).
    let recipe = plan.recipe(n, records);
    if recipe.key() != key {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(NodeError::Stage {
            message: format!(
                "internal error: the bound inputs hash to key {}, not {}",
                recipe.key().short(),
                key.short()
            ),
        });
    }
    let result = (|| -> Result<Provenance, NodeError> {
        let mut writer = ArtifactWriter::create(&tmp)?;
        let coords = plan.named_coords(n);
        let id = node.id.clone();
        let report = |f: f64, msg: &str| progress.update(&id, f, msg);
        let cancel = engine.cancel.clone();
        let cancelled = move || cancel.load(Ordering::Relaxed);
        let mut ctx = StageContext::new(
            &node.id,
            &coords,
            node.seed,
            &bound,
            &mut writer,
            cache.scratch_dir(&key),
            &report,
            &cancelled,
        );
        let run = std::panic::catch_unwind(AssertUnwindSafe(|| {
            stage.kind.run_json(&node.params, &mut ctx)
        }));
        match run {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e.into()),
            Err(panic) => {
                let message = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "unknown panic".into());
                return Err(NodeError::Panic { message });
            }
        }
        let written: Vec<&str> = writer.array_names().collect();
        let missing: Vec<&&str> = stage
            .kind
            .outputs()
            .iter()
            .filter(|o| !written.contains(o))
            .collect();
        if !missing.is_empty() {
            return Err(NodeError::Stage {
                message: format!(
                    "stage `{}` did not write its declared output(s) {missing:?}",
                    stage.kind.kind()
                ),
            });
        }
        let wall = t0.elapsed().as_secs_f64();
        writer
            .finish(|arrays, files, digest| Provenance {
                format: ARTIFACT_FORMAT,
                node: node.id.clone(),
                pipeline: plan.spec.name.clone(),
                recipe: recipe.clone(),
                key,
                digest,
                arrays: arrays.clone(),
                files: files.clone(),
                sdt_version: env!("CARGO_PKG_VERSION").to_string(),
                wall_seconds: wall,
                threads: rayon::current_num_threads(),
                host: gethostname::gethostname().to_string_lossy().into_owned(),
                started: started.clone(),
                finished: now(),
            })
            .map_err(NodeError::from)
    })();
    progress.finished(&node.id);
    let prov = match result {
        Ok(p) => p,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            tracing::warn!("failed: {e}");
            return Err(e);
        }
    };
    tracing::info!(seconds = prov.wall_seconds, digest = %prov.digest.short(), "published");
    cache
        .publish(&tmp, &key)
        .map_err(|e| NodeError::io("publishing the artifact", e))?;
    let _ = std::fs::remove_dir_all(cache.scratch_dir(&key));
    record_index(engine, n, key, prov.digest, recipe);
    Ok(Outcome {
        status: Status::Ran,
        digest: prov.digest,
        seconds: prov.wall_seconds,
    })
}

/// Remembers that `key` (with `digest`) is the latest artifact of node `n` in this pipeline.
pub fn record_index(engine: &Engine, n: NodeIdx, key: Key, digest: Digest, recipe: KeyRecipe) {
    let plan = &engine.plan;
    let node = &plan.nodes[n];
    let rec = IndexRecord {
        node: node.id.clone(),
        recipe,
        key,
        digest,
    };
    if let Err(e) = engine.cache.write_index(&plan.spec.name, &rec) {
        tracing::warn!(node = %node.id, "could not update the node index: {e}");
    }
}
