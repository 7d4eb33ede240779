//! The `sdt` command line. `main.rs` only calls [`main`].

pub mod progress;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Args, Parser, Subcommand, ValueEnum};
use serde_json::json;

use crate::Registry;
use crate::cache::Cache;
use crate::exec::{Engine, Status};
use crate::explain::{explain, resolve};
use crate::plan::Plan;
use crate::runs::{RunNode, RunRecord, Totals, diff, list_ids, new_run_id};
use crate::schedule::{Executor, RunOptions};
use crate::spec::PipelineSpec;
use crate::{Error, executor};

/// sdt: synthetic dynamic X-ray tomography pipelines.
#[derive(Debug, Parser)]
#[command(name = "sdt", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// More log output (-v info, -vv debug, -vvv trace); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Only errors.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// Options that name the cache.
#[derive(Debug, Clone, Args)]
pub struct CacheArg {
    /// Cache directory.
    #[arg(long, env = "SDT_CACHE", default_value = "cache")]
    pub cache: PathBuf,
}

/// Which executor runs nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ExecutorKind {
    /// Threads on this machine.
    Local,
    /// Jobs submitted to Slurm.
    Slurm,
}

/// Graph output formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GraphFormat {
    /// Graphviz.
    Dot,
    /// Mermaid.
    Mermaid,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a pipeline (default: the embedded quick pipeline).
    Run(RunArgs),
    /// Show what a run would do, and why each node would run.
    Plan(PlanArgs),
    /// Print the pipeline's graph.
    Graph {
        /// Pipeline file (default: the embedded quick pipeline).
        pipeline: Option<PathBuf>,
        /// Output format.
        #[arg(long, value_enum, default_value = "dot")]
        format: GraphFormat,
        /// One vertex per node instead of per stage.
        #[arg(long)]
        nodes: bool,
    },
    /// Show an artifact: where it is and its metadata.
    Show {
        /// A node id (`simulate[params=0]`), a stage name, or a key (or a unique prefix of one).
        node_or_key: String,
        /// The pipeline the node belongs to (default: the embedded quick pipeline).
        #[arg(long)]
        pipeline: Option<PathBuf>,
        /// JSON output.
        #[arg(long)]
        json: bool,
        /// The cache directory.
        #[command(flatten)]
        cache: CacheArg,
    },
    /// Inspect and maintain the cache.
    Cache {
        /// What to do.
        #[command(subcommand)]
        command: CacheCommand,
    },
    /// List recorded runs.
    Runs {
        /// JSON output.
        #[arg(long)]
        json: bool,
        /// The cache directory.
        #[command(flatten)]
        cache: CacheArg,
    },
    /// What changed between two runs: parameters, artifacts, metrics.
    Diff {
        /// Run A (an id, a unique prefix, `previous` or `latest`).
        a: String,
        /// Run B.
        b: String,
        /// JSON output.
        #[arg(long)]
        json: bool,
        /// The cache directory.
        #[command(flatten)]
        cache: CacheArg,
    },
    /// List stage kinds, or describe one.
    Kinds {
        /// A kind to describe.
        kind: Option<String>,
    },
    /// Write a self-contained dataset directory (Zarr v3 + manifest + card) from a pipeline.
    Release(ReleaseArgs),
    /// Run one node (used by the Slurm executor's jobs).
    #[command(hide = true)]
    ExecNode {
        /// The pipeline file.
        #[arg(long)]
        pipeline: PathBuf,
        /// Node ids to run, in order (a job array task picks one with --array-index).
        #[arg(long = "node", required = true)]
        nodes: Vec<String>,
        /// Pick `nodes[index]`, default `$SLURM_ARRAY_TASK_ID`.
        #[arg(long)]
        array_index: Option<usize>,
        /// The cache directory.
        #[command(flatten)]
        cache: CacheArg,
    },
}

/// `sdt run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Pipeline file (default: the embedded quick pipeline, the same as `pipelines/quick.toml`).
    pub pipeline: Option<PathBuf>,
    /// The cache directory.
    #[command(flatten)]
    pub cache: CacheArg,
    /// Nodes to run at once (default: the number of CPUs).
    #[arg(short, long)]
    pub jobs: Option<usize>,
    /// Only compute what this stage or node id needs (repeatable).
    #[arg(long)]
    pub target: Vec<String>,
    /// Keep running what does not depend on a failed node.
    #[arg(long)]
    pub keep_going: bool,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
    /// Where nodes run.
    #[arg(long, value_enum, default_value = "local")]
    pub executor: ExecutorKind,
}

/// `sdt release`.
#[derive(Debug, Args)]
pub struct ReleaseArgs {
    /// Pipeline file (default: the embedded quick pipeline).
    pub pipeline: Option<PathBuf>,
    /// The dataset directory to create (see docs/dataset-format.md).
    #[arg(long)]
    pub out: PathBuf,
    /// The cache directory.
    #[command(flatten)]
    pub cache: CacheArg,
    /// Nodes to run at once (default: the number of CPUs).
    #[arg(short, long)]
    pub jobs: Option<usize>,
    /// Leave out the 3D voxel volumes (they are rebuilt from the lazy volume artifacts).
    #[arg(long)]
    pub no_volumes: bool,
    /// Replace --out if it exists and is not empty.
    #[arg(long)]
    pub force: bool,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
    /// Where nodes run.
    #[arg(long, value_enum, default_value = "local")]
    pub executor: ExecutorKind,
}

