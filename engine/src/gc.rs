//! Garbage collection: keep the artifacts that some plan reaches (or that are young), delete
//! the rest.
//!
//! A plan *reaches* an artifact when walking it from its sources through cached artifacts
//! keys a node to that artifact's key ([`crate::explain::resolve`]): exactly what `sdt run`
//! would find cached. Collection holds the cache exclusively ([`Cache::exclusive_for_gc`]), so
//! no run publishes or reads an artifact while the decision is made and carried out.

use std::collections::BTreeSet;
use std::time::{Duration, SystemTime};

use serde::Serialize;

use crate::Error;
use crate::cache::{Cache, dir_size};
use crate::explain::resolve;
use crate::key::Key;
use crate::plan::Plan;

/// What to keep besides what the plans reach, and whether to delete.
#[derive(Debug, Clone, Copy, Default)]
pub struct GcOptions {
    /// Also keep artifacts published less than this long ago (zero: none for their age).
    pub keep_younger_than: Duration,
    /// Only report what would be deleted.
    pub dry_run: bool,
}

/// What a collection kept and deleted.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GcReport {
    /// Artifacts kept (reached by a plan, or young), in key order.
    pub kept: Vec<Key>,
    /// Artifacts deleted (or, in a dry run, that would be), in key order.
    pub deleted: Vec<Key>,
    /// Bytes the deleted artifacts took.
    pub freed_bytes: u64,
    /// Temporary entries removed (crashed writers' leftovers; none in a dry run).
    pub tmp_removed: usize,
    /// Whether nothing was deleted.
    pub dry_run: bool,
}

/// The keys of every artifact in `cache` that one of `plans` reaches.
pub fn reachable<'p>(plans: impl IntoIterator<Item = &'p Plan>, cache: &Cache) -> BTreeSet<Key> {
    let mut keep = BTreeSet::new();
    for plan in plans {
        let r = resolve(plan, cache, &vec![true; plan.nodes.len()]);
        for (k, d) in r.keys.iter().zip(&r.digests) {
            if let (Some(k), Some(_)) = (k, d) {
                keep.insert(*k);
            }
        }
    }
    keep
}

