//! `sdt cache ls | gc | verify`: [`Cache::list`], [`crate::gc::collect`], [`Cache::verify`].

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::json;

use super::output::{plan_of, print_json};
use crate::cache::Cache;
use crate::gc::{GcOptions, collect};
use crate::{Error, Registry};

/// `sdt cache ls`.
pub(super) fn ls(json: bool, cache_dir: &Path) -> Result<i32, Error> {
    let cache = Cache::open(cache_dir)?;
    let listed = cache.list()?;
    if json {
        let rows: Vec<_> = listed
            .iter()
            .map(|a| match &a.provenance {
                Ok(p) => json!({ "key": a.key, "node": p.node, "kind": p.recipe.kind, "pipeline": p.pipeline, "size_bytes": a.size_bytes, "made": p.finished, "path": a.path }),
                Err(e) => json!({ "key": a.key, "error": e, "size_bytes": a.size_bytes, "path": a.path }),
            })
            .collect();
        print_json(&rows);
        return Ok(0);
    }
    for a in &listed {
        let (pipeline, kind, node) = match &a.provenance {
            Ok(p) => (p.pipeline.as_str(), p.recipe.kind.as_str(), p.node.as_str()),
            Err(e) => ("?", "?", e.as_str()),
        };
        println!(
            "{}  {:>10}  {pipeline:<10} {kind:<10} {node}",
            a.key.short(),
            a.size_bytes,
        );
    }
    let total: u64 = listed.iter().map(|a| a.size_bytes).sum();
    println!("{} artifacts, {total} bytes", listed.len());
    Ok(0)
}

/// `sdt cache gc`.
pub(super) fn gc(
    pipelines: &[PathBuf],
    keep_days: f64,
    dry_run: bool,
    json: bool,
    cache_dir: &Path,
    registry: &Registry,
) -> Result<i32, Error> {
    let keep_younger_than = (keep_days >= 0.0)
        .then(|| Duration::try_from_secs_f64(keep_days * 86_400.0).ok())
        .flatten()
        .ok_or_else(|| Error::User(format!("--keep-days {keep_days} must be >= 0")))?;
    let plans = if pipelines.is_empty() {
        vec![plan_of(None, registry)?]
    } else {
        pipelines
            .iter()
            .map(|p| plan_of(Some(p), registry))
            .collect::<Result<_, _>>()?
    };
    let cache = Cache::open(cache_dir)?;
    let opts = GcOptions {
        keep_younger_than,
        dry_run,
    };
    let r = collect(&cache, &plans, &opts, || {
        eprintln!(
            "waiting for running sdt processes on {} to finish",
            cache.root().display()
        )
    })?;
    if json {
        print_json(
            &json!({ "deleted": r.deleted, "kept": r.kept.len(), "freed_bytes": r.freed_bytes, "tmp_removed": r.tmp_removed, "dry_run": r.dry_run }),
        );
    } else {
        let verb = if dry_run { "would delete" } else { "deleted" };
        println!(
            "{verb} {} artifacts ({} bytes), kept {}; removed {} temporary entries",
            r.deleted.len(),
            r.freed_bytes,
            r.kept.len(),
            r.tmp_removed
        );
    }
    Ok(0)
}

/// `sdt cache verify`: exit code 1 if an artifact is damaged.
pub(super) fn verify(json: bool, cache_dir: &Path) -> Result<i32, Error> {
    let cache = Cache::open(cache_dir)?;
    let report = cache.verify()?;
    if json {
        let bad: Vec<_> = report
            .damaged
            .iter()
            .map(|d| json!({ "key": d.key, "path": d.path, "problems": d.problems }))
            .collect();
        print_json(&json!({ "checked": report.checked, "bad": bad }));
    } else {
        for d in &report.damaged {
            println!("BAD {}", d.path.display());
            for p in &d.problems {
                println!("    {p}");
            }
        }
        println!(
            "verified {} artifacts: {} bad",
            report.checked,
            report.damaged.len()
        );
    }
    Ok(if report.is_clean() { 0 } else { 1 })
}
