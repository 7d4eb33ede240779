//! `sdt runs` ([`crate::runs::load_all`]) and `sdt diff` ([`crate::runs::diff_recorded`]).

use std::path::Path;

use serde_json::json;

use super::output::print_json;
use crate::Error;
use crate::cache::Cache;
use crate::key::Digest;
use crate::runs::{RunDiff, diff_recorded, load_all};

/// `sdt runs`.
pub(super) fn runs(json: bool, cache_dir: &Path) -> Result<i32, Error> {
    let cache = Cache::open(cache_dir)?;
    let records = load_all(&cache)?;
    if json {
        let rows: Vec<_> = records
            .iter()
            .map(|r| json!({ "id": r.id, "pipeline": r.pipeline, "pipeline_digest": r.pipeline_digest, "started": r.started, "status": r.status, "totals": r.totals, "seconds": r.seconds, "executor": r.executor, "jobs": r.jobs }))
            .collect();
        print_json(&rows);
        return Ok(0);
    }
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
    Ok(0)
}

/// `sdt diff A B`.
pub(super) fn diff(a: &str, b: &str, json: bool, cache_dir: &Path) -> Result<i32, Error> {
    let cache = Cache::open(cache_dir)?;
    let d = diff_recorded(&cache, a, b)?;
    if json {
        print_json(&d);
    } else {
        print_diff(&d);
    }
    Ok(0)
}

fn print_diff(d: &RunDiff) {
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
    let digest = |x: &Option<Digest>| x.map_or("(none)".to_string(), |d| d.short());
    for (n, o, v) in &d.artifacts {
        println!("  artifact  {n}: {} → {}", digest(o), digest(v));
    }
    let value = |x: Option<f64>| x.map_or("(none)".to_string(), |v| format!("{v:.6}"));
    for m in &d.metrics {
        let delta = match (m.a, m.b) {
            (Some(x), Some(y)) => format!(" ({:+.6})", y - x),
            _ => String::new(),
        };
        println!(
            "  metric    {} {}: {} → {}{delta}",
            m.node,
            m.metric,
            value(m.a),
            value(m.b)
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
}
