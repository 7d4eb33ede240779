//! The Slurm executor: ready nodes become Slurm job arrays; the cache, on a filesystem that the
//! submitting host and the compute nodes share, is where the jobs meet.
//!
//! `sdt run --executor slurm` keys nodes exactly as a local run does. Each round of ready,
//! uncached nodes is grouped by stage (a stage's nodes share its resources) into one
//! `sbatch --parsable --array=0-(N-1)[%K]` per group; array task `i` runs
//! `sdt exec-node --pipeline CACHE/runs/RUN_ID.toml --cache CACHE --node ID` for line `i + 1` of
//! the submission's node list, which calls the same [`crate::exec::execute_node`] as a local run:
//! lock the key, bind the inputs, run the stage, publish the artifact atomically. Downstream nodes
//! are submitted as their inputs land, because their keys are made of their inputs' digests.
//!
//! Resources come from the pipeline file, per stage over the pipeline's `[resources]`:
//!
//! ```
//! # let text = r#"
//! [resources]
//! time = "30:00"
//! account = "tomo"
//! [stages.simulate]
//! kind = "test.source"
//! resources = { cpus = 4, memory = "8G", partition = "cpu", array_throttle = 50, sbatch = ["--qos=normal"] }
//! # "#;
//! # let spec = sdt_engine::PipelineSpec::parse(sdt_engine::spec::Source::new("p.toml", text), "p").unwrap();
//! # let r = spec.stages[0].resources.over(&spec.resources);
//! # assert_eq!((r.cpus, r.account.as_deref(), r.array_throttle), (Some(4), Some("tomo"), Some(50)));
//! ```
//!
//! ## Design
//! - **Completion** is read from the shared filesystem first: the batch script writes
//!   `CACHE/slurm/RUN_ID/exit/JOB_TASK` with `sdt exec-node`'s exit code, and a task whose exit
//!   code is 0 is done when its artifact is published under the key the scheduler computed.
//!   The directory is listed every [`SlurmConfig::poll`]`/5`; it costs one `readdir`.
//! - **`squeue`** is asked once per poll interval, one batched call for every array with
//!   unfinished tasks (`--states=all`, so tasks that ended recently show their final state). It
//!   finds tasks that ended without an exit file: killed for time or memory, cancelled, lost with
//!   their node. Those fail with their state, job id and log path; `sacct` is asked for the final
//!   state of tasks that already left the queue, where accounting exists (the cluster in the tests
//!   has none, and `sacct` is then not asked again).
//! - **Filesystem lag**: a task that Slurm says COMPLETED, or that left the queue unseen, but
//!   whose exit file or artifact is not visible yet (NFS attribute caches) gets
//!   [`SlurmConfig::fs_grace`] before it is declared failed.
//! - **Stopping** after a failure cancels only the *pending* tasks (`scancel --state=PENDING`,
//!   so that the controller, not a stale `squeue`, decides what has not started); running tasks
//!   finish, as they do locally. **Ctrl-C** cancels every job of this run that has unfinished
//!   tasks; the run waits (at most [`SlurmConfig::cancel_grace`]) until they have left the queue.
//! - Slurm's tools run in their own process group so that the terminal's Ctrl-C cannot kill an
//!   `sbatch` half-way and leave a job whose id sdt never learnt.
//! - Every submission is recorded in `CACHE/slurm/RUN_ID/jobs.tsv` (job id, stage, tasks,
//!   script), so that what a run submitted can be found, and cancelled, even if sdt died.

mod commands;
mod dry_run;
#[cfg(test)]
mod fake_slurm;
pub mod parse;
pub mod submit;
mod track;

use std::collections::{BTreeMap, HashMap};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

pub use commands::SlurmCommands;
pub use dry_run::{PlannedArray, first_round, render_first_round};
use parse::{JobId, JobState};
use submit::{RunDir, ScriptParts};

use crate::cache::Cache;
use crate::exec::{Engine, NodeError, ProgressSink};
use crate::key::Key;
use crate::plan::{NodeIdx, Plan};
use crate::schedule::{Completion, Executor, Job};
use crate::spec::PipelineSpec;

/// The environment variable with the `squeue` poll interval in seconds (default 1).
pub const POLL_ENV: &str = "SDT_SLURM_POLL";
/// The environment variable with the filesystem grace period in seconds (default 10).
pub const FS_GRACE_ENV: &str = "SDT_SLURM_FS_GRACE";

/// `MaxArraySize` when `scontrol show config` cannot tell (Slurm's default).
const DEFAULT_MAX_ARRAY_SIZE: usize = 1001;
/// Job ids per `squeue`, `sacct` or `scancel` call.
const IDS_PER_CALL: usize = 500;

