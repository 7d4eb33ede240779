//! Tracking submitted tasks: exit files on the shared filesystem, one batched `squeue` per poll
//! interval, `sacct` for tasks that left the queue, and the failure message of a task that ended
//! without its artifact.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::{Read as _, Seek as _, SeekFrom};
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::parse::{self, JobState, QueueEntry};
use super::{IDS_PER_CALL, SlurmExecutor, TaskRef, commands};
use crate::exec::{NodeError, Outcome, Status};
use crate::schedule::Completion;

impl SlurmExecutor {
    pub(super) fn task_name(&self, t: TaskRef) -> String {
        format!("{}_{}", self.arrays[t.0].job.id, t.1)
    }

    fn log_of(&self, t: TaskRef) -> PathBuf {
        self.dir.log_of(self.arrays[t.0].job.id, t.1)
    }

    fn exit_code(&self, t: TaskRef) -> Option<i32> {
        let s = std::fs::read_to_string(self.dir.exit_of(self.arrays[t.0].job.id, t.1)).ok()?;
        s.trim().parse().ok()
    }

    /// Names of the exit files present now.
    fn exit_files(&self) -> HashSet<String> {
        std::fs::read_dir(self.dir.exits())
            .map(|rd| {
                rd.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Reports task `t` as ended: `Ok` if its artifact is published.
    pub(super) fn finish(&mut self, t: TaskRef, result: Result<Outcome, NodeError>) {
        let task = self.tasks.remove(&t).expect("finishing a tracked task");
        self.progress.finished(&task.id);
        self.done.push(Completion {
            node: task.node,
            result,
        });
    }

    /// The outcome of a task whose artifact is published, if it is.
    fn published(&self, t: TaskRef) -> Option<Outcome> {
        let task = &self.tasks[&t];
        let digest = self.cache.digest_of(&task.key)?;
        // `sdt exec-node` prints `ID STATUS KEY DIGEST`; `Cached` means another process made it.
        let cached = tail(&self.log_of(t), 16 * 1024)
            .lines()
            .any(|l| l.starts_with(&format!("{} Cached {}", task.id, task.key)));
        let seconds = if cached {
            0.0
        } else {
            self.cache
                .open_artifact(&task.key)
                .map_or(0.0, |a| a.provenance().wall_seconds)
        };
        Some(Outcome {
            status: if cached { Status::Cached } else { Status::Ran },
            digest,
            seconds,
        })
    }

    /// Why task `t` failed: the typed cause `sdt exec-node` logged (a stage failure, a bad
    /// parameter, …), or else a lost job; either way with the job, its state and its log.
    fn failure(&self, t: TaskRef, state: &str, exit: Option<i32>) -> NodeError {
        let log = self.log_of(t);
        let text = tail(&log, 8 * 1024);
        let exit = exit
            .map(|c| format!(" (exit code {c})"))
            .unwrap_or_default();
        let context = format!(
            "slurm job {} (sdt-{}) {state}{exit}; log {}",
            self.task_name(t),
            self.arrays[t.0].stage,
            log.display()
        );
        if let Some(e) = NodeError::from_log(&text) {
            return e.with_context(&context);
        }
        let last = text
            .lines()
            .map(str::trim)
            .rfind(|l| !l.is_empty())
            .map(|l| format!(": {}", truncate(l, 400)))
            .unwrap_or_default();
        NodeError::LostJob {
            message: format!("{context}{last}"),
        }
    }

    /// A task that ended without a usable exit file and artifact: fails it, drops it (not
    /// started, the run is stopping) or, if the filesystem may still be catching up, waits.
    fn ended_without_result(&mut self, t: TaskRef, state: Option<&JobState>, now: Instant) {
        let final_failure = state.is_some_and(|s| s.is_final() && *s != JobState::Completed);
        let task = &self.tasks[&t];
        if final_failure
            && (self.stopping || self.cancelled_at.is_some())
            && !task.seen_running
            && state == Some(&JobState::Cancelled)
        {
            let task = self.tasks.remove(&t).expect("tracked");
            self.dropped.push(task.node);
            return;
        }
        if !final_failure {
            let since = *self
                .tasks
                .get_mut(&t)
                .expect("tracked")
                .missing_since
                .get_or_insert(now);
            if now.duration_since(since) < self.cfg.fs_grace {
                return;
            }
        }
        let what = match state {
            Some(s) if s.is_final() => s.to_string(),
            Some(s) => format!("{s} then left the queue"),
            None => "left the queue (final state unknown: no accounting)".to_string(),
        };
        let what = if final_failure {
            what
        } else {
            format!("{what} without a published artifact or exit file")
        };
        let msg = self.failure(t, &what, None);
        self.finish(t, Err(msg));
    }

    /// Collects what ended: exit files always, the queue when `query` is set.
    pub(super) fn poll(&mut self, query: bool) {
        let now = Instant::now();
        let exits = self.exit_files();
        let with_exit: Vec<TaskRef> = self
            .tasks
            .keys()
            .copied()
            .filter(|&t| exits.contains(&self.task_name(t)))
            .collect();
        for t in with_exit {
            self.ended_with_exit(t, now);
        }
        if !query || self.tasks.is_empty() {
            return;
        }
        self.last_squeue = Some(now);
        let Some(entries) = self.squeue() else { return };
        let mut gone: Vec<TaskRef> = Vec::new();
        let keys: Vec<TaskRef> = self.tasks.keys().copied().collect();
        for t in keys {
            let state = entries
                .get(&t.0)
                .and_then(|es| parse::state_of(es, t.1))
                .cloned();
            match state {
                Some(s) if !s.is_final() => {
                    let task = self.tasks.get_mut(&t).expect("tracked");
                    task.missing_since = None;
                    if s == JobState::Running && !task.seen_running {
                        task.seen_running = true;
                        self.progress.started(&task.id);
                    }
                    task.state = Some(s);
                }
                other => {
                    let task = self.tasks.get_mut(&t).expect("tracked");
                    if other.is_some() {
                        task.state = other;
                    } else if task.state.as_ref().is_some_and(|s| !s.is_final()) {
                        // Remember that it was last seen active; the queue forgot it since.
                        task.state = None;
                    }
                    gone.push(t);
                }
            }
        }
        // Tasks that ended in the meantime wrote their exit file before leaving the queue.
        let exits = self.exit_files();
        let mut unknown = Vec::new();
        for t in gone {
            if exits.contains(&self.task_name(t)) {
                self.ended_with_exit(t, now);
            } else if let Some(o) = self.published(t) {
                self.finish(t, Ok(o));
            } else if self.tasks[&t].state.is_some() {
                let s = self.tasks[&t].state.clone();
                self.ended_without_result(t, s.as_ref(), now);
            } else {
                unknown.push(t);
            }
        }
        if !unknown.is_empty() {
            let states = self.sacct(&unknown);
            for t in unknown {
                let s = states.get(&t).cloned();
                if let Some(s) = &s {
                    self.tasks.get_mut(&t).expect("tracked").state = Some(s.clone());
                }
                self.ended_without_result(t, s.as_ref(), now);
            }
        }
    }

    fn ended_with_exit(&mut self, t: TaskRef, now: Instant) {
        match self.exit_code(t) {
            Some(0) => match self.published(t) {
                Some(o) => self.finish(t, Ok(o)),
                None => {
                    let task = self.tasks.get_mut(&t).expect("tracked");
                    let since = *task.missing_since.get_or_insert(now);
                    if now.duration_since(since) >= self.cfg.fs_grace {
                        let key = task.key.short();
                        let msg = self.failure(t, &format!("COMPLETED but no artifact is published under key {key} (do the jobs see the same cache and sdt binary?)"), Some(0));
                        self.finish(t, Err(msg));
                    }
                }
            },
            Some(code) => {
                let msg = self.failure(t, "FAILED", Some(code));
                self.finish(t, Err(msg));
            }
            // Half-written (it is renamed into place, so only by a foreign writer): next time.
            None => {}
        }
    }

    /// Job ids with unfinished tasks, grouped by cluster, in chunks for one call each.
    pub(super) fn live_jobs(&self) -> Vec<(Option<String>, Vec<String>)> {
        let mut by_cluster: BTreeMap<Option<String>, Vec<String>> = BTreeMap::new();
        let mut seen = HashSet::new();
        for &(a, _) in self.tasks.keys() {
            if seen.insert(a) {
                let j = &self.arrays[a].job;
                by_cluster
                    .entry(j.cluster.clone())
                    .or_default()
                    .push(j.id.to_string());
            }
        }
        by_cluster
            .into_iter()
            .flat_map(|(c, ids)| {
                ids.chunks(IDS_PER_CALL)
                    .map(|ch| (c.clone(), ch.to_vec()))
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// One batched `squeue` per cluster: array index → entries. `None` if the queue could not be
    /// read (the tasks are then left as they were).
    fn squeue(&mut self) -> Option<HashMap<usize, Vec<QueueEntry>>> {
        let mut out: HashMap<usize, Vec<QueueEntry>> = HashMap::new();
        for (cluster, ids) in self.live_jobs() {
            let mut args = vec![
                "--noheader".to_string(),
                "--array".into(),
                "--states=all".into(),
                format!("--format={}", parse::SQUEUE_FORMAT),
                format!("--jobs={}", ids.join(",")),
            ];
            if let Some(c) = &cluster {
                args.push(format!("--clusters={c}"));
            }
            let res = commands::run(&self.cfg.commands.squeue, &args);
            let text = match res {
                Ok(o) if o.success => o.stdout,
                Ok(o) if parse::squeue_ids_unknown(&o.stderr) => String::new(),
                Ok(o) => return self.squeue_failed(&o.describe(&self.cfg.commands.squeue)),
                Err(e) => return self.squeue_failed(&e),
            };
            let (entries, junk) = parse::parse_squeue(&text);
            for j in junk.iter().filter(|j| !j.starts_with("CLUSTER:")) {
                tracing::debug!("ignoring squeue output line `{j}`");
            }
            for e in entries {
                if let Some(&a) = self.by_job.get(&(cluster.clone(), e.job)) {
                    out.entry(a).or_default().push(e);
                }
            }
        }
        self.squeue_failures = 0;
        Some(out)
    }

    fn squeue_failed(&mut self, why: &str) -> Option<HashMap<usize, Vec<QueueEntry>>> {
        self.squeue_failures += 1;
        // Say it the first time and then now and then, not every second.
        if self.squeue_failures == 1 || self.squeue_failures.is_multiple_of(30) {
            tracing::warn!(
                failures = self.squeue_failures,
                "cannot read the Slurm queue (will retry): {why}"
            );
        }
        None
    }

    /// Final states from accounting, where there is accounting.
    fn sacct(&mut self, tasks: &[TaskRef]) -> HashMap<TaskRef, JobState> {
        let mut out = HashMap::new();
        if self.sacct_works == Some(false) {
            return out;
        }
        let mut by_cluster: BTreeMap<Option<String>, Vec<String>> = BTreeMap::new();
        for &(a, i) in tasks {
            let j = &self.arrays[a].job;
            by_cluster
                .entry(j.cluster.clone())
                .or_default()
                .push(format!("{}_{i}", j.id));
        }
        for (cluster, ids) in by_cluster {
            for chunk in ids.chunks(IDS_PER_CALL) {
                let mut args = vec![
                    "--noheader".to_string(),
                    "--parsable2".into(),
                    "--allocations".into(),
                    format!("--format={}", parse::SACCT_FORMAT),
                    format!("--jobs={}", chunk.join(",")),
                ];
                if let Some(c) = &cluster {
                    args.push(format!("--clusters={c}"));
                }
                match commands::run(&self.cfg.commands.sacct, &args) {
                    Ok(o) if o.success => {
                        self.sacct_works = Some(true);
                        for e in parse::parse_sacct(&o.stdout) {
                            let Some(&a) = self.by_job.get(&(cluster.clone(), e.job)) else {
                                continue;
                            };
                            for &(ta, ti) in tasks {
                                if ta == a && e.tasks.contains(ti) {
                                    out.insert((ta, ti), e.state.clone());
                                }
                            }
                        }
                    }
                    Ok(o) if parse::sacct_unavailable(&o.stderr) => {
                        tracing::info!(
                            "no Slurm accounting here; final states come from squeue and exit files only"
                        );
                        self.sacct_works = Some(false);
                        return out;
                    }
                    Ok(o) => tracing::warn!("{}", o.describe(&self.cfg.commands.sacct)),
                    Err(e) => {
                        tracing::warn!("{e}");
                        self.sacct_works = Some(false);
                        return out;
                    }
                }
            }
        }
        out
    }

    pub(super) fn scancel(&self, extra: &[&str]) {
        for (cluster, ids) in self.live_jobs() {
            let mut args: Vec<String> = vec!["--quiet".into()];
            args.extend(extra.iter().map(|s| s.to_string()));
            if let Some(c) = &cluster {
                args.push(format!("--clusters={c}"));
            }
            args.extend(ids.iter().cloned());
            match commands::run(&self.cfg.commands.scancel, &args) {
                Ok(o) if o.success => {
                    tracing::info!(jobs = %ids.join(","), "scancel {}", extra.join(" "))
                }
                Ok(o) => tracing::warn!("{}", o.describe(&self.cfg.commands.scancel)),
                Err(e) => tracing::warn!("{e}"),
            }
        }
    }

    /// After Ctrl-C: tasks that have not left the queue in time are given up on.
    pub(super) fn expire_cancelled(&mut self) {
        let Some(at) = self.cancelled_at else { return };
        if at.elapsed() < self.cfg.cancel_grace {
            return;
        }
        let left: Vec<TaskRef> = self.tasks.keys().copied().collect();
        for t in left {
            let s = self.tasks[&t]
                .state
                .as_ref()
                .map_or_else(|| "UNKNOWN".to_string(), |s| s.to_string());
            let msg = self.failure(
                t,
                &format!(
                    "was cancelled but is still {s} after {} s",
                    self.cfg.cancel_grace.as_secs()
                ),
                None,
            );
            self.finish(t, Err(msg));
        }
    }
}

/// The last `max` bytes of a file (empty if it cannot be read).
fn tail(path: &Path, max: u64) -> String {
    let Ok(mut f) = std::fs::File::open(path) else {
        return String::new();
    };
    let len = f.metadata().map_or(0, |m| m.len());
    if len > max && f.seek(SeekFrom::Start(len - max)).is_err() {
        return String::new();
    }
    let mut buf = Vec::new();
    let _ = f.read_to_end(&mut buf);
    String::from_utf8_lossy(&buf).into_owned()
}

fn truncate(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        format!("{}…", s.chars().take(n).collect::<String>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tail_reads_the_end() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("log");
        std::fs::write(&p, "first\nsecond\nlast line\n").unwrap();
        assert_eq!(tail(&p, 10), "last line\n");
        assert_eq!(tail(&p, 1000), "first\nsecond\nlast line\n");
        assert_eq!(tail(&tmp.path().join("missing"), 10), "");
        assert_eq!(truncate("abcdef", 3), "abc…");
    }
}
