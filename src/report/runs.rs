//! The last run of the pipeline, from the cache's run records: every node's status, key and time,
//! and why each node that ran had to run (against the run before it); and what a run would do
//! now.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::html::{Cell, Table, duration, esc};
use super::{Context, Section};
use crate::Error;
use crate::exec::Status;
use crate::explain::{diff_json, explain};
use crate::plan::Plan;
use crate::runs::{RunNode, RunRecord, list_ids};

/// The section.
pub struct LastRun;

fn status_name(s: Status) -> &'static str {
    match s {
        Status::Ran => "ran",
        Status::Cached => "cached",
        Status::Failed => "failed",
        Status::Skipped => "skipped",
    }
}

/// The latest recorded run of `plan`'s pipeline (or the run `wanted` names) and the run of the
/// same pipeline before it.
fn records(
    cx: &Context<'_>,
    wanted: Option<&str>,
) -> Result<(Option<RunRecord>, Option<RunRecord>), Error> {
    let name = &cx.plan.spec.name;
    let ids = list_ids(cx.cache)?;
    let mut of_pipeline: Vec<RunRecord> = Vec::new();
    let chosen = match wanted {
        Some(w) => Some(RunRecord::load(cx.cache, w)?),
        None => None,
    };
    for id in ids.iter().rev() {
        if let Some(c) = &chosen
            && id >= &c.id
        {
            continue;
        }
        let Ok(r) = RunRecord::load(cx.cache, id) else {
            continue;
        };
        if &r.pipeline == name {
            of_pipeline.push(r);
            if of_pipeline.len() == 2 - usize::from(chosen.is_some()) {
                break;
            }
        }
    }
    let mut it = of_pipeline.into_iter();
    Ok(match chosen {
        Some(c) => (Some(c), it.next()),
        None => (it.next(), it.next()),
    })
}

/// Why node `node` ran in `run`, from what the run before it recorded.
pub fn why_ran(
    plan: &Plan,
    node: &RunNode,
    run: &RunRecord,
    previous: Option<&RunRecord>,
) -> String {
    let Some(prev) = previous else {
        return "no earlier run of this pipeline is recorded".into();
    };
    let Some(p) = prev.nodes.iter().find(|n| n.id == node.id) else {
        return "new since the previous run".into();
    };
    if p.status == Status::Failed {
        return "it failed in the previous run".into();
    }
    if p.key.is_some() && p.key == node.key {
        return "same key as before: its artifact was no longer in the cache".into();
    }
    let mut reasons = Vec::new();
    let mut changed = Vec::new();
    diff_json("", &p.params, &node.params, &mut changed);
    for (param, old, new) in changed.iter().take(3) {
        reasons.push(format!("parameter {param} changed {old} → {new}"));
    }
    if changed.len() > 3 {
        reasons.push(format!("and {} more parameters", changed.len() - 3));
    }
    if let Some(n) = plan.node_by_id(&node.id) {
        let digest_in =
            |r: &RunRecord, id: &str| r.nodes.iter().find(|x| x.id == id).and_then(|x| x.digest);
        let mut inputs: Vec<String> = Vec::new();
        for (_, ups) in &plan.nodes[n].inputs {
            for &u in ups {
                let id = &plan.nodes[u].id;
                let (a, b) = (digest_in(prev, id), digest_in(run, id));
                if a != b {
                    inputs.push(match (a, b) {
                        (Some(a), Some(b)) => format!("{id} ({} → {})", a.short(), b.short()),
                        _ => id.clone(),
                    });
                }
            }
        }
        if !inputs.is_empty() {
            let more = if inputs.len() > 2 {
                format!(" and {} more", inputs.len() - 2)
            } else {
                String::new()
            };
            reasons.push(format!(
                "input {} changed{more}",
                inputs.into_iter().take(2).collect::<Vec<_>>().join(", ")
            ));
        }
    }
    if reasons.is_empty() {
        "its kind's version or the key recipe changed".into()
    } else {
        reasons.join("; ")
    }
}