/// How the executor talks to Slurm.
#[derive(Debug, Clone)]
pub struct SlurmConfig {
    /// The least time between two `squeue` calls.
    pub poll: Duration,
    /// How long a task that Slurm says has ended may take to show its exit file and artifact.
    pub fs_grace: Duration,
    /// How long Ctrl-C waits for cancelled jobs to leave the queue.
    pub cancel_grace: Duration,
    /// Tries of an `sbatch` that fails because the controller is busy.
    pub sbatch_tries: u32,
    /// The Slurm programs.
    pub commands: SlurmCommands,
    /// The `sdt` binary the jobs run (it must be reachable at this path on the compute nodes).
    pub sdt: PathBuf,
}

fn env_seconds(name: &str, default: f64, min: f64) -> Result<Duration, String> {
    match std::env::var(name) {
        Ok(s) => match s.trim().parse::<f64>() {
            Ok(x) if x.is_finite() && x >= min => Ok(Duration::from_secs_f64(x)),
            _ => Err(format!("{name}={s} is not a number of seconds >= {min}")),
        },
        Err(_) => Ok(Duration::from_secs_f64(default)),
    }
}

impl SlurmConfig {
    /// The defaults, with [`POLL_ENV`] and [`FS_GRACE_ENV`] applied; the jobs run this process's
    /// own binary.
    pub fn from_env() -> Result<Self, String> {
        let sdt = std::env::current_exe()
            .map_err(|e| format!("finding the sdt binary for the jobs: {e}"))?;
        Ok(Self {
            poll: env_seconds(POLL_ENV, 1.0, 0.05)?,
            fs_grace: env_seconds(FS_GRACE_ENV, 10.0, 0.0)?,
            cancel_grace: Duration::from_secs(60),
            sbatch_tries: 4,
            commands: SlurmCommands::default(),
            sdt,
        })
    }

    fn scan_interval(&self) -> Duration {
        (self.poll / 5).clamp(Duration::from_millis(20), Duration::from_millis(250))
    }
}

/// One submitted job array.
#[derive(Debug)]
struct Array {
    job: JobId,
    stage: String,
}

/// One array task that has not been reported yet.
#[derive(Debug)]
struct Task {
    node: NodeIdx,
    id: String,
    key: Key,
    state: Option<JobState>,
    seen_running: bool,
    /// When it was first seen ended without a visible exit file and artifact.
    missing_since: Option<Instant>,
}

/// A task, as (index into `arrays`, array index).
type TaskRef = (usize, u32);

struct Setup {
    pipeline: PathBuf,
    max_array: usize,
}

/// Runs nodes as Slurm job arrays. See the [module docs](self).
pub struct SlurmExecutor {
    cfg: SlurmConfig,
    cache: Cache,
    run_id: String,
    dir: RunDir,
    progress: Arc<dyn ProgressSink>,
    setup: Option<Setup>,
    seq: usize,
    arrays: Vec<Array>,
    by_job: HashMap<(Option<String>, u64), usize>,
    tasks: BTreeMap<TaskRef, Task>,
    /// Ended, to be returned by the next `wait`.
    done: Vec<Completion>,
    /// Dropped before they started, to be returned by the next `stop`.
    dropped: Vec<NodeIdx>,
    last_squeue: Option<Instant>,
    squeue_failures: u32,
    sacct_works: Option<bool>,
    stopping: bool,
    cancelled_at: Option<Instant>,
}

impl SlurmExecutor {
    /// An executor for run `run_id` on `cache`, configured from the environment.
    pub fn new(
        cache: &Cache,
        run_id: &str,
        progress: Arc<dyn ProgressSink>,
    ) -> Result<Self, String> {
        Self::with_config(cache, run_id, progress, SlurmConfig::from_env()?)
    }

    /// An executor with an explicit configuration.
    pub fn with_config(
        cache: &Cache,
        run_id: &str,
        progress: Arc<dyn ProgressSink>,
        cfg: SlurmConfig,
    ) -> Result<Self, String> {
        let root = std::fs::canonicalize(cache.root()).map_err(|e| {
            format!(
                "resolving the cache directory {}: {e}",
                cache.root().display()
            )
        })?;
        let cache = Cache::open(&root).map_err(|e| e.to_string())?;
        Ok(Self {
            cfg,
            dir: RunDir::new(&root, run_id),
            run_id: run_id.to_string(),
            cache,
            progress,
            setup: None,
            seq: 0,
            arrays: Vec::new(),
            by_job: HashMap::new(),
            tasks: BTreeMap::new(),
            done: Vec::new(),
            dropped: Vec::new(),
            last_squeue: None,
            squeue_failures: 0,
            sacct_works: None,
            stopping: false,
            cancelled_at: None,
        })
    }

    /// The run's Slurm directory (`CACHE/slurm/RUN_ID`).
    pub fn run_dir(&self) -> &Path {
        &self.dir.root
    }

