//! `sdt report`: a static web page of a pipeline and what its cached artifacts say, for a person
//! to read rather than JSON.
//!
//! ```text
//! DIR/
//!   index.html        the page: inline CSS, no script, nothing fetched from the network
//!   figures/*.svg     every figure (sdt-plot SVGs; raster data embedded as PNG)
//!   data/*.json       small files copied beside it: each evaluation's metrics, the run record
//! ```
//! Links to artifacts are relative paths into the cache (`../cache/artifacts/ab/abcd…`), so the
//! page works from `file://` while the cache stays where it is.
//!
//! ```no_run
//! let plan = sdt::Plan::build(sdt::pipelines::quick(), &sdt::registry::standard()).unwrap();
//! let cache = sdt::cache::Cache::open("cache".as_ref())?;
//! let summary = sdt::report::write(&plan, &cache, "report".as_ref(), &Default::default())?;
//! println!("{} ({} figures)", summary.index.display(), summary.figures);
//! for h in &summary.headlines {
//!     println!("{}: {} ({})", h.label, h.value, h.detail);
//! }
//! # Ok::<(), sdt::Error>(())
//! ```
//!
//! ## Sections
//! Each section is a [`Section`]: it looks in the plan for the artifact types it shows and
//! renders HTML, or nothing when the pipeline has none of them (a dataset-only pipeline has no
//! results section; a pipeline with several `evaluate` nodes gets a view-sparsity curve). The
//! list is [`sections`]; adding one is a type with three methods and a line there. In page
//! order: summary (headline numbers; [`headlines`]), reconstruction ([`reconstruction`]),
//! physical inference from `infer` artifacts ([`inference`]), training, dataset and split
//! ([`dataset`]), the pipeline graph ([`graph`]), the last run ([`runs`]) and the artifacts
//! ([`artifacts`]).
//!
//! ## Design
//! - **Typed reads only.** Artifacts are read through [`crate::schema`]'s readers; nothing here
//!   knows an attribute's name. Evaluation numbers come from `sdt_field::EvaluationMetrics`
//!   read back from the artifact's metrics file.
//! - **What is cached is shown.** Nodes without an artifact are left out (and counted); a report
//!   of a partly run pipeline shows what exists. Nothing is computed but the figures.
//! - **Failures are visible, not fatal.** A section or figure that cannot be made shows its error
//!   in the page and in [`ReportSummary::warnings`], and the rest of the report is written.
//! - **Static and self-contained.** Plain HTML and CSS (system fonts, no web fonts, no script):
//!   it opens from `file://` in any browser and prints. The page is written beside `DIR` and
//!   renamed into place, replacing an earlier report but never a directory that is not one.

pub mod artifacts;
pub mod dataset;
pub mod graph;
pub mod html;
pub mod inference;
pub mod reconstruction;
pub mod runs;
pub mod summary;
pub mod training;

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::Error;
use crate::artifact::ArtifactReader;
use crate::cache::Cache;
use crate::explain::resolve;
use crate::key::{Digest, Key};
use crate::plan::{NodeIdx, Plan};
use crate::stage::ArtifactType;
use html::esc;

/// The marker that tells a report directory from any other (in `index.html`'s head).
const GENERATOR: &str = r#"<meta name="generator" content="sdt report">"#;

/// What to report.
#[derive(Debug, Clone, Default)]
pub struct ReportOptions {
    /// The run whose nodes the page lists: an id, a unique prefix of one, `latest` or
    /// `previous` (default: the latest run of this pipeline).
    pub run: Option<String>,
    /// The page's title (default: the pipeline's name and description).
    pub title: Option<String>,
}

/// One headline number: what `sdt run` prints at its end and the report's summary shows first.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Headline {
    /// What it is (`held-out volume PSNR`).
    pub label: String,
    /// The value with its unit (`31.2 dB`).
    pub value: String,
    /// What it is compared with, or how it was measured.
    pub detail: String,
    /// The node it comes from.
    pub node: Option<String>,
}

