//! `sdt plan`: what a run would do, and why each node would run.

use serde::Serialize;
use serde_json::Value as Json;

use crate::cache::Cache;
use crate::key::{Digest, Key};
use crate::plan::{NodeIdx, Plan};

/// One node resolved in parallel: index, key and digest (when known), its plan entry.
type NodeResolution = (usize, Option<Key>, Option<Digest>, Option<PlannedNode>);

/// One node of a dry run.
#[derive(Debug, Clone, Serialize)]
pub struct PlannedNode {
    /// Node id.
    pub id: String,
    /// Stage kind.
    pub kind: String,
    /// Its key, if its inputs' digests are known now.
    pub key: Option<Key>,
    /// Whether its artifact is in the cache.
    pub cached: bool,
    /// Why it would run (`None` if cached).
    pub reason: Option<String>,
}

/// A dry run: every node in scope, keyed where its inputs are cached, with why it would run.
#[derive(Debug, Clone)]
pub struct DryRun {
    /// Which nodes are in scope (the targets' closure, or every node).
    pub scope: Vec<bool>,
    /// The nodes in scope, stage by stage in plan order.
    pub nodes: Vec<PlannedNode>,
}

impl DryRun {
    /// Nodes whose artifacts are in the cache.
    pub fn cached(&self) -> usize {
        self.nodes.iter().filter(|n| n.cached).count()
    }
    /// Nodes that would run.
    pub fn would_run(&self) -> usize {
        self.nodes.len() - self.cached()
    }
}

/// What a run of `targets` (every node if empty) would do: [`explain`] over their closure.
pub fn dry_run(plan: &Plan, cache: &Cache, targets: &[NodeIdx]) -> DryRun {
    let scope = if targets.is_empty() {
        vec![true; plan.nodes.len()]
    } else {
        plan.closure(targets)
    };
    let nodes = explain(plan, cache, &scope);
    DryRun { scope, nodes }
}

/// Keys and digests known without running anything.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// Per node: its key, if its inputs' digests are known.
    pub keys: Vec<Option<Key>>,
    /// Per node: its artifact's digest, if it is cached.
    pub digests: Vec<Option<Digest>>,
}

/// Walks the nodes in `scope` stage by stage (the nodes of one stage are independent, so they are
/// keyed in parallel), keying each whose inputs are cached.
pub fn resolve(plan: &Plan, cache: &Cache, scope: &[bool]) -> Resolved {
    let (keys, digests, _) = walk(plan, cache, scope, false);
    Resolved { keys, digests }
}

/// Resolves every key that can be known without running anything and explains each node.
pub fn explain(plan: &Plan, cache: &Cache, scope: &[bool]) -> Vec<PlannedNode> {
    walk(plan, cache, scope, true).2
}

type Walk = (Vec<Option<Key>>, Vec<Option<Digest>>, Vec<PlannedNode>);

fn walk(plan: &Plan, cache: &Cache, scope: &[bool], reasons: bool) -> Walk {
    use rayon::prelude::*;
    let n = plan.nodes.len();
    let mut keys: Vec<Option<Key>> = vec![None; n];
    let mut digests: Vec<Option<Digest>> = vec![None; n];
    let mut out = Vec::new();
    for stage in &plan.stages {
        let range = stage.first..stage.first + stage.count;
        let kind = stage.kind.kind().to_string();
        let results: Vec<NodeResolution> = range
            .into_par_iter()
            .filter(|&i| scope[i])
            .map(|i| {
                let node = &plan.nodes[i];
                let Some(inputs) = plan.input_digests(i, &digests) else {
                    let explained = reasons.then(|| {
                        let waits: Vec<&str> = node.inputs.iter().flat_map(|(_, u)| u.iter()).filter(|&&u| digests[u].is_none()).map(|&u| plan.nodes[u].id.as_str()).collect();
                        let first = waits.first().copied().unwrap_or("?");
                        let more = if waits.len() > 1 { format!(" and {} more", waits.len() - 1) } else { String::new() };
                        PlannedNode { id: node.id.clone(), kind: kind.clone(), key: None, cached: false, reason: Some(format!("its input {first}{more} will be (re)computed first; its key depends on the result")) }
                    });
                    return (i, None, None, explained);
                };
                let key = plan.key(i, &inputs);
                let digest = cache.digest_of(&key);
                let explained = reasons.then(|| {
                    let reason = if digest.is_some() { None } else { Some(why(plan, cache, i, &key, &inputs)) };
                    PlannedNode { id: node.id.clone(), kind: kind.clone(), key: Some(key), cached: digest.is_some(), reason }
                });
                (i, Some(key), digest, explained)
            })
            .collect();
        for (i, k, d, p) in results {
            keys[i] = k;
            digests[i] = d;
            out.extend(p);
        }
    }
    (keys, digests, out)
}

