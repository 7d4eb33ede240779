//! The `sdt` command line. `main.rs` only calls [`main`].
//!
//! Every command parses its arguments, calls one library function (of the engine, or of this
//! crate's [`release`](crate::release)), and formats what it returns; one module per command
//! or concern: [`args`] (clap), `run` (`run`, `release`), `plan` (`plan`, `graph`), `cache`
//! (`cache ls|gc|verify`), `show`, `runs` (`runs`, `diff`), `kinds`, `exec_node`, and
//! [`progress`] (bars). The submodules depend on [`args`] and `output`, never on this file.

pub mod args;
mod cache;
mod exec_node;
mod kinds;
mod output;
mod plan;
pub mod progress;
mod run;
mod runs;
mod show;

use clap::Parser;
use serde_json::json;

pub use args::{
    CacheArg, CacheCommand, Cli, Command, ExecutorKind, GraphFormat, PlanArgs, ReleaseArgs,
    ReportArgs, RunArgs,
};
pub use output::load_pipeline;

use crate::Error;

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
        output::print_json(&v);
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

fn dispatch(cli: Cli) -> Result<i32, Error> {
    let registry = crate::registry::standard();
    match cli.command {
        Command::Run(args) => run::run(&args, &registry, cli.quiet),
        Command::Release(args) => run::release(&args, &registry, cli.quiet),
        Command::Report(args) => run::report(&args, &registry, cli.quiet),
        Command::Plan(args) => plan::plan(&args, &registry),
        Command::Graph {
            pipeline,
            format,
            nodes,
        } => plan::graph(pipeline.as_deref(), format, nodes, &registry),
        Command::Show {
            node_or_key,
            pipeline,
            json,
            cache,
        } => show::show(
            &node_or_key,
            pipeline.as_deref(),
            json,
            &cache.cache,
            &registry,
        ),
        Command::Cache { command } => match command {
            CacheCommand::Ls { json, cache } => cache::ls(json, &cache.cache),
            CacheCommand::Gc {
                pipelines,
                keep_days,
                dry_run,
                json,
                cache,
            } => cache::gc(
                &pipelines,
                keep_days,
                dry_run,
                json,
                &cache.cache,
                &registry,
            ),
            CacheCommand::Verify { json, cache } => cache::verify(json, &cache.cache),
        },
        Command::Runs { json, cache } => runs::runs(json, &cache.cache),
        Command::Diff { a, b, json, cache } => runs::diff(&a, &b, json, &cache.cache),
        Command::Kinds { kind, markdown } => kinds::kinds(kind.as_deref(), markdown, &registry),
        Command::ExecNode {
            pipeline,
            nodes,
            array_index,
            cache,
        } => exec_node::exec_node(&pipeline, &nodes, array_index, &cache.cache, &registry),
    }
}