/// Holds the cache exclusively (calling `on_wait` once if a run holds it), keeps what `plans`
/// reach and what is younger than `opts.keep_younger_than`, deletes every other artifact and
/// every temporary entry (unless `opts.dry_run`).
///
/// # Errors
/// The cache cannot be listed, locked, or an artifact cannot be removed.
pub fn collect(
    cache: &Cache,
    plans: &[Plan],
    opts: &GcOptions,
    on_wait: impl FnOnce(),
) -> Result<GcReport, Error> {
    let _lock = cache.exclusive_for_gc(on_wait)?;
    let keep = reachable(plans, cache);
    // A cutoff before the clock's epoch keeps everything: every artifact is younger.
    let cutoff = SystemTime::now().checked_sub(opts.keep_younger_than);
    let young = |dir: &std::path::Path| {
        !opts.keep_younger_than.is_zero()
            && cutoff.is_none_or(|cutoff| {
                std::fs::metadata(dir.join("zarr.json"))
                    .and_then(|m| m.modified())
                    .is_ok_and(|t| t > cutoff)
            })
    };
    let mut report = GcReport {
        kept: Vec::new(),
        deleted: Vec::new(),
        freed_bytes: 0,
        tmp_removed: 0,
        dry_run: opts.dry_run,
    };
    for (k, dir) in cache.artifacts()? {
        if keep.contains(&k) || young(&dir) {
            report.kept.push(k);
            continue;
        }
        report.freed_bytes += dir_size(&dir);
        if !opts.dry_run {
            cache.remove_artifact(&k)?;
        }
        report.deleted.push(k);
    }
    if !opts.dry_run {
        report.tmp_removed = cache.clear_tmp()?;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Registry;
    use crate::schedule::RunReport;
    use crate::testing::{plan_text, register, run_text, sum_pipeline};

    fn pipeline(values: &str) -> String {
        sum_pipeline("gc", values)
    }

    fn registry() -> Registry {
        let mut r = Registry::new();
        register(&mut r);
        r
    }

    fn keys(report: &RunReport) -> BTreeSet<Key> {
        report.nodes.iter().filter_map(|n| n.key).collect()
    }

    fn stored(cache: &Cache) -> BTreeSet<Key> {
        cache
            .artifacts()
            .unwrap()
            .into_iter()
            .map(|(k, _)| k)
            .collect()
    }

    fn opts(dry_run: bool, keep_younger_than: Duration) -> GcOptions {
        GcOptions {
            keep_younger_than,
            dry_run,
        }
    }

    #[test]
    fn keeps_exactly_what_the_plan_reaches() {
        let tmp = tempfile::tempdir().unwrap();
        let r = registry();
        let old = keys(&run_text(
            &pipeline("[1, 2]"),
            &r,
            tmp.path(),
            1,
            false,
            &[],
        ));
        let new = keys(&run_text(
            &pipeline("[1, 3]"),
            &r,
            tmp.path(),
            1,
            false,
            &[],
        ));
        assert_eq!(new.len(), 4);
        assert_eq!(old.intersection(&new).count(), 1, "src[params=0] is shared");
        let cache = Cache::open(tmp.path()).unwrap();
        std::fs::create_dir_all(tmp.path().join("tmp").join("crashed.1.0")).unwrap();
        let plan = plan_text(&pipeline("[1, 3]"), &r);
        let plans = std::slice::from_ref(&plan);
        let no_wait = || panic!("no run holds the cache");

        let dry = collect(&cache, plans, &opts(true, Duration::ZERO), no_wait).unwrap();
        assert_eq!(dry.kept.iter().copied().collect::<BTreeSet<_>>(), new);
        let gone: BTreeSet<Key> = old.difference(&new).copied().collect();
        assert_eq!(dry.deleted.iter().copied().collect::<BTreeSet<_>>(), gone);
        assert!(dry.freed_bytes > 0);
        assert_eq!((dry.tmp_removed, dry.dry_run), (0, true));
        assert_eq!(stored(&cache).len(), 7, "a dry run deletes nothing");

        let day = Duration::from_secs(86_400);
        let young = collect(&cache, plans, &opts(true, day), no_wait).unwrap();
        assert!(young.deleted.is_empty(), "everything is younger than a day");
        assert_eq!(young.kept.len(), 7);

        let done = collect(&cache, plans, &opts(false, Duration::ZERO), no_wait).unwrap();
        assert_eq!(
            (&done.deleted, done.freed_bytes),
            (&dry.deleted, dry.freed_bytes)
        );
        assert_eq!(done.tmp_removed, 1, "the crashed writer's entry");
        assert_eq!(stored(&cache), new);
        let again = run_text(&pipeline("[1, 3]"), &r, tmp.path(), 1, false, &[]);
        assert_eq!(again.cached, 4, "nothing the plan needs was deleted");
    }

    #[test]
    fn nothing_downstream_of_a_missing_artifact_is_reached() {
        let tmp = tempfile::tempdir().unwrap();
        let r = registry();
        let report = run_text(&pipeline("[1, 2]"), &r, tmp.path(), 1, false, &[]);
        let key_of = |id: &str| {
            report
                .nodes
                .iter()
                .find(|n| n.id == id)
                .and_then(|n| n.key)
                .unwrap()
        };
        let cache = Cache::open(tmp.path()).unwrap();
        cache.remove_artifact(&key_of("src[params=1]")).unwrap();
        let plan = plan_text(&pipeline("[1, 2]"), &r);
        let reached = reachable([&plan], &cache);
        let expected: BTreeSet<Key> = [key_of("params"), key_of("src[params=0]")].into();
        assert_eq!(
            reached, expected,
            "`total` cannot be keyed without src[params=1]"
        );
        let done = collect(&cache, &[plan], &GcOptions::default(), || {}).unwrap();
        assert_eq!(done.deleted, [key_of("total")]);
    }
}
