//! `sdt show`: an artifact found by [`crate::show::find`], with its provenance.

use std::path::Path;

use serde_json::json;

use super::output::{plan_of, print_json};
use crate::cache::Cache;
use crate::show::{Shown, find};
use crate::{Error, Registry};

/// `sdt show`.
pub(super) fn show(
    what: &str,
    pipeline: Option<&Path>,
    json: bool,
    cache_dir: &Path,
    registry: &Registry,
) -> Result<i32, Error> {
    let cache = Cache::open(cache_dir)?;
    let plan = pipeline.map(|p| plan_of(Some(p), registry)).transpose()?;
    let found = find(&cache, what, plan.as_ref())?;
    if json {
        let all: Vec<_> = found
            .iter()
            .map(|s| json!({ "path": s.path(), "size_bytes": s.size_bytes, "provenance": s.artifact.provenance(), "attributes": s.artifact.attrs() }))
            .collect();
        if all.len() == 1 {
            print_json(&all[0]);
        } else {
            print_json(&all);
        }
        return Ok(0);
    }
    for s in &found {
        print_text(s);
    }
    Ok(0)
}

fn print_text(s: &Shown) {
    let p = s.artifact.provenance();
    println!("{}", p.node);
    println!("  path      {}", s.path().display());
    println!(
        "  kind      {} (version {}, schema {})",
        p.recipe.kind, p.recipe.version, p.recipe.schema
    );
    println!("  key       {}", p.key);
    println!("  digest    {}", p.digest);
    println!("  pipeline  {}", p.pipeline);
    println!(
        "  made      {} on {} in {:.3} s with {} threads (sdt {})",
        p.finished, p.host, p.wall_seconds, p.threads, p.sdt_version
    );
    println!("  size      {} bytes", s.size_bytes);
    println!(
        "  params    {}",
        serde_json::to_string(&p.recipe.params).expect("json")
    );
    if let Some(seed) = p.recipe.seed {
        println!("  seed      {seed}");
    }
    for (slot, ins) in &p.recipe.inputs {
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
    for (k, v) in s.artifact.attrs() {
        let mut text = serde_json::to_string(v).expect("json");
        if text.len() > 100 {
            // Cut at a character boundary: attributes may hold any text.
            let mut end = 97;
            while !text.is_char_boundary(end) {
                end -= 1;
            }
            text.truncate(end);
            text.push_str("...");
        }
        println!("  attr      {k} = {text}");
    }
}
