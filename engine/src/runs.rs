//! Experiment tracking: a record of every `sdt run`, and the difference between two runs.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use crate::Error;
use crate::artifact::ArtifactReader;
use crate::cache::{Cache, write_atomic};
use crate::exec::Status;
use crate::explain::diff_json;
use crate::key::{Digest, Key};
use crate::schedule::RunReport;

/// The content attribute in which a metrics-reporting kind ([`crate::stage::Stage::METRICS`])
/// writes its metrics: any JSON value whose numeric leaves [`diff`] compares by dotted path.
pub const METRICS_ATTRIBUTE: &str = "metrics";

/// The metrics an artifact reports (its [`METRICS_ATTRIBUTE`]), if it has any.
pub fn reported_metrics(artifact: &ArtifactReader) -> Option<&Json> {
    artifact.attrs().get(METRICS_ATTRIBUTE)
}

/// Where a run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    /// Started and not finished (or its process died).
    Running,
    /// Every node in scope ran or was cached.
    Ok,
    /// A node failed or was skipped.
    Failed,
    /// Cancelled (Ctrl-C).
    Cancelled,
}

impl RunStatus {
    /// How a finished run ended.
    pub fn of(report: &RunReport) -> Self {
        if report.cancelled {
            Self::Cancelled
        } else if report.success() {
            Self::Ok
        } else {
            Self::Failed
        }
    }

    /// Its name in run records: `running`, `ok`, `failed`, `cancelled`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Running => "running",
            Self::Ok => "ok",
            Self::Failed => "failed",
            Self::Cancelled => "cancelled",
        }
    }
}

impl std::fmt::Display for RunStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

/// One node as a run record keeps it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunNode {
    /// Node id.
    pub id: String,
    /// Kind.
    pub kind: String,
    /// Key.
    pub key: Option<Key>,
    /// Artifact digest.
    pub digest: Option<Digest>,
    /// Status.
    pub status: Status,
    /// Seconds.
    pub seconds: f64,
    /// Canonical parameters.
    pub params: Json,
    /// Error, if failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Totals of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Totals {
    /// Ran.
    pub ran: usize,
    /// Cached.
    pub cached: usize,
    /// Failed.
    pub failed: usize,
    /// Skipped.
    pub skipped: usize,
}

/// The record of one run, in `CACHE/runs/ID.json` (the pipeline text beside it as `ID.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Run id: `YYYYMMDD-HHMMSS.mmm-xxxx`, sortable by start time.
    pub id: String,
    /// Pipeline name.
    pub pipeline: String,
    /// The file it was read from.
    pub pipeline_file: String,
    /// blake3 of the pipeline text.
    pub pipeline_digest: Digest,
    /// Start, RFC 3339.
    pub started: String,
    /// End, RFC 3339 (absent while running or if the process died).
    pub finished: Option<String>,
    /// How it ended (`running` while it runs, or if its process died).
    pub status: RunStatus,
    /// Executor.
    pub executor: String,
    /// `--jobs`.
    pub jobs: usize,
    /// Targets, if any.
    pub targets: Vec<String>,
    /// Host.
    pub host: String,
    /// sdt version.
    pub sdt_version: String,
    /// Totals.
    pub totals: Totals,
    /// Wall seconds.
    pub seconds: f64,
    /// Nodes in scope.
    pub nodes: Vec<RunNode>,
    /// Node id → metrics reported by its artifact.
    pub metrics: BTreeMap<String, Json>,
}

/// A new run id.
pub fn new_run_id() -> String {
    let now = jiff::Timestamp::now();
    let nanos = now.as_nanosecond();
    let h = blake3::hash(format!("{nanos}-{}", std::process::id()).as_bytes());
    format!("{}-{}", now.strftime("%Y%m%d-%H%M%S%.3f"), &h.to_hex()[..4])
}

impl RunRecord {
    /// Writes the record (atomically) and, the first time, the pipeline text beside it.
    pub fn save(&self, cache: &Cache, pipeline_text: &str) -> Result<(), Error> {
        let dir = cache.runs_dir();
        let toml = dir.join(format!("{}.toml", self.id));
        if !toml.exists() {
            write_atomic(&toml, pipeline_text.as_bytes())?;
        }
        write_atomic(
            &dir.join(format!("{}.json", self.id)),
            &serde_json::to_vec_pretty(self).expect("records serialise"),
        )
    }

