//! `sdt plan` (a dry run, [`crate::explain::dry_run`]) and `sdt graph` ([`crate::graph`]).

use std::io::Write as _;
use std::path::Path;

use serde_json::json;

use super::args::{ExecutorKind, GraphFormat, PlanArgs};
use super::output::{plan_of, print_json};
use crate::cache::Cache;
use crate::explain::{DryRun, dry_run};
use crate::graph::{GraphLevel, render};
use crate::session::resolve_targets;
use crate::{Error, Plan, Registry, executor};

/// `sdt plan`.
pub(super) fn plan(args: &PlanArgs, registry: &Registry) -> Result<i32, Error> {
    let plan = plan_of(args.pipeline.as_deref(), registry)?;
    let targets = resolve_targets(&plan, &args.target)?;
    let cache = Cache::open(&args.cache.cache)?;
    let dry = dry_run(&plan, &cache, &targets);
    if args.executor == ExecutorKind::Slurm && slurm_plan(&plan, &cache, &dry, args.json)? {
        return Ok(0);
    }
    let (cached, would_run) = (dry.cached(), dry.would_run());
    if args.json {
        print_json(
            &json!({ "pipeline": plan.spec.name, "nodes": dry.nodes, "cached": cached, "would_run": would_run }),
        );
        return Ok(0);
    }
    let mut out = std::io::stdout().lock();
    let _ = writeln!(
        out,
        "pipeline {} ({} nodes; {cached} cached, {would_run} would run)",
        plan.spec.name,
        dry.nodes.len(),
    );
    for n in &dry.nodes {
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

/// `sdt plan --executor slurm`: the sbatch calls of the first submission round, printed before
/// the plan (text), or the whole plan with them as JSON (then `true`: nothing more to print).
fn slurm_plan(plan: &Plan, cache: &Cache, dry: &DryRun, json: bool) -> Result<bool, Error> {
    let rounds = executor::slurm::first_round(plan, cache, &dry.scope).map_err(Error::Failed)?;
    if json {
        let slurm = json!({ "first_round": rounds, "note": "downstream nodes are submitted as their inputs land" });
        print_json(&json!({
            "pipeline": plan.spec.name, "nodes": dry.nodes, "cached": dry.cached(),
            "would_run": dry.would_run(), "slurm": slurm,
        }));
        return Ok(true);
    }
    print!("{}", executor::slurm::render_first_round(&rounds));
    Ok(false)
}

/// `sdt graph`.
pub(super) fn graph(
    pipeline: Option<&Path>,
    format: GraphFormat,
    nodes: bool,
    registry: &Registry,
) -> Result<i32, Error> {
    let plan = plan_of(pipeline, registry)?;
    let format = match format {
        GraphFormat::Dot => crate::graph::GraphFormat::Dot,
        GraphFormat::Mermaid => crate::graph::GraphFormat::Mermaid,
        GraphFormat::Text => crate::graph::GraphFormat::Text,
    };
    let level = if nodes {
        GraphLevel::Nodes
    } else {
        GraphLevel::Stages
    };
    print!("{}", render(&plan, format, level));
    Ok(0)
}
