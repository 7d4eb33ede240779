//! Parsers for what Slurm's command-line tools print: `sbatch --parsable`, `squeue` and `sacct`
//! with a `|`-separated format, and `scontrol show config`.
//!
//! They are lenient where Slurm versions differ (extra columns, `CANCELLED by 0`, array ranges
//! with a `%` throttle, lines of other jobs) and strict where a mistake would lose a job (a job id
//! that is not a number is an error, never a zero).

use std::fmt;

/// A submitted job (for a job array: the array's job id), with the cluster that holds it when
/// `sbatch` named one (`--clusters`, federations).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JobId {
    /// The numeric id.
    pub id: u64,
    /// The cluster, if `sbatch --parsable` printed `ID;CLUSTER`.
    pub cluster: Option<String>,
}

impl fmt::Display for JobId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.id)
    }
}

/// Parses what `sbatch --parsable` prints on stdout: `ID` or `ID;CLUSTER`, possibly after
/// warnings on lines of their own; the last non-empty line counts.
pub fn parse_sbatch(stdout: &str) -> Result<JobId, String> {
    let line = stdout
        .lines()
        .map(str::trim)
        .rfind(|l| !l.is_empty())
        .ok_or_else(|| "sbatch printed no job id".to_string())?;
    let (id, cluster) = match line.split_once(';') {
        Some((id, c)) => (
            id.trim(),
            Some(c.trim().to_string()).filter(|c| !c.is_empty()),
        ),
        None => (line, None),
    };
    let id = id
        .parse::<u64>()
        .map_err(|_| format!("sbatch printed `{line}`, not a job id"))?;
    Ok(JobId { id, cluster })
}

/// A job's state as `squeue %T` and `sacct State` spell it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum JobState {
    /// Waiting for resources (or a throttle, a dependency, a hold).
    Pending,
    /// Running.
    Running,
    /// Suspended.
    Suspended,
    /// Finishing: processes are being killed or epilogs run.
    Completing,
    /// Ended with exit code 0.
    Completed,
    /// Cancelled by a user or an administrator.
    Cancelled,
    /// Ended with a non-zero exit code.
    Failed,
    /// Ran past its time limit.
    Timeout,
    /// Ran out of memory.
    OutOfMemory,
    /// Its node failed.
    NodeFail,
    /// Preempted.
    Preempted,
    /// Could not boot its node.
    BootFail,
    /// Missed its deadline.
    Deadline,
    /// Any other state (`CONFIGURING`, `REQUEUED`, `RESIZING`, `SIGNALING`, …): not final.
    Other(String),
}

impl JobState {
    /// Parses a state word; `sacct` may add words (`CANCELLED by 1000`), and abbreviations
    /// (`PD`, `R`, `CG`, `CD`, `CA`, `F`, `TO`, `OOM`, `NF`) are accepted too.
    pub fn parse(s: &str) -> JobState {
        let word = s
            .split_whitespace()
            .next()
            .unwrap_or("")
            .trim_end_matches('+')
            .to_ascii_uppercase();
        match word.as_str() {
            "PENDING" | "PD" => JobState::Pending,
            "RUNNING" | "R" => JobState::Running,
            "SUSPENDED" | "S" => JobState::Suspended,
            "COMPLETING" | "CG" => JobState::Completing,
            "COMPLETED" | "CD" => JobState::Completed,
            "CANCELLED" | "CA" => JobState::Cancelled,
            "FAILED" | "F" => JobState::Failed,
            "TIMEOUT" | "TO" => JobState::Timeout,
            "OUT_OF_MEMORY" | "OOM" => JobState::OutOfMemory,
            "NODE_FAIL" | "NF" => JobState::NodeFail,
            "PREEMPTED" | "PR" => JobState::Preempted,
            "BOOT_FAIL" | "BF" => JobState::BootFail,
            "DEADLINE" | "DL" => JobState::Deadline,
            _ => JobState::Other(word),
        }
    }