/// `sdt plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Pipeline file (default: the embedded quick pipeline).
    pub pipeline: Option<PathBuf>,
    /// The cache directory.
    #[command(flatten)]
    pub cache: CacheArg,
    /// Only what this stage or node id needs (repeatable).
    #[arg(long)]
    pub target: Vec<String>,
    /// JSON output.
    #[arg(long)]
    pub json: bool,
    /// Show what this executor would do (`slurm`: the sbatch calls).
    #[arg(long, value_enum, default_value = "local")]
    pub executor: ExecutorKind,
}

/// `sdt cache …`.
#[derive(Debug, Subcommand)]
pub enum CacheCommand {
    /// List artifacts.
    Ls {
        /// JSON output.
        #[arg(long)]
        json: bool,
        /// The cache directory.
        #[command(flatten)]
        cache: CacheArg,
    },
    /// Delete artifacts that the given pipelines do not reach.
    Gc {
        /// Pipelines whose artifacts to keep (default: the embedded quick pipeline).
        pipelines: Vec<PathBuf>,
        /// Also keep artifacts made less than this many days ago.
        #[arg(long, default_value_t = 0.0)]
        keep_days: f64,
        /// Only say what would be deleted.
        #[arg(long)]
        dry_run: bool,
        /// JSON output.
        #[arg(long)]
        json: bool,
        /// The cache directory.
        #[command(flatten)]
        cache: CacheArg,
    },
    /// Re-hash every artifact and report those that no longer match their recorded digests.
    Verify {
        /// JSON output.
        #[arg(long)]
        json: bool,
        /// The cache directory.
        #[command(flatten)]
        cache: CacheArg,
    },
}

/// Parses arguments, runs, prints errors, returns the exit code.
pub fn main() -> i32 {
    let cli = Cli::parse();
    init_logging(cli.verbose, cli.quiet);
    let json = matches!(
        &cli.command,
        Command::Run(RunArgs { json: true, .. }) | Command::Plan(PlanArgs { json: true, .. })
    );
    if json || cli.quiet {
        progress::hide();
    }
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            report_error(&e, json);
            e.exit_code()
        }
    }
}

fn report_error(e: &Error, json: bool) {
    if json {
        let v = match e {
            Error::Spec(s) => {
                json!({ "error": s.message(), "file": s.file(), "line": s.location().map(|l| l.0), "column": s.location().map(|l| l.1), "help": s.help_text() })
            }
            other => json!({ "error": other.to_string() }),
        };
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
    }
    match e {
        Error::Spec(s) => eprint!("{}", s.render()),
        other => eprintln!("error: {other}"),
    }
}

