//! The Slurm executor against a real Slurm: a single-node cluster on loopback that `.ci/run`
//! starts (`/work/shared/slurm/start-local-slurm.sh`) and names with `SDT_SLURM_CONF` (or
//! `SLURM_CONF`). With `SDT_REQUIRE_SLURM=1` a missing or dead cluster fails every test here;
//! without it they print a loud `SKIPPED` line (past the test harness's capture) and pass.
//!
//! The tests share the cluster's two CPUs, so they take turns.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use sdt::executor::slurm::parse::{JobState, parse_squeue, state_of};
use serde_json::Value;

use crate::fixture::{array_bytes, sdt, write};

static CLUSTER: Mutex<()> = Mutex::new(());

/// The cluster's `slurm.conf`, or why there is no Slurm to test. Asked once per test binary:
/// `sinfo` retries for a minute when the controller does not answer.
fn probe() -> &'static Result<PathBuf, String> {
    static PROBE: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    PROBE.get_or_init(|| {
        let conf = std::env::var_os("SDT_SLURM_CONF")
            .or_else(|| std::env::var_os("SLURM_CONF"))
            .map(PathBuf::from)
            .ok_or("neither SDT_SLURM_CONF nor SLURM_CONF is set")?;
        let o = Command::new("sinfo")
            .env("SLURM_CONF", &conf)
            .args(["--noheader", "--format=%T"])
            .output()
            .map_err(|e| format!("cannot run `sinfo`: {e}"))?;
        let states = String::from_utf8_lossy(&o.stdout);
        // A node that is down, drained or not responding (`idle*`) would leave every job
        // pending until the tests time out.
        let usable = |s: &str| ["idle", "mixed", "allocated", "completing"].contains(&s.trim());
        if o.status.success() && states.lines().any(usable) {
            Ok(conf)
        } else {
            Err(format!(
                "`sinfo` with SLURM_CONF={} says {:?} (no idle, mixed or allocated node): {}",
                conf.display(),
                states.trim(),
                String::from_utf8_lossy(&o.stderr).trim()
            ))
        }
    })
}

/// The cluster's `slurm.conf`, or `None` (after saying so loudly) if there is no Slurm to test;
/// with `SDT_REQUIRE_SLURM=1`, a panic instead.
fn slurm() -> Option<PathBuf> {
    let required = std::env::var("SDT_REQUIRE_SLURM").is_ok_and(|v| v == "1");
    match probe() {
        Ok(conf) => Some(conf.clone()),
        Err(p) if required => panic!("SDT_REQUIRE_SLURM=1 but there is no working Slurm: {p}"),
        Err(p) => {
            // Straight to the process's stderr: libtest captures only the print macros.
            let _ = writeln!(
                std::io::stderr(),
                "\n*** SKIPPED: no Slurm ({p}); start one with /work/shared/slurm/start-local-slurm.sh and set SDT_SLURM_CONF ***\n"
            );
            None
        }
    }
}

/// `sdt` talking to the cluster at `conf`, polling fast.
fn sdt_on(conf: &Path) -> Command {
    let mut c = sdt();
    c.env("SLURM_CONF", conf).env("SDT_SLURM_POLL", "0.2");
    c
}

fn json_of(out: &Output) -> Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}): {}\nstderr: {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

fn node<'a>(run: &'a Value, id: &str) -> &'a Value {
    run["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["id"] == id)
        .unwrap_or_else(|| panic!("no node {id} in {run}"))
}

/// The run's Slurm directory, and the job ids and stages of `jobs.tsv` in it.
fn submissions(cache: &Path, run: &Value) -> (PathBuf, Vec<(u64, String, usize)>) {
    let dir = cache.join("slurm").join(run["run"].as_str().unwrap());
    let text = std::fs::read_to_string(dir.join("jobs.tsv")).unwrap_or_default();
    let jobs = text
        .lines()
        .map(|l| {
            let c: Vec<&str> = l.split('\t').collect();
            (
                c[0].parse().unwrap(),
                c[2].to_string(),
                c[3].parse().unwrap(),
            )
        })
        .collect();
    (dir, jobs)
}