    /// Whether the job has ended for good (it will not run, or run again, by itself).
    pub fn is_final(&self) -> bool {
        !matches!(
            self,
            JobState::Pending
                | JobState::Running
                | JobState::Suspended
                | JobState::Completing
                | JobState::Other(_)
        )
    }

    /// Whether it is waiting to start.
    pub fn is_pending(&self) -> bool {
        matches!(self, JobState::Pending)
    }

    /// Slurm's spelling.
    pub fn as_str(&self) -> &str {
        match self {
            JobState::Pending => "PENDING",
            JobState::Running => "RUNNING",
            JobState::Suspended => "SUSPENDED",
            JobState::Completing => "COMPLETING",
            JobState::Completed => "COMPLETED",
            JobState::Cancelled => "CANCELLED",
            JobState::Failed => "FAILED",
            JobState::Timeout => "TIMEOUT",
            JobState::OutOfMemory => "OUT_OF_MEMORY",
            JobState::NodeFail => "NODE_FAIL",
            JobState::Preempted => "PREEMPTED",
            JobState::BootFail => "BOOT_FAIL",
            JobState::Deadline => "DEADLINE",
            JobState::Other(s) => s,
        }
    }
}

impl fmt::Display for JobState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Which tasks of a job a line of `squeue`/`sacct` is about.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Tasks {
    /// The whole job (a job that is not an array, or an array not yet split into tasks).
    All,
    /// These array task indices.
    Some(Vec<u32>),
}

impl Tasks {
    /// Whether task `index` is among them.
    pub fn contains(&self, index: u32) -> bool {
        match self {
            Tasks::All => true,
            Tasks::Some(v) => v.contains(&index),
        }
    }
}

/// One line of `squeue`/`sacct` output: a job, which of its tasks, their state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct QueueEntry {
    /// The (array) job id.
    pub job: u64,
    /// Its tasks the line covers.
    pub tasks: Tasks,
    /// Their state.
    pub state: JobState,
    /// `sacct`'s `ExitCode` (`code:signal`), if printed.
    pub exit_code: Option<(i32, i32)>,
}

/// Parses a job id as `squeue %i` or `sacct JobID` print it: `123`, `123_4`,
/// `123_[4-9%2]`, `123_[1,3-5]`. Returns `None` for job steps (`123.batch`, `123_4.0`) and
/// anything else that is not an allocation.
pub fn parse_task_id(s: &str) -> Option<(u64, Tasks)> {
    let s = s.trim();
    if s.contains('.') || s.contains('+') {
        return None;
    }
    let (job, rest) = match s.split_once('_') {
        Some((j, r)) => (j, Some(r)),
        None => (s, None),
    };
    let job = job.parse::<u64>().ok()?;
    let tasks = match rest {
        None => Tasks::All,
        Some(r) if r.starts_with('[') => Tasks::Some(parse_index_list(
            r.trim_start_matches('[').trim_end_matches(']'),
        )?),
        Some(r) => Tasks::Some(vec![r.parse().ok()?]),
    };
    Some((job, tasks))
}

/// Parses an array index list: `0-9`, `1,3,5-7`, with an optional `%K` throttle or `:step`.
pub fn parse_index_list(s: &str) -> Option<Vec<u32>> {
    let s = s.split('%').next().unwrap_or("");
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (range, step) = match part.split_once(':') {
            Some((r, st)) => (r, st.parse::<u32>().ok().filter(|&x| x > 0)?),
            None => (part, 1),
        };
        match range.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (a.parse::<u32>().ok()?, b.parse::<u32>().ok()?);
                if b < a || b - a > 10_000_000 {
                    return None;
                }
                out.extend((a..=b).step_by(step as usize));
            }
            None => out.push(range.parse().ok()?),
        }
    }
    (!out.is_empty()).then_some(out)
}

/// The `--format` [`parse_squeue`] reads: job id (array tasks as `JOB_TASK`), long state.
pub const SQUEUE_FORMAT: &str = "%i|%T";