impl Section for LastRun {
    fn id(&self) -> &'static str {
        "run"
    }

    fn title(&self) -> &'static str {
        "Last run"
    }

    fn render(&self, cx: &mut Context<'_>) -> Result<Option<String>, Error> {
        let (run, previous) = records(cx, cx.options.run.as_deref())?;
        let mut h = String::new();
        match &run {
            None => h.push_str(&format!(
                "<p>No run of pipeline <code>{}</code> is recorded in <code>{}</code>. The \
                 state of the cache now:</p>\n",
                esc(&cx.plan.spec.name),
                esc(&cx.cache.runs_dir().display().to_string())
            )),
            Some(r) => {
                cx.run = Some(r.id.clone());
                let t = &r.totals;
                let summary = format!(
                    "<code>{}</code>: <b>{}</b> · {} ran, {} cached, {} failed, {} skipped · {} \
                     wall time · {} executor, {} jobs · started {} on {}",
                    esc(&r.id),
                    esc(r.status.as_str()),
                    t.ran,
                    t.cached,
                    t.failed,
                    t.skipped,
                    duration(r.seconds),
                    esc(&r.executor),
                    r.jobs,
                    esc(&r.started),
                    esc(&r.host)
                );
                cx.facts.push(("Last run".into(), summary.clone()));
                let _ = writeln!(h, "<p>Run {summary}.</p>");
                if r.pipeline_digest != cx.plan.spec.digest {
                    h.push_str(
                        "<p class=\"warning\">The pipeline file has changed since this run: the \
                         run's nodes below are as they were then.</p>\n",
                    );
                }
                let json = serde_json::to_vec_pretty(r).unwrap_or_default();
                let file = format!("data/run-{}.json", super::file_name(&r.id));
                cx.write_file(&file, &json)?;
                h.push_str(&stage_table(cx.plan, r, previous.as_ref()).render());
                h.push_str(&node_details(cx, r, previous.as_ref()));
                let _ = writeln!(
                    h,
                    "<p>The run record: <a href=\"{file}\"><code>{file}</code></a> (a copy of \
                     <code>runs/{}.json</code> in the cache).</p>",
                    esc(&r.id)
                );
                h.push_str("<p>What a run would do now:</p>\n");
            }
        }
        h.push_str(&now(cx));
        Ok(Some(h))
    }
}

/// One row per stage: its nodes' statuses, their time, and why the nodes that ran did.
fn stage_table(plan: &Plan, run: &RunRecord, previous: Option<&RunRecord>) -> Table {
    let mut t = Table::new()
        .caption(
            "<b>Stages in the run</b>: how many of each stage's nodes ran, were found cached, \
             failed or were skipped, the time its nodes ran (summed), and why the nodes that ran \
             had to (compared with the run before).",
        )
        .labels([
            "stage",
            "kind",
            "ran",
            "cached",
            "failed",
            "skipped",
            "time",
            "why it ran",
        ]);
    let by_id: BTreeMap<&str, &RunNode> = run.nodes.iter().map(|n| (n.id.as_str(), n)).collect();
    for st in &plan.stages {
        let nodes: Vec<&RunNode> = (st.first..st.first + st.count)
            .filter_map(|i| by_id.get(plan.nodes[i].id.as_str()).copied())
            .collect();
        if nodes.is_empty() {
            continue;
        }
        let count = |s: Status| nodes.iter().filter(|n| n.status == s).count();
        let ran: Vec<&&RunNode> = nodes.iter().filter(|n| n.status == Status::Ran).collect();
        let mut why: Vec<String> = Vec::new();
        for n in &ran {
            let w = why_ran(plan, n, run, previous);
            if !why.contains(&w) {
                why.push(w);
            }
        }
        let why = match why.len() {
            0 => String::new(),
            1 => why.remove(0),
            k => format!("{} (and {} other reasons)", why[0], k - 1),
        };
        let cell = |k: usize, class: &'static str| {
            if k == 0 {
                Cell::right("·").class("dim")
            } else {
                Cell::right(k.to_string()).class(class)
            }
        };
        t.row([
            Cell::html(format!("<code>{}</code>", esc(&st.name))),
            Cell::text(st.kind.kind()),
            cell(count(Status::Ran), ""),
            cell(count(Status::Cached), ""),
            cell(count(Status::Failed), "bad"),
            cell(count(Status::Skipped), ""),
            Cell::right(duration(nodes.iter().map(|n| n.seconds).sum())),
            Cell::text(why),
        ]);
    }
    t
}

