//! `sdt show`: an artifact and its provenance, found by a key (or a unique prefix of one), by a
//! node id or stage name of a given plan, or — with no plan — by a node id or stage name in the
//! cache's node index, which says which pipeline made the node and the last artifact it made.
//!
//! A node id found in the index of one pipeline is that pipeline's node. Found in several, it
//! is ambiguous unless they all name the same artifacts (a shared sweep table, say): then any
//! answer is the same answer.

use std::cmp::Ordering;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::Error;
use crate::artifact::ArtifactReader;
use crate::cache::{Cache, IndexRecord, dir_size};
use crate::explain::resolve;
use crate::key::Key;
use crate::plan::Plan;
use crate::runs::{RunRecord, list_ids};
use crate::session::resolve_targets;

/// An artifact found for `sdt show`.
#[derive(Debug, Clone)]
pub struct Shown {
    /// The artifact (its provenance, attributes and directory).
    pub artifact: ArtifactReader,
    /// Bytes on disk.
    pub size_bytes: u64,
}

impl Shown {
    fn open(dir: &Path) -> Result<Self, Error> {
        Ok(Self {
            artifact: ArtifactReader::open(dir)?,
            size_bytes: dir_size(dir),
        })
    }

    /// Its directory.
    pub fn path(&self) -> &Path {
        self.artifact.dir()
    }
}

/// The pipeline that made a node (or a stage's nodes), from the cache's node index.
#[derive(Debug, Clone, PartialEq)]
pub struct Producer {
    /// The pipeline's name.
    pub pipeline: String,
    /// The index records: the last artifact the pipeline made for each node, in id order
    /// (numbers compared as numbers).
    pub nodes: Vec<IndexRecord>,
}

/// The artifacts `what` names: a key or a unique key prefix (6 or more hex digits) first;
/// otherwise a node id or stage name of `plan`, or, with no plan, of the pipeline that made
/// it ([`producer`]).
///
/// # Errors
/// [`Error::User`]: a key prefix that matches several artifacts; a name that is not in the plan,
/// whose artifact is not in the cache, or that no pipeline (or several) made.
pub fn find(cache: &Cache, what: &str, plan: Option<&Plan>) -> Result<Vec<Shown>, Error> {
    let looks_like_key = what.len() >= 6 && what.chars().all(|c| c.is_ascii_hexdigit());
    if looks_like_key && let Some(dir) = by_key_prefix(cache, what)? {
        return Ok(vec![Shown::open(&dir)?]);
    }
    let keys = match plan {
        Some(plan) => in_plan(plan, cache, what)?,
        None => {
            let p = producer(cache, what)?;
            for r in &p.nodes {
                if !cache.contains(&r.key) {
                    return Err(Error::User(format!(
                        "node {} of pipeline `{}`: its last artifact (key {}) is no longer in {} \
                         (removed by `sdt cache gc`?); `sdt run` makes it again",
                        r.node,
                        p.pipeline,
                        r.key.short(),
                        cache.root().display()
                    )));
                }
            }
            p.nodes.iter().map(|r| r.key).collect()
        }
    };
    keys.iter()
        .map(|k| Shown::open(&cache.artifact_dir(k)))
        .collect()
}

/// The artifact whose key starts with `prefix` (any case), if exactly one does.
///
/// # Errors
/// [`Error::User`] if several do.
pub fn by_key_prefix(cache: &Cache, prefix: &str) -> Result<Option<PathBuf>, Error> {
    let lower = prefix.to_ascii_lowercase();
    let mut dirs: Vec<PathBuf> = cache
        .artifacts()?
        .into_iter()
        .filter(|(k, _)| k.to_hex().starts_with(&lower))
        .map(|(_, p)| p)
        .collect();
    if dirs.len() > 1 {
        return Err(Error::User(format!(
            "key prefix `{prefix}` matches {} artifacts; give more characters",
            dirs.len()
        )));
    }
    Ok(dirs.pop())
}

