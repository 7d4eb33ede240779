//! The local executor: nodes run on a rayon thread pool of `--jobs` threads, at most that many at a
//! time; a stage's own parallelism runs on the same pool.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::Duration;

use crate::exec::{Engine, ProgressSink, execute_node};
use crate::plan::NodeIdx;
use crate::schedule::{Completion, Executor, Job};

/// Runs nodes on a local thread pool.
pub struct LocalExecutor {
    pool: Arc<rayon::ThreadPool>,
    max_parallel: usize,
    queue: VecDeque<Job>,
    running: usize,
    tx: Sender<Completion>,
    rx: Receiver<Completion>,
    progress: Arc<dyn ProgressSink>,
}

impl LocalExecutor {
    /// An executor with `jobs` threads.
    pub fn new(jobs: usize, progress: Arc<dyn ProgressSink>) -> Result<Self, String> {
        let jobs = jobs.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(jobs)
            .thread_name(|i| format!("sdt-worker-{i}"))
            .build()
            .map_err(|e| format!("starting {jobs} worker threads: {e}"))?;
        let (tx, rx) = channel();
        Ok(Self {
            pool: Arc::new(pool),
            max_parallel: jobs,
            queue: VecDeque::new(),
            running: 0,
            tx,
            rx,
            progress,
        })
    }

    fn launch(&mut self, engine: &Arc<Engine>) {
        while self.running < self.max_parallel {
            let Some(job) = self.queue.pop_front() else {
                break;
            };
            self.running += 1;
            let tx = self.tx.clone();
            let engine = engine.clone();
            let progress = self.progress.clone();
            self.pool.spawn(move || {
                let result =
                    execute_node(&engine, job.node, job.key, &job.inputs, progress.as_ref());
                let _ = tx.send(Completion {
                    node: job.node,
                    result,
                });
            });
        }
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
        if self.running > 0
            && let Ok(c) = self.rx.recv_timeout(Duration::from_millis(500))
        {
            out.push(c);
        }
        while let Ok(c) = self.rx.try_recv() {
            out.push(c);
        }
        self.running -= out.len();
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
        self.running + self.queue.len()
    }
}
