//! `sdt run` and `sdt release`: a recorded run ([`crate::session`]) on the executor the
//! arguments choose, with progress bars and Ctrl-C; the release is written from the run's
//! artifacts ([`crate::release`]).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use serde_json::json;

use super::args::{ExecutorKind, ReleaseArgs, ReportArgs, RunArgs};
use super::output::{plan_of, print_json};
use super::progress;
use crate::cache::Cache;
use crate::exec::Status;
use crate::runs::RunStatus;
use crate::schedule::Executor;
use crate::session::{RunOutcome, RunSettings, Session, failure_diagnostic};
use crate::{Error, Plan, Registry, executor};

/// `sdt run`.
pub(super) fn run(args: &RunArgs, registry: &Registry, quiet: bool) -> Result<i32, Error> {
    let plan = Arc::new(plan_of(args.pipeline.as_deref(), registry)?);
    let outcome = run_plan(plan.clone(), args, quiet)?;
    let code = exit_code(outcome.status());
    if args.json {
        return Ok(code);
    }
    let cache = Cache::open(&args.cache.cache)?;
    if !quiet {
        // What was learned: the headline numbers of the evaluations and inferences.
        match crate::report::headlines(&plan, &cache) {
            Ok(h) if !h.is_empty() => {
                eprintln!("results:");
                for l in &h {
                    let node = l
                        .node
                        .as_deref()
                        .map(|n| format!(" [{n}]"))
                        .unwrap_or_default();
                    eprintln!("  {}: {} ({}){node}", l.label, l.value, l.detail);
                }
            }
            Ok(_) => {}
            Err(e) => eprintln!("results: not read: {e}"),
        }
    }
    match &args.report {
        Some(out) => {
            let summary =
                crate::report::write(&plan, &cache, out, &crate::report::ReportOptions::default())?;
            if !quiet {
                eprintln!(
                    "report: {} ({} figures, {} bytes)",
                    summary.index.display(),
                    summary.figures,
                    summary.bytes
                );
            }
        }
        None if !quiet => {
            let pipeline = args
                .pipeline
                .as_ref()
                .map(|p| format!(" {}", p.display()))
                .unwrap_or_default();
            let cache_arg = if args.cache.cache == std::path::Path::new("cache") {
                String::new()
            } else {
                format!(" --cache {}", args.cache.cache.display())
            };
            eprintln!(
                "see it: sdt report{pipeline}{cache_arg} --out report  (then open report/index.html)"
            );
        }
        None => {}
    }
    Ok(code)
}

pub(super) fn report(args: &ReportArgs, registry: &Registry, quiet: bool) -> Result<i32, Error> {
    let plan = plan_of(args.pipeline.as_deref(), registry)?;
    let cache = Cache::open(&args.cache.cache)?;
    let options = crate::report::ReportOptions {
        run: Some(args.run.clone()),
        ..crate::report::ReportOptions::default()
    };
    let summary = crate::report::write(&plan, &cache, &args.out, &options)?;
    if args.json {
        print_json(&serde_json::to_value(&summary).map_err(|e| Error::Failed(e.to_string()))?);
    } else if !quiet {
        eprintln!(
            "report: {} ({} sections, {} figures, {} files, {} bytes)",
            summary.index.display(),
            summary.sections.len(),
            summary.figures,
            summary.files,
            summary.bytes
        );
        for w in &summary.warnings {
            eprintln!("  warning: {w}");
        }
    }
    Ok(0)
}

/// 0 ok, 1 a node failed or was skipped, 130 cancelled.
fn exit_code(status: RunStatus) -> i32 {
    match status {
        RunStatus::Ok => 0,
        RunStatus::Cancelled => 130,
        RunStatus::Failed | RunStatus::Running => 1,
    }
}

/// Runs `plan` as `args` say (also `sdt release`'s first step), printing a line per node that
/// ran or failed, then the summary (or JSON) and every failure.
fn run_plan(plan: Arc<Plan>, args: &RunArgs, quiet: bool) -> Result<RunOutcome, Error> {
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let cancel = Arc::new(AtomicBool::new(false));
    let settings = RunSettings {
        targets: args.target.clone(),
        keep_going: args.keep_going,
        jobs,
        cancel: cancel.clone(),
    };
    let session = Session::open(plan.clone(), &args.cache.cache, settings)?;
    install_ctrlc(cancel);
    let cache = session.cache().clone();
    let bars = progress::RunBars::new(session.scope(), quiet || args.json);
    let mut exec: Box<dyn Executor> = match args.executor {
        ExecutorKind::Local => {
            Box::new(executor::LocalExecutor::new(jobs, bars.clone()).map_err(Error::Failed)?)
        }
        ExecutorKind::Slurm => Box::new(
            executor::SlurmExecutor::new(&cache, session.id(), bars.clone())
                .map_err(Error::Failed)?,
        ),
    };
    let outcome = session.run(exec.as_mut(), &mut |r| {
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
    let outcome = outcome?;
    let report = &outcome.report;
    if args.json {
        print_json(&json!({
            "run": outcome.record.id,
            "pipeline": plan.spec.name,
            "ran": report.ran, "cached": report.cached, "failed": report.failed, "skipped": report.skipped,
            "seconds": report.seconds,
            "cancelled": report.cancelled,
            "nodes": report.nodes,
        }));
        return Ok(outcome);
    }
    if !quiet {
        eprintln!(
            "run {}: {} ran, {} cached, {} failed, {} skipped in {:.2} s (cache {})",
            outcome.record.id,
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
        if let Some(d) = failure_diagnostic(&plan, r) {
            eprintln!("{}", d.render());
        }
    }
    Ok(outcome)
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

/// `sdt release`: runs what the release reads, then writes it.
pub(super) fn release(args: &ReleaseArgs, registry: &Registry, quiet: bool) -> Result<i32, Error> {
    let plan = Arc::new(plan_of(args.pipeline.as_deref(), registry)?);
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
        report: None,
    };
    let outcome = run_plan(plan.clone(), &run, quiet || args.json)?;
    let code = exit_code(outcome.status());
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
    let totals = &outcome.record.totals;
    if args.json {
        print_json(
            &json!({ "ran": totals.ran, "cached": totals.cached, "release": summary, "release_seconds": seconds }),
        );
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
