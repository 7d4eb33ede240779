//! The executor's bookkeeping against fake Slurm commands (small shell scripts that print what a
//! test wants and record how they were called), so that it is tested where no Slurm is.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::{SlurmCommands, SlurmConfig, SlurmExecutor};
use crate::cache::Cache;
use crate::exec::{Engine, NoProgress, NodeError, ProgressSink, Status, execute_node};
use crate::plan::Plan;
use crate::registry::Registry;
use crate::schedule::{Executor, Job};
use crate::spec::{PipelineSpec, Source};

#[derive(Default)]
struct Seen(Mutex<Vec<String>>);
impl ProgressSink for Seen {
    fn started(&self, node: &str) {
        self.0.lock().unwrap().push(format!("started {node}"));
    }
    fn update(&self, _: &str, _: f64, _: &str) {}
    fn finished(&self, node: &str) {
        self.0.lock().unwrap().push(format!("finished {node}"));
    }
    fn println(&self, _: &str) {}
}

fn script(dir: &Path, name: &str, body: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, format!("#!/bin/sh\nD='{}'\n{body}\n", dir.display())).unwrap();
    std::process::Command::new("chmod")
        .arg("+x")
        .arg(&p)
        .status()
        .unwrap();
    p.display().to_string()
}

fn fake_commands(bin: &Path) -> SlurmCommands {
    SlurmCommands {
        // Job ids 42, 43, … from a counter file.
        sbatch: script(
            bin,
            "sbatch",
            r#"echo "$@" >> "$D/sbatch.args"; n=$(cat "$D/n" 2>/dev/null || echo 41); n=$((n + 1)); echo $n > "$D/n"; echo $n"#,
        ),
        squeue: script(
            bin,
            "squeue",
            r#"echo "$@" >> "$D/squeue.args"; cat "$D/queue""#,
        ),
        sacct: script(
            bin,
            "sacct",
            "echo 'Slurm accounting storage is disabled' >&2; exit 1",
        ),
        // The controller cancels what is pending.
        scancel: script(
            bin,
            "scancel",
            r#"echo "$@" >> "$D/scancel.args"; sed -i 's/PENDING/CANCELLED/' "$D/queue""#,
        ),
        scontrol: script(bin, "scontrol", "echo 'MaxArraySize = 2'"),
    }
}

fn read(p: PathBuf) -> String {
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn tasks_end_by_exit_file_by_queue_state_or_by_being_cancelled() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = tmp.path().join("bin");
    std::fs::create_dir(&bin).unwrap();
    let mut registry = Registry::new();
    crate::testing::register(&mut registry);
    let text = "[pipeline]\nname = \"fake\"\n[stages.params]\nkind = \"sweep\"\nsweep.grid.value = [1, 2, 3, 4]\n[stages.src]\nkind = \"test.source\"\nforeach = \"params\"\nresources = { array_throttle = 1 }\n";
    let plan = Arc::new(
        Plan::build(
            PipelineSpec::parse(Source::new("fake.toml", text), "fake").unwrap(),
            &registry,
        )
        .unwrap(),
    );
    let cache = Cache::open(&tmp.path().join("cache")).unwrap();
    let engine = Arc::new(Engine {
        plan: plan.clone(),
        cache: cache.clone(),
        cancel: Arc::new(AtomicBool::new(false)),
    });
    let seen = Arc::new(Seen::default());
    let cfg = SlurmConfig {
        poll: Duration::ZERO,
        fs_grace: Duration::ZERO,
        cancel_grace: Duration::from_secs(5),
        sbatch_tries: 1,
        commands: fake_commands(&bin),
        sdt: bin.join("sbatch"),
    };
    let mut ex = SlurmExecutor::with_config(&cache, "RUN1", seen.clone(), cfg).unwrap();
    let src = plan.stages.iter().find(|s| s.name == "src").unwrap();
    let jobs: Vec<Job> = (src.first..src.first + src.count)
        .map(|n| Job {
            node: n,
            key: plan.key(n, &[]),
            inputs: vec![],
            attempt: 1,
        })
        .collect();
    let node = |i: usize| jobs[i].node;
    std::fs::write(
        bin.join("queue"),
        "42_0|TIMEOUT\n42_1|RUNNING\n43_0|RUNNING\n43_1|PENDING\n",
    )
    .unwrap();
    ex.submit(&engine, jobs.clone()).unwrap();

    // MaxArraySize = 2: four nodes of one stage go as two arrays, throttled.
    let calls = read(bin.join("sbatch.args"));
    let calls: Vec<&str> = calls.lines().collect();
    assert_eq!(calls.len(), 2, "{calls:?}");
    assert!(
        calls[0].contains("--job-name=sdt-src --array=0-1%1 --cpus-per-task=1")
            && calls[1].contains("--array=0-1%1"),
        "{calls:?}"
    );
    assert!(
        calls[0].ends_with("/slurm/RUN1/sub-0001-src.sh")
            && calls[1].ends_with("/slurm/RUN1/sub-0002-src.sh"),
        "{calls:?}"
    );
    let dir = ex.run_dir().to_path_buf();
    assert_eq!(
        read(dir.join("sub-0002-src.nodes")),
        "src[params=2]\nsrc[params=3]\n"
    );
    assert_eq!(
        read(dir.join("jobs.tsv"))
            .lines()
            .map(|l| l.split('\t').next().unwrap())
            .collect::<Vec<_>>(),
        ["42", "43"]
    );
    assert_eq!(ex.job_ids(), [42, 43]);
    assert_eq!(ex.in_flight(), 4);

    // A task killed for its time limit leaves no exit file: the queue tells.
    let c = ex.wait(&engine);
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].node, node(0));
    let err = c[0].result.clone().unwrap_err();
    assert_eq!(
        err,
        NodeError::LostJob {
            message: format!(
                "slurm job 42_0 (sdt-src) TIMEOUT; log {}",
                dir.join("logs/42_0.out").display()
            )
        }
    );
    assert!(err.is_transient(), "a job killed for time may be retried");
    assert_eq!(
        read(bin.join("squeue.args")).lines().next().unwrap(),
        "--noheader --array --states=all --format=%i|%T --jobs=42,43",
        "one batched call"
    );
    assert!(
        seen.0
            .lock()
            .unwrap()
            .contains(&"started src[params=1]".to_string())
    );

    // An exit file with a failure, and the log's last line.
    std::fs::write(
        dir.join("logs/42_1.out"),
        "some output\nerror: node src[params=1]: boom\n\n",
    )
    .unwrap();
    std::fs::write(dir.join("exit/42_1"), "3\n").unwrap();
    let c = ex.wait(&engine);
    assert_eq!((c.len(), c[0].node), (1, node(1)));
    assert!(
        c[0].result
            .clone()
            .unwrap_err()
            .to_string()
            .starts_with("slurm job 42_1 (sdt-src) FAILED (exit code 3); log ")
    );
    assert!(
        c[0].result
            .clone()
            .unwrap_err()
            .to_string()
            .ends_with("42_1.out: error: node src[params=1]: boom")
    );

    // Exit code 0 and the artifact published: done, with the key the scheduler expects.
    let j = &jobs[2];
    execute_node(&engine, j.node, j.key, &[], &NoProgress).unwrap();
    std::fs::write(dir.join("exit/43_0"), "0").unwrap();
    let c = ex.wait(&engine);
    assert_eq!((c.len(), c[0].node), (1, node(2)));
    let o = c[0].result.clone().unwrap();
    assert_eq!(
        (o.status, Some(o.digest)),
        (Status::Ran, cache.digest_of(&j.key))
    );

    // Stopping cancels what has not started; the controller says which.
    let dropped = ex.stop();
    assert_eq!(
        read(bin.join("scancel.args")).trim(),
        "--quiet --state=PENDING 43"
    );
    assert_eq!(dropped, [node(3)]);
    assert_eq!(ex.in_flight(), 0);
    assert!(ex.stop().is_empty(), "stop acts once");
}