/// The keys of the artifacts that node id or stage name `what` of `plan` has now.
///
/// # Errors
/// [`Error::User`]: `what` is not in the plan, or a node's artifact is not in the cache (or its
/// key cannot be known because an input is not).
pub fn in_plan(plan: &Plan, cache: &Cache, what: &str) -> Result<Vec<Key>, Error> {
    let nodes = resolve_targets(plan, &[what.to_string()])?;
    let resolved = resolve(plan, cache, &plan.closure(&nodes));
    nodes
        .iter()
        .map(|&n| match (resolved.keys[n], resolved.digests[n]) {
            (Some(k), Some(_)) => Ok(k),
            (Some(k), None) => Err(Error::User(format!(
                "node {} (key {}) has no artifact in {} yet; `sdt run` makes it",
                plan.nodes[n].id,
                k.short(),
                cache.root().display()
            ))),
            (None, _) => Err(Error::User(format!(
                "node {} has no artifact yet: its inputs are not all computed",
                plan.nodes[n].id
            ))),
        })
        .collect()
}

/// The pipeline whose node index has node id `what` (or, if no pipeline has that id, nodes of
/// a stage called `what`).
///
/// # Errors
/// [`Error::User`]: no pipeline made such a node; several did, with different artifacts (the
/// message lists them, with the file each last ran from).
pub fn producer(cache: &Cache, what: &str) -> Result<Producer, Error> {
    let pipelines = cache.indexed_pipelines()?;
    let mut found: Vec<Producer> = pipelines
        .iter()
        .filter_map(|p| {
            cache.read_index(p, what).map(|r| Producer {
                pipeline: p.clone(),
                nodes: vec![r],
            })
        })
        .collect();
    if found.is_empty() {
        for p in &pipelines {
            let mut nodes: Vec<IndexRecord> = cache
                .index_records(p)?
                .into_iter()
                .filter(|r| stage_of(&r.node) == what)
                .collect();
            nodes.sort_by(|a, b| natural_cmp(&a.node, &b.node));
            if !nodes.is_empty() {
                found.push(Producer {
                    pipeline: p.clone(),
                    nodes,
                });
            }
        }
    }
    let keys = |p: &Producer| p.nodes.iter().map(|r| r.key).collect::<Vec<_>>();
    match found.as_slice() {
        [] => Err(Error::User(format!(
            "no pipeline has made a node or stage `{what}` in {} (`sdt run` makes it; \
             `--pipeline FILE` looks it up in a pipeline that has not run)",
            cache.root().display()
        ))),
        [first, rest @ ..] if rest.iter().all(|p| keys(p) == keys(first)) => {
            Ok(found.swap_remove(0))
        }
        many => {
            let last = latest_runs(cache);
            let list: Vec<String> = many
                .iter()
                .map(|p| match last.get(&p.pipeline) {
                    Some(r) => format!(
                        "`{}` (last run {}, from {})",
                        p.pipeline, r.id, r.pipeline_file
                    ),
                    None => format!("`{}`", p.pipeline),
                })
                .collect();
            Err(Error::User(format!(
                "`{what}` is ambiguous: {} pipelines made it in {}: {}; name one with \
                 `--pipeline FILE`",
                many.len(),
                cache.root().display(),
                list.join(", ")
            )))
        }
    }
}

/// The stage name in a node id (`stage` or `stage[axis=i,…]`).
fn stage_of(id: &str) -> &str {
    id.split_once('[').map_or(id, |(stage, _)| stage)
}

/// The latest readable run record of each pipeline, by pipeline name.
fn latest_runs(cache: &Cache) -> BTreeMap<String, RunRecord> {
    let mut out = BTreeMap::new();
    for id in list_ids(cache).unwrap_or_default().iter().rev() {
        if let Ok(r) = RunRecord::load(cache, id) {
            out.entry(r.pipeline.clone()).or_insert(r);
        }
    }
    out
}