    /// The job ids this executor submitted, in order.
    pub fn job_ids(&self) -> Vec<u64> {
        self.arrays.iter().map(|a| a.job.id).collect()
    }

    fn ensure_setup(&mut self, plan: &Plan) -> Result<(), String> {
        if self.setup.is_some() {
            return Ok(());
        }
        for d in [self.dir.root.clone(), self.dir.logs(), self.dir.exits()] {
            std::fs::create_dir_all(&d).map_err(|e| format!("creating {}: {e}", d.display()))?;
        }
        if !self.cfg.sdt.is_file() {
            return Err(format!(
                "the sdt binary {} is not a file (was it rebuilt or deleted while running?)",
                self.cfg.sdt.display()
            ));
        }
        let pipeline = self.job_pipeline(plan)?;
        let max_array = max_array_size(&self.cfg.commands);
        self.setup = Some(Setup {
            pipeline,
            max_array,
        });
        Ok(())
    }

    /// The pipeline file the jobs read: `CACHE/runs/RUN_ID.toml`, which `sdt run` saved, if it
    /// reads back as the same pipeline; otherwise (a pipeline without `[pipeline] name` is named
    /// after its file) a copy named after the pipeline in the run's Slurm directory.
    fn job_pipeline(&self, plan: &Plan) -> Result<PathBuf, String> {
        let same = |p: &Path| {
            PipelineSpec::from_file(p)
                .is_ok_and(|s| s.digest == plan.spec.digest && s.name == plan.spec.name)
        };
        let saved = self.cache.runs_dir().join(format!("{}.toml", self.run_id));
        if same(&saved) {
            return Ok(saved);
        }
        let copy = self.dir.root.join(format!("{}.toml", plan.spec.name));
        crate::cache::write_atomic(&copy, plan.spec.source.text.as_bytes())
            .map_err(|e| e.to_string())?;
        if same(&copy) {
            Ok(copy)
        } else {
            Err(format!(
                "cannot write a pipeline file that the jobs read back as pipeline `{}` (tried {})",
                plan.spec.name,
                copy.display()
            ))
        }
    }

    fn submit_array(&mut self, plan: &Plan, stage: usize, jobs: &[Job]) -> Result<(), String> {
        let setup = self.setup.as_ref().expect("set up before submitting");
        let st = &plan.stages[stage];
        self.seq += 1;
        let list = self.dir.node_list(self.seq, &st.name);
        let script = self.dir.script(self.seq, &st.name);
        let mut ids = String::new();
        for j in jobs {
            ids.push_str(&plan.nodes[j.node].id);
            ids.push('\n');
        }
        std::fs::write(&list, ids).map_err(|e| format!("writing {}: {e}", list.display()))?;
        let what = format!(
            "sdt: stage {} of pipeline {}, {} task(s), submission {}",
            st.name,
            plan.spec.name,
            jobs.len(),
            self.seq
        );
        let text = submit::batch_script(&ScriptParts {
            sdt: &self.cfg.sdt,
            pipeline: &setup.pipeline,
            cache: self.cache.root(),
            node_list: &list,
            exits: &self.dir.exits(),
            what: &what,
        });
        std::fs::write(&script, text).map_err(|e| format!("writing {}: {e}", script.display()))?;
        let mut args = submit::sbatch_args(&self.dir, &st.name, &st.resources, jobs.len());
        args.push(script.display().to_string());
        let out = commands::run_retrying(&self.cfg.commands.sbatch, &args, self.cfg.sbatch_tries)?;
        if !out.success {
            return Err(out.describe(&self.cfg.commands.sbatch));
        }
        let job = parse::parse_sbatch(&out.stdout)?;
        tracing::info!(job = job.id, stage = %st.name, tasks = jobs.len(), "submitted a job array");
        self.progress.println(&format!(
            "  submitted {} × {} as slurm job {}",
            jobs.len(),
            st.name,
            job.id
        ));
        let line = format!(
            "{}\t{}\t{}\t{}\t{}\n",
            job.id,
            job.cluster.as_deref().unwrap_or("-"),
            st.name,
            jobs.len(),
            script.display()
        );
        if let Err(e) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.dir.jobs_file())
            .and_then(|mut f| f.write_all(line.as_bytes()))
        {
            tracing::warn!(
                "could not record job {} in {}: {e}",
                job.id,
                self.dir.jobs_file().display()
            );
        }
        let a = self.arrays.len();
        self.by_job.insert((job.cluster.clone(), job.id), a);
        self.arrays.push(Array {
            job,
            stage: st.name.clone(),
        });
        for (i, j) in jobs.iter().enumerate() {
            let index = u32::try_from(i).expect("arrays are smaller than MaxArraySize");
            self.tasks.insert(
                (a, index),
                Task {
                    node: j.node,
                    id: plan.nodes[j.node].id.clone(),
                    key: j.key,
                    state: None,
                    seen_running: false,
                    missing_since: None,
                },
            );
        }
        Ok(())
    }
}