fn init_logging(verbose: u8, quiet: bool) {
    use tracing_subscriber::EnvFilter;
    let default = match (quiet, verbose) {
        (true, _) => "error",
        (false, 0) => "warn",
        (false, 1) => "info",
        (false, 2) => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(progress::SuspendingStderr)
        .with_target(false)
        .try_init();
}

/// Loads the pipeline at `path`, or the embedded quick pipeline.
pub fn load_pipeline(path: Option<&Path>) -> Result<PipelineSpec, Error> {
    match path {
        Some(p) => PipelineSpec::from_file(p),
        None => Ok(crate::pipelines::quick()),
    }
}

fn plan_of(path: Option<&Path>, registry: &Registry) -> Result<Plan, Error> {
    let spec = load_pipeline(path)?;
    Ok(Plan::build(spec, registry)?)
}

fn targets(plan: &Plan, names: &[String]) -> Result<Vec<usize>, Error> {
    let mut out = Vec::new();
    for t in names {
        let nodes = plan.target_nodes(t).ok_or_else(|| {
            let stages: Vec<&str> = plan.stages.iter().map(|s| s.name.as_str()).collect();
            Error::User(format!(
                "target `{t}` is neither a stage nor a node id of pipeline `{}`; {}",
                plan.spec.name,
                crate::spec::error::allowed_help(t, &stages)
            ))
        })?;
        out.extend(nodes);
    }
    Ok(out)
}

fn dispatch(cli: Cli) -> Result<i32, Error> {
    let registry = crate::registry::standard();
    match cli.command {
        Command::Run(args) => cmd_run(args, &registry, cli.quiet),
        Command::Release(args) => cmd_release(args, &registry, cli.quiet),
        Command::Plan(args) => cmd_plan(args, &registry),
        Command::Graph {
            pipeline,
            format,
            nodes,
        } => {
            let plan = plan_of(pipeline.as_deref(), &registry)?;
            print!("{}", graph(&plan, format, nodes));
            Ok(0)
        }
        Command::Show {
            node_or_key,
            pipeline,
            json,
            cache,
        } => cmd_show(
            &node_or_key,
            pipeline.as_deref(),
            json,
            &cache.cache,
            &registry,
        ),
        Command::Cache { command } => match command {
            CacheCommand::Ls { json, cache } => cmd_cache_ls(json, &cache.cache),
            CacheCommand::Gc {
                pipelines,
                keep_days,
                dry_run,
                json,
                cache,
            } => cmd_gc(
                &pipelines,
                keep_days,
                dry_run,
                json,
                &cache.cache,
                &registry,
            ),
            CacheCommand::Verify { json, cache } => cmd_verify(json, &cache.cache),
        },
        Command::Runs { json, cache } => cmd_runs(json, &cache.cache),
        Command::Diff { a, b, json, cache } => cmd_diff(&a, &b, json, &cache.cache),
        Command::Kinds { kind } => cmd_kinds(kind.as_deref(), &registry),
        Command::ExecNode {
            pipeline,
            nodes,
            array_index,
            cache,
        } => cmd_exec_node(&pipeline, &nodes, array_index, &cache.cache, &registry),
    }
}

fn cmd_run(args: RunArgs, registry: &Registry, quiet: bool) -> Result<i32, Error> {
    run_pipeline(args, registry, quiet).map(|(code, _)| code)
}

/// `sdt run`'s work (also `sdt release`'s first step): runs, records, prints; returns the exit
/// code and the totals.
fn run_pipeline(args: RunArgs, registry: &Registry, quiet: bool) -> Result<(i32, Totals), Error> {
    let spec = load_pipeline(args.pipeline.as_deref())?;
    let pipeline_file = spec.source.name.clone();
    let text = spec.source.text.clone();
    let plan = Arc::new(Plan::build(spec, registry)?);
    let tgt = targets(&plan, &args.target)?;
    let cache = Cache::open(&args.cache.cache)?;
    let _gc = cache.hold_against_gc()?;
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let cancel = Arc::new(AtomicBool::new(false));
    install_ctrlc(cancel.clone());
    let engine = Arc::new(Engine {
        plan: plan.clone(),
        cache: cache.clone(),
        cancel: cancel.clone(),
    });

    let scope = if tgt.is_empty() {
        plan.nodes.len()
    } else {
        plan.closure(&tgt).iter().filter(|&&b| b).count()
    };
    let bars = progress::RunBars::new(scope, quiet || args.json);
    let run_id = new_run_id();
    let mut exec: Box<dyn Executor> = match args.executor {
        ExecutorKind::Local => {
            Box::new(executor::LocalExecutor::new(jobs, bars.clone()).map_err(Error::Failed)?)
        }
        ExecutorKind::Slurm => Box::new(
            executor::SlurmExecutor::new(&cache, &run_id, bars.clone()).map_err(Error::Failed)?,
        ),
    };
    let started = jiff::Timestamp::now().to_string();
    let mut record = RunRecord {
        id: run_id.clone(),
        pipeline: plan.spec.name.clone(),
        pipeline_file,
        pipeline_digest: plan.spec.digest,
        started,
        finished: None,
        status: "running".into(),
        executor: exec.name().into(),
        jobs,
        targets: args.target.clone(),
        host: gethostname::gethostname().to_string_lossy().into_owned(),
        sdt_version: env!("CARGO_PKG_VERSION").into(),
        totals: Totals::default(),
        seconds: 0.0,
        nodes: Vec::new(),
        metrics: Default::default(),
    };
    record.save(&cache, &text)?;
    tracing::info!(run = %run_id, pipeline = %plan.spec.name, nodes = scope, jobs, "run started");

    let opts = RunOptions {
        keep_going: args.keep_going,
        targets: tgt,
    };
    let report = crate::schedule::run(&engine, exec.as_mut(), &opts, &mut |r| {
        let line = match r.status {
            Status::Ran => Some(format!("  ran     {} ({:.2} s)", r.id, r.seconds)),
            Status::Failed => Some(format!(
                "  FAILED  {}: {}",
                r.id,
                r.error.as_deref().unwrap_or("?")
            )),
            _ => None,
        };
        bars.done_one(line.as_deref());
    });
    bars.finish();

    // Record the run.
    record.finished = Some(jiff::Timestamp::now().to_string());
    record.status = if report.cancelled {
        "cancelled"
    } else if report.success() {
        "ok"
    } else {
        "failed"
    }
    .into();
    record.totals = Totals {
        ran: report.ran,
        cached: report.cached,
        failed: report.failed,
        skipped: report.skipped,
    };
    record.seconds = report.seconds;
    for r in &report.nodes {
        let n = plan.node_by_id(&r.id).expect("report ids are plan ids");
        record.nodes.push(RunNode {
            id: r.id.clone(),
            kind: r.kind.clone(),
            key: r.key,
            digest: r.digest,
            status: r.status,
            seconds: r.seconds,
            params: plan.nodes[n].params.clone(),
            error: r.error.clone(),
        });
        if plan.stage_of(n).kind.reports_metrics()
            && let Some(k) = r.key
            && let Ok(a) = cache.open_artifact(&k)
            && let Some(m) = a.attrs().get("metrics")
        {
            record.metrics.insert(r.id.clone(), m.clone());
        }
    }
    record.save(&cache, &text)?;

    if args.json {
        let v = json!({
            "run": run_id,
            "pipeline": plan.spec.name,
            "ran": report.ran, "cached": report.cached, "failed": report.failed, "skipped": report.skipped,
            "seconds": report.seconds,
            "cancelled": report.cancelled,
            "nodes": report.nodes,
        });
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
    } else {
        if !quiet {
            eprintln!(
                "run {run_id}: {} ran, {} cached, {} failed, {} skipped in {:.2} s (cache {})",
                report.ran,
                report.cached,
                report.failed,
                report.skipped,
                report.seconds,
                cache.root().display()
            );
        }
        // Every failure is printed, with `-q` too: a script's log must say why.
        for r in report.nodes.iter().filter(|r| r.status == Status::Failed) {
            eprintln!(
                "  failed: {} ({}): {}",
                r.id,
                r.kind,
                r.error.as_deref().unwrap_or("?")
            );
            if let Some(crate::exec::NodeError::BadParameter { parameter, message }) = &r.failure
                && let Some(n) = plan.node_by_id(&r.id)
            {
                eprintln!(
                    "{}",
                    plan.parameter_diagnostic(n, parameter, message).render()
                );
            }
        }
    }
    let code = if report.cancelled {
        130
    } else if report.success() {
        0
    } else {
        1
    };
    Ok((code, record.totals))
}

fn cmd_release(args: ReleaseArgs, registry: &Registry, quiet: bool) -> Result<i32, Error> {
    let plan = plan_of(args.pipeline.as_deref(), registry)?;
    let target = crate::release::inputs::release_stages(&plan);
    if target.is_empty() {
        return Err(Error::User(format!(
            "pipeline `{}` has no stage of a kind a release reads (simulate, import, lift, \
             perturb, project, split)",
            plan.spec.name
        )));
    }
    let run = RunArgs {
        pipeline: args.pipeline.clone(),
        cache: args.cache.clone(),
        jobs: args.jobs,
        target,
        keep_going: false,
        json: false,
        executor: args.executor,
    };
    let (code, totals) = run_pipeline(run, registry, quiet || args.json)?;
    if code != 0 {
        eprintln!("release: the pipeline did not finish; nothing was released");
        return Ok(code);
    }
    // The card shows the command on the release's own copy of the pipeline: no local paths.
    let mut command = String::from("sdt release pipeline.toml --out DIR");
    if args.no_volumes {
        command.push_str(" --no-volumes");
    }
    let opts = crate::release::ReleaseOptions {
        out: args.out.clone(),
        volumes: !args.no_volumes,
        force: args.force,
        command,
    };
    let cache = Cache::open(&args.cache.cache)?;
    let _gc = cache.hold_against_gc()?;
    let started = std::time::Instant::now();
    let summary = crate::release::release(&plan, &cache, &opts)?;
    let seconds = started.elapsed().as_secs_f64();
    if args.json {
        let v = json!({ "ran": totals.ran, "cached": totals.cached, "release": summary, "release_seconds": seconds });
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
    } else if !quiet {
        eprintln!(
            "released {} sequences, {} samples, {} frame groups, {} volumes, {} splits: {} arrays, \
             {} bytes in {:.2} s to {} (dataset digest {})",
            summary.sequences,
            summary.samples,
            summary.frames,
            summary.volumes,
            summary.splits,
            summary.arrays,
            summary.bytes,
            seconds,
            summary.out.display(),
            summary.dataset_digest.short()
        );
    }
    Ok(0)
}

fn install_ctrlc(cancel: Arc<AtomicBool>) {
    let _ = ctrlc::set_handler(move || {
        if cancel.swap(true, Ordering::SeqCst) {
            // Second Ctrl-C: leave at once.
            std::process::exit(130);
        }
        eprintln!("\ncancelling: running nodes are being stopped (Ctrl-C again to quit at once)");
    });
}

fn cmd_plan(args: PlanArgs, registry: &Registry) -> Result<i32, Error> {
    let plan = plan_of(args.pipeline.as_deref(), registry)?;
    let tgt = targets(&plan, &args.target)?;
    let cache = Cache::open(&args.cache.cache)?;
    let scope = if tgt.is_empty() {
        vec![true; plan.nodes.len()]
    } else {
        plan.closure(&tgt)
    };
    let nodes = explain(&plan, &cache, &scope);
    if args.executor == ExecutorKind::Slurm
        && let Some(code) = slurm_plan(&plan, &cache, &scope, &nodes, args.json)?
    {
        return Ok(code);
    }
    let would_run = nodes.iter().filter(|n| !n.cached).count();
    if args.json {
        let v = json!({ "pipeline": plan.spec.name, "nodes": nodes, "cached": nodes.len() - would_run, "would_run": would_run });
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
        return Ok(0);
    }
    let mut out = std::io::stdout().lock();
    let _ = writeln!(
        out,
        "pipeline {} ({} nodes; {} cached, {} would run)",
        plan.spec.name,
        nodes.len(),
        nodes.len() - would_run,
        would_run
    );
    for n in &nodes {
        let key = n
            .key
            .map_or_else(|| "(pending)   ".to_string(), |k| k.short());
        let _ = match &n.reason {
            None => writeln!(out, "  cached  {key}  {}", n.id),
            Some(r) => writeln!(out, "  run     {key}  {}: {r}", n.id),
        };
    }
    Ok(0)
}

/// The pipeline as a graph in DOT or Mermaid.
pub fn graph(plan: &Plan, format: GraphFormat, nodes: bool) -> String {
    let mut vertices: Vec<(String, String)> = Vec::new();
    let mut edges: Vec<(String, String, String)> = Vec::new();
    if nodes {
        for (i, n) in plan.nodes.iter().enumerate() {
            vertices.push((
                format!("n{i}"),
                format!("{}\\n{}", n.id, plan.stage_of(i).kind.kind()),
            ));
            for (slot, ups) in &n.inputs {
                for &u in ups {
                    edges.push((format!("n{u}"), format!("n{i}"), slot.clone()));
                }
            }
        }
    } else {
        for (i, s) in plan.stages.iter().enumerate() {
            let count = if s.count > 1 {
                format!(" ×{}", s.count)
            } else {
                String::new()
            };
            vertices.push((
                format!("s{i}"),
                format!("{}\\n{}{count}", s.name, s.kind.kind()),
            ));
        }
        for st in &plan.spec.stages {
            let to = plan
                .stages
                .iter()
                .position(|s| s.name == st.name.value)
                .expect("planned");
            for inp in &st.inputs {
                let from = plan
                    .stages
                    .iter()
                    .position(|s| s.name == inp.stage.value)
                    .expect("planned");
                let label = if inp.gather {
                    format!("{}[*]", inp.slot.value)
                } else {
                    inp.slot.value.clone()
                };
                edges.push((format!("s{from}"), format!("s{to}"), label));
            }
            for f in &st.foreach {
                let from = plan
                    .stages
                    .iter()
                    .position(|s| s.name == f.value)
                    .expect("planned");
                edges.push((format!("s{from}"), format!("s{to}"), "foreach".into()));
            }
        }
    }
    let mut s = String::new();
    match format {
        GraphFormat::Dot => {
            s.push_str(&format!(
                "digraph \"{}\" {{\n  rankdir=LR;\n  node [shape=box];\n",
                plan.spec.name
            ));
            for (id, label) in &vertices {
                s.push_str(&format!(
                    "  {id} [label=\"{}\"];\n",
                    label.replace('"', "\\\"")
                ));
            }
            for (a, b, l) in &edges {
                s.push_str(&format!("  {a} -> {b} [label=\"{l}\"];\n"));
            }
            s.push_str("}\n");
        }
        GraphFormat::Mermaid => {
            s.push_str("flowchart LR\n");
            for (id, label) in &vertices {
                s.push_str(&format!(
                    "  {id}[\"{}\"]\n",
                    label.replace("\\n", "<br/>").replace('"', "#quot;")
                ));
            }
            for (a, b, l) in &edges {
                s.push_str(&format!("  {a} -->|{l}| {b}\n"));
            }
        }
    }
    s
}

fn dir_size(p: &Path) -> u64 {
    let mut total = 0;
    if let Ok(rd) = std::fs::read_dir(p) {
        for e in rd.flatten() {
            let path = e.path();
            total += if path.is_dir() {
                dir_size(&path)
            } else {
                e.metadata().map_or(0, |m| m.len())
            };
        }
    }
    total
}

fn cmd_show(
    what: &str,
    pipeline: Option<&Path>,
    json: bool,
    cache_dir: &Path,
    registry: &Registry,
) -> Result<i32, Error> {
    let cache = Cache::open(cache_dir)?;
    let looks_like_key = what.len() >= 6 && what.chars().all(|c| c.is_ascii_hexdigit());
    let mut dirs = Vec::new();
    if looks_like_key {
        dirs = cache
            .artifacts()?
            .into_iter()
            .filter(|(k, _)| k.to_hex().starts_with(&what.to_ascii_lowercase()))
            .map(|(_, p)| p)
            .collect();
        if dirs.len() > 1 {
            return Err(Error::User(format!(
                "key prefix `{what}` matches {} artifacts; give more characters",
                dirs.len()
            )));
        }
    }
    if dirs.is_empty() {
        let plan = plan_of(pipeline, registry)?;
        let nodes = targets(&plan, &[what.to_string()])?;
        let resolved = resolve(&plan, &cache, &plan.closure(&nodes));
        for &n in &nodes {
            match (resolved.keys[n], resolved.digests[n]) {
                (Some(k), Some(_)) => dirs.push(cache.artifact_dir(&k)),
                (Some(k), None) => {
                    return Err(Error::User(format!(
                        "node {} (key {}) has no artifact in {} yet; `sdt run` makes it",
                        plan.nodes[n].id,
                        k.short(),
                        cache.root().display()
                    )));
                }
                (None, _) => {
                    return Err(Error::User(format!(
                        "node {} has no artifact yet: its inputs are not all computed",
                        plan.nodes[n].id
                    )));
                }
            }
        }
    }
    let mut all = Vec::new();
    for dir in dirs {
        let a = crate::artifact::ArtifactReader::open(&dir)?;
        let p = a.provenance();
        if json {
            all.push(json!({ "path": dir, "size_bytes": dir_size(&dir), "provenance": p, "attributes": a.attrs() }));
            continue;
        }
        println!("{}", p.node);
        println!("  path      {}", dir.display());
        println!(
            "  kind      {} (version {}, schema {})",
            p.kind, p.version, p.schema
        );
        println!("  key       {}", p.key);
        println!("  digest    {}", p.digest);
        println!("  pipeline  {}", p.pipeline);
        println!(
            "  made      {} on {} in {:.3} s with {} threads (sdt {})",
            p.finished, p.host, p.wall_seconds, p.threads, p.sdt_version
        );
        println!("  size      {} bytes", dir_size(&dir));
        println!(
            "  params    {}",
            serde_json::to_string(&p.params).expect("json")
        );
        if let Some(s) = p.seed {
            println!("  seed      {s}");
        }
        for (slot, ins) in &p.inputs {
            for i in ins {
                println!("  input     {slot} ← {} ({})", i.node, i.digest.short());
            }
        }
        for (name, r) in &p.arrays {
            println!(
                "  array     {name} {} {:?} [{}]",
                r.dtype,
                r.shape,
                r.dims.join(", ")
            );
        }
        for name in p.files.keys() {
            println!("  file      files/{name}");
        }
        for (k, v) in a.attrs() {
            let mut s = serde_json::to_string(v).expect("json");
            if s.len() > 100 {
                s.truncate(97);
                s.push_str("...");
            }
            println!("  attr      {k} = {s}");
        }
    }
    if json {
        let v = if all.len() == 1 {
            all.pop().expect("one")
        } else {
            serde_json::Value::Array(all)
        };
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
    }
    Ok(0)
}

fn cmd_cache_ls(json: bool, cache_dir: &Path) -> Result<i32, Error> {
    let cache = Cache::open(cache_dir)?;
    let mut rows = Vec::new();
    for (k, dir) in cache.artifacts()? {
        let size = dir_size(&dir);
        match crate::artifact::ArtifactReader::open(&dir) {
            Ok(a) => {
                let p = a.provenance();
                rows.push(json!({ "key": k, "node": p.node, "kind": p.kind, "pipeline": p.pipeline, "size_bytes": size, "made": p.finished, "path": dir }));
            }
            Err(e) => rows
                .push(json!({ "key": k, "error": e.to_string(), "size_bytes": size, "path": dir })),
        }
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&rows).expect("json"));
    } else {
        let total: u64 = rows
            .iter()
            .map(|r| r["size_bytes"].as_u64().unwrap_or(0))
            .sum();
        for r in &rows {
            println!(
                "{}  {:>10}  {:<10} {:<10} {}",
                &r["key"].as_str().unwrap_or("")[..12],
                r["size_bytes"],
                r["pipeline"].as_str().unwrap_or("?"),
                r["kind"].as_str().unwrap_or("?"),
                r["node"].as_str().or(r["error"].as_str()).unwrap_or("?")
            );
        }
        println!("{} artifacts, {total} bytes", rows.len());
    }
    Ok(0)
}

