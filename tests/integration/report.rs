//! `sdt::report`: the quick pipeline run in-process, its report written, and the page read back
//! as a reader's browser gets it: small, nothing fetched from the network, every referenced file
//! there, every figure drawn with its axes and colour bars, the numbers those of the artifacts,
//! and (with Debian's `chromium`) every image loaded and no console error in a real browser.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use base64::Engine as _;
use sdt::report::{ReportOptions, ReportSummary};
use sdt::runs::{RunNode, RunRecord, Totals};

/// The quick pipeline's cache, run once for every test here, with a run record like `sdt run`'s,
/// and its report.
struct Quick {
    dir: tempfile::TempDir,
    plan: sdt::Plan,
    summary: ReportSummary,
    run_id: String,
}

fn quick() -> &'static Quick {
    static QUICK: OnceLock<Quick> = OnceLock::new();
    QUICK.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let cache_dir = dir.path().join("cache");
        let registry = sdt::registry::standard();
        let text = sdt::pipelines::QUICK_PIPELINE;
        let report = sdt::testing::run_text(text, &registry, &cache_dir, 2, false, &[]);
        assert!(report.success(), "the quick pipeline failed: {report:?}");
        let plan = sdt::testing::plan_text(text, &registry);
        let cache = sdt::cache::Cache::open(&cache_dir).unwrap();
        let run_id = "20250101-120000.000-test".to_string();
        let record = RunRecord {
            id: run_id.clone(),
            pipeline: plan.spec.name.clone(),
            pipeline_file: plan.spec.source.name.clone(),
            pipeline_digest: plan.spec.digest,
            started: "2025-01-01T12:00:00Z".into(),
            finished: Some("2025-01-01T12:00:12Z".into()),
            status: sdt::runs::RunStatus::Ok,
            executor: "local".into(),
            jobs: 2,
            targets: Vec::new(),
            host: "test".into(),
            sdt_version: "0".into(),
            totals: Totals {
                ran: report.ran,
                cached: report.cached,
                failed: report.failed,
                skipped: report.skipped,
            },
            seconds: report.seconds,
            nodes: report
                .nodes
                .iter()
                .map(|r| RunNode {
                    id: r.id.clone(),
                    kind: r.kind.clone(),
                    key: r.key,
                    digest: r.digest,
                    status: r.status,
                    seconds: r.seconds,
                    params: plan.nodes[plan.node_by_id(&r.id).unwrap()].params.clone(),
                    error: r.error.clone(),
                })
                .collect(),
            metrics: Default::default(),
        };
        record.save(&cache, text).unwrap();
        let started = std::time::Instant::now();
        let summary = sdt::report::write(
            &plan,
            &cache,
            &dir.path().join("report"),
            &ReportOptions::default(),
        )
        .unwrap();
        eprintln!(
            "the quick pipeline's report: {} bytes in {} files ({} figures), written in {:.2} s",
            summary.bytes,
            summary.files,
            summary.figures,
            started.elapsed().as_secs_f64()
        );
        Quick {
            dir,
            plan,
            summary,
            run_id,
        }
    })
}

fn report_dir() -> PathBuf {
    quick().dir.path().join("report")
}

fn page() -> String {
    std::fs::read_to_string(report_dir().join("index.html")).unwrap()
}

/// Every value of attribute `attr` (`src`, `href`) in an HTML or SVG text.
fn attribute_values(text: &str, attr: &str) -> Vec<String> {
    let needle = format!(" {attr}=\"");
    text.match_indices(&needle)
        .map(|(i, _)| {
            let rest = &text[i + needle.len()..];
            rest[..rest.find('"').unwrap()].to_string()
        })
        .collect()
}

fn files_under(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            files_under(&p, out);
        } else {
            out.push(p);
        }
    }
}