/// Orders strings with their digit runs compared as numbers: `s[a=2]` before `s[a=10]`.
fn natural_cmp(a: &str, b: &str) -> Ordering {
    fn chunk(s: &str) -> (&str, &str) {
        let digit = s.as_bytes()[0].is_ascii_digit();
        let end = s
            .find(|c: char| c.is_ascii_digit() != digit)
            .unwrap_or(s.len());
        s.split_at(end)
    }
    let (mut a, mut b) = (a, b);
    loop {
        if a.is_empty() || b.is_empty() {
            return a.len().cmp(&b.len());
        }
        let ((ca, ra), (cb, rb)) = (chunk(a), chunk(b));
        let ord = if ca.as_bytes()[0].is_ascii_digit() && cb.as_bytes()[0].is_ascii_digit() {
            let (x, y) = (ca.trim_start_matches('0'), cb.trim_start_matches('0'));
            x.len().cmp(&y.len()).then(x.cmp(y))
        } else {
            ca.cmp(cb)
        };
        if ord != Ordering::Equal {
            return ord;
        }
        (a, b) = (ra, rb);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Registry;
    use crate::testing::{plan_text, register, run_text, sum_pipeline};

    fn pipeline(name: &str, values: &str, extra: bool) -> String {
        let mut s = sum_pipeline(name, values);
        if extra {
            s.push_str("[stages.extra]\nkind = \"test.map\"\ninputs = { x = \"src\" }\n");
        }
        s
    }

    fn registry() -> Registry {
        let mut r = Registry::new();
        register(&mut r);
        r
    }

    fn nodes(shown: &[Shown]) -> Vec<(String, String)> {
        shown
            .iter()
            .map(|s| {
                let p = s.artifact.provenance();
                (p.pipeline.clone(), p.node.clone())
            })
            .collect()
    }

    #[test]
    fn finds_the_pipeline_that_made_a_node_and_refuses_to_guess() {
        let tmp = tempfile::tempdir().unwrap();
        let r = registry();
        let alpha = pipeline("alpha", "[1, 2]", false);
        let beta = pipeline("beta", "[1, 5]", true);
        run_text(&alpha, &r, tmp.path(), 1, false, &[]);
        let b = run_text(&beta, &r, tmp.path(), 1, false, &[]);
        let cache = Cache::open(tmp.path()).unwrap();
        assert_eq!(cache.indexed_pipelines().unwrap(), ["alpha", "beta"]);

        let p = producer(&cache, "extra[params=1]").unwrap();
        assert_eq!(p.pipeline, "beta");
        let shown = find(&cache, "extra", None).unwrap();
        assert_eq!(
            nodes(&shown),
            [
                ("beta".into(), "extra[params=0]".into()),
                ("beta".into(), "extra[params=1]".into())
            ],
            "a stage name: every node, in order"
        );
        let key = b
            .nodes
            .iter()
            .find(|n| n.id == "total")
            .unwrap()
            .key
            .unwrap();
        assert!(shown[0].size_bytes > 0);

        let e = find(&cache, "total", None).unwrap_err();
        let m = e.to_string();
        assert_eq!(e.exit_code(), 2);
        assert!(
            m.contains("ambiguous") && m.contains("`alpha`") && m.contains("`beta`"),
            "{m}"
        );
        let beta_plan = plan_text(&beta, &r);
        let shown = find(&cache, "total", Some(&beta_plan)).unwrap();
        assert_eq!(shown[0].artifact.provenance().key, key);
        let shown = find(&cache, &key.to_hex()[..10], None).unwrap();
        assert_eq!(nodes(&shown), [("beta".into(), "total".into())]);

        // Same parameters, seed and inputs in both pipelines: one artifact, so one answer.
        let shared = find(&cache, "src[params=0]", None).unwrap();
        assert_eq!(shared.len(), 1);

        let e = find(&cache, "nope", None).unwrap_err();
        assert!(e.to_string().contains("no pipeline has made"), "{e}");

        cache.remove_artifact(&p.nodes[0].key).unwrap();
        let e = find(&cache, "extra[params=1]", None).unwrap_err();
        assert!(e.to_string().contains("is no longer in"), "{e}");
    }

    #[test]
    fn natural_order_compares_numbers_as_numbers() {
        let mut ids = vec!["s[a=10]", "s[a=2]", "s[a=1,b=3]", "s[a=1,b=12]", "s"];
        ids.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(ids, ["s", "s[a=1,b=3]", "s[a=1,b=12]", "s[a=2]", "s[a=10]"]);
        assert_eq!(natural_cmp("x007", "x7"), Ordering::Equal);
    }

    #[test]
    fn stage_names_come_from_node_ids() {
        assert_eq!(stage_of("simulate[params=3]"), "simulate");
        assert_eq!(stage_of("total"), "total");
    }
}