/// Parses `squeue --noheader --array --format=%i|%T` output. Lines that do not parse (messages
/// of newer versions, blank lines) are returned apart so the caller can log them.
pub fn parse_squeue(stdout: &str) -> (Vec<QueueEntry>, Vec<String>) {
    let mut entries = Vec::new();
    let mut junk = Vec::new();
    for line in stdout.lines().map(str::trim).filter(|l| !l.is_empty()) {
        let mut cols = line.split('|');
        let (Some(id), Some(state)) = (cols.next(), cols.next()) else {
            junk.push(line.to_string());
            continue;
        };
        match parse_task_id(id) {
            Some((job, tasks)) => entries.push(QueueEntry {
                job,
                tasks,
                state: JobState::parse(state),
                exit_code: None,
            }),
            None => junk.push(line.to_string()),
        }
    }
    (entries, junk)
}

/// The state of task `index` among the entries of its array job. A line about that task (or a
/// range holding it) wins over a line about the whole job: Slurm shows the tasks that have not
/// been split off the array yet as the bare job id (`123|CANCELLED` beside `123_0|COMPLETED`).
pub fn state_of(entries: &[QueueEntry], index: u32) -> Option<&JobState> {
    let specific = entries
        .iter()
        .rev()
        .find(|e| matches!(&e.tasks, Tasks::Some(v) if v.contains(&index)));
    specific
        .or_else(|| entries.iter().rev().find(|e| e.tasks == Tasks::All))
        .map(|e| &e.state)
}

/// The `--format` [`parse_sacct`] reads.
pub const SACCT_FORMAT: &str = "JobID,State,ExitCode";

/// Parses `sacct --noheader --parsable2 --allocations --format=JobID,State,ExitCode` output.
/// Job steps (`123_4.batch`) are skipped.
pub fn parse_sacct(stdout: &str) -> Vec<QueueEntry> {
    let mut out = Vec::new();
    for line in stdout.lines().map(str::trim).filter(|l| !l.is_empty()) {
        let cols: Vec<&str> = line.split('|').collect();
        if cols.len() < 2 {
            continue;
        }
        let Some((job, tasks)) = parse_task_id(cols[0]) else {
            continue;
        };
        let exit_code = cols.get(2).and_then(|c| {
            let (a, b) = c.split_once(':').unwrap_or((c, "0"));
            Some((a.trim().parse().ok()?, b.trim().parse().ok()?))
        });
        out.push(QueueEntry {
            job,
            tasks,
            state: JobState::parse(cols[1]),
            exit_code,
        });
    }
    out
}

/// Whether `sacct` failed because this cluster keeps no accounting (so asking again is useless).
pub fn sacct_unavailable(stderr: &str) -> bool {
    let s = stderr.to_ascii_lowercase();
    s.contains("accounting storage is disabled")
        || s.contains("slurmdbd")
        || s.contains("not running a supported accounting_storage plugin")
}

/// Whether an `squeue` error only says that none of the job ids it was given is known any more.
pub fn squeue_ids_unknown(stderr: &str) -> bool {
    stderr.to_ascii_lowercase().contains("invalid job id")
}

/// Whether an error of a Slurm client is worth retrying (the controller was busy or restarting).
pub fn transient_error(stderr: &str) -> bool {
    let s = stderr.to_ascii_lowercase();
    [
        "socket timed out",
        "temporarily unavailable",
        "temporarily unable",
        "unable to contact slurm controller",
        "connection refused",
        "slurm_persist_conn",
        "try again",
    ]
    .iter()
    .any(|p| s.contains(p))
}