#[test]
fn tasks_that_leave_the_queue_unseen_fail_after_the_grace_and_ctrl_c_cancels_all() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = tmp.path().join("bin");
    std::fs::create_dir(&bin).unwrap();
    let mut registry = Registry::new();
    crate::testing::register(&mut registry);
    let text = "[stages.a]\nkind = \"test.source\"\n[stages.b]\nkind = \"test.source\"\nparams = { value = 1.0 }\n";
    let plan = Arc::new(
        Plan::build(
            PipelineSpec::parse(Source::new("two.toml", text), "two").unwrap(),
            &registry,
        )
        .unwrap(),
    );
    let cache = Cache::open(&tmp.path().join("cache")).unwrap();
    let engine = Arc::new(Engine {
        plan: plan.clone(),
        cache: cache.clone(),
        cancel: Arc::new(AtomicBool::new(false)),
    });
    let cfg = SlurmConfig {
        poll: Duration::ZERO,
        fs_grace: Duration::from_millis(300),
        cancel_grace: Duration::from_secs(5),
        sbatch_tries: 1,
        commands: fake_commands(&bin),
        sdt: bin.join("sbatch"),
    };
    let mut ex = SlurmExecutor::with_config(&cache, "RUN2", Arc::new(NoProgress), cfg).unwrap();
    let jobs: Vec<Job> = (0..2)
        .map(|n| Job {
            node: n,
            key: plan.key(n, &[]),
            inputs: vec![],
            attempt: 1,
        })
        .collect();
    // Two stages: two arrays. `a` (job 42) is gone from the queue without a trace; `b` runs.
    std::fs::write(bin.join("queue"), "43_0|RUNNING\n").unwrap();
    ex.submit(&engine, jobs).unwrap();
    assert_eq!(ex.job_ids(), [42, 43]);
    // The pipeline has no `[pipeline] name`: the jobs read a copy named so that its name holds.
    assert!(ex.run_dir().join("two.toml").is_file());
    assert!(read(ex.run_dir().join("sub-0001-a.sh")).contains(&format!(
        "--pipeline {}",
        ex.run_dir().join("two.toml").display()
    )));

    let t0 = std::time::Instant::now();
    let mut c = Vec::new();
    while c.is_empty() {
        c = ex.wait(&engine);
    }
    assert!(
        t0.elapsed() >= Duration::from_millis(300),
        "waited out the filesystem grace"
    );
    assert_eq!(c[0].node, 0);
    let err = c[0].result.clone().unwrap_err().to_string();
    assert!(err.starts_with("slurm job 42_0 (sdt-a) left the queue (final state unknown: no accounting) without a published artifact or exit file; log "), "{err}");

    // Ctrl-C: scancel every job with unfinished tasks; a task seen running fails as cancelled.
    std::fs::write(bin.join("queue"), "43_0|CANCELLED\n").unwrap();
    ex.cancel(&engine);
    assert_eq!(read(bin.join("scancel.args")).trim(), "--quiet 43");
    let c = ex.wait(&engine);
    assert_eq!((c.len(), c[0].node), (1, 1));
    assert!(
        c[0].result
            .clone()
            .unwrap_err()
            .to_string()
            .starts_with("slurm job 43_0 (sdt-b) CANCELLED; log ")
    );
    assert_eq!(ex.in_flight(), 0);
}
