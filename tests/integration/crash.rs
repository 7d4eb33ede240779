//! Crash safety: `sdt run` killed with SIGKILL at random moments leaves nothing that
//! `sdt cache verify` rejects, and the run that finally completes is bit-identical to a clean run.

use std::process::Stdio;
use std::time::{Duration, Instant};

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

#[test]
fn sigkill_at_random_moments_never_corrupts_the_cache() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "crash.toml", PIPELINE);
    let cache = tmp.path().join("cache");
    let clean = tmp.path().join("clean");

    // How long a whole run takes here, to spread the kills over it.
    let t0 = Instant::now();
    let st = sdt()
        .args(["run", "-q", "--jobs", "2", "--cache"])
        .arg(&clean)
        .arg(&file)
        .status()
        .unwrap();
    assert!(st.success());
    let full = t0.elapsed().as_secs_f64().max(0.05);

    // A fixed sequence of pseudo-random kill times (LCG), so failures reproduce.
    let mut s: u64 = 0x5eed;
    let mut kills = 0;
    let mut finished_early = 0;
    while kills < 24 {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let frac = (s >> 11) as f64 / (1u64 << 53) as f64;
        let mut child = sdt()
            .args(["run", "-q", "--jobs", "2", "--cache"])
            .arg(&cache)
            .arg(&file)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_secs_f64(frac * full));
        if child.try_wait().unwrap().is_some() {
            finished_early += 1;
        } else {
            child.kill().unwrap(); // SIGKILL
        }
        child.wait().unwrap();
        kills += 1;
        let out = sdt()
            .args(["cache", "verify", "--cache"])
            .arg(&cache)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "verify after kill {kills}: {}",
            String::from_utf8_lossy(&out.stdout)
        );
        // Wipe published artifacts now and then so that later kills hit early stages again.
        if kills % 6 == 0 {
            std::fs::remove_dir_all(cache.join("artifacts")).unwrap();
        }
    }
    assert!(
        finished_early < kills,
        "every run finished before its kill: the test did not test anything"
    );
    let st = sdt()
        .args(["run", "-q", "--jobs", "2", "--cache"])
        .arg(&cache)
        .arg(&file)
        .status()
        .unwrap();
    assert!(st.success());
    let out = sdt()
        .args(["cache", "verify", "--cache"])
        .arg(&cache)
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(array_bytes(&cache), array_bytes(&clean));
}