fn cmd_gc(
    pipelines: &[PathBuf],
    keep_days: f64,
    dry_run: bool,
    json: bool,
    cache_dir: &Path,
    registry: &Registry,
) -> Result<i32, Error> {
    if !(keep_days >= 0.0) {
        return Err(Error::User(format!("--keep-days {keep_days} must be >= 0")));
    }
    let cache = Cache::open(cache_dir)?;
    let _lock = cache.exclusive_for_gc(|| {
        eprintln!(
            "waiting for running sdt processes on {} to finish",
            cache.root().display()
        )
    })?;
    let mut keep = std::collections::HashSet::new();
    let specs: Vec<Option<&Path>> = if pipelines.is_empty() {
        vec![None]
    } else {
        pipelines.iter().map(|p| Some(p.as_path())).collect()
    };
    for p in specs {
        let plan = plan_of(p, registry)?;
        let r = resolve(&plan, &cache, &vec![true; plan.nodes.len()]);
        for (k, d) in r.keys.iter().zip(&r.digests) {
            if let (Some(k), Some(_)) = (k, d) {
                keep.insert(*k);
            }
        }
    }
    let cutoff =
        std::time::SystemTime::now() - std::time::Duration::from_secs_f64(keep_days * 86_400.0);
    let mut deleted = Vec::new();
    let mut freed = 0u64;
    let mut kept = 0usize;
    for (k, dir) in cache.artifacts()? {
        let young = keep_days > 0.0
            && std::fs::metadata(dir.join("zarr.json"))
                .and_then(|m| m.modified())
                .is_ok_and(|t| t > cutoff);
        if keep.contains(&k) || young {
            kept += 1;
            continue;
        }
        freed += dir_size(&dir);
        if !dry_run {
            cache.remove_artifact(&k)?;
        }
        deleted.push(k);
    }
    let tmp = if dry_run { 0 } else { cache.clear_tmp()? };
    if json {
        println!("{}", serde_json::to_string_pretty(&json!({ "deleted": deleted, "kept": kept, "freed_bytes": freed, "tmp_removed": tmp, "dry_run": dry_run })).expect("json"));
    } else {
        let verb = if dry_run { "would delete" } else { "deleted" };
        println!(
            "{verb} {} artifacts ({freed} bytes), kept {kept}; removed {tmp} temporary entries",
            deleted.len()
        );
    }
    Ok(0)
}

