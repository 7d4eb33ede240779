//! The scheduler: walks the plan in dependency order, keys each node once its inputs' digests are
//! known, serves cached nodes at once and hands the rest to an [`Executor`].
//!
//! It stops cleanly at the first failure (nodes already running finish; nothing new starts), or
//! with `keep_going` runs everything that does not depend on a failed node. Every failed node is
//! reported with its error; nodes that were not run are `skipped`.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use serde::Serialize;

use crate::artifact::InputRecord;
use crate::exec::{Engine, NodeError, Outcome, Status, record_index};
use crate::key::{Digest, Key};
use crate::plan::NodeIdx;

/// A node ready to run.
#[derive(Debug, Clone)]
pub struct Job {
    /// The node.
    pub node: NodeIdx,
    /// Its key.
    pub key: Key,
    /// Slot → upstream nodes and their keys.
    pub inputs: Vec<(String, Vec<(NodeIdx, Key)>)>,
    /// 1 for the first try.
    pub attempt: u32,
}

/// A job that ended.
#[derive(Debug, Clone)]
pub struct Completion {
    /// The node.
    pub node: NodeIdx,
    /// How it ended.
    pub result: Result<Outcome, NodeError>,
}

/// Where nodes run: the local thread pool, or a cluster.
pub trait Executor {
    /// A short name (`local`, `slurm`).
    fn name(&self) -> &'static str;
    /// Starts these jobs (an executor may batch them, e.g. into job arrays). An error fails
    /// every job of the batch with [`NodeError::Submit`].
    fn submit(&mut self, engine: &Arc<Engine>, jobs: Vec<Job>) -> Result<(), String>;
    /// Blocks until at least one job ends (or about a second passes); returns what ended.
    fn wait(&mut self, engine: &Arc<Engine>) -> Vec<Completion>;
    /// Drops the jobs that have not started yet (the run is stopping) and returns their nodes.
    fn stop(&mut self) -> Vec<NodeIdx>;
    /// Cancels everything this executor started.
    fn cancel(&mut self, engine: &Arc<Engine>);
    /// How many jobs are in flight.
    fn in_flight(&self) -> usize;
}

/// Options of one run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Keep going after a failure.
    pub keep_going: bool,
    /// Only these nodes and what they need (empty: everything).
    pub targets: Vec<NodeIdx>,
}

/// What happened to one node.
#[derive(Debug, Clone, Serialize)]
pub struct NodeReport {
    /// Node id.
    pub id: String,
    /// Stage kind.
    pub kind: String,
    /// Its key, once known.
    pub key: Option<Key>,
    /// Its artifact's digest, once known.
    pub digest: Option<Digest>,
    /// How it ended.
    pub status: Status,
    /// Seconds its stage ran (0 if cached).
    pub seconds: f64,
    /// The error, for failed nodes; why it was skipped, for skipped ones.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Why it failed, typed (failed nodes only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<NodeError>,
    /// Tries made.
    pub attempts: u32,
}

/// The outcome of a run.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Nodes that ran.
    pub ran: usize,
    /// Nodes found cached.
    pub cached: usize,
    /// Nodes that failed.
    pub failed: usize,
    /// Nodes not run.
    pub skipped: usize,
    /// Wall seconds of the whole run.
    pub seconds: f64,
    /// Every node in the run's scope, in plan order.
    pub nodes: Vec<NodeReport>,
    /// Whether the run was cancelled.
    pub cancelled: bool,
}

impl RunReport {
    /// Whether every node ran or was cached.
    pub fn success(&self) -> bool {
        self.failed == 0 && self.skipped == 0 && !self.cancelled
    }
}