/// The state of each of the `tasks` tasks of array job `job`, as `squeue --states=all` shows it.
fn task_states(conf: &Path, job: u64, tasks: u32) -> Vec<Option<JobState>> {
    let out = Command::new("squeue")
        .env("SLURM_CONF", conf)
        .args(["--noheader", "--array", "--states=all", "--format=%i|%T"])
        .arg(format!("--jobs={job}"))
        .output()
        .unwrap();
    let (entries, _) = parse_squeue(&String::from_utf8_lossy(&out.stdout));
    (0..tasks).map(|i| state_of(&entries, i).cloned()).collect()
}

fn wait_for(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(
            t0.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

const SWEEP: &str = r#"
[pipeline]
name = "slurm-sweep"
[resources]
time = "10"
memory = "200M"
array_throttle = 3
[stages.params]
kind = "sweep"
sweep.grid.value = [1, 2, 3, 4]
[stages.src]
kind = "test.source"
foreach = "params"
params = { len = 2000, step = 0.5, noise = 0.25 }
[stages.map]
kind = "test.map"
inputs = { x = "src" }
params = { scale = 3.0, offset = 1.0 }
[stages.total]
kind = "test.sum"
inputs = { xs = "map[*]" }
"#;

#[test]
fn slurm_runs_are_bit_identical_to_local_runs() {
    let Some(conf) = slurm() else { return };
    let _turn = CLUSTER.lock().unwrap_or_else(|p| p.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "sweep.toml", SWEEP);
    let (on_slurm, local) = (
        tmp.path().join("slurm-cache"),
        tmp.path().join("local-cache"),
    );

    // The plan shows the first round's sbatch calls: the sweep node and one array for `src`.
    let out = sdt_on(&conf)
        .args(["plan", "--executor", "slurm", "--json", "--cache"])
        .arg(&on_slurm)
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let plan = json_of(&out);
    let round = plan["slurm"]["first_round"].as_array().unwrap();
    let stages: Vec<&str> = round.iter().map(|r| r["stage"].as_str().unwrap()).collect();
    assert_eq!(stages, ["params", "src"], "{plan}");
    assert_eq!(round[1]["nodes"].as_array().unwrap().len(), 4);
    let argv: Vec<&str> = round[1]["argv"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    for want in [
        "sbatch",
        "--parsable",
        "--job-name=sdt-src",
        "--array=0-3%3",
        "--cpus-per-task=1",
        "--mem=200M",
        "--time=10",
        "--export=ALL",
    ] {
        assert!(argv.contains(&want), "{want} not in {argv:?}");
    }
    let text = sdt_on(&conf)
        .args(["plan", "--executor", "slurm", "--cache"])
        .arg(&on_slurm)
        .arg(&file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("sbatch --parsable --job-name=sdt-src --array=0-3%3")
            && text.contains("submitted as their inputs land"),
        "{text}"
    );

    let exec_log = tmp.path().join("exec.log");
    let out = sdt_on(&conf)
        .env("SDT_EXEC_LOG", &exec_log)
        .args(["run", "--executor", "slurm", "--json", "--cache"])
        .arg(&on_slurm)
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = json_of(&out);
    assert_eq!(
        (run["ran"].as_u64(), run["failed"].as_u64()),
        (Some(10), Some(0)),
        "{run}"
    );
    // The stages ran in the jobs (the exec log is appended by the process that runs a stage).
    assert_eq!(
        std::fs::read_to_string(&exec_log).unwrap().lines().count(),
        10
    );
    let (dir, jobs) = submissions(&on_slurm, &run);
    let src: Vec<_> = jobs.iter().filter(|j| j.1 == "src").collect();
    assert_eq!(
        src.len(),
        1,
        "the four src nodes go as one job array: {jobs:?}"
    );
    assert_eq!(src[0].2, 4);
    assert_eq!(
        jobs.iter().map(|j| j.2).sum::<usize>(),
        10,
        "every node submitted once: {jobs:?}"
    );
    for (job, stage, n) in &jobs {
        for i in 0..*n {
            let log = dir.join("logs").join(format!("{job}_{i}.out"));
            let text = std::fs::read_to_string(&log)
                .unwrap_or_else(|e| panic!("{stage}: {}: {e}", log.display()));
            assert!(text.contains(" Ran "), "{}: {text}", log.display());
            assert_eq!(
                std::fs::read_to_string(dir.join("exit").join(format!("{job}_{i}")))
                    .unwrap()
                    .trim(),
                "0"
            );
        }
    }

    let out = sdt()
        .args(["run", "--json", "--cache"])
        .arg(&local)
        .arg(&file)
        .output()
        .unwrap();
    assert!(out.status.success());
    let here = json_of(&out);
    let bytes = array_bytes(&on_slurm);
    assert_eq!(
        bytes.keys().filter(|(_, a)| a == "x").count(),
        9,
        "one array `x` per non-sweep node: {:?}",
        bytes.keys()
    );
    assert_eq!(
        bytes,
        array_bytes(&local),
        "Slurm and local artifacts differ"
    );
    for n in here["nodes"].as_array().unwrap() {
        assert_eq!(
            node(&run, n["id"].as_str().unwrap())["digest"],
            n["digest"],
            "{}",
            n["id"]
        );
    }

    // A rerun submits nothing.
    let out = sdt_on(&conf)
        .args(["run", "--executor", "slurm", "--json", "--cache"])
        .arg(&on_slurm)
        .arg(&file)
        .output()
        .unwrap();
    let again = json_of(&out);
    assert_eq!(
        (again["ran"].as_u64(), again["cached"].as_u64()),
        (Some(0), Some(10))
    );
    assert!(submissions(&on_slurm, &again).1.is_empty());
}

/// Runs `cmd` with its output in files under `dir`, killing it (and failing) after `limit`, so
/// that a lost job cannot hang the test suite.
fn output_within(mut cmd: Command, limit: Duration, dir: &Path, name: &str) -> Output {
    let (out, err) = (
        dir.join(format!("{name}.out")),
        dir.join(format!("{name}.err")),
    );
    let mut child = cmd
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "`{name}` did not finish in {limit:?}; stderr:\n{}",
                std::fs::read_to_string(&err).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    Output {
        status,
        stdout: std::fs::read(&out).unwrap(),
        stderr: std::fs::read(&err).unwrap(),
    }
}

/// The embedded quick pipeline (`pipelines/quick.toml`, every stage of sdt) through Slurm and
/// locally: every node's artifact has the same content digest, and the Slurm cache verifies.
#[test]
fn the_quick_pipeline_through_slurm_matches_a_local_run() {
    let Some(conf) = slurm() else { return };
    let _turn = CLUSTER.lock().unwrap_or_else(|p| p.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let (on_slurm, local) = (tmp.path().join("slurm"), tmp.path().join("local"));
    let limit = Duration::from_secs(900);

    let mut cmd = sdt();
    cmd.args(["run", "--json", "--cache"]).arg(&local);
    let out = output_within(cmd, limit, tmp.path(), "local");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let here = json_of(&out);

    let mut cmd = sdt_on(&conf);
    cmd.args(["run", "--executor", "slurm", "--json", "--cache"])
        .arg(&on_slurm);
    let out = output_within(cmd, limit, tmp.path(), "slurm");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = json_of(&out);

    // Every node ran in both, to the same content.
    let nodes = here["nodes"].as_array().unwrap();
    assert_eq!(
        (run["ran"].as_u64(), run["failed"].as_u64()),
        (Some(nodes.len() as u64), Some(0)),
        "{run}"
    );
    let mut stages = std::collections::BTreeSet::new();
    for n in nodes {
        let id = n["id"].as_str().unwrap();
        assert_eq!(n["status"], "ran", "{n}");
        assert!(n["digest"].is_string(), "{n}");
        assert_eq!(
            node(&run, id)["digest"],
            n["digest"],
            "{id}: Slurm and local artifacts differ"
        );
        stages.insert(id.split('[').next().unwrap().to_string());
    }
    assert!(
        stages.len() >= 6,
        "the quick pipeline has only the stages {stages:?}"
    );

    // Each node was one array task of its stage's submissions, and ended with exit code 0.
    let (dir, jobs) = submissions(&on_slurm, &run);
    assert_eq!(
        jobs.iter().map(|j| j.2).sum::<usize>(),
        nodes.len(),
        "{jobs:?}"
    );
    let submitted: std::collections::BTreeSet<String> = jobs.iter().map(|j| j.1.clone()).collect();
    assert_eq!(submitted, stages);
    for (job, _, n) in &jobs {
        for i in 0..*n {
            let exit = std::fs::read_to_string(dir.join("exit").join(format!("{job}_{i}")));
            assert_eq!(exit.unwrap().trim(), "0", "task {job}_{i}");
        }
    }
    // The jobs ran this test's sdt binary against the cache by its absolute path.
    let script = std::fs::read_to_string(dir.join(format!("sub-0001-{}.sh", jobs[0].1))).unwrap();
    let bin = std::fs::canonicalize(env!("CARGO_BIN_EXE_sdt")).unwrap();
    let cache = std::fs::canonicalize(&on_slurm).unwrap();
    assert!(
        script.contains(&format!("{} exec-node", bin.display()))
            && script.contains(&format!("--cache {}", cache.display())),
        "{script}"
    );

    // What the jobs published re-hashes to the digests recorded.
    let out = sdt()
        .args(["cache", "verify", "--cache"])
        .arg(&on_slurm)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_failed_node_is_reported_with_its_job_id_state_and_log() {
    let Some(conf) = slurm() else { return };
    let _turn = CLUSTER.lock().unwrap_or_else(|p| p.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let file = write(
        tmp.path(),
        "fail.toml",
        r#"
[pipeline]
name = "slurm-fail"
[stages.params]
kind = "sweep"
sweep.grid.value = [1, 2]
[stages.flaky]
kind = "test.source"
foreach = "params"
retries = 1
params = { len = 8, fail_first = 1 }
[stages.bad]
kind = "test.source"
params = { fail = true }
[stages.after]
kind = "test.map"
inputs = { x = "bad" }
"#,
    );
    let cache = tmp.path().join("cache");
    let out = sdt_on(&conf)
        .args([
            "run",
            "--executor",
            "slurm",
            "--keep-going",
            "--json",
            "--cache",
        ])
        .arg(&cache)
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = json_of(&out);
    let (_, jobs) = submissions(&cache, &run);

    let bad = node(&run, "bad");
    assert_eq!(bad["status"], "failed");
    let err = bad["error"].as_str().unwrap();
    // `slurm job JOB_0 (sdt-bad) FAILED (exit code 1); log PATH: error: node bad: failing on purpose`
    let rest = err
        .strip_prefix("slurm job ")
        .unwrap_or_else(|| panic!("{err}"));
    let (task, rest) = rest.split_once(' ').unwrap();
    let job: u64 = task
        .strip_suffix("_0")
        .unwrap_or_else(|| panic!("{err}"))
        .parse()
        .unwrap();
    assert!(
        jobs.iter().any(|j| j.0 == job && j.1 == "bad"),
        "job {job} is not bad's submission: {jobs:?}"
    );
    assert!(
        rest.starts_with("(sdt-bad) FAILED (exit code 1); log "),
        "{err}"
    );
    let log = rest
        .split("; log ")
        .nth(1)
        .unwrap()
        .split(": ")
        .next()
        .unwrap();
    assert!(log.ends_with(&format!("{job}_0.out")), "{err}");
    assert!(
        std::fs::read_to_string(log)
            .unwrap()
            .contains("failing on purpose"),
        "{log}"
    );
    assert!(err.ends_with("failing on purpose (fail = true)"), "{err}");
    assert_eq!(node(&run, "after")["status"], "skipped");

    // Retries resubmit: each flaky node failed once on Slurm, then ran.
    for id in ["flaky[params=0]", "flaky[params=1]"] {
        let n = node(&run, id);
        assert_eq!(
            (n["status"].as_str(), n["attempts"].as_u64()),
            (Some("ran"), Some(2)),
            "{n}"
        );
    }
    assert_eq!(
        jobs.iter()
            .filter(|j| j.1 == "flaky")
            .map(|j| j.2)
            .sum::<usize>(),
        4,
        "{jobs:?}"
    );
}

/// A task killed outside sdt leaves no exit file; the queue says how it ended.
#[test]
fn a_job_killed_outside_sdt_fails_with_its_slurm_state() {
    let Some(conf) = slurm() else { return };
    let _turn = CLUSTER.lock().unwrap_or_else(|p| p.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let file = write(
        tmp.path(),
        "slow.toml",
        "[pipeline]\nname = \"slurm-killed\"\n[stages.slow]\nkind = \"test.source\"\nparams = { delay_ms = 120000 }\n",
    );
    let cache = tmp.path().join("cache");
    let child = sdt_on(&conf)
        .args(["run", "--executor", "slurm", "--json", "--cache"])
        .arg(&cache)
        .arg(&file)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let slurm_dir = cache.join("slurm");
    let mut job = 0;
    wait_for("the job to run", Duration::from_secs(30), || {
        let Some(tsv) = std::fs::read_dir(&slurm_dir)
            .ok()
            .and_then(|mut d| d.next())
            .and_then(|e| std::fs::read_to_string(e.ok()?.path().join("jobs.tsv")).ok())
        else {
            return false;
        };
        job = tsv.split('\t').next().unwrap().parse().unwrap();
        task_states(&conf, job, 1)[0] == Some(JobState::Running)
    });
    assert!(
        Command::new("scancel")
            .env("SLURM_CONF", &conf)
            .arg(job.to_string())
            .status()
            .unwrap()
            .success()
    );
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = json_of(&out);
    let err = node(&run, "slow")["error"].as_str().unwrap().to_string();
    assert!(
        err.starts_with(&format!("slurm job {job}_0 (sdt-slow) CANCELLED; log ")),
        "{err}"
    );
    assert!(!run["cancelled"].as_bool().unwrap());
}

#[test]
fn ctrl_c_cancels_every_job_the_run_submitted() {
    let Some(conf) = slurm() else { return };
    let _turn = CLUSTER.lock().unwrap_or_else(|p| p.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    // Three one-CPU tasks on a two-CPU cluster: two run, one waits.
    let file = write(
        tmp.path(),
        "sleepy.toml",
        "[pipeline]\nname = \"slurm-cancel\"\n[stages.params]\nkind = \"sweep\"\nsweep.grid.value = [1, 2, 3]\n[stages.sleepy]\nkind = \"test.source\"\nforeach = \"params\"\nparams = { delay_ms = 120000 }\n",
    );
    let cache = tmp.path().join("cache");
    let child = sdt_on(&conf)
        .args(["run", "--executor", "slurm", "--json", "--cache"])
        .arg(&cache)
        .arg(&file)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let slurm_dir = cache.join("slurm");
    let mut jobs: Vec<(u64, String, u32)> = Vec::new();
    wait_for("the sleepy tasks to run", Duration::from_secs(30), || {
        let Some(tsv) = std::fs::read_dir(&slurm_dir)
            .ok()
            .and_then(|mut d| d.next())
            .and_then(|e| std::fs::read_to_string(e.ok()?.path().join("jobs.tsv")).ok())
        else {
            return false;
        };
        jobs = tsv
            .lines()
            .map(|l| {
                let c: Vec<&str> = l.split('\t').collect();
                (
                    c[0].parse().unwrap(),
                    c[2].to_string(),
                    c[3].parse().unwrap(),
                )
            })
            .collect();
        jobs.iter().any(|(job, stage, n)| {
            stage == "sleepy" && task_states(&conf, *job, *n).contains(&Some(JobState::Running))
        })
    });
    assert!(
        Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap()
            .success()
    );
    let t0 = Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(
        t0.elapsed() < Duration::from_secs(30),
        "sdt took {:?} to stop",
        t0.elapsed()
    );
    assert_eq!(
        out.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = json_of(&out);
    assert_eq!(run["cancelled"], true);
    // Every job the run submitted has ended; the sleepy tasks were cancelled.
    for (job, stage, n) in &jobs {
        let states = task_states(&conf, *job, *n);
        assert!(
            states
                .iter()
                .all(|s| s.as_ref().is_some_and(JobState::is_final)),
            "job {job} ({stage}) still live after Ctrl-C: {states:?}"
        );
        if stage == "sleepy" {
            assert_eq!(states, vec![Some(JobState::Cancelled); 3], "job {job}");
        }
    }
    for i in 0..3 {
        assert_ne!(node(&run, &format!("sleepy[params={i}]"))["status"], "ran");
    }
}

/// Without `--keep-going`, a failure stops the run as locally: what has not started is cancelled,
/// what runs finishes.
#[test]
fn a_failure_cancels_pending_tasks_and_lets_running_ones_finish() {
    let Some(conf) = slurm() else { return };
    let _turn = CLUSTER.lock().unwrap_or_else(|p| p.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    // Two CPUs: `bad` and then one or two `slow` tasks run; at least one `slow` task waits.
    let file = write(
        tmp.path(),
        "stop.toml",
        "[pipeline]\nname = \"slurm-stop\"\n[stages.bad]\nkind = \"test.source\"\nparams = { fail = true, delay_ms = 1500 }\n[stages.params]\nkind = \"sweep\"\nsweep.grid.value = [1, 2, 3]\n[stages.slow]\nkind = \"test.source\"\nforeach = \"params\"\nparams = { delay_ms = 4000 }\n",
    );
    let cache = tmp.path().join("cache");
    let out = sdt_on(&conf)
        .args(["run", "--executor", "slurm", "--json", "--cache"])
        .arg(&cache)
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = json_of(&out);
    assert_eq!(node(&run, "bad")["status"], "failed");
    let (_, jobs) = submissions(&cache, &run);
    let slow_job = jobs.iter().find(|j| j.1 == "slow").unwrap().0;
    // A task's script exits just after its exit file is written: let the queue catch up.
    let mut states = Vec::new();
    wait_for("the slow tasks to end", Duration::from_secs(20), || {
        states = task_states(&conf, slow_job, 3);
        states
            .iter()
            .all(|s| s.as_ref().is_some_and(JobState::is_final))
    });
    let (mut ran, mut skipped) = (0, 0);
    for (i, state) in states.iter().enumerate() {
        let n = node(&run, &format!("slow[params={i}]"));
        let state = state.clone();
        match n["status"].as_str().unwrap() {
            "ran" => {
                ran += 1;
                assert_eq!(state, Some(JobState::Completed), "{n}");
            }
            "skipped" => {
                skipped += 1;
                assert_eq!(state, Some(JobState::Cancelled), "{n}");
            }
            other => panic!("slow[params={i}] {other}: {n}"),
        }
    }
    assert!(
        ran >= 1 && skipped >= 1,
        "ran {ran}, skipped {skipped}: {states:?}"
    );
}