fn cmd_verify(json: bool, cache_dir: &Path) -> Result<i32, Error> {
    let cache = Cache::open(cache_dir)?;
    let mut bad = Vec::new();
    let mut n = 0;
    for (k, dir) in cache.artifacts()? {
        n += 1;
        let problems = match crate::artifact::ArtifactReader::open(&dir) {
            Ok(a) => {
                let mut p = a.verify();
                if a.provenance().key != k {
                    p.push(format!(
                        "stored under key {} but records key {}",
                        k.short(),
                        a.provenance().key.short()
                    ));
                }
                p
            }
            Err(e) => vec![e.to_string()],
        };
        if !problems.is_empty() {
            bad.push(json!({ "key": k, "path": dir, "problems": problems }));
        }
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({ "checked": n, "bad": bad })).expect("json")
        );
    } else {
        for b in &bad {
            println!("BAD {}", b["path"].as_str().unwrap_or("?"));
            for p in b["problems"].as_array().into_iter().flatten() {
                println!("    {}", p.as_str().unwrap_or("?"));
            }
        }
        println!("verified {n} artifacts: {} bad", bad.len());
    }
    Ok(if bad.is_empty() { 0 } else { 1 })
}

fn cmd_runs(json: bool, cache_dir: &Path) -> Result<i32, Error> {
    let cache = Cache::open(cache_dir)?;
    let mut records = Vec::new();
    for id in list_ids(&cache)? {
        records.push(RunRecord::load(&cache, &id)?);
    }
    if json {
        let rows: Vec<_> = records
            .iter()
            .map(|r| json!({ "id": r.id, "pipeline": r.pipeline, "pipeline_digest": r.pipeline_digest, "started": r.started, "status": r.status, "totals": r.totals, "seconds": r.seconds, "executor": r.executor, "jobs": r.jobs }))
            .collect();
        println!("{}", serde_json::to_string_pretty(&rows).expect("json"));
    } else {
        println!(
            "{:<22} {:<12} {:<9} {:>6} {:>7} {:>7} {:>9}  pipeline digest",
            "run", "pipeline", "status", "ran", "cached", "failed", "seconds"
        );
        for r in &records {
            println!(
                "{:<22} {:<12} {:<9} {:>6} {:>7} {:>7} {:>9.2}  {}",
                r.id,
                r.pipeline,
                r.status,
                r.totals.ran,
                r.totals.cached,
                r.totals.failed,
                r.seconds,
                r.pipeline_digest.short()
            );
        }
    }
    Ok(0)
}

