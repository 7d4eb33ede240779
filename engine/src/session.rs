//! A recorded run: what `sdt run` does between parsing its arguments and printing its summary.
//!
//! [`Session::open`] resolves the targets, opens the cache and holds it against garbage
//! collection, and picks a run id (a Slurm executor names its job directory after it);
//! [`Session::run`] records the run as `running`, runs the plan on the caller's executor, and
//! records how it ended, with every node's key, digest and parameters and the metrics that each
//! metrics-reporting node's artifact carries ([`crate::runs::reported_metrics`]). The caller keeps
//! what is its own: choosing and building the executor, progress display, Ctrl-C.
//!
//! [`execute_by_id`] is the worker side of a cluster run (`sdt exec-node`): one node by id,
//! keyed from the artifacts of its inputs already in the cache.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use crate::Error;
use crate::cache::{Cache, GcGuard};
use crate::exec::{Engine, NoProgress, NodeError, Outcome, execute_node};
use crate::explain::resolve;
use crate::key::Key;
use crate::plan::{NodeIdx, Plan};
use crate::runs::{RunNode, RunRecord, RunStatus, Totals, new_run_id, reported_metrics};
use crate::schedule::{Executor, NodeReport, RunOptions, RunReport};
use crate::spec::SpecError;

/// How to run a plan.
#[derive(Debug, Clone)]
pub struct RunSettings {
    /// Stage names or node ids to compute, with what they need (empty: every node).
    pub targets: Vec<String>,
    /// Keep running what does not depend on a failed node.
    pub keep_going: bool,
    /// Nodes at once, as recorded (the executor enforces it).
    pub jobs: usize,
    /// Set to cancel the run (running nodes are asked to stop; nothing new starts).
    pub cancel: Arc<AtomicBool>,
}

/// A run about to start: targets resolved, the cache held against garbage collection.
pub struct Session {
    engine: Arc<Engine>,
    settings: RunSettings,
    targets: Vec<NodeIdx>,
    scope: usize,
    id: String,
    _gc: GcGuard,
}

/// A finished run: what happened to every node, and the record saved in the cache.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// What happened to every node in scope.
    pub report: RunReport,
    /// The record saved as `runs/ID.json`.
    pub record: RunRecord,
}

impl RunOutcome {
    /// How the run ended.
    pub fn status(&self) -> RunStatus {
        self.record.status
    }
}

/// The nodes that target names (stage names or node ids) stand for, in the order given.
///
/// # Errors
/// [`Error::User`] naming a target that is neither, with the stage names to choose from.
pub fn resolve_targets(plan: &Plan, names: &[String]) -> Result<Vec<NodeIdx>, Error> {
    let mut out = Vec::new();
    for t in names {
        let nodes = plan.target_nodes(t).ok_or_else(|| {
            let stages: Vec<&str> = plan.stages.iter().map(|s| s.name.as_str()).collect();
            Error::User(format!(
                "target `{t}` is neither a stage nor a node id of pipeline `{}`; {}",
                plan.spec.name,
                crate::spec::error::allowed_help(t, &stages)
            ))
        })?;
        out.extend(nodes);
    }
    Ok(out)
}

/// For a node that failed because its stage rejected a parameter, or an input its message names
/// (``input `SLOT` ``), a diagnostic that points at that parameter or input in the pipeline file
/// (file:line:column); `None` for any other report.
pub fn failure_diagnostic(plan: &Plan, node: &NodeReport) -> Option<SpecError> {
    let n = plan.node_by_id(&node.id)?;
    match node.failure.as_ref()? {
        NodeError::BadParameter { parameter, message } => {
            Some(plan.parameter_diagnostic(n, parameter, message))
        }
        // A stage's message that names the input it rejects: point at that input.
        NodeError::Stage { message } => {
            let rest = message.split_once("input `")?.1;
            let slot = rest.split_once('`')?.0;
            plan.input_diagnostic(n, slot, message)
        }
        _ => None,
    }
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("id", &self.id)
            .field("pipeline", &self.engine.plan.spec.name)
            .field("scope", &self.scope)
            .finish_non_exhaustive()
    }
}

