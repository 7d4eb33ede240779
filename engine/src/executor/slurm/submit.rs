//! What one submission is made of: the run's directory layout under `CACHE/slurm/RUN_ID/`, the
//! batch script of a job array, its node list, and the `sbatch` arguments from a stage's
//! resources.
//!
//! ```text
//! CACHE/slurm/RUN_ID/
//!   jobs.tsv                  one line per submitted array: job id, stage, tasks, script
//!   sub-0001-simulate.sh      the batch script of submission 1
//!   sub-0001-simulate.nodes   its node ids, one a line: array task i runs line i + 1
//!   logs/JOB_TASK.out         stdout and stderr of each task
//!   exit/JOB_TASK             the exit code of `sdt exec-node`, written when it returns
//! ```

use std::path::{Path, PathBuf};

use crate::cache::escape_file_name;
use crate::spec::Resources;

/// CPUs per task when a stage names none.
pub const DEFAULT_CPUS: u32 = 1;

/// Where one run keeps its Slurm files.
#[derive(Debug, Clone)]
pub struct RunDir {
    /// `CACHE/slurm/RUN_ID` (absolute).
    pub root: PathBuf,
}

impl RunDir {
    /// The directory of run `run_id` in the cache at `cache_root` (which should be absolute).
    pub fn new(cache_root: &Path, run_id: &str) -> Self {
        Self {
            root: cache_root.join("slurm").join(escape_file_name(run_id)),
        }
    }

    /// Task logs.
    pub fn logs(&self) -> PathBuf {
        self.root.join("logs")
    }

    /// Exit files.
    pub fn exits(&self) -> PathBuf {
        self.root.join("exit")
    }

    /// The log of task `index` of array job `job`.
    pub fn log_of(&self, job: u64, index: u32) -> PathBuf {
        self.logs().join(format!("{job}_{index}.out"))
    }

    /// The exit file of task `index` of array job `job`.
    pub fn exit_of(&self, job: u64, index: u32) -> PathBuf {
        self.exits().join(format!("{job}_{index}"))
    }

    /// The batch script of submission `seq`.
    pub fn script(&self, seq: usize, stage: &str) -> PathBuf {
        self.root
            .join(format!("sub-{seq:04}-{}.sh", escape_file_name(stage)))
    }

    /// The node list of submission `seq`.
    pub fn node_list(&self, seq: usize, stage: &str) -> PathBuf {
        self.root
            .join(format!("sub-{seq:04}-{}.nodes", escape_file_name(stage)))
    }

    /// The list of submitted arrays.
    pub fn jobs_file(&self) -> PathBuf {
        self.root.join("jobs.tsv")
    }
}

