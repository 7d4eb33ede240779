//! Links to the artifacts: every node's artifact directory in the cache, the files an evaluation
//! attached (its figures), and small copies beside the page (each evaluation's metrics).

use std::fmt::Write as _;

use super::html::{Cell, Table, bytes, esc};
use super::{Context, Section};
use crate::Error;
use crate::schema;
use crate::schema::evaluation::{Evaluation, METRICS_FILE};

/// Files up to this size are copied beside the page; larger ones are linked in the cache.
const COPY_LIMIT: u64 = 2 << 20;
/// Node links listed per stage before the rest are folded away.
const SHOWN: usize = 6;

/// The section.
pub struct Artifacts;

impl Section for Artifacts {
    fn id(&self) -> &'static str {
        "artifacts"
    }

    fn title(&self) -> &'static str {
        "Artifacts"
    }

    fn render(&self, cx: &mut Context<'_>) -> Result<Option<String>, Error> {
        let mut h = String::from(
            "<p>Every artifact is a Zarr v3 group in the cache, named by its key; the links open \
             its directory (<code>zarr.json</code> holds its attributes and provenance). \
             <code>sdt show NODE</code> prints the same from the command line.</p>\n",
        );
        let mut t = Table::new().class("compact").labels([
            "stage",
            "kind",
            "artifact type",
            "cached",
            "artifacts",
        ]);
        for st in &cx.plan.stages {
            let nodes: Vec<usize> = (st.first..st.first + st.count).collect();
            let cached: Vec<usize> = nodes
                .iter()
                .copied()
                .filter(|&n| cx.artifacts[n].is_some())
                .collect();
            let links: Vec<String> = cached
                .iter()
                .map(|&n| cx.artifact_link(n, &cx.plan.nodes[n].id))
                .collect();
            let shown = if links.len() > SHOWN {
                format!(
                    "{} <details><summary>{} more</summary>{}</details>",
                    links[..SHOWN].join(" "),
                    links.len() - SHOWN,
                    links[SHOWN..].join(" ")
                )
            } else {
                links.join(" ")
            };
            let ty = cx.plan.nodes[st.first].output.to_string();
            t.row([
                Cell::html(format!("<code>{}</code>", esc(&st.name))),
                Cell::text(st.kind.kind()),
                Cell::text(ty),
                Cell::right(format!("{} / {}", cached.len(), nodes.len())),
                Cell::html(shown),
            ]);
        }
        h.push_str(&t.render());
        h.push_str(&evaluation_files(cx)?);
        Ok(Some(h))
    }
}

/// An evaluation's node, its metrics file and its figures (label, path).
type EvalFiles = (usize, std::path::PathBuf, Vec<(String, std::path::PathBuf)>);

/// Each evaluation's metrics file (copied when small) and its figures (linked).
fn evaluation_files(cx: &mut Context<'_>) -> Result<String, Error> {
    let evals: Vec<EvalFiles> = cx
        .of_type(schema::evaluation::TYPE)
        .into_iter()
        .map(|(n, a)| {
            let ev = Evaluation::open(a)?;
            let figures = ev
                .attrs
                .cases
                .iter()
                .flat_map(|c| c.figures.iter().map(|f| (c.id.clone(), f.clone())))
                .map(|(id, f)| (format!("{id}: {f}"), ev.file_path(&f)))
                .collect();
            Ok((n, ev.file_path(METRICS_FILE), figures))
        })
        .collect::<Result<_, Error>>()?;
    let mut h = String::new();
    for (n, metrics, figures) in evals {
        let id = cx.plan.nodes[n].id.clone();
        let size = std::fs::metadata(&metrics).map(|m| m.len()).unwrap_or(0);
        let link = if size > 0 && size <= COPY_LIMIT {
            let name = format!("data/{}-{METRICS_FILE}", super::file_name(&id));
            let data = std::fs::read(&metrics).map_err(|e| Error::Io {
                context: format!("reading {}", metrics.display()),
                source: e,
            })?;
            cx.write_file(&name, &data)?;
            format!(
                "<a href=\"{name}\"><code>{name}</code></a> ({}, a copy)",
                bytes(size)
            )
        } else {
            match cx.cache_href(&metrics) {
                Some(href) => format!(
                    "<a href=\"{href}\"><code>{METRICS_FILE}</code></a> ({})",
                    bytes(size)
                ),
                None => format!("<code>{}</code>", esc(&metrics.display().to_string())),
            }
        };
        let _ = write!(
            h,
            "<h3>Files of <code>{}</code></h3>\n<p>Every number of the evaluation: {link}.</p>\n",
            esc(&id)
        );
        let items: Vec<String> = figures
            .iter()
            .filter_map(|(label, p)| {
                cx.cache_href(p)
                    .map(|href| format!("<li><a href=\"{href}\">{}</a></li>", esc(label)))
            })
            .collect();
        if !items.is_empty() {
            let _ = writeln!(
                h,
                "<details><summary>The evaluation's own {} figures (PNG, in the cache)</summary><ul>{}</ul></details>",
                items.len(),
                items.join("")
            );
        }
    }
    Ok(h)
}