impl Session {
    /// Prepares a run of `plan` on the cache at `cache_dir`. Targets are resolved before the
    /// cache is opened, so a bad target writes nothing; then the cache is held against garbage
    /// collection (waiting while `sdt cache gc` runs) until the session is dropped.
    ///
    /// # Errors
    /// A target that names nothing ([`Error::User`]); the cache cannot be created or locked.
    pub fn open(plan: Arc<Plan>, cache_dir: &Path, settings: RunSettings) -> Result<Self, Error> {
        let targets = resolve_targets(&plan, &settings.targets)?;
        let cache = Cache::open(cache_dir)?;
        let gc = cache.hold_against_gc()?;
        let scope = if targets.is_empty() {
            plan.nodes.len()
        } else {
            plan.closure(&targets).iter().filter(|&&b| b).count()
        };
        let engine = Arc::new(Engine {
            plan,
            cache,
            cancel: settings.cancel.clone(),
        });
        Ok(Self {
            engine,
            settings,
            targets,
            scope,
            id: new_run_id(),
            _gc: gc,
        })
    }

    /// The run's id (`YYYYMMDD-HHMMSS.mmm-xxxx`).
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The shared state executors run nodes with.
    pub fn engine(&self) -> &Arc<Engine> {
        &self.engine
    }

    /// The cache.
    pub fn cache(&self) -> &Cache {
        &self.engine.cache
    }

    /// The plan.
    pub fn plan(&self) -> &Arc<Plan> {
        &self.engine.plan
    }

    /// How many nodes the run covers (the targets' closure, or every node).
    pub fn scope(&self) -> usize {
        self.scope
    }

    /// Records the run as `running`, runs it on `executor` (calling `on_done` as each node
    /// ends), and records how it ended.
    ///
    /// # Errors
    /// Only failures to write the run record: node failures are in the outcome.
    pub fn run(
        self,
        executor: &mut dyn Executor,
        on_done: &mut dyn FnMut(&NodeReport),
    ) -> Result<RunOutcome, Error> {
        let plan = self.engine.plan.clone();
        let cache = &self.engine.cache;
        let text = &plan.spec.source.text;
        let mut record = RunRecord {
            id: self.id.clone(),
            pipeline: plan.spec.name.clone(),
            pipeline_file: plan.spec.source.name.clone(),
            pipeline_digest: plan.spec.digest,
            started: jiff::Timestamp::now().to_string(),
            finished: None,
            status: RunStatus::Running,
            executor: executor.name().into(),
            jobs: self.settings.jobs,
            targets: self.settings.targets.clone(),
            host: gethostname::gethostname().to_string_lossy().into_owned(),
            sdt_version: env!("CARGO_PKG_VERSION").into(),
            totals: Totals::default(),
            seconds: 0.0,
            nodes: Vec::new(),
            metrics: Default::default(),
        };
        record.save(cache, text)?;
        tracing::info!(run = %self.id, pipeline = %plan.spec.name, nodes = self.scope,
            jobs = self.settings.jobs, "run started");
        let opts = RunOptions {
            keep_going: self.settings.keep_going,
            targets: self.targets.clone(),
        };
        let report = crate::schedule::run(&self.engine, executor, &opts, on_done);
        finish_record(&mut record, &plan, cache, &report);
        record.save(cache, text)?;
        Ok(RunOutcome { report, record })
    }
}

/// Fills in how the run ended: status, totals, every node, and the metrics of each
/// metrics-reporting node whose artifact exists.
fn finish_record(record: &mut RunRecord, plan: &Plan, cache: &Cache, report: &RunReport) {
    record.finished = Some(jiff::Timestamp::now().to_string());
    record.status = RunStatus::of(report);
    record.totals = Totals {
        ran: report.ran,
        cached: report.cached,
        failed: report.failed,
        skipped: report.skipped,
    };
    record.seconds = report.seconds;
    for r in &report.nodes {
        let n = plan.node_by_id(&r.id).expect("report ids are plan ids");
        record.nodes.push(RunNode {
            id: r.id.clone(),
            kind: r.kind.clone(),
            key: r.key,
            digest: r.digest,
            status: r.status,
            seconds: r.seconds,
            params: plan.nodes[n].params.clone(),
            error: r.error.clone(),
        });
        // A node that failed or was skipped has a key but no artifact: `digest` says which.
        if plan.stage_of(n).kind.reports_metrics()
            && r.digest.is_some()
            && let Some(k) = r.key
            && let Ok(a) = cache.open_artifact(&k)
            && let Some(m) = reported_metrics(&a)
        {
            record.metrics.insert(r.id.clone(), m.clone());
        }
    }
}

