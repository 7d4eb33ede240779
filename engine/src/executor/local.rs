//! The local executor: at most `--jobs` nodes at a time, each on a rayon thread pool of its own
//! (one of `--jobs` slots, each of `--jobs` threads), where its stage's own parallelism runs.
//!
//! A pool of its own, because a rayon worker that waits in a `join` runs whatever work its pool
//! has queued, and a node queued on a shared pool is such work: a node could wait for the whole
//! of another node that it had picked up mid-join (a 4-view fit at 128³ once waited 37 minutes
//! so under `--jobs 2`). A node's pool holds only that node's work, so no node runs inside
//! another. With two nodes running on two slots of two threads, four threads share two cores;
//! a node running alone has all of its slot's.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::Duration;

use crate::exec::{Engine, ProgressSink, execute_node};
use crate::plan::NodeIdx;
use crate::schedule::{Completion, Executor, Job};

/// Runs nodes on local thread pools, one per running node.
pub struct LocalExecutor {
    slots: Slots,
    queue: VecDeque<Job>,
    tx: Sender<(usize, Completion)>,
    rx: Receiver<(usize, Completion)>,
    progress: Arc<dyn ProgressSink>,
}

/// `n` thread pools of `threads` threads each, and which of them are free: a running node holds
/// one.
pub(crate) struct Slots {
    pools: Vec<Arc<rayon::ThreadPool>>,
    free: Vec<usize>,
}

impl Slots {
    /// `n` pools of `threads` threads, named `sdt-worker-{slot}-{thread}`.
    pub(crate) fn new(n: usize, threads: usize) -> Result<Self, String> {
        let pools = (0..n)
            .map(|slot| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .thread_name(move |i| format!("sdt-worker-{slot}-{i}"))
                    .build()
                    .map(Arc::new)
                    .map_err(|e| format!("starting {threads} worker threads: {e}"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        // Handed out lowest first.
        let free = (0..n).rev().collect();
        Ok(Self { pools, free })
    }

    /// A free slot, if any.
    pub(crate) fn acquire(&mut self) -> Option<usize> {
        self.free.pop()
    }

    /// How many slots are held: the nodes running.
    pub(crate) fn busy(&self) -> usize {
        self.pools.len() - self.free.len()
    }

    /// Gives `slot` back.
    pub(crate) fn release(&mut self, slot: usize) {
        debug_assert!(!self.free.contains(&slot), "slot {slot} released twice");
        self.free.push(slot);
    }

    /// Runs `f` on `slot`'s pool, where its own parallelism stays.
    pub(crate) fn spawn(&self, slot: usize, f: impl FnOnce() + Send + 'static) {
        self.pools[slot].spawn(f);
    }
}

impl LocalExecutor {
    /// An executor that runs up to `jobs` nodes at once, each on `jobs` threads of its own.
    pub fn new(jobs: usize, progress: Arc<dyn ProgressSink>) -> Result<Self, String> {
        let jobs = jobs.max(1);
        let (tx, rx) = channel();
        Ok(Self {
            slots: Slots::new(jobs, jobs)?,
            queue: VecDeque::new(),
            tx,
            rx,
            progress,
        })
    }

    fn launch(&mut self, engine: &Arc<Engine>) {
        while !self.queue.is_empty() {
            let Some(slot) = self.slots.acquire() else {
                break;
            };
            let job = self.queue.pop_front().expect("checked non-empty");
            let tx = self.tx.clone();
            let engine = engine.clone();
            let progress = self.progress.clone();
            self.slots.spawn(slot, move || {
                let result =
                    execute_node(&engine, job.node, job.key, &job.inputs, progress.as_ref());
                let _ = tx.send((
                    slot,
                    Completion {
                        node: job.node,
                        result,
                    },
                ));
            });
        }
    }

    fn finished(&mut self, (slot, c): (usize, Completion), out: &mut Vec<Completion>) {
        self.slots.release(slot);
        out.push(c);
    }
}

impl Executor for LocalExecutor {
    fn name(&self) -> &'static str {
        "local"
    }

    fn submit(&mut self, engine: &Arc<Engine>, jobs: Vec<Job>) -> Result<(), String> {
        self.queue.extend(jobs);
        self.launch(engine);
        Ok(())
    }

    fn wait(&mut self, engine: &Arc<Engine>) -> Vec<Completion> {
        let mut out = Vec::new();
        if self.slots.busy() > 0
            && let Ok(c) = self.rx.recv_timeout(Duration::from_millis(500))
        {
            self.finished(c, &mut out);
        }
        while let Ok(c) = self.rx.try_recv() {
            self.finished(c, &mut out);
        }
        self.launch(engine);
        out
    }

    fn stop(&mut self) -> Vec<NodeIdx> {
        self.queue.drain(..).map(|j| j.node).collect()
    }

    fn cancel(&mut self, _engine: &Arc<Engine>) {
        // Running stages see the engine's cancel flag; queued ones never start.
        self.queue.clear();
    }

    fn in_flight(&self) -> usize {
        self.slots.busy() + self.queue.len()
    }
}

#[cfg(test)]
mod tests {
    use super::Slots;
    use std::sync::mpsc::channel;
    use std::time::Duration;

    /// A node that waits in a `join` while another node is queued does not run that node: it
    /// finishes first, though the other was started while it waited. On one shared pool of
    /// two threads the waiting worker picks the queued node up and finishes it before itself.
    #[test]
    fn a_node_waiting_in_a_join_never_runs_another_node() {
        let mut slots = Slots::new(2, 2).unwrap();
        let (tx, rx) = channel();
        let a = slots.acquire().unwrap();
        let done = tx.clone();
        slots.spawn(a, move || {
            // The second half is stolen by the pool's idle thread and outlasts the first, so
            // this worker waits in the join.
            rayon::join(
                || std::thread::sleep(Duration::from_millis(20)),
                || std::thread::sleep(Duration::from_millis(400)),
            );
            done.send("a").unwrap();
        });
        std::thread::sleep(Duration::from_millis(100));
        let c = slots.acquire().unwrap();
        assert_ne!(a, c);
        slots.spawn(c, move || {
            std::thread::sleep(Duration::from_millis(1500));
            tx.send("c").unwrap();
        });
        assert_eq!(rx.recv().unwrap(), "a");
        assert_eq!(rx.recv().unwrap(), "c");
        assert_eq!(slots.acquire(), None, "two slots, both held");
        slots.release(a);
        assert_eq!(slots.acquire(), Some(a));
    }
}