/// What a report wrote.
#[derive(Debug, Clone, Serialize)]
pub struct ReportSummary {
    /// The report directory.
    pub out: PathBuf,
    /// Its page, `out/index.html`.
    pub index: PathBuf,
    /// The sections written, by anchor id, in page order.
    pub sections: Vec<String>,
    /// Figures written.
    pub figures: usize,
    /// Files written.
    pub files: usize,
    /// Bytes written.
    pub bytes: u64,
    /// The run whose nodes it lists, if any run of the pipeline is recorded.
    pub run: Option<String>,
    /// Nodes of the plan without an artifact in the cache (not shown).
    pub missing: usize,
    /// The headline numbers.
    pub headlines: Vec<Headline>,
    /// What could not be shown (each also shown in the page).
    pub warnings: Vec<String>,
}

/// One part of the page.
pub trait Section {
    /// Its anchor id (`reconstruction`).
    fn id(&self) -> &'static str;
    /// Its heading.
    fn title(&self) -> &'static str;
    /// Its HTML (without the heading), or `None` when the pipeline has nothing for it.
    ///
    /// # Errors
    /// When an artifact it needs cannot be read; the page shows the error in its place.
    fn render(&self, cx: &mut Context<'_>) -> Result<Option<String>, Error>;
}

/// The sections, in page order (the summary comes first and is made last, from what the others
/// found).
pub fn sections() -> Vec<Box<dyn Section>> {
    vec![
        Box::new(reconstruction::Reconstruction),
        Box::new(inference::InferenceSection),
        Box::new(training::Training),
        Box::new(dataset::Dataset),
        Box::new(dataset::SplitSection),
        Box::new(graph::PipelineGraph),
        Box::new(runs::LastRun),
        Box::new(artifacts::Artifacts),
    ]
}

/// What sections read and write.
pub struct Context<'a> {
    /// The plan.
    pub plan: &'a Plan,
    /// The cache.
    pub cache: &'a Cache,
    /// Each node's key, when its inputs are cached.
    pub keys: Vec<Option<Key>>,
    /// Each node's artifact, when cached.
    pub artifacts: Vec<Option<ArtifactReader>>,
    /// The options.
    pub options: &'a ReportOptions,
    /// Headline numbers found so far.
    pub headlines: Vec<Headline>,
    /// Problems found so far.
    pub warnings: Vec<String>,
    /// Key facts for the summary: (what, HTML).
    pub facts: Vec<(String, String)>,
    /// The run whose nodes the page lists.
    pub run: Option<String>,
    dir: PathBuf,
    cache_href: String,
    figures: usize,
    files: Vec<PathBuf>,
}

impl<'a> Context<'a> {
    /// The cached artifacts of type `ty`, in plan order.
    pub fn of_type(&self, ty: ArtifactType) -> Vec<(NodeIdx, &ArtifactReader)> {
        self.artifacts
            .iter()
            .enumerate()
            .filter(|&(n, _)| self.plan.nodes[n].output == ty)
            .filter_map(|(n, a)| a.as_ref().map(|a| (n, a)))
            .collect()
    }

    /// The cached artifact of the node with id `id`, if its digest is `digest` (when given).
    pub fn by_id(&self, id: &str, digest: Option<Digest>) -> Option<(NodeIdx, &ArtifactReader)> {
        let n = self.plan.node_by_id(id)?;
        let a = self.artifacts[n].as_ref()?;
        (digest.is_none_or(|d| d == a.digest())).then_some((n, a))
    }