fn cmd_diff(a: &str, b: &str, json: bool, cache_dir: &Path) -> Result<i32, Error> {
    let cache = Cache::open(cache_dir)?;
    let ra = RunRecord::load(&cache, a)?;
    let rb = RunRecord::load(&cache, b)?;
    let d = diff(&ra, &rb);
    if json {
        println!("{}", serde_json::to_string_pretty(&d).expect("json"));
        return Ok(0);
    }
    println!(
        "{} → {}  (pipeline {})",
        d.a,
        d.b,
        if d.pipeline_changed {
            "changed"
        } else {
            "unchanged"
        }
    );
    for n in &d.only_in_a {
        println!("  - node {n} (only in {})", d.a);
    }
    for n in &d.only_in_b {
        println!("  + node {n} (only in {})", d.b);
    }
    for (n, p, o, v) in &d.params {
        println!("  param     {n}: {p} {o} → {v}");
    }
    for (n, o, v) in &d.artifacts {
        let s = |x: &Option<crate::key::Digest>| x.map_or("(none)".to_string(), |d| d.short());
        println!("  artifact  {n}: {} → {}", s(o), s(v));
    }
    for m in &d.metrics {
        let f = |x: Option<f64>| x.map_or("(none)".to_string(), |v| format!("{v:.6}"));
        let delta = match (m.a, m.b) {
            (Some(x), Some(y)) => format!(" ({:+.6})", y - x),
            _ => String::new(),
        };
        println!(
            "  metric    {} {}: {} → {}{delta}",
            m.node,
            m.metric,
            f(m.a),
            f(m.b)
        );
    }
    if d.params.is_empty()
        && d.artifacts.is_empty()
        && d.metrics.is_empty()
        && d.only_in_a.is_empty()
        && d.only_in_b.is_empty()
    {
        println!("  no differences");
    }
    Ok(0)
}