    /// Loads a run by id, or by a unique prefix of one; `latest` and `previous` name the last two.
    pub fn load(cache: &Cache, id: &str) -> Result<Self, Error> {
        let ids = list_ids(cache)?;
        let pick = match id {
            "latest" | "last" => ids.last().cloned(),
            "previous" | "prev" => ids.len().checked_sub(2).map(|i| ids[i].clone()),
            _ => {
                let matches: Vec<&String> = ids.iter().filter(|x| x.starts_with(id)).collect();
                match matches.as_slice() {
                    [one] => Some((*one).clone()),
                    [] => None,
                    many => {
                        return Err(Error::User(format!(
                            "run id `{id}` is ambiguous: {}",
                            many.iter()
                                .map(|s| s.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        )));
                    }
                }
            }
        };
        let Some(pick) = pick else {
            return Err(Error::User(format!(
                "no run `{id}` in {} (`sdt runs` lists them)",
                cache.runs_dir().display()
            )));
        };
        let path = cache.runs_dir().join(format!("{pick}.json"));
        let bytes = std::fs::read(&path).map_err(|e| Error::Io {
            context: format!("reading {}", path.display()),
            source: e,
        })?;
        serde_json::from_slice(&bytes)
            .map_err(|e| Error::User(format!("{} is not a run record: {e}", path.display())))
    }
}

/// Every recorded run, oldest first.
pub fn load_all(cache: &Cache) -> Result<Vec<RunRecord>, Error> {
    list_ids(cache)?
        .iter()
        .map(|id| RunRecord::load(cache, id))
        .collect()
}

/// The difference between two recorded runs, each named as [`RunRecord::load`] takes it.
pub fn diff_recorded(cache: &Cache, a: &str, b: &str) -> Result<RunDiff, Error> {
    Ok(diff(
        &RunRecord::load(cache, a)?,
        &RunRecord::load(cache, b)?,
    ))
}

/// Run ids, oldest first.
pub fn list_ids(cache: &Cache) -> Result<Vec<String>, Error> {
    let dir = cache.runs_dir();
    let mut ids = Vec::new();
    for e in std::fs::read_dir(&dir).map_err(|e| Error::Io {
        context: format!("listing {}", dir.display()),
        source: e,
    })? {
        let p = e
            .map_err(|e| Error::Io {
                context: "listing runs".into(),
                source: e,
            })?
            .path();
        if p.extension().is_some_and(|x| x == "json")
            && let Some(stem) = p.file_stem().and_then(|s| s.to_str())
        {
            ids.push(stem.to_string());
        }
    }
    ids.sort();
    Ok(ids)
}

/// What changed between two runs.
#[derive(Debug, Clone, Serialize)]
pub struct RunDiff {
    /// Run A.
    pub a: String,
    /// Run B.
    pub b: String,
    /// Whether the pipeline text differs.
    pub pipeline_changed: bool,
    /// Nodes only in A.
    pub only_in_a: Vec<String>,
    /// Nodes only in B.
    pub only_in_b: Vec<String>,
    /// Parameter changes: node, parameter, old, new.
    pub params: Vec<(String, String, String, String)>,
    /// Nodes whose artifact digest changed: node, old, new.
    pub artifacts: Vec<(String, Option<Digest>, Option<Digest>)>,
    /// Metric changes: node, metric, old, new.
    pub metrics: Vec<MetricChange>,
}

/// One metric in two runs.
#[derive(Debug, Clone, Serialize)]
pub struct MetricChange {
    /// Node id.
    pub node: String,
    /// Dotted metric name.
    pub metric: String,
    /// Value in A.
    pub a: Option<f64>,
    /// Value in B.
    pub b: Option<f64>,
}

/// Compares two runs.
pub fn diff(a: &RunRecord, b: &RunRecord) -> RunDiff {
    let amap: BTreeMap<&str, &RunNode> = a.nodes.iter().map(|n| (n.id.as_str(), n)).collect();
    let bmap: BTreeMap<&str, &RunNode> = b.nodes.iter().map(|n| (n.id.as_str(), n)).collect();
    let only_in_a = amap
        .keys()
        .filter(|k| !bmap.contains_key(*k))
        .map(|k| k.to_string())
        .collect();
    let only_in_b = bmap
        .keys()
        .filter(|k| !amap.contains_key(*k))
        .map(|k| k.to_string())
        .collect();
    let mut params = Vec::new();
    let mut artifacts = Vec::new();
    for (id, na) in &amap {
        let Some(nb) = bmap.get(id) else { continue };
        let mut d = Vec::new();
        diff_json("", &na.params, &nb.params, &mut d);
        params.extend(d.into_iter().map(|(p, o, n)| (id.to_string(), p, o, n)));
        if na.digest != nb.digest {
            artifacts.push((id.to_string(), na.digest, nb.digest));
        }
    }
    let mut metrics = Vec::new();
    let mut ids: Vec<&String> = a.metrics.keys().chain(b.metrics.keys()).collect();
    ids.sort();
    ids.dedup();
    for id in ids {
        let mut fa = BTreeMap::new();
        let mut fb = BTreeMap::new();
        if let Some(m) = a.metrics.get(id) {
            flatten_numbers("", m, &mut fa);
        }
        if let Some(m) = b.metrics.get(id) {
            flatten_numbers("", m, &mut fb);
        }
        let mut names: Vec<&String> = fa.keys().chain(fb.keys()).collect();
        names.sort();
        names.dedup();
        for name in names {
            let (x, y) = (fa.get(name).copied(), fb.get(name).copied());
            if x != y {
                metrics.push(MetricChange {
                    node: id.clone(),
                    metric: name.clone(),
                    a: x,
                    b: y,
                });
            }
        }
    }
    RunDiff {
        a: a.id.clone(),
        b: b.id.clone(),
        pipeline_changed: a.pipeline_digest != b.pipeline_digest,
        only_in_a,
        only_in_b,
        params,
        artifacts,
        metrics,
    }
}

/// Every numeric leaf of a JSON value, by dotted path.
pub fn flatten_numbers(prefix: &str, v: &Json, out: &mut BTreeMap<String, f64>) {
    match v {
        Json::Number(n) => {
            if let Some(x) = n.as_f64() {
                out.insert(prefix.to_string(), x);
            }
        }
        Json::Object(m) => {
            for (k, x) in m {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten_numbers(&p, x, out);
            }
        }
        Json::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                let p = if prefix.is_empty() {
                    i.to_string()
                } else {
                    format!("{prefix}.{i}")
                };
                flatten_numbers(&p, x, out);
            }
        }
        _ => {}
    }
}