    /// A figure: writes `figures/NAME.svg` and returns its `<figure>` with a numbered caption
    /// (`caption` is HTML). A figure that could not be drawn becomes a visible note.
    pub fn figure(
        &mut self,
        name: &str,
        svg: Result<String, sdt_plot::PlotError>,
        alt: &str,
        caption: &str,
    ) -> String {
        let svg = match svg {
            Ok(s) => s,
            Err(e) => return self.warn(format!("figure `{name}` could not be drawn: {e}")),
        };
        let file = format!("figures/{}.svg", file_name(name));
        if let Err(e) = self.write_file(&file, svg.as_bytes()) {
            return self.warn(format!("figure `{name}`: {e}"));
        }
        self.figures += 1;
        format!(
            "<figure><a href=\"{file}\"><img src=\"{file}\" alt=\"{}\"></a>\
             <figcaption><span class=\"fig-no\">Figure {}.</span> {caption}</figcaption></figure>\n",
            esc(alt),
            self.figures
        )
    }

    /// Writes `rel` (a path under the report directory) and counts it.
    pub fn write_file(&mut self, rel: &str, bytes: &[u8]) -> Result<(), Error> {
        let path = self.dir.join(rel);
        if let Some(p) = path.parent() {
            std::fs::create_dir_all(p).map_err(io(format!("creating {}", p.display())))?;
        }
        std::fs::write(&path, bytes).map_err(io(format!("writing {}", path.display())))?;
        self.files.push(path);
        Ok(())
    }

    /// A link to node `n`'s artifact in the cache (its directory), labelled with `label`.
    pub fn artifact_link(&self, n: NodeIdx, label: &str) -> String {
        match &self.keys[n] {
            Some(k) if self.artifacts[n].is_some() => format!(
                "<a href=\"{}\" title=\"artifact {}\"><code>{}</code></a>",
                self.artifact_href(k),
                k.short(),
                esc(label)
            ),
            _ => format!("<code>{}</code>", esc(label)),
        }
    }

    /// The relative link to the artifact (directory) of key `k` in the cache.
    pub fn artifact_href(&self, k: &Key) -> String {
        let hex = k.to_hex();
        format!("{}/artifacts/{}/{hex}/", self.cache_href, &hex[..2])
    }

    /// The relative link to `path`, a file inside the cache.
    pub fn cache_href(&self, path: &Path) -> Option<String> {
        let rel = path.strip_prefix(self.cache.root()).ok()?;
        let parts: Vec<String> = rel
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        Some(format!("{}/{}", self.cache_href, parts.join("/")))
    }

    /// Records a problem and returns its note for the page.
    pub fn warn(&mut self, message: String) -> String {
        let note = format!("<p class=\"warning\">{}</p>\n", esc(&message));
        self.warnings.push(message);
        note
    }
}