/// Runs the plan's nodes (or the targets' closure) on `executor`.
pub fn run(
    engine: &Arc<Engine>,
    executor: &mut dyn Executor,
    opts: &RunOptions,
    on_done: &mut dyn FnMut(&NodeReport),
) -> RunReport {
    let plan = engine.plan.clone();
    let t0 = Instant::now();
    let n_nodes = plan.nodes.len();
    let need = if opts.targets.is_empty() {
        vec![true; n_nodes]
    } else {
        plan.closure(&opts.targets)
    };
    let mut pending: Vec<usize> = vec![0; n_nodes];
    for n in 0..n_nodes {
        if need[n] {
            let mut ups: Vec<NodeIdx> = plan.nodes[n]
                .inputs
                .iter()
                .flat_map(|(_, u)| u.iter().copied())
                .collect();
            ups.sort_unstable();
            ups.dedup();
            pending[n] = ups.len();
        }
    }
    let mut keys: Vec<Option<Key>> = vec![None; n_nodes];
    let mut digests: Vec<Option<Digest>> = vec![None; n_nodes];
    let mut reports: Vec<Option<NodeReport>> = vec![None; n_nodes];
    let mut attempts: Vec<u32> = vec![0; n_nodes];
    // Ready nodes, smallest index (plan order) first.
    let mut ready: BinaryHeap<Reverse<NodeIdx>> = (0..n_nodes)
        .filter(|&n| need[n] && pending[n] == 0)
        .map(Reverse)
        .collect();
    let mut stopping = false;
    let mut cancelled = false;

    let report_of = |n: NodeIdx,
                     status: Status,
                     key: Option<Key>,
                     digest: Option<Digest>,
                     seconds: f64,
                     error: Option<String>,
                     attempts: u32| NodeReport {
        id: plan.nodes[n].id.clone(),
        kind: plan.stage_of(n).kind.kind().to_string(),
        key,
        digest,
        status,
        seconds,
        error,
        failure: None,
        attempts,
    };
    let failed_report = |n: NodeIdx, key: Option<Key>, e: NodeError, attempts: u32| NodeReport {
        error: Some(e.to_string()),
        failure: Some(e),
        ..report_of(n, Status::Failed, key, None, 0.0, None, attempts)
    };

    loop {
        if engine.cancel.load(Ordering::Relaxed) && !cancelled {
            cancelled = true;
            stopping = true;
            executor.cancel(engine);
        }
        // Key ready nodes; serve cached ones at once; batch the rest.
        let mut jobs = Vec::new();
        while let Some(Reverse(n)) = (!stopping).then(|| ready.pop()).flatten() {
            let inputs = plan
                .input_digests(n, &digests)
                .expect("ready nodes have all input digests");
            let key = plan.key(n, &inputs);
            keys[n] = Some(key);
            if let Some(d) = engine.cache.digest_of(&key) {
                tracing::info!(node = %plan.nodes[n].id, key = %key.short(), "cache hit");
                let recs = input_records(engine, n, &digests);
                record_index(engine, n, key, d, plan.recipe(n, recs));
                let r = report_of(n, Status::Cached, Some(key), Some(d), 0.0, None, 0);
                on_done(&r);
                reports[n] = Some(r);
                digests[n] = Some(d);
                release(&plan, n, &need, &mut pending, &mut ready);
                continue;
            }
            let input_keys = plan.nodes[n]
                .inputs
                .iter()
                .map(|(slot, ups)| {
                    (
                        slot.clone(),
                        ups.iter()
                            .map(|&u| (u, keys[u].expect("inputs are keyed")))
                            .collect(),
                    )
                })
                .collect();
            attempts[n] += 1;
            jobs.push(Job {
                node: n,
                key,
                inputs: input_keys,
                attempt: attempts[n],
            });
        }
        if !jobs.is_empty()
            && let Err(e) = executor.submit(engine, jobs.clone())
        {
            for j in jobs {
                let failure = NodeError::Submit { message: e.clone() };
                let r = failed_report(j.node, Some(j.key), failure, attempts[j.node]);
                on_done(&r);
                reports[j.node] = Some(r);
            }
            if !opts.keep_going {
                stopping = true;
            }
        }
        if executor.in_flight() == 0 && (ready.is_empty() || stopping) {
            break;
        }
        for c in executor.wait(engine) {
            let n = c.node;
            match c.result {
                Ok(o) => {
                    let r = report_of(
                        n,
                        o.status,
                        keys[n],
                        Some(o.digest),
                        o.seconds,
                        None,
                        attempts[n],
                    );
                    on_done(&r);
                    reports[n] = Some(r);
                    digests[n] = Some(o.digest);
                    release(&plan, n, &need, &mut pending, &mut ready);
                }
                Err(e)
                    if e.is_transient()
                        && attempts[n] <= plan.stage_of(n).retries
                        && !stopping
                        && !engine.cancel.load(Ordering::Relaxed) =>
                {
                    tracing::warn!(node = %plan.nodes[n].id, attempt = attempts[n], kind = e.kind(), "failed, retrying: {e}");
                    // Retry: back on the ready list (its key is recomputed identically).
                    ready.push(Reverse(n));
                }
                Err(e) => {
                    if !e.is_transient() && attempts[n] <= plan.stage_of(n).retries {
                        tracing::info!(node = %plan.nodes[n].id, kind = e.kind(), "not retried: the failure is deterministic");
                    }
                    let r = failed_report(n, keys[n], e, attempts[n]);
                    on_done(&r);
                    reports[n] = Some(r);
                    if !opts.keep_going {
                        stopping = true;
                    }
                }
            }
        }
        if stopping {
            for n in executor.stop() {
                tracing::debug!(node = %plan.nodes[n].id, "not started: the run is stopping");
            }
        }
    }

    // Everything in scope that did not finish was skipped; say why.
    let mut nodes = Vec::new();
    for n in 0..n_nodes {
        if !need[n] {
            continue;
        }
        let r = reports[n].take().unwrap_or_else(|| {
            let failed_input = plan.nodes[n]
                .inputs
                .iter()
                .flat_map(|(_, u)| u.iter())
                .find(|&&u| digests[u].is_none())
                .map(|&u| plan.nodes[u].id.clone());
            let why = if cancelled {
                "the run was cancelled".to_string()
            } else if let Some(u) = failed_input {
                format!("input {u} was not produced")
            } else {
                "the run stopped after a failure".to_string()
            };
            report_of(
                n,
                Status::Skipped,
                keys[n],
                None,
                0.0,
                Some(why),
                attempts[n],
            )
        });
        nodes.push(r);
    }
    let count = |s: Status| nodes.iter().filter(|r| r.status == s).count();
    RunReport {
        ran: count(Status::Ran),
        cached: count(Status::Cached),
        failed: count(Status::Failed),
        skipped: count(Status::Skipped),
        seconds: t0.elapsed().as_secs_f64(),
        nodes,
        cancelled,
    }
}

fn input_records(
    engine: &Engine,
    n: NodeIdx,
    digests: &[Option<Digest>],
) -> BTreeMap<String, Vec<InputRecord>> {
    let plan = &engine.plan;
    plan.nodes[n]
        .inputs
        .iter()
        .map(|(slot, ups)| {
            (
                slot.clone(),
                ups.iter()
                    .map(|&u| InputRecord {
                        node: plan.nodes[u].id.clone(),
                        digest: digests[u].expect("known"),
                    })
                    .collect(),
            )
        })
        .collect()
}

fn release(
    plan: &crate::plan::Plan,
    n: NodeIdx,
    need: &[bool],
    pending: &mut [usize],
    ready: &mut BinaryHeap<Reverse<NodeIdx>>,
) {
    for &d in &plan.dependents[n] {
        if need[d] {
            pending[d] -= 1;
            if pending[d] == 0 {
                ready.push(Reverse(d));
            }
        }
    }
}