/// Quotes `s` for a POSIX shell (single quotes; `'` as `'\''`), leaving plain words bare.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_=.,/:%@+[]".contains(c))
    {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// A command line as a shell would read it.
pub fn shell_line(program: &str, args: &[String]) -> String {
    std::iter::once(shell_quote(program))
        .chain(args.iter().map(|a| shell_quote(a)))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The `--array` value for `count` tasks, with the stage's throttle.
pub fn array_spec(count: usize, throttle: Option<u32>) -> String {
    let last = count.saturating_sub(1);
    match throttle {
        Some(k) => format!("0-{last}%{k}"),
        None => format!("0-{last}"),
    }
}

/// The `sbatch` arguments (before the script) of a `count`-task array of stage `stage`.
pub fn sbatch_args(dir: &RunDir, stage: &str, res: &Resources, count: usize) -> Vec<String> {
    let mut a = vec![
        "--parsable".to_string(),
        format!("--job-name=sdt-{stage}"),
        format!("--array={}", array_spec(count, res.array_throttle)),
        format!("--cpus-per-task={}", res.cpus.unwrap_or(DEFAULT_CPUS)),
    ];
    if let Some(m) = &res.memory {
        a.push(format!("--mem={m}"));
    }
    if let Some(t) = &res.time {
        a.push(format!("--time={t}"));
    }
    if let Some(p) = &res.partition {
        a.push(format!("--partition={p}"));
    }
    if let Some(acc) = &res.account {
        a.push(format!("--account={acc}"));
    }
    a.push(format!(
        "--output={}",
        dir.logs().join("%A_%a.out").display()
    ));
    a.push(format!("--chdir={}", dir.root.display()));
    a.push("--export=ALL".to_string());
    a.extend(res.sbatch.iter().cloned());
    a
}

/// What a batch script runs.
#[derive(Debug, Clone)]
pub struct ScriptParts<'a> {
    /// The `sdt` binary (absolute).
    pub sdt: &'a Path,
    /// The pipeline file the jobs read (absolute).
    pub pipeline: &'a Path,
    /// The cache (absolute).
    pub cache: &'a Path,
    /// The node list (absolute).
    pub node_list: &'a Path,
    /// Where exit files go (absolute).
    pub exits: &'a Path,
    /// A comment line: what this submission is.
    pub what: &'a str,
}

/// The batch script of a job array: task `i` runs `sdt exec-node` for line `i + 1` of the node
/// list, then records its exit code in `exit/JOB_TASK` (written to a temporary name and renamed,
/// so a reader never sees half a number).
pub fn batch_script(p: &ScriptParts<'_>) -> String {
    let q = |x: &Path| shell_quote(&x.display().to_string());
    format!(
        r#"#!/bin/bash
# {what}
i=${{SLURM_ARRAY_TASK_ID:?this script runs as a Slurm job array task}}
job=${{SLURM_ARRAY_JOB_ID:-${{SLURM_JOB_ID:-0}}}}
node=$(sed -n "$((i + 1))p" {nodes})
export RAYON_NUM_THREADS=${{SLURM_CPUS_PER_TASK:-1}}
if [ -z "$node" ]; then
  echo "sdt: array task $i has no line in {nodes_plain}" >&2
  rc=2
else
  {sdt} exec-node --pipeline {pipeline} --cache {cache} --array-index 0 --node "$node"
  rc=$?
fi
exit_file={exits}/"${{job}}_${{i}}"
echo "$rc" > "$exit_file.tmp" && mv -f "$exit_file.tmp" "$exit_file"
exit "$rc"
"#,
        what = p.what.replace('\n', " "),
        nodes = q(p.node_list),
        nodes_plain = p
            .node_list
            .display()
            .to_string()
            .replace(['"', '$', '`', '\\'], "_"),
        sdt = q(p.sdt),
        pipeline = q(p.pipeline),
        cache = q(p.cache),
        exits = q(p.exits),
    )
}

#[cfg(test)]
mod tests {
    use std::process::Command;

    use super::*;

    #[test]
    fn quoting_survives_a_shell() {
        for s in [
            "plain",
            "src[params=3]",
            "with space",
            "it's",
            "$HOME",
            "`x`",
            "a\"b",
            "",
        ] {
            let out = Command::new("sh")
                .arg("-c")
                .arg(format!("printf %s {}", shell_quote(s)))
                .output()
                .unwrap();
            assert_eq!(String::from_utf8(out.stdout).unwrap(), s);
        }
        assert_eq!(shell_quote("--array=0-3%2"), "--array=0-3%2");
    }

    #[test]
    fn sbatch_arguments_from_resources() {
        let dir = RunDir::new(Path::new("/c"), "R1");
        let res = Resources {
            cpus: Some(4),
            memory: Some("8G".into()),
            time: Some("1:00:00".into()),
            partition: Some("gpu".into()),
            account: Some("proj".into()),
            sbatch: vec!["--qos=high".into(), "--constraint=avx2".into()],
            array_throttle: Some(16),
        };
        let a = sbatch_args(&dir, "simulate", &res, 100);
        assert_eq!(
            a,
            [
                "--parsable",
                "--job-name=sdt-simulate",
                "--array=0-99%16",
                "--cpus-per-task=4",
                "--mem=8G",
                "--time=1:00:00",
                "--partition=gpu",
                "--account=proj",
                "--output=/c/slurm/R1/logs/%A_%a.out",
                "--chdir=/c/slurm/R1",
                "--export=ALL",
                "--qos=high",
                "--constraint=avx2"
            ]
        );
        let d = sbatch_args(&dir, "lift", &Resources::default(), 1);
        assert_eq!(
            &d[..4],
            [
                "--parsable",
                "--job-name=sdt-lift",
                "--array=0-0",
                "--cpus-per-task=1"
            ]
        );
        assert!(!d.iter().any(|x| x.starts_with("--mem")
            || x.starts_with("--time")
            || x.starts_with("--partition")));
    }

    /// Runs the script as Slurm would for one task, with a fake `sdt` that prints its arguments.
    #[test]
    fn the_batch_script_picks_its_node_and_writes_an_exit_file() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        let fake = d.join("fake sdt");
        std::fs::write(&fake, "#!/bin/sh\nfor a in \"$@\"; do printf '<%s>' \"$a\"; done\necho\ncase \"$*\" in *fail*) exit 3;; esac\n").unwrap();
        Command::new("chmod").arg("+x").arg(&fake).status().unwrap();
        let nodes = d.join("n.nodes");
        std::fs::write(&nodes, "src[params=0]\nsrc[params=1]\nfail[params=2]\n").unwrap();
        std::fs::create_dir(d.join("exit")).unwrap();
        let script = batch_script(&ScriptParts {
            sdt: &fake,
            pipeline: &d.join("p.toml"),
            cache: &d.join("c"),
            node_list: &nodes,
            exits: &d.join("exit"),
            what: "test",
        });
        let run = |i: &str| {
            Command::new("bash")
                .arg("-c")
                .arg(&script)
                .env("SLURM_ARRAY_TASK_ID", i)
                .env("SLURM_ARRAY_JOB_ID", "77")
                .env("SLURM_CPUS_PER_TASK", "3")
                .output()
                .unwrap()
        };
        let out = run("1");
        assert!(out.status.success());
        let args = String::from_utf8(out.stdout).unwrap();
        let c = d.join("c");
        assert_eq!(
            args.trim(),
            format!(
                "<exec-node><--pipeline><{}><--cache><{}><--array-index><0><--node><src[params=1]>",
                d.join("p.toml").display(),
                c.display()
            )
        );
        assert_eq!(
            std::fs::read_to_string(d.join("exit/77_1")).unwrap().trim(),
            "0"
        );
        let out = run("2");
        assert_eq!(out.status.code(), Some(3));
        assert_eq!(
            std::fs::read_to_string(d.join("exit/77_2")).unwrap().trim(),
            "3"
        );
        // An index past the list fails loudly instead of running nothing successfully.
        let out = run("3");
        assert_eq!(out.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&out.stderr).contains("has no line"));
        assert_eq!(
            std::fs::read_to_string(d.join("exit/77_3")).unwrap().trim(),
            "2"
        );
        assert!(!d.join("exit/77_1.tmp").exists());
    }
}