fn cmd_kinds(kind: Option<&str>, registry: &Registry) -> Result<i32, Error> {
    match kind {
        None => {
            for k in registry.iter() {
                println!("{:<12} v{:<3} {}", k.kind(), k.version(), k.summary());
            }
        }
        Some(name) => {
            let k = registry.get(name).ok_or_else(|| {
                Error::User(format!(
                    "unknown stage kind `{name}`; {}",
                    crate::spec::error::allowed_help(name, &registry.names())
                ))
            })?;
            println!(
                "{} (version {}, schema {}{})",
                k.kind(),
                k.version(),
                k.schema(),
                if k.seeded() { ", seeded" } else { "" }
            );
            println!("  {}", k.summary());
            for s in k.inputs() {
                let form = if s.arity == crate::stage::Arity::Many {
                    "\"STAGE[*]\""
                } else {
                    "\"STAGE\""
                };
                println!(
                    "  input  {} = {form}{}  {}",
                    s.name,
                    if s.required { "" } else { " (optional)" },
                    s.doc
                );
            }
            for o in k.outputs() {
                println!("  output {o}");
            }
            match k.canonicalize(serde_json::Value::Object(Default::default())) {
                Ok(defaults) => println!(
                    "  defaults {}",
                    serde_json::to_string_pretty(&defaults).expect("json")
                ),
                Err(e) => println!("  (has required parameters: {})", e.message),
            }
        }
    }
    Ok(0)
}