#[test]
fn the_quick_report_is_small_complete_and_fetches_nothing() {
    let q = quick();
    let s = &q.summary;
    assert!(s.warnings.is_empty(), "warnings: {:?}", s.warnings);
    assert_eq!(s.missing, 0, "the quick pipeline ran entirely");
    for id in [
        "summary",
        "reconstruction",
        "training",
        "dataset",
        "split",
        "pipeline",
        "run",
        "artifacts",
    ] {
        assert!(
            s.sections.iter().any(|x| x == id),
            "no section {id}: {:?}",
            s.sections
        );
    }
    assert_eq!(s.run.as_deref(), Some(q.run_id.as_str()));
    let mut files = Vec::new();
    files_under(&report_dir(), &mut files);
    let total: u64 = files
        .iter()
        .map(|f| std::fs::metadata(f).unwrap().len())
        .sum();
    assert_eq!(files.len(), s.files);
    assert_eq!(total, s.bytes);
    assert!(total < 5 << 20, "the report is {total} bytes, over 5 MB");

    let page = page();
    assert!(page.starts_with("<!doctype html>"));
    // No script, no style sheet or font from anywhere, nothing absolute.
    assert!(!page.contains("<script"), "the page needs no script");
    assert!(
        !page.contains("@import") && !page.contains("url("),
        "no CSS resource"
    );
    let refs: Vec<String> = attribute_values(&page, "src")
        .into_iter()
        .chain(attribute_values(&page, "href"))
        .collect();
    assert!(refs.len() > 20, "{refs:?}");
    for r in &refs {
        assert!(
            !r.contains("://") && !r.starts_with("//") && !r.starts_with('/'),
            "`{r}` is not a relative reference"
        );
        if let Some(id) = r.strip_prefix('#') {
            assert!(page.contains(&format!("id=\"{id}\"")), "no anchor {r}");
            continue;
        }
        let path = report_dir().join(r.split('#').next().unwrap());
        assert!(path.exists(), "`{r}` does not exist ({})", path.display());
    }
    // Every figure file is referenced by an <img>, and every <img> is a figure file.
    let imgs = attribute_values(&page, "src");
    assert_eq!(imgs.len(), s.figures);
    let mut figures = Vec::new();
    files_under(&report_dir().join("figures"), &mut figures);
    assert_eq!(figures.len(), s.figures);
    // SVGs reference nothing outside themselves (raster data is embedded).
    for f in &figures {
        let svg = std::fs::read_to_string(f).unwrap();
        for h in attribute_values(&svg, "href")
            .into_iter()
            .chain(attribute_values(&svg, "xlink:href"))
        {
            assert!(
                h.starts_with("data:image/png;base64,") || h.starts_with('#'),
                "{} references {}",
                f.display(),
                &h[..h.len().min(60)]
            );
        }
    }
}

/// An embedded raster of a figure: its class, `data-*` attributes and decoded pixels.
struct Raster {
    class: String,
    vmin: Option<f64>,
    vmax: Option<f64>,
    distinct_colours: usize,
}

/// A figure parsed as XML: its rasters, its texts, its line elements and the most vertices of
/// one polyline (a data curve has more than a tick, a grid line or a legend swatch).
fn parse_svg(path: &Path) -> (Vec<Raster>, Vec<String>, usize, usize) {
    let text = std::fs::read_to_string(path).unwrap();
    let doc = roxmltree::Document::parse(&text)
        .unwrap_or_else(|e| panic!("{} is not well-formed XML: {e}", path.display()));
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    let mut rasters = Vec::new();
    let mut texts = Vec::new();
    let mut lines = 0;
    let mut longest = 0;
    let mut bars = 0;
    for n in doc.descendants() {
        match n.tag_name().name() {
            "image" => {
                let href = n.attribute("href").unwrap();
                let b64 = href.strip_prefix("data:image/png;base64,").unwrap();
                let png = base64::engine::general_purpose::STANDARD
                    .decode(b64)
                    .unwrap();
                let mut dec = png::Decoder::new(std::io::Cursor::new(png));
                dec.set_transformations(png::Transformations::EXPAND);
                let mut reader = dec.read_info().unwrap();
                let mut buf = vec![0; reader.output_buffer_size().unwrap()];
                let info = reader.next_frame(&mut buf).unwrap();
                let mut colours: Vec<&[u8]> = buf[..info.buffer_size()].chunks(3).collect();
                colours.sort_unstable();
                colours.dedup();
                let num = |a: &str| n.attribute(a).and_then(|v| v.parse().ok());
                rasters.push(Raster {
                    class: n.attribute("class").unwrap_or_default().to_string(),
                    vmin: num("data-vmin"),
                    vmax: num("data-vmax"),
                    distinct_colours: colours.len(),
                });
            }
            "text" => texts.push(
                n.descendants()
                    .filter(|d| d.is_text())
                    .filter_map(|d| d.text())
                    .collect::<String>()
                    .trim()
                    .to_string(),
            ),
            "polyline" => {
                lines += 1;
                let points = n.attribute("points").unwrap_or_default();
                longest = longest.max(points.split_whitespace().count());
            }
            "path" | "line" => lines += 1,
            "rect" => {
                // A bar: a coloured rectangle larger than a legend swatch (14 px).
                let fill = n.attribute("fill").unwrap_or("none").to_ascii_uppercase();
                let size = |a: &str| n.attribute(a).and_then(|v| v.parse::<f64>().ok());
                let grey = [
                    "NONE", "#000000", "#FFFFFF", "#E4E4E4", "#C8C8C8", "#3C3C3C",
                ];
                if !grey.contains(&fill.as_str())
                    && size("width").is_some_and(|w| w >= 3.0)
                    && size("height").is_some_and(|h| h > 14.0)
                {
                    bars += 1;
                }
            }
            _ => {}
        }
    }
    (rasters, texts, lines, longest.max(bars_as_points(bars)))
}