/// `MaxArraySize` from `scontrol show config` (the largest array index is one less).
pub fn parse_max_array_size(stdout: &str) -> Option<usize> {
    stdout.lines().find_map(|l| {
        let (k, v) = l.split_once('=')?;
        (k.trim() == "MaxArraySize")
            .then(|| v.trim().parse().ok())
            .flatten()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sbatch_parsable_ids() {
        assert_eq!(
            parse_sbatch("4242\n").unwrap(),
            JobId {
                id: 4242,
                cluster: None
            }
        );
        assert_eq!(
            parse_sbatch("77;cluster-b\n").unwrap(),
            JobId {
                id: 77,
                cluster: Some("cluster-b".into())
            }
        );
        // Warnings before the id (lua job_submit plugins print them on stdout).
        assert_eq!(
            parse_sbatch("sbatch: warning: no time limit given, using 1:00:00\n  901 \n\n")
                .unwrap()
                .id,
            901
        );
        assert!(parse_sbatch("").is_err());
        assert!(
            parse_sbatch("Submitted batch job 12\n")
                .unwrap_err()
                .contains("not a job id")
        );
        assert!(parse_sbatch("-3").is_err());
    }

    #[test]
    fn task_ids_and_ranges() {
        assert_eq!(parse_task_id("123"), Some((123, Tasks::All)));
        assert_eq!(parse_task_id("123_4"), Some((123, Tasks::Some(vec![4]))));
        assert_eq!(
            parse_task_id("123_[4-6]"),
            Some((123, Tasks::Some(vec![4, 5, 6])))
        );
        assert_eq!(
            parse_task_id("123_[1,3-5%2]"),
            Some((123, Tasks::Some(vec![1, 3, 4, 5])))
        );
        assert_eq!(
            parse_task_id("9_[0-8:4]"),
            Some((9, Tasks::Some(vec![0, 4, 8])))
        );
        assert_eq!(parse_task_id("123_4.batch"), None);
        assert_eq!(parse_task_id("123.0"), None);
        assert_eq!(parse_task_id("123+1"), None);
        assert_eq!(parse_task_id("abc"), None);
        assert_eq!(parse_task_id("12_[5-3]"), None);
        assert_eq!(parse_task_id("12_x"), None);
        assert!(
            Tasks::Some(vec![1, 2]).contains(2)
                && !Tasks::Some(vec![1, 2]).contains(3)
                && Tasks::All.contains(7)
        );
    }

    #[test]
    fn squeue_output_as_slurm_22_prints_it() {
        // Captured from `squeue -h -r --states=all -o '%i|%T'` on the local test cluster, plus a
        // not-yet-split array, an abbreviation and junk.
        let out = "1_4|PENDING\n1_5|PENDING\n1_2|RUNNING\n1_3|COMPLETED\n\n  7_[2-9%3]|PENDING  \n8|CG\nslurm_load_jobs error: something\n9_1|OUT_OF_MEMORY|extra column\n";
        let (e, junk) = parse_squeue(out);
        assert_eq!(junk, vec!["slurm_load_jobs error: something".to_string()]);
        assert_eq!(e.len(), 7);
        assert_eq!(
            e[0],
            QueueEntry {
                job: 1,
                tasks: Tasks::Some(vec![4]),
                state: JobState::Pending,
                exit_code: None
            }
        );
        assert_eq!(e[2].state, JobState::Running);
        assert_eq!(e[3].state, JobState::Completed);
        assert_eq!(e[4].tasks, Tasks::Some((2..=9).collect()));
        assert_eq!(
            (e[5].job, &e[5].tasks, &e[5].state),
            (8, &Tasks::All, &JobState::Completing)
        );
        assert_eq!(e[6].state, JobState::OutOfMemory);
    }

    #[test]
    fn a_task_line_wins_over_the_array_line() {
        // Captured: task 0 ran; tasks 1 and 2 were cancelled before they were split off.
        let (e, _) = parse_squeue("77|CANCELLED\n77_0|COMPLETED\n");
        assert_eq!(state_of(&e, 0), Some(&JobState::Completed));
        assert_eq!(state_of(&e, 1), Some(&JobState::Cancelled));
        let (e, _) = parse_squeue("5_[3-4]|PENDING\n5_1|RUNNING\n");
        assert_eq!(state_of(&e, 4), Some(&JobState::Pending));
        assert_eq!(state_of(&e, 1), Some(&JobState::Running));
        assert_eq!(state_of(&e, 0), None);
    }

    #[test]
    fn states_final_or_not() {
        for s in [
            "COMPLETED",
            "FAILED",
            "CANCELLED by 0",
            "TIMEOUT",
            "OUT_OF_MEMORY",
            "NODE_FAIL",
            "PREEMPTED",
            "BOOT_FAIL",
            "DEADLINE",
            "CA",
        ] {
            assert!(JobState::parse(s).is_final(), "{s}");
        }
        for s in [
            "PENDING",
            "RUNNING",
            "COMPLETING",
            "SUSPENDED",
            "CONFIGURING",
            "REQUEUED",
            "RESIZING",
            "weird",
        ] {
            assert!(!JobState::parse(s).is_final(), "{s}");
        }
        assert_eq!(JobState::parse("CANCELLED by 1000"), JobState::Cancelled);
        assert_eq!(JobState::parse("cancelled+"), JobState::Cancelled);
        assert_eq!(JobState::parse("REQUEUE_HOLD").as_str(), "REQUEUE_HOLD");
        assert!(JobState::parse("PD").is_pending() && !JobState::parse("R").is_pending());
    }

    #[test]
    fn sacct_output_with_steps_and_exit_codes() {
        let out = "55_0|COMPLETED|0:0\n55_0.batch|COMPLETED|0:0\n55_1|FAILED|1:0\n55_2|CANCELLED by 0|0:15\n55_[3-4]|PENDING|0:0\n56|TIMEOUT|0:1\n57_1|OUT_OF_MEMORY|0:125\ngarbage\n58_2|NODE_FAIL\n";
        let e = parse_sacct(out);
        assert_eq!(e.len(), 7);
        assert_eq!(
            e[0],
            QueueEntry {
                job: 55,
                tasks: Tasks::Some(vec![0]),
                state: JobState::Completed,
                exit_code: Some((0, 0))
            }
        );
        assert_eq!(
            (e[1].state.clone(), e[1].exit_code),
            (JobState::Failed, Some((1, 0)))
        );
        assert_eq!(
            (e[2].state.clone(), e[2].exit_code),
            (JobState::Cancelled, Some((0, 15)))
        );
        assert_eq!(e[3].tasks, Tasks::Some(vec![3, 4]));
        assert_eq!(
            (e[4].job, &e[4].tasks, &e[4].state),
            (56, &Tasks::All, &JobState::Timeout)
        );
        assert_eq!(e[5].state, JobState::OutOfMemory);
        assert_eq!(
            (e[6].state.clone(), e[6].exit_code),
            (JobState::NodeFail, None)
        );
    }

    #[test]
    fn error_messages_are_classified() {
        assert!(sacct_unavailable("Slurm accounting storage is disabled\n"));
        assert!(sacct_unavailable(
            "sacct: error: Problem talking to the database: Connection refused (slurmdbd)"
        ));
        assert!(!sacct_unavailable("sacct: error: Invalid job id"));
        assert!(squeue_ids_unknown(
            "slurm_load_jobs error: Invalid job id specified\n"
        ));
        assert!(!squeue_ids_unknown(
            "slurm_load_jobs error: Socket timed out on send/recv operation"
        ));
        assert!(transient_error(
            "sbatch: error: Batch job submission failed: Socket timed out on send/recv operation"
        ));
        assert!(transient_error(
            "sbatch: error: Slurm temporarily unable to accept job, sleeping and retrying"
        ));
        assert!(!transient_error(
            "sbatch: error: Batch job submission failed: Invalid partition name specified"
        ));
    }

    #[test]
    fn max_array_size_from_scontrol() {
        let out = "Configuration data as of 2024-01-01T00:00:00\nMaxArraySize            = 10001\nMaxJobCount             = 10000\n";
        assert_eq!(parse_max_array_size(out), Some(10001));
        assert_eq!(parse_max_array_size("MaxJobCount = 5\n"), None);
    }
}