/// Why [`execute_by_id`] did not run a node.
#[derive(Debug, thiserror::Error)]
pub enum ExecNodeError {
    /// The node cannot be run here: it is not in the plan, or its inputs are not in the cache.
    #[error(transparent)]
    Setup(#[from] Error),
    /// The node ran and failed.
    #[error("node {id}: {source}")]
    Node {
        /// The node id.
        id: String,
        /// The typed cause.
        source: NodeError,
    },
}

/// Runs the node called `id` of the engine's plan (or finds it cached), keyed from the
/// artifacts of its inputs, which must be in the cache: the worker side of a cluster run.
///
/// # Errors
/// [`ExecNodeError::Setup`]: `id` is not a node of the plan ([`Error::User`]) or an input is
/// missing ([`Error::Failed`]); [`ExecNodeError::Node`]: the node failed.
pub fn execute_by_id(engine: &Engine, id: &str) -> Result<(Key, Outcome), ExecNodeError> {
    let plan = &engine.plan;
    let n = plan.node_by_id(id).ok_or_else(|| {
        Error::User(format!(
            "node `{id}` is not in pipeline `{}`",
            plan.spec.name
        ))
    })?;
    let r = resolve(plan, &engine.cache, &plan.closure(&[n]));
    let key = r.keys[n]
        .ok_or_else(|| Error::Failed(format!("node {id}: its inputs are not all in the cache")))?;
    let input_keys: Vec<(String, Vec<(NodeIdx, Key)>)> = plan.nodes[n]
        .inputs
        .iter()
        .map(|(slot, ups)| {
            (
                slot.clone(),
                ups.iter()
                    .map(|&u| (u, r.keys[u].expect("inputs of a keyed node are keyed")))
                    .collect(),
            )
        })
        .collect();
    let outcome = execute_node(engine, n, key, &input_keys, &NoProgress).map_err(|source| {
        ExecNodeError::Node {
            id: id.to_string(),
            source,
        }
    })?;
    Ok((key, outcome))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Registry;
    use crate::exec::Status;
    use crate::executor::LocalExecutor;
    use crate::testing::{plan_text, register};

    const PIPELINE: &str = r#"
[pipeline]
name = "session"
[stages.params]
kind = "sweep"
sweep.grid.value = [1, 2]
[stages.src]
kind = "test.source"
foreach = "params"
params = { len = 3 }
[stages.total]
kind = "test.sum"
inputs = { xs = "src[*]" }
"#;

    fn plan(text: &str) -> Arc<Plan> {
        let mut r = Registry::new();
        register(&mut r);
        Arc::new(plan_text(text, &r))
    }

    fn settings(targets: &[&str], keep_going: bool) -> RunSettings {
        RunSettings {
            targets: targets.iter().map(|t| t.to_string()).collect(),
            keep_going,
            jobs: 1,
            cancel: Arc::new(AtomicBool::new(false)),
        }
    }

    fn run(plan: Arc<Plan>, dir: &Path, settings: RunSettings) -> RunOutcome {
        let s = Session::open(plan, dir, settings).unwrap();
        let mut exec = LocalExecutor::new(1, Arc::new(NoProgress)).unwrap();
        s.run(&mut exec, &mut |_| {}).unwrap()
    }

    #[test]
    fn records_the_run_with_the_metrics_its_artifacts_report() {
        let tmp = tempfile::tempdir().unwrap();
        let s = Session::open(plan(PIPELINE), tmp.path(), settings(&[], false)).unwrap();
        assert_eq!(s.scope(), 4);
        let id = s.id().to_string();
        let cache = s.cache().clone();
        let mut exec = LocalExecutor::new(1, Arc::new(NoProgress)).unwrap();
        let mut done = Vec::new();
        let o = s.run(&mut exec, &mut |r| done.push(r.id.clone())).unwrap();
        assert_eq!(done.len(), 4);
        assert_eq!(o.status(), RunStatus::Ok);
        assert_eq!((o.record.totals.ran, o.record.nodes.len()), (4, 4));
        // Only `test.sum` reports metrics: x = [1+2; 3], so sum 9 over 2 inputs.
        assert_eq!(o.record.metrics.keys().collect::<Vec<_>>(), ["total"]);
        assert_eq!(o.record.metrics["total"]["sum"], 9.0);
        assert_eq!(o.record.metrics["total"]["count"], 2);
        assert_eq!(RunRecord::load(&cache, &id).unwrap(), o.record);
        let text = std::fs::read_to_string(cache.runs_dir().join(format!("{id}.toml"))).unwrap();
        assert_eq!(
            text, PIPELINE,
            "the pipeline text is kept beside the record"
        );

        let again = run(plan(PIPELINE), tmp.path(), settings(&[], false));
        assert_eq!(again.record.totals.cached, 4);
        assert_eq!(
            again.record.metrics, o.record.metrics,
            "cached nodes report their artifacts' metrics too"
        );
    }

    #[test]
    fn targets_limit_the_scope_and_a_bad_one_writes_nothing() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("cache");
        let e = Session::open(plan(PIPELINE), &dir, settings(&["src", "nope"], false)).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("target `nope` is neither"), "{e}");
        assert!(!dir.exists(), "nothing written for a bad target");
        let o = run(plan(PIPELINE), &dir, settings(&["src[params=1]"], false));
        assert_eq!(o.record.targets, ["src[params=1]"]);
        let ids: Vec<&str> = o.report.nodes.iter().map(|n| n.id.as_str()).collect();
        assert_eq!(
            ids,
            ["src[params=1]"],
            "`foreach` binds no input: only the node"
        );
        assert!(o.record.metrics.is_empty());
    }

    #[test]
    fn a_rejected_parameter_is_a_failure_that_points_at_the_file() {
        let text = r#"[stages.src]
kind = "test.source"
params = { len = 3 }
[stages.cut]
kind = "test.map"
inputs = { x = "src" }
params = { take = 10 }
[stages.broken]
kind = "test.source"
params = { fail = true }
"#;
        let tmp = tempfile::tempdir().unwrap();
        let plan = plan(text);
        let o = run(plan.clone(), tmp.path(), settings(&[], true));
        assert_eq!(o.status(), RunStatus::Failed);
        assert_eq!(o.record.status, RunStatus::Failed);
        let failed: Vec<&NodeReport> = o
            .report
            .nodes
            .iter()
            .filter(|n| n.status == Status::Failed)
            .collect();
        assert_eq!(failed.len(), 2, "with keep_going both fail");
        let cut = failed.iter().find(|n| n.id == "cut").unwrap();
        assert_eq!(
            cut.error.as_deref(),
            Some("parameter `take`: take = 10 is more than the input's 3 values")
        );
        let d = failure_diagnostic(&plan, cut).expect("a bad parameter has a place");
        assert_eq!(d.location().map(|l| l.0), Some(7), "{}", d.render());
        assert!(d.render().contains("test.toml:7:"), "{}", d.render());
        let broken = failed.iter().find(|n| n.id == "broken").unwrap();
        assert!(failure_diagnostic(&plan, broken).is_none());
    }

    #[test]
    fn execute_by_id_runs_one_node_from_cached_inputs() {
        let tmp = tempfile::tempdir().unwrap();
        let plan = plan(PIPELINE);
        let engine = |dir: &Path| Engine {
            plan: plan.clone(),
            cache: Cache::open(dir).unwrap(),
            cancel: Arc::new(AtomicBool::new(false)),
        };
        let fresh = engine(&tmp.path().join("fresh"));
        match execute_by_id(&fresh, "total") {
            Err(ExecNodeError::Setup(Error::Failed(m))) => {
                assert!(m.contains("inputs are not all in the cache"), "{m}")
            }
            other => panic!("{other:?}"),
        }
        run(plan.clone(), tmp.path(), settings(&["src"], false));
        let e = engine(tmp.path());
        let (key, o) = execute_by_id(&e, "total").unwrap();
        assert_eq!(o.status, Status::Ran);
        assert_eq!(e.cache.digest_of(&key), Some(o.digest));
        let (again, o2) = execute_by_id(&e, "total").unwrap();
        assert_eq!(
            (again, o2.status, o2.digest),
            (key, Status::Cached, o.digest)
        );
        assert!(matches!(
            execute_by_id(&e, "nope"),
            Err(ExecNodeError::Setup(Error::User(_)))
        ));
    }
}