/// A bar chart counts as a curve through its bars.
fn bars_as_points(bars: usize) -> usize {
    bars
}

fn is_number(t: &str) -> bool {
    t.replace('−', "-")
        .trim_end_matches('°')
        .parse::<f64>()
        .is_ok()
}

#[test]
fn every_figure_is_drawn_with_its_axes_and_colour_bars() {
    let q = quick();
    let mut figures = Vec::new();
    files_under(&report_dir().join("figures"), &mut figures);
    figures.sort();
    assert!(figures.len() >= 10, "{figures:?}");
    for f in &figures {
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        let (rasters, texts, lines, longest) = parse_svg(f);
        if name == "pipeline.svg" {
            for st in &q.plan.stages {
                assert!(
                    texts.contains(&st.name),
                    "the graph has no stage {}",
                    st.name
                );
            }
            assert!(lines >= q.plan.stages.len(), "the graph has no edges");
            continue;
        }
        let ticks = texts.iter().filter(|t| is_number(t)).count();
        assert!(ticks >= 4, "{name}: {ticks} tick labels in {texts:?}");
        let labels = texts
            .iter()
            .filter(|t| t.len() > 3 && !is_number(t))
            .count();
        assert!(labels >= 3, "{name}: no title or axis labels in {texts:?}");
        let panels: Vec<&Raster> = rasters
            .iter()
            .filter(|r| r.class == "panel" || r.class == "categorical")
            .collect();
        if rasters.is_empty() {
            // A curve, bars, or a scatter of error bars (two-point lines).
            assert!(
                longest >= 3 || lines >= 6,
                "{name}: a chart without a curve ({lines} line elements)"
            );
        } else {
            for p in &panels {
                assert!(p.distinct_colours > 1, "{name}: a blank panel");
            }
        }
        if rasters.iter().any(|r| r.class == "panel") {
            assert!(
                rasters.iter().any(|r| r.class == "colorbar"),
                "{name}: image panels without a colour bar"
            );
        }
    }
    // The slices: truth, reconstruction and error, the first two on one colour scale, the error
    // on its own, with labelled axes and colour bars.
    let slices = figures
        .iter()
        .find(|f| f.to_string_lossy().contains("slices-case0"))
        .expect("a slices figure of the first case");
    let (rasters, texts, ..) = parse_svg(slices);
    let panels: Vec<&Raster> = rasters.iter().filter(|r| r.class == "panel").collect();
    assert_eq!(panels.len(), 3);
    assert_eq!(rasters.iter().filter(|r| r.class == "colorbar").count(), 2);
    assert_eq!(
        (panels[0].vmin, panels[0].vmax),
        (panels[1].vmin, panels[1].vmax)
    );
    assert_eq!(
        panels[2].vmin.map(|v| -v),
        panels[2].vmax,
        "the error is centred at 0"
    );
    for t in [
        "x (domain units)",
        "z (domain units)",
        "attenuation μ (per domain unit)",
        "error: attenuation μ (per domain unit)",
        "ground truth",
        "reconstruction",
    ] {
        assert!(texts.iter().any(|x| x == t), "no {t:?} in {texts:?}");
    }
}