impl Executor for SlurmExecutor {
    fn name(&self) -> &'static str {
        "slurm"
    }

    fn submit(&mut self, engine: &Arc<Engine>, jobs: Vec<Job>) -> Result<(), String> {
        let plan = engine.plan.clone();
        self.ensure_setup(&plan)?;
        let max_array = self.setup.as_ref().expect("set up").max_array;
        for (stage, group) in group_by_stage(&plan, jobs) {
            for chunk in group.chunks(max_array) {
                if engine.cancel.load(Ordering::Relaxed) {
                    self.dropped.extend(chunk.iter().map(|j| j.node));
                    continue;
                }
                if let Err(e) = self.submit_array(&plan, stage, chunk) {
                    tracing::warn!(stage = %plan.stages[stage].name, "sbatch failed: {e}");
                    self.done.extend(chunk.iter().map(|j| Completion {
                        node: j.node,
                        result: Err(NodeError::Submit {
                            message: format!("sbatch failed: {e}"),
                        }),
                    }));
                }
            }
        }
        Ok(())
    }

    fn wait(&mut self, _engine: &Arc<Engine>) -> Vec<Completion> {
        let deadline = Instant::now() + Duration::from_secs(1);
        loop {
            let query = self
                .last_squeue
                .is_none_or(|t| t.elapsed() >= self.cfg.poll);
            if !self.tasks.is_empty() {
                self.poll(query);
            }
            self.expire_cancelled();
            let now = Instant::now();
            if !self.done.is_empty() || self.tasks.is_empty() || now >= deadline {
                return std::mem::take(&mut self.done);
            }
            std::thread::sleep(self.cfg.scan_interval().min(deadline - now));
        }
    }

    fn stop(&mut self) -> Vec<NodeIdx> {
        if !self.stopping {
            self.stopping = true;
            if !self.tasks.is_empty() {
                // The controller cancels exactly the tasks that have not started.
                self.scancel(&["--state=PENDING"]);
                self.poll(true);
            }
        }
        std::mem::take(&mut self.dropped)
    }

    fn cancel(&mut self, _engine: &Arc<Engine>) {
        if self.cancelled_at.is_some() {
            return;
        }
        self.cancelled_at = Some(Instant::now());
        self.stopping = true;
        if self.tasks.is_empty() {
            return;
        }
        let ids: Vec<String> = self
            .live_jobs()
            .into_iter()
            .flat_map(|(_, ids)| ids)
            .collect();
        self.progress
            .println(&format!("cancelling slurm job(s) {}", ids.join(" ")));
        self.scancel(&[]);
        self.last_squeue = None;
    }

    fn in_flight(&self) -> usize {
        self.tasks.len() + self.done.len()
    }
}

/// Jobs grouped by stage (a stage's nodes share its resources), stages in order of first
/// appearance, nodes in the order given.
fn group_by_stage(plan: &Plan, jobs: Vec<Job>) -> Vec<(usize, Vec<Job>)> {
    let mut groups: Vec<(usize, Vec<Job>)> = Vec::new();
    for j in jobs {
        let s = plan.nodes[j.node].stage;
        match groups.iter_mut().find(|(g, _)| *g == s) {
            Some((_, v)) => v.push(j),
            None => groups.push((s, vec![j])),
        }
    }
    groups
}

/// `MaxArraySize` of the cluster, or Slurm's default if `scontrol` cannot say.
fn max_array_size(cmds: &SlurmCommands) -> usize {
    match commands::run(&cmds.scontrol, &["show".into(), "config".into()]) {
        Ok(o) if o.success => parse::parse_max_array_size(&o.stdout)
            .filter(|&n| n > 0)
            .unwrap_or(DEFAULT_MAX_ARRAY_SIZE),
        _ => DEFAULT_MAX_ARRAY_SIZE,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn env_durations_are_checked() {
        assert_eq!(
            env_seconds("SDT_SLURM_TEST_UNSET_VARIABLE", 1.5, 0.1).unwrap(),
            Duration::from_millis(1500)
        );
        let cfg = SlurmConfig {
            poll: Duration::from_secs(1),
            fs_grace: Duration::ZERO,
            cancel_grace: Duration::ZERO,
            sbatch_tries: 1,
            commands: SlurmCommands::default(),
            sdt: PathBuf::new(),
        };
        assert_eq!(cfg.scan_interval(), Duration::from_millis(200));
        let fast = SlurmConfig {
            poll: Duration::from_millis(50),
            ..cfg
        };
        assert_eq!(fast.scan_interval(), Duration::from_millis(20));
    }
}
