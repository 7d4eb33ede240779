//! Crash safety: `sdt run` killed with SIGKILL while it has nodes in flight leaves nothing that
//! `sdt cache verify` rejects; after every kill, a resumed run completes, removes every temporary
//! directory the kill left, and publishes artifacts bit-identical to those of a clean run.
//!
//! Only kills that hit work in flight count: the process died of the SIGKILL (it was alive when
//! the signal arrived, not already exiting on its own), and at least one node it had started —
//! from its own execution log (`SDT_EXEC_LOG`), which a node appends to after creating its
//! temporary directory and before running its stage — had not published its artifact.

use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use sdt::cache::Cache;
use sdt::key::Key;

use crate::fixture::{array_bytes, sdt, write};

// Big enough arrays that a kill often lands while an artifact is being written.
const PIPELINE: &str = r#"
[pipeline]
name = "crash"
[stages.params]
kind = "sweep"
sweep.grid.value = [1, 2, 3, 4, 5, 6]
[stages.src]
kind = "test.source"
foreach = "params"
params = { len = 400000, step = 0.5, noise = 0.1, delay_ms = 30 }
[stages.map]
kind = "test.map"
inputs = { x = "src" }
params = { scale = 2.0, delay_ms = 10 }
[stages.total]
kind = "test.sum"
inputs = { xs = "map[*]" }
"#;

/// Kills that must hit work in flight.
const IN_FLIGHT_KILLS: usize = 24;
/// Attempts allowed to get them (most attempts count; this only bounds a broken test).
const MAX_ATTEMPTS: usize = 100;
/// The signal number of SIGKILL.
const SIGKILL: i32 = 9;

/// The keys of the nodes a run logged as started.
fn started_keys(log: &Path) -> Vec<Key> {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.split_whitespace().nth(1))
        .map(|hex| hex.parse().expect("a key in the execution log"))
        .collect()
}

/// Waits until the run of `child` has started a node (or ended); returns how long that took.
fn wait_for_a_start(child: &mut Child, log: &Path, what: &str) -> Duration {
    let waiting = Instant::now();
    while started_keys(log).is_empty() && child.try_wait().unwrap().is_none() {
        assert!(
            waiting.elapsed() < Duration::from_secs(30),
            "{what}: no node started"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    waiting.elapsed()
}

/// Entries under the cache's `tmp/`.
fn tmp_entries(cache: &Path) -> Vec<String> {
    std::fs::read_dir(cache.join("tmp"))
        .map(|d| {
            d.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

fn verify(cache: &Path, after: &str) {
    let out = sdt()
        .args(["cache", "verify", "--cache"])
        .arg(cache)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "verify after {after}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn sigkill_with_nodes_in_flight_never_corrupts_the_cache() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "crash.toml", PIPELINE);
    let cache = tmp.path().join("cache");
    let clean = tmp.path().join("clean");
    let clock = Instant::now();

    // How long a run works here (from its first node's start to its end), to spread the kills
    // over that time.
    let clean_log = tmp.path().join("exec-clean.log");
    let t0 = Instant::now();
    let mut child = sdt()
        .args(["run", "-q", "--jobs", "2", "--cache"])
        .arg(&clean)
        .arg(&file)
        .env("SDT_EXEC_LOG", &clean_log)
        .spawn()
        .unwrap();
    let first_start = wait_for_a_start(&mut child, &clean_log, "the clean run");
    assert!(child.wait().unwrap().success());
    let work = (t0.elapsed() - first_start).as_secs_f64().max(0.05);
    let clean_bytes = array_bytes(&clean);
    assert!(!clean_bytes.is_empty(), "the clean run published no array");

    // A fixed sequence of pseudo-random delays (LCG), so that failures reproduce.
    let mut s: u64 = 0x5eed;
    let (mut attempts, mut in_flight, mut writing, mut between, mut finished) = (0, 0, 0, 0, 0);
    while in_flight < IN_FLIGHT_KILLS {
        assert!(
            attempts < MAX_ATTEMPTS,
            "only {in_flight} of {attempts} kills hit a node in flight ({finished} runs finished \
             first, {between} kills fell between nodes)"
        );
        attempts += 1;
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let frac = (s >> 11) as f64 / (1u64 << 53) as f64;
        let log = tmp.path().join(format!("exec-{attempts}.log"));
        let mut child = sdt()
            .args(["run", "-q", "--jobs", "2", "--cache"])
            .arg(&cache)
            .arg(&file)
            .env("SDT_EXEC_LOG", &log)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        wait_for_a_start(&mut child, &log, &format!("attempt {attempts}"));
        std::thread::sleep(Duration::from_secs_f64(frac * work));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
        }
        let status = child.wait().unwrap();
        let c = Cache::open(&cache).unwrap();
        if status.signal() == Some(SIGKILL) {
            let unpublished: Vec<Key> = started_keys(&log)
                .into_iter()
                .filter(|k| !c.contains(k))
                .collect();
            if unpublished.is_empty() {
                between += 1;
            } else {
                in_flight += 1;
                // The killed nodes' temporary directories stay until the next writer of the key.
                let left = tmp_entries(&cache);
                for k in &unpublished {
                    let prefix = format!("{}.{}.", k.to_hex(), child.id());
                    assert!(
                        left.iter().any(|e| e.starts_with(&prefix)),
                        "attempt {attempts}: node {} was in flight, but left no tmp entry",
                        k.short()
                    );
                }
                // Did the kill land while arrays were being written (not during the sleep)?
                if left.iter().any(|e| {
                    std::fs::read_dir(cache.join("tmp").join(e))
                        .is_ok_and(|d| d.filter_map(Result::ok).any(|x| x.path().is_dir()))
                }) {
                    writing += 1;
                }
            }
        } else {
            assert!(status.success(), "attempt {attempts}: {status}");
            finished += 1;
        }
        let after = format!("attempt {attempts}");
        verify(&cache, &after);
        // A resumed run completes, removes every temporary directory the kill left, and
        // publishes exactly the bytes of the clean run.
        if !status.success() {
            let st = sdt()
                .args(["run", "-q", "--jobs", "2", "--cache"])
                .arg(&cache)
                .arg(&file)
                .status()
                .unwrap();
            assert!(st.success(), "{after}: the resumed run failed: {st}");
            verify(&cache, &format!("the run resumed after {after}"));
            assert_eq!(
                tmp_entries(&cache),
                Vec::<String>::new(),
                "{after}: temporary directories outlived the resumed run"
            );
        }
        assert!(
            array_bytes(&cache) == clean_bytes,
            "{after}: the artifacts differ from those of a clean run"
        );
        // Wipe the published artifacts, so that the next kill hits nodes with work to do.
        std::fs::remove_dir_all(cache.join("artifacts")).unwrap();
    }
    eprintln!(
        "crash: {attempts} attempts (each killed run then resumed) in {:.1} s: {in_flight} kills \
         with nodes in flight ({writing} while arrays were being written), {between} between nodes, \
         {finished} runs finished first",
        clock.elapsed().as_secs_f64()
    );
}