#[test]
fn the_headline_numbers_are_the_evaluations() {
    let q = quick();
    let h = &q.summary.headlines;
    let volume = h
        .iter()
        .find(|x| x.label == "held-out volume PSNR")
        .expect("a held-out volume PSNR headline");
    // The same number from the evaluation's metrics: the mean over its held-out sequences of the
    // volume PSNR inside the support over the frames with fitted views (the frames the baselines
    // reconstruct too, so that the two compare).
    let cache = sdt::cache::Cache::open(&q.dir.path().join("cache")).unwrap();
    let n = q.plan.node_by_id("evaluate").unwrap();
    let resolved = sdt::explain::resolve(&q.plan, &cache, &vec![true; q.plan.nodes.len()]);
    let a = cache.open_artifact(&resolved.keys[n].unwrap()).unwrap();
    let ev = sdt::schema::evaluation::Evaluation::open(&a).unwrap();
    let metrics = ev.metrics().unwrap();
    let held: Vec<f64> = ev
        .attrs
        .cases
        .iter()
        .zip(&metrics.cases)
        .filter(|(e, _)| e.role == "held_out")
        .map(|(_, m)| m.volume.fitted_frames.psnr)
        .collect();
    assert!(
        !held.is_empty() && held.iter().all(|x| x.is_finite()),
        "{held:?}"
    );
    let want = held.iter().sum::<f64>() / held.len() as f64;
    assert_eq!(volume.value, format!("{want:.1} dB"));
    assert!(volume.detail.contains("best baseline"), "{}", volume.detail);
    let page = page();
    assert!(page.contains(&format!("<div class=\"card-value\">{want:.1} dB</div>")));
    // `headlines` alone gives the same numbers (what `sdt run` prints).
    assert_eq!(&sdt::report::headlines(&q.plan, &cache).unwrap(), h);
}

#[test]
fn the_page_lists_the_run_and_the_sweep() {
    let q = quick();
    let page = page();
    assert!(page.contains(&q.run_id));
    assert!(page.contains("no earlier run of this pipeline is recorded"));
    assert!(page.contains("a run now would compute nothing"));
    for st in &q.plan.stages {
        assert!(
            page.contains(&format!("<code>{}</code>", st.name)),
            "{}",
            st.name
        );
    }
    // Every node of the run is listed with its status, and every sequence in the sweep table
    // with its sweep values.
    for n in &q.plan.nodes {
        assert!(
            page.contains(&format!("<code>{}</code>", n.id)),
            "no node {}",
            n.id
        );
    }
    let ran = page
        .matches("<span class=\"status ran\">ran</span>")
        .count();
    assert_eq!(ran, q.plan.nodes.len(), "every node of the run ran");
    let project = q.plan.stages.iter().find(|s| s.name == "project").unwrap();
    let rows = page.matches("<td class=\"num dim\">training</td>").count()
        + page.matches("<td class=\"num bad\">held out</td>").count();
    assert_eq!(rows, project.count, "one sweep row per sequence");
    assert!(
        page.contains(">0.8<") && page.contains(">sphere<"),
        "sweep values shown"
    );
}

#[test]
fn a_report_replaces_an_earlier_report_but_nothing_else() {
    let q = quick();
    let cache = sdt::cache::Cache::open(&q.dir.path().join("cache")).unwrap();
    let out = q.dir.path().join("again");
    let first = sdt::report::write(&q.plan, &cache, &out, &ReportOptions::default()).unwrap();
    let page1 = std::fs::read(out.join("index.html")).unwrap();
    let second = sdt::report::write(&q.plan, &cache, &out, &ReportOptions::default()).unwrap();
    assert_eq!(
        page1,
        std::fs::read(out.join("index.html")).unwrap(),
        "deterministic"
    );
    assert_eq!(first.bytes, second.bytes);
    let other = q.dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let e = sdt::report::write(&q.plan, &cache, &other, &ReportOptions::default()).unwrap_err();
    assert!(e.to_string().contains("is not an sdt report"), "{e}");
    assert_eq!(
        std::fs::read_to_string(other.join("notes.txt")).unwrap(),
        "mine"
    );
}

fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("SDT_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .flat_map(|d| ["chromium", "chromium-browser"].map(|n| d.join(n)))
        .find(|p| p.is_file())
}

#[test]
fn the_page_renders_in_headless_chromium_with_every_image_and_no_error() {
    let required = std::env::var("SDT_REQUIRE_CHROMIUM").is_ok_and(|v| v == "1");
    let Some(chromium) = chromium() else {
        assert!(
            !required,
            "SDT_REQUIRE_CHROMIUM=1 but no chromium in PATH (apt-get install -y chromium, or set SDT_CHROMIUM)"
        );
        eprintln!(
            "skipped: no chromium in PATH (set SDT_REQUIRE_CHROMIUM=1 to make this an error)"
        );
        return;
    };
    let q = quick();
    let artifacts = std::env::var_os("SDT_CI_ARTIFACTS").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/ci-artifacts"),
        PathBuf::from,
    );
    let shot = artifacts.join("report-quick.png");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/browser/check_report.py");
    let python = std::env::var_os("SDT_PYTHON3").unwrap_or_else(|| "python3".into());
    let o = Command::new(python)
        .arg(&script)
        .arg("--chromium")
        .arg(&chromium)
        .arg("--page")
        .arg(report_dir().join("index.html"))
        .arg("--screenshot")
        .arg(&shot)
        .output()
        .expect("python3 runs tests/browser/check_report.py");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "the browser check failed ({}):\n{out}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    let found: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(found["images"].as_u64(), Some(q.summary.figures as u64));
    assert_eq!(found["broken"], serde_json::json!([]));
    assert_eq!(found["errors"], serde_json::json!([]));
    assert_eq!(
        found["overflowing"],
        serde_json::json!([]),
        "a figure wider than the page"
    );
    let sections: Vec<String> = serde_json::from_value(found["sections"].clone()).unwrap();
    assert_eq!(sections, q.summary.sections);
    let png = std::fs::read(&shot).unwrap();
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 50_000,
        "a real screenshot"
    );
}

/// `evaluate` bound to the quick pipeline's `infer` scores the physics forecast on the field's own
/// held-out views and support volumes: at the later frames, which no view shows, the forecast is
/// far better than the field, and its volume score agrees with the one `infer` computed
/// independently (from the `perturb` volumes, not the `truth` artifact evaluate reads).
#[test]
fn evaluate_scores_the_physics_forecast_beside_the_field() {
    let q = quick();
    let cache = sdt::cache::Cache::open(&q.dir.path().join("cache")).unwrap();
    let open = |id: &str| {
        let key = cache.read_index(&q.plan.spec.name, id).unwrap().key;
        sdt::artifact::ArtifactReader::open(&cache.artifact_dir(&key)).unwrap()
    };
    let eval = open("evaluate");
    let metrics = &eval.attrs()["metrics"]["held_out"]["sequences"];
    let infer = open("infer");
    let inf = sdt::schema::inference::Inference::open(&infer).unwrap();
    assert!(!inf.attrs.estimates.is_empty());
    for (id, est) in &inf.attrs.estimates {
        let f = &metrics[id]["physics_forecast"];
        assert!(
            f.is_object(),
            "{id}: no physics_forecast in {}",
            metrics[id]
        );
        let later = f["later_frames"].as_array().unwrap();
        assert_eq!(later.len(), 3, "{id}: {f}");
        let (pf, field) = (
            f["later_projection_psnr"].as_f64().unwrap(),
            f["field_later_projection_psnr"].as_f64().unwrap(),
        );
        assert!(
            pf >= 30.0 && pf > field + 10.0,
            "{id}: forecast {pf} dB, field {field} dB"
        );
        let v = f["later_volume_psnr"].as_f64().unwrap();
        let own = est.forecast_volume_psnr.unwrap();
        // The same volumes and mask; the peaks differ (evaluate: max − min of the truth over
        // every frame; infer: over the later frames), by a fraction of a dB here.
        assert!(
            (v - own).abs() < 0.5,
            "{id}: evaluate {v} dB, infer {own} dB"
        );
        assert_eq!(f["g"].as_f64(), Some(est.g.value));
    }
}