/// Every node of the run, folded away.
fn node_details(cx: &Context<'_>, run: &RunRecord, previous: Option<&RunRecord>) -> String {
    let mut t = Table::new().class("compact").labels([
        "node",
        "status",
        "key",
        "digest",
        "time",
        "why it ran / error",
    ]);
    for n in &run.nodes {
        let idx = cx.plan.node_by_id(&n.id);
        let label = match idx {
            Some(i) => cx.artifact_link(i, &n.id),
            None => format!("<code>{}</code>", esc(&n.id)),
        };
        let why = match n.status {
            Status::Ran => why_ran(cx.plan, n, run, previous),
            Status::Failed | Status::Skipped => n.error.clone().unwrap_or_default(),
            Status::Cached => String::new(),
        };
        let s = status_name(n.status);
        t.row([
            Cell::html(label),
            Cell::html(format!("<span class=\"status {s}\">{s}</span>")),
            Cell::html(
                n.key
                    .map_or(String::new(), |k| format!("<code>{}</code>", k.short())),
            ),
            Cell::html(
                n.digest
                    .map_or(String::new(), |d| format!("<code>{}</code>", d.short())),
            ),
            Cell::right(duration(n.seconds)),
            Cell::text(why),
        ]);
    }
    format!(
        "<details><summary>All {} nodes of the run</summary>{}</details>\n",
        run.nodes.len(),
        t.render()
    )
}

/// What a run would do now: everything cached, or which nodes would run and why.
fn now(cx: &Context<'_>) -> String {
    let all = vec![true; cx.plan.nodes.len()];
    let planned = explain(cx.plan, cx.cache, &all);
    let would: Vec<_> = planned.iter().filter(|p| !p.cached).collect();
    if would.is_empty() {
        return format!(
            "<p>All {} nodes are cached: a run now would compute nothing.</p>\n",
            planned.len()
        );
    }
    let mut t = Table::new()
        .class("compact")
        .labels(["node", "kind", "why it would run"]);
    for p in &would {
        t.row([
            Cell::html(format!("<code>{}</code>", esc(&p.id))),
            Cell::text(&p.kind),
            Cell::text(p.reason.clone().unwrap_or_default()),
        ]);
    }
    format!(
        "<p>{} of {} nodes would run now.</p><details><summary>Which, and why</summary>{}</details>\n",
        would.len(),
        planned.len(),
        t.render()
    )
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;
    use crate::key::{Digest, Key};

    fn node(id: &str, key: u8, digest: u8, params: serde_json::Value) -> RunNode {
        RunNode {
            id: id.into(),
            kind: "k".into(),
            key: Some(Key::from_bytes([key; 32])),
            digest: Some(Digest::from_bytes([digest; 32])),
            status: Status::Ran,
            seconds: 1.0,
            params,
            error: None,
        }
    }

    fn record(id: &str, nodes: Vec<RunNode>) -> RunRecord {
        RunRecord {
            id: id.into(),
            pipeline: "quick".into(),
            pipeline_file: "q.toml".into(),
            pipeline_digest: Digest::from_bytes([0; 32]),
            started: String::new(),
            finished: None,
            status: crate::runs::RunStatus::Ok,
            executor: "local".into(),
            jobs: 1,
            targets: Vec::new(),
            host: String::new(),
            sdt_version: String::new(),
            totals: Default::default(),
            seconds: 0.0,
            nodes,
            metrics: Default::default(),
        }
    }

    #[test]
    fn why_a_node_ran_is_found_against_the_run_before() {
        let plan =
            crate::Plan::build(crate::pipelines::quick(), &crate::registry::standard()).unwrap();
        let sim = "simulate[params=0]";
        let lift = "lift[params=0]";
        let prev = record(
            "a",
            vec![
                node(sim, 1, 1, json!({})),
                node(lift, 2, 2, json!({ "size": 32 })),
            ],
        );
        // Its input's digest changed.
        let now = record(
            "b",
            vec![
                node(sim, 3, 9, json!({})),
                node(lift, 4, 5, json!({ "size": 32 })),
            ],
        );
        let w = why_ran(&plan, &now.nodes[1], &now, Some(&prev));
        assert!(
            w.starts_with(&format!("input {sim} (0101"))
                && w.contains(&Digest::from_bytes([9; 32]).short()),
            "{w}"
        );
        // Its parameter changed.
        let now = record(
            "b",
            vec![
                node(sim, 1, 1, json!({})),
                node(lift, 4, 5, json!({ "size": 64 })),
            ],
        );
        assert_eq!(
            why_ran(&plan, &now.nodes[1], &now, Some(&prev)),
            "parameter size changed 32 → 64"
        );
        // Same key: its artifact was gone.
        let now = record("b", vec![node(lift, 2, 2, json!({ "size": 32 }))]);
        assert!(why_ran(&plan, &now.nodes[0], &now, Some(&prev)).starts_with("same key"));
        // New, or nothing to compare with.
        let other = record("b", vec![node("split", 7, 7, json!({}))]);
        assert_eq!(
            why_ran(&plan, &other.nodes[0], &other, Some(&prev)),
            "new since the previous run"
        );
        assert!(why_ran(&plan, &other.nodes[0], &other, None).starts_with("no earlier run"));
    }
}
