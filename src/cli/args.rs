//! The command line's arguments (clap). Doc comments here are the `--help` text.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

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
    /// Plain text: each vertex, then its inputs.
    Text,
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
        /// The pipeline the node belongs to (default: the pipeline that made it, from the
        /// cache's node index; needed only when several pipelines made a node of that id).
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
    /// List stage kinds, or describe one: its inputs, outputs and every parameter.
    Kinds {
        /// A kind to describe.
        kind: Option<String>,
        /// Print the reference of every kind as Markdown (`docs/stages.md` is this output).
        #[arg(long, conflicts_with = "kind")]
        markdown: bool,
    },
    /// Write a self-contained dataset directory (Zarr v3 + manifest + card) from a pipeline.
    Release(ReleaseArgs),
    /// Write a static report page (HTML + SVG, no network) of a pipeline's cached results.
    Report(ReportArgs),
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
    /// Also write the report page (as `sdt report`) into this directory when the run ends.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
}

/// `sdt report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Pipeline file (default: the embedded quick pipeline).
    pub pipeline: Option<PathBuf>,
    /// The report directory to write (`DIR/index.html`; an earlier report there is replaced).
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
    /// The cache directory.
    #[command(flatten)]
    pub cache: CacheArg,
    /// The run whose nodes the page lists (an id, a unique prefix, `latest` or `previous`).
    #[arg(long, default_value = "latest")]
    pub run: String,
    /// JSON summary of what was written on stdout.
    #[arg(long)]
    pub json: bool,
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