fn io(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> Error {
    let context = context.into();
    move |source| Error::Io { context, source }
}

/// A file name made of `name`'s letters, digits, `-` and `_` (others become `_`).
fn file_name(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The headline numbers of `plan`'s cached artifacts (its evaluations and inferences), without
/// writing a page:
/// what `sdt run` prints at its end.
///
/// # Errors
/// When an evaluation artifact cannot be read.
pub fn headlines(plan: &Plan, cache: &Cache) -> Result<Vec<Headline>, Error> {
    let (_, artifacts) = open_artifacts(plan, cache);
    let evals = reconstruction::read_all(plan, &artifacts)?;
    let mut out = summary::result_headlines(&evals);
    for (n, a) in artifacts.iter().enumerate() {
        if let Some(a) = a
            && plan.nodes[n].output == inference::TYPE
        {
            out.extend(inference::headlines(&inference::view_of(
                &plan.nodes[n].id,
                a.attrs(),
            )?));
        }
    }
    Ok(out)
}

fn open_artifacts(plan: &Plan, cache: &Cache) -> (Vec<Option<Key>>, Vec<Option<ArtifactReader>>) {
    let all = vec![true; plan.nodes.len()];
    let resolved = resolve(plan, cache, &all);
    let artifacts = resolved
        .keys
        .iter()
        .zip(&resolved.digests)
        .map(|(k, d)| match (k, d) {
            (Some(k), Some(_)) => cache.open_artifact(k).ok(),
            _ => None,
        })
        .collect();
    (resolved.keys, artifacts)
}

/// Writes the report of `plan` from `cache` into `out` (created, or replaced if it holds an
/// earlier report).
///
/// # Errors
/// If `out` exists and is neither empty nor an earlier report, or writing fails. Nothing is left
/// at `out` on failure: the report is written beside it and renamed into place.
pub fn write(
    plan: &Plan,
    cache: &Cache,
    out: &Path,
    options: &ReportOptions,
) -> Result<ReportSummary, Error> {
    check_replaceable(out)?;
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(io(format!("creating {}", parent.display())))?;
    let base = out
        .file_name()
        .ok_or_else(|| Error::User(format!("--out {} names no directory", out.display())))?
        .to_string_lossy()
        .into_owned();
    let abs_parent = parent
        .canonicalize()
        .map_err(io(format!("resolving {}", parent.display())))?;
    let abs_cache = cache
        .root()
        .canonicalize()
        .map_err(io(format!("resolving {}", cache.root().display())))?;
    let cache_href = pathdiff::diff_paths(&abs_cache, abs_parent.join(&base))
        .map(|p| {
            p.components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect::<Vec<_>>()
                .join("/")
        })
        .unwrap_or_else(|| format!("file://{}", abs_cache.display()));
    let tmp = parent.join(format!(".{base}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(io(format!("creating {}", tmp.display())))?;

    let (keys, artifacts) = open_artifacts(plan, cache);
    let missing = artifacts.iter().filter(|a| a.is_none()).count();
    let mut cx = Context {
        plan,
        cache,
        keys,
        artifacts,
        options,
        headlines: Vec::new(),
        warnings: Vec::new(),
        facts: Vec::new(),
        run: None,
        dir: tmp.clone(),
        cache_href,
        figures: 0,
        files: Vec::new(),
    };
    let result = summary::page(&mut cx, &sections(), missing);
    let (page, written) = match result {
        Ok(p) => p,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    if let Err(e) = cx.write_file("index.html", page.as_bytes()) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let bytes = cx
        .files
        .iter()
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.len())
        .sum();
    if out.exists() {
        let old = parent.join(format!(".{base}.old-{}", std::process::id()));
        std::fs::rename(out, &old).map_err(io(format!("moving {} aside", out.display())))?;
        std::fs::rename(&tmp, out).map_err(io(format!("renaming into {}", out.display())))?;
        std::fs::remove_dir_all(&old).map_err(io(format!("removing {}", old.display())))?;
    } else {
        std::fs::rename(&tmp, out).map_err(io(format!("renaming into {}", out.display())))?;
    }
    Ok(ReportSummary {
        out: out.to_path_buf(),
        index: out.join("index.html"),
        sections: written.sections,
        figures: cx.figures,
        files: cx.files.len(),
        bytes,
        run: written.run,
        missing,
        headlines: cx.headlines,
        warnings: cx.warnings,
    })
}

/// `out` may be written: it does not exist, is empty, or is an earlier report.
fn check_replaceable(out: &Path) -> Result<(), Error> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(Error::User(format!(
            "{} exists and is not a directory; choose another --out",
            out.display()
        )));
    }
    let empty = std::fs::read_dir(out)
        .map_err(io(format!("reading {}", out.display())))?
        .next()
        .is_none();
    let ours =
        std::fs::read_to_string(out.join("index.html")).is_ok_and(|page| page.contains(GENERATOR));
    if empty || ours {
        Ok(())
    } else {
        Err(Error::User(format!(
            "{} exists and is not an sdt report; choose another --out (a report replaces only an earlier report)",
            out.display()
        )))
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn figure_file_names_keep_only_safe_characters() {
        assert_eq!(
            super::file_name("evaluate/params=1,variant=0 x"),
            "evaluate_params_1_variant_0_x"
        );
    }
}