fn why(
    plan: &Plan,
    cache: &Cache,
    i: NodeIdx,
    key: &Key,
    inputs: &[(String, Vec<Digest>)],
) -> String {
    let node = &plan.nodes[i];
    let kind = &plan.stage_of(i).kind;
    let Some(rec) = cache.read_index(&plan.spec.name, &node.id) else {
        return "never run".into();
    };
    if rec.key == *key {
        return "its artifact is no longer in the cache (removed by `sdt cache gc`?)".into();
    }
    let mut reasons = Vec::new();
    if rec.recipe.kind != kind.kind() {
        reasons.push(format!(
            "kind changed from `{}` to `{}`",
            rec.recipe.kind,
            kind.kind()
        ));
    }
    let version = kind.version_for(&node.params);
    if rec.recipe.version != version {
        reasons.push(format!(
            "`{}` implementation version changed {} → {version}",
            kind.kind(),
            rec.recipe.version,
        ));
    }
    if rec.recipe.schema != kind.schema() {
        reasons.push(format!(
            "artifact schema changed {} → {}",
            rec.recipe.schema,
            kind.schema()
        ));
    }
    let mut changed = Vec::new();
    diff_json("", &rec.recipe.params, &node.params, &mut changed);
    for (p, old, new) in changed.iter().take(8) {
        reasons.push(format!("parameter `{p}` changed {old} → {new}"));
    }
    if changed.len() > 8 {
        reasons.push(format!("and {} more parameters changed", changed.len() - 8));
    }
    let seed_now = kind.seeded().then_some(node.seed);
    // Seeds derive from sweep point values, so a changed point explains a changed seed.
    if rec.recipe.seed != seed_now && changed.is_empty() {
        reasons.push("its seed changed".into());
    }
    for (slot, digests) in inputs {
        let old = rec.recipe.inputs.get(slot);
        let ups = &node.inputs.iter().find(|(s, _)| s == slot).expect("slot").1;
        match old {
            None => reasons.push(format!("input `{slot}` is new")),
            Some(old) if old.len() != digests.len() => reasons.push(format!(
                "input `{slot}` now binds {} artifacts instead of {}",
                digests.len(),
                old.len()
            )),
            Some(old) => {
                let diffs: Vec<String> = old
                    .iter()
                    .zip(digests)
                    .zip(ups.iter())
                    .filter(|((o, d), _)| o.digest != **d)
                    .map(|((o, d), &u)| {
                        format!(
                            "{} ({} → {})",
                            plan.nodes[u].id,
                            o.digest.short(),
                            d.short()
                        )
                    })
                    .collect();
                if !diffs.is_empty() {
                    let more = if diffs.len() > 3 {
                        format!(" and {} more", diffs.len() - 3)
                    } else {
                        String::new()
                    };
                    reasons.push(format!(
                        "input `{slot}` changed: {}{more}",
                        diffs.into_iter().take(3).collect::<Vec<_>>().join(", ")
                    ));
                }
            }
        }
    }
    for slot in rec.recipe.inputs.keys() {
        if !inputs.iter().any(|(s, _)| s == slot) {
            reasons.push(format!("input `{slot}` was removed"));
        }
    }
    if reasons.is_empty() {
        // Same parameters and inputs, different key: the key recipe itself changed.
        reasons.push("the key recipe changed (a different sdt version)".into());
    }
    reasons.join("; ")
}

/// Leaf-level differences between two JSON values: (dotted path, old, new).
pub fn diff_json(prefix: &str, old: &Json, new: &Json, out: &mut Vec<(String, String, String)>) {
    match (old, new) {
        (Json::Object(a), Json::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                match (a.get(k), b.get(k)) {
                    (Some(x), Some(y)) => diff_json(&p, x, y, out),
                    (Some(x), None) => out.push((p, x.to_string(), "(unset)".into())),
                    (None, Some(y)) => out.push((p, "(unset)".into(), y.to_string())),
                    (None, None) => {}
                }
            }
        }
        (Json::Array(a), Json::Array(b)) if a.len() == b.len() => {
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                let p = if prefix.is_empty() {
                    i.to_string()
                } else {
                    format!("{prefix}.{i}")
                };
                diff_json(&p, x, y, out);
            }
        }
        (a, b) if a != b => out.push((prefix.to_string(), a.to_string(), b.to_string())),
        _ => {}
    }
}
