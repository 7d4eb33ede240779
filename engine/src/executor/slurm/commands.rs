//! Running Slurm's command-line tools.
//!
//! Each runs in a process group of its own, so that the Ctrl-C that the terminal sends to sdt's
//! group does not kill an `sbatch` half-way (which could leave a submitted job whose id sdt never
//! learnt, and so could not cancel).

use std::process::{Command, Stdio};
use std::time::Duration;

use super::parse::transient_error;

/// The programs the executor calls (names looked up on `PATH`, or paths).
#[derive(Debug, Clone)]
pub struct SlurmCommands {
    /// `sbatch`.
    pub sbatch: String,
    /// `squeue`.
    pub squeue: String,
    /// `sacct`.
    pub sacct: String,
    /// `scancel`.
    pub scancel: String,
    /// `scontrol`.
    pub scontrol: String,
}

impl Default for SlurmCommands {
    fn default() -> Self {
        Self {
            sbatch: "sbatch".into(),
            squeue: "squeue".into(),
            sacct: "sacct".into(),
            scancel: "scancel".into(),
            scontrol: "scontrol".into(),
        }
    }
}

/// What a command printed and how it ended.
#[derive(Debug, Clone)]
pub struct Output {
    /// Whether it exited with status 0.
    pub success: bool,
    /// Its exit status, for messages.
    pub status: String,
    /// Stdout.
    pub stdout: String,
    /// Stderr.
    pub stderr: String,
}

impl Output {
    /// `program: status: stderr` for an error message.
    pub fn describe(&self, program: &str) -> String {
        let err = self.stderr.trim();
        let err = if err.is_empty() {
            self.stdout.trim()
        } else {
            err
        };
        format!(
            "`{program}` {}: {}",
            self.status,
            if err.is_empty() { "(no output)" } else { err }
        )
    }
}

/// Runs `program args…`, capturing its output. Fails only if it cannot be started.
pub fn run(program: &str, args: &[String]) -> Result<Output, String> {
    let mut cmd = Command::new(program);
    cmd.args(args).stdin(Stdio::null());
    #[cfg(unix)]
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    let out = cmd.output().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            format!("`{program}` was not found: is Slurm installed here and on PATH? ({e})")
        } else {
            format!("running `{program}`: {e}")
        }
    })?;
    Ok(Output {
        success: out.status.success(),
        status: out.status.to_string(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    })
}

/// Runs `program`, retrying up to `tries` times (1 s, 2 s, 4 s … apart) while it fails with an
/// error that says the controller is busy. Returns the last output, successful or not.
pub fn run_retrying(program: &str, args: &[String], tries: u32) -> Result<Output, String> {
    let mut delay = Duration::from_secs(1);
    let mut attempt = 1;
    loop {
        let out = run(program, args)?;
        if out.success || attempt >= tries || !transient_error(&out.stderr) {
            return Ok(out);
        }
        tracing::warn!(
            attempt,
            "{}; retrying in {} s",
            out.describe(program),
            delay.as_secs()
        );
        std::thread::sleep(delay);
        delay *= 2;
        attempt += 1;
    }
}