fn cmd_exec_node(
    pipeline: &Path,
    nodes: &[String],
    array_index: Option<usize>,
    cache_dir: &Path,
    registry: &Registry,
) -> Result<i32, Error> {
    let index = match array_index {
        Some(i) => Some(i),
        None => std::env::var("SLURM_ARRAY_TASK_ID")
            .ok()
            .and_then(|s| s.parse().ok()),
    };
    let picked: Vec<&String> = match index {
        Some(i) => vec![nodes.get(i).ok_or_else(|| {
            Error::User(format!(
                "array index {i} is out of range (0..{})",
                nodes.len()
            ))
        })?],
        None => nodes.iter().collect(),
    };
    let plan = Arc::new(plan_of(Some(pipeline), registry)?);
    let cache = Cache::open(cache_dir)?;
    let _gc = cache.hold_against_gc()?;
    let engine = Engine {
        plan: plan.clone(),
        cache: cache.clone(),
        cancel: Arc::new(AtomicBool::new(false)),
    };
    for id in picked {
        let n = plan.node_by_id(id).ok_or_else(|| {
            Error::User(format!(
                "node `{id}` is not in pipeline `{}`",
                plan.spec.name
            ))
        })?;
        let r = resolve(&plan, &cache, &plan.closure(&[n]));
        let key = r.keys[n].ok_or_else(|| {
            Error::Failed(format!("node {id}: its inputs are not all in the cache"))
        })?;
        let input_keys: Vec<(String, Vec<(usize, crate::key::Key)>)> = plan.nodes[n]
            .inputs
            .iter()
            .map(|(slot, ups)| {
                (
                    slot.clone(),
                    ups.iter()
                        .map(|&u| (u, r.keys[u].expect("inputs keyed")))
                        .collect(),
                )
            })
            .collect();
        let o = crate::exec::execute_node(&engine, n, key, &input_keys, &crate::exec::NoProgress)
            .map_err(|e| {
            // The typed cause, for the submitting side (see `NodeError::from_log`).
            eprintln!("{}", e.log_line());
            Error::Failed(format!("node {id}: {e}"))
        })?;
        println!("{id} {:?} {} {}", o.status, key, o.digest);
    }
    Ok(0)
}

/// `sdt plan --executor slurm`: the sbatch calls of the first submission round, before the plan
/// (text), or the whole plan with them as JSON (then `Some(0)`: nothing more to print).
fn slurm_plan(
    plan: &Plan,
    cache: &Cache,
    scope: &[bool],
    nodes: &[crate::explain::PlannedNode],
    json: bool,
) -> Result<Option<i32>, Error> {
    let rounds = executor::slurm::first_round(plan, cache, scope).map_err(Error::Failed)?;
    if json {
        let would_run = nodes.iter().filter(|n| !n.cached).count();
        let slurm = json!({ "first_round": rounds, "note": "downstream nodes are submitted as their inputs land" });
        let v = json!({ "pipeline": plan.spec.name, "nodes": nodes, "cached": nodes.len() - would_run, "would_run": would_run, "slurm": slurm });
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
        return Ok(Some(0));
    }
    print!("{}", executor::slurm::render_first_round(&rounds));
    Ok(None)
}
