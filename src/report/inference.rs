//! Physical inference results, from `infer` artifacts (type `inference`): recovered (A, g, k·a₀)
//! against the true values with their intervals, and how well the simulation run forward from
//! the estimate forecasts the later frames, beside the inference's own baselines (the nearest
//! training sequence and the linear-theory fit).
//!
//! The attributes are read leniently ([`crate::schema::lenient`]) into a few structs of this
//! module that keep the field names of the `infer` stage's `InferenceAttrs` (`sequences`,
//! `estimates.{id}.{atwood,g,ka0}.{value,low,high}`, `misfit`, `simulations`, `forecast_psnr`,
//! `forecast_volume_psnr`, `truth.{id}.{atwood,g,ka0}`, `baselines.{id}.{nearest,linear}`,
//! `observed_frames`); fields the page does not show are ignored. [`view_of`] turns them into an
//! [`InferenceView`], which [`render`] draws.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use sdt_plot::{Estimate, Figure, GroupedBars, ParameterRecovery, RecoveryPanel};
use serde::Deserialize;
use serde_json::Value as Json;

use super::html::{Cell, Table, esc, num, sig};
use super::reconstruction::mean;
use super::{Context, Headline, Section};
use crate::Error;
use crate::stage::ArtifactType;

/// The artifact type the `infer` stage writes.
pub const TYPE: ArtifactType = ArtifactType::new("inference");

/// What the intervals are: the `infer` stage's estimate ± 1.96 standard deviations of its
/// inverse-Fisher covariance, in its coordinates (A, ln g, ln k·a₀).
const INTERVAL: &str = "95 % intervals (±1.96σ)";

/// An estimate with its interval, as the stage writes it.
#[derive(Debug, Clone, Copy, Deserialize)]
struct StoredEstimate {
    value: f64,
    low: f64,
    high: f64,
}

/// One sequence's `estimates` entry.
#[derive(Debug, Clone, Deserialize)]
struct StoredSequence {
    atwood: StoredEstimate,
    g: StoredEstimate,
    ka0: StoredEstimate,
    #[serde(default)]
    misfit: Option<f64>,
    #[serde(default)]
    simulations: Option<usize>,
    #[serde(default)]
    forecast_psnr: Option<f64>,
    #[serde(default)]
    forecast_volume_psnr: Option<f64>,
}

/// The true parameters (`truth` entry).
#[derive(Debug, Clone, Copy, Deserialize)]
struct StoredTruth {
    atwood: f64,
    g: f64,
    ka0: f64,
}

/// A baseline of the inference (`baselines.{id}.{nearest,linear}`).
#[derive(Debug, Clone, Deserialize)]
struct StoredBaseline {
    #[serde(default)]
    forecast_psnr: Option<f64>,
    #[serde(default)]
    forecast_volume_psnr: Option<f64>,
}

/// A fitted sequence's record (`sequences[k]`).
#[derive(Debug, Clone, Deserialize)]
struct StoredSource {
    id: String,
}

/// The attributes the page reads.
#[derive(Debug, Clone, Deserialize)]
struct StoredAttrs {
    #[serde(default)]
    sequences: Vec<StoredSource>,
    estimates: BTreeMap<String, StoredSequence>,
    #[serde(default)]
    truth: BTreeMap<String, Option<StoredTruth>>,
    #[serde(default)]
    baselines: BTreeMap<String, BTreeMap<String, StoredBaseline>>,
    #[serde(default)]
    observed_frames: BTreeMap<String, Vec<usize>>,
}

/// The baselines the page shows, in order: (key in `baselines`, how the page names it).
const BASELINES: [(&str, &str); 2] = [
    ("nearest", "nearest training sequence"),
    ("linear", "linear-theory fit"),
];

/// The parameters, in order: (how the page names them).
const PARAMETERS: [&str; 3] = ["Atwood number A", "gravity g", "k·a₀"];

/// Reads one `inference` artifact's attributes (`attrs`, of node `node`) into a view.
///
/// # Errors
/// When the attributes lack `estimates` or an estimate lacks one of its numbers.
pub fn view_of(node: &str, attrs: &serde_json::Map<String, Json>) -> Result<InferenceView, Error> {
    let a: StoredAttrs = crate::schema::lenient::from_value(&Json::Object(attrs.clone()), &[])
        .map_err(|e| {
            Error::Failed(format!(
                "{node}: inference attribute `{}`: {}",
                e.path(),
                e.inner()
            ))
        })?;
    let mut order: Vec<String> = a
        .sequences
        .iter()
        .map(|s| s.id.clone())
        .filter(|id| a.estimates.contains_key(id))
        .collect();
    for id in a.estimates.keys() {
        if !order.contains(id) {
            order.push(id.clone());
        }
    }
    let sequences = order
        .into_iter()
        .map(|id| {
            let e = &a.estimates[&id];
            let truth = a.truth.get(&id).copied().flatten();
            let ests = [e.atwood, e.g, e.ka0];
            let truths = truth.map(|t| [t.atwood, t.g, t.ka0]);
            let parameters = PARAMETERS
                .iter()
                .enumerate()
                .map(|(i, name)| Recovered {
                    name: (*name).to_string(),
                    truth: truths.map(|t| t[i]),
                    estimate: ests[i].value,
                    low: ests[i].low,
                    high: ests[i].high,
                })
                .collect();
            let baselines = BASELINES
                .iter()
                .map(|(key, _)| {
                    a.baselines
                        .get(&id)
                        .and_then(|b| b.get(*key))
                        .map(|b| Forecast {
                            psnr: b.forecast_psnr.unwrap_or(f64::NAN),
                            volume_psnr: b.forecast_volume_psnr.unwrap_or(f64::NAN),
                        })
                })
                .collect();
            InferredSequence {
                parameters,
                forecast: Forecast {
                    psnr: e.forecast_psnr.unwrap_or(f64::NAN),
                    volume_psnr: e.forecast_volume_psnr.unwrap_or(f64::NAN),
                },
                baselines,
                observed_frames: a.observed_frames.get(&id).cloned().unwrap_or_default(),
                misfit: e.misfit.unwrap_or(f64::NAN),
                simulations: e.simulations.unwrap_or(0),
                sequence: id,
            }
        })
        .collect();
    Ok(InferenceView {
        node: node.to_string(),
        interval: INTERVAL.to_string(),
        sequences,
    })
}

/// The section: every cached inference of the plan.
pub struct InferenceSection;

impl Section for InferenceSection {
    fn id(&self) -> &'static str {
        "inference"
    }

    fn title(&self) -> &'static str {
        "Physical inference"
    }

    fn render(&self, cx: &mut Context<'_>) -> Result<Option<String>, Error> {
        let views: Vec<(usize, InferenceView)> = cx
            .of_type(TYPE)
            .into_iter()
            .map(|(n, a)| Ok((n, view_of(&cx.plan.nodes[n].id, a.attrs())?)))
            .collect::<Result<_, Error>>()?;
        if views.is_empty() {
            return Ok(None);
        }
        let mut h = String::new();
        for (n, v) in &views {
            if views.len() > 1 {
                let _ = writeln!(h, "<h3>{}</h3>", cx.artifact_link(*n, &v.node));
            }
            cx.headlines.extend(headlines(v));
            h.push_str(&render(cx, v));
        }
        Ok(Some(h))
    }
}

/// One recovered parameter of one sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    /// The parameter as the page names it (`Atwood number A`, `gravity g`, `k·a₀`).
    pub name: String,
    /// The value the data were made with, when known.
    pub truth: Option<f64>,
    /// The estimate.
    pub estimate: f64,
    /// The interval's lower end.
    pub low: f64,
    /// The interval's upper end.
    pub high: f64,
}

impl Recovered {
    /// Whether the interval contains the truth (`None` without a truth).
    pub fn covered(&self) -> Option<bool> {
        self.truth.map(|t| self.low <= t && t <= self.high)
    }
}

/// Scores of a forecast of the later frames (no observed view); NaN when not measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Forecast {
    /// Projection PSNR (dB), every view.
    pub psnr: f64,
    /// Volume PSNR (dB) inside the support.
    pub volume_psnr: f64,
}

/// One sequence's inference.
#[derive(Debug, Clone, PartialEq)]
pub struct InferredSequence {
    /// The sequence id.
    pub sequence: String,
    /// Its parameters, in one order for every sequence.
    pub parameters: Vec<Recovered>,
    /// The forecast from the estimate.
    pub forecast: Forecast,
    /// The forecasts of the baselines, in `BASELINES` order (`None`: not run).
    pub baselines: Vec<Option<Forecast>>,
    /// The frames observed (with at least one view fitted).
    pub observed_frames: Vec<usize>,
    /// The misfit at the estimate.
    pub misfit: f64,
    /// Simulations run.
    pub simulations: usize,
}

/// What one inference artifact says, for the page.
#[derive(Debug, Clone, PartialEq)]
pub struct InferenceView {
    /// The node.
    pub node: String,
    /// What the intervals are.
    pub interval: String,
    /// The sequences inferred.
    pub sequences: Vec<InferredSequence>,
}

impl InferenceView {
    /// The parameter names, in order.
    fn names(&self) -> Vec<String> {
        self.sequences
            .first()
            .map(|s| s.parameters.iter().map(|p| p.name.clone()).collect())
            .unwrap_or_default()
    }

    /// `(covered, with a truth)` over every parameter of every sequence.
    pub fn coverage(&self) -> (usize, usize) {
        let c: Vec<bool> = self
            .sequences
            .iter()
            .flat_map(|s| s.parameters.iter().filter_map(Recovered::covered))
            .collect();
        (c.iter().filter(|&&x| x).count(), c.len())
    }
}

fn plural(n: usize) -> &'static str {
    if n == 1 { "" } else { "s" }
}

/// Headline numbers of an inference: interval coverage and the mean forecast PSNR against the
/// best baseline's.
pub fn headlines(v: &InferenceView) -> Vec<Headline> {
    let mut out = Vec::new();
    let (hit, of) = v.coverage();
    if of > 0 {
        out.push(Headline {
            label: "parameters inside their intervals".into(),
            value: format!("{hit} / {of}"),
            detail: format!(
                "{} of {} sequence{} ({})",
                v.names().join(", "),
                v.sequences.len(),
                plural(v.sequences.len()),
                v.interval
            ),
            node: Some(v.node.clone()),
        });
    }
    let f = mean(v.sequences.iter().map(|s| s.forecast.psnr));
    if f.is_finite() {
        let best = BASELINES
            .iter()
            .enumerate()
            .map(|(i, (_, name))| {
                let m = mean(
                    v.sequences
                        .iter()
                        .filter_map(|s| s.baselines.get(i).copied().flatten().map(|b| b.psnr)),
                );
                (name, m)
            })
            .filter(|(_, m)| m.is_finite())
            .max_by(|a, b| a.1.total_cmp(&b.1));
        out.push(Headline {
            label: "forecast PSNR".into(),
            value: format!("{} dB", num(f, 1)),
            detail: best.map_or_else(
                || "later frames simulated from the recovered parameters, mean".to_string(),
                |(name, m)| {
                    format!(
                        "later frames simulated from the recovered parameters, mean; {name} {} dB",
                        num(m, 1)
                    )
                },
            ),
            node: Some(v.node.clone()),
        });
    }
    out
}

/// The inference's figures and tables.
pub fn render(cx: &mut Context<'_>, v: &InferenceView) -> String {
    let names = v.names();
    let mut h = String::new();
    let mut fig = ParameterRecovery::new().title(format!(
        "Recovered against true parameters ({})",
        v.interval
    ));
    let mut panels = 0;
    for (i, name) in names.iter().enumerate() {
        let est: Vec<Estimate> = v
            .sequences
            .iter()
            .filter_map(|s| s.parameters.get(i))
            .filter_map(|p| {
                p.truth
                    .map(|t| Estimate::new(t, p.estimate).interval(p.low, p.high))
            })
            .collect();
        if !est.is_empty() {
            fig = fig.panel(RecoveryPanel::new(name.clone(), est));
            panels += 1;
        }
    }
    if panels > 0 {
        h.push_str(&cx.figure(
            &format!("{}-recovery", v.node),
            fig.to_svg(),
            "recovered against true parameters",
            &format!(
                "<b>Parameter recovery</b> of {} sequence{}: each point is one sequence's estimate \
                 against the value its data were made with, with its {}; the diagonal is perfect \
                 recovery. In the linear regime only √(A g k)·t and a₀ are visible, so A and g \
                 trade off; the nonlinear bubble/spike asymmetry separates them.",
                v.sequences.len(),
                plural(v.sequences.len()),
                esc(&v.interval)
            ),
        ));
    }
    let mut head = vec![Cell::text("sequence")];
    for n in &names {
        head.push(Cell::right(format!("{n}: truth")));
        head.push(Cell::right("estimate [interval]"));
    }
    head.push(Cell::right("observed frames"));
    head.push(Cell::right("simulations"));
    let mut t = Table::new()
        .class("compact")
        .caption(format!(
            "<b>Recovered parameters</b> with their {}; a bold estimate's interval misses the \
             truth. Observed frames: those with at least one fitted view.",
            esc(&v.interval)
        ))
        .head(head);
    for s in &v.sequences {
        let mut row = vec![Cell::text(&s.sequence)];
        for p in &s.parameters {
            row.push(Cell::right(p.truth.map_or("—".into(), sig)));
            let c = Cell::right(format!(
                "{} [{}, {}]",
                sig(p.estimate),
                sig(p.low),
                sig(p.high)
            ));
            row.push(if p.covered() == Some(false) {
                c.class("bad")
            } else {
                c
            });
        }
        row.push(Cell::right(frame_list(&s.observed_frames)));
        row.push(Cell::right(s.simulations.to_string()));
        t.row(row);
    }
    h.push_str(&t.render());
    h.push_str(&forecasts(cx, v));
    h
}

/// The forecast table and chart: the estimate's forecast beside each baseline's.
fn forecasts(cx: &mut Context<'_>, v: &InferenceView) -> String {
    let mut head = vec![Cell::text("sequence"), Cell::right("recovered: PSNR")];
    head.push(Cell::right("volume PSNR"));
    for (_, name) in BASELINES {
        head.push(Cell::right(format!("{name}: PSNR")));
        head.push(Cell::right("volume PSNR"));
    }
    let mut t = Table::new()
        .class("compact")
        .caption(
            "<b>Forecasts of the later frames</b> (no view of them was fitted), in dB: \
             projection PSNR over every view and volume PSNR inside the support, of the \
             simulation run forward from the recovered parameters and from each baseline's.",
        )
        .head(head);
    let cell = |x: f64| {
        if x.is_finite() {
            Cell::num(x, 1)
        } else {
            Cell::right("—")
        }
    };
    for s in &v.sequences {
        let mut row = vec![
            Cell::text(&s.sequence),
            cell(s.forecast.psnr),
            cell(s.forecast.volume_psnr),
        ];
        for b in &s.baselines {
            let b = b.unwrap_or(Forecast {
                psnr: f64::NAN,
                volume_psnr: f64::NAN,
            });
            row.push(cell(b.psnr));
            row.push(cell(b.volume_psnr));
        }
        t.row(row);
    }
    let mut h = t.render();
    let measured = v.sequences.iter().any(|s| s.forecast.psnr.is_finite());
    if measured {
        let mut chart = GroupedBars::new(
            "forecast projection PSNR (dB)",
            v.sequences.iter().map(|s| s.sequence.clone()),
        )
        .title("Forecasts of the later frames")
        .series(
            "recovered parameters",
            v.sequences.iter().map(|s| s.forecast.psnr),
        );
        for (i, (_, name)) in BASELINES.iter().enumerate() {
            let vals: Vec<f64> = v
                .sequences
                .iter()
                .map(|s| {
                    s.baselines
                        .get(i)
                        .copied()
                        .flatten()
                        .map_or(f64::NAN, |b| b.psnr)
                })
                .collect();
            if vals.iter().any(|x| x.is_finite()) {
                chart = chart.series(*name, vals);
            }
        }
        h.push_str(&cx.figure(
            &format!("{}-forecast", v.node),
            chart.to_svg(),
            "forecast PSNR of each sequence",
            "<b>Forecasts</b>: each held-out sequence simulated forward from its recovered \
             parameters and from the baselines', scored against the recorded projections of the \
             frames it was not fitted to.",
        ));
    }
    h
}

/// `0–3, 7` for `[0, 1, 2, 3, 7]`.
fn frame_list(frames: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < frames.len() {
        let mut j = i;
        while j + 1 < frames.len() && frames[j + 1] == frames[j] + 1 {
            j += 1;
        }
        out.push(if j > i {
            format!("{}–{}", frames[i], frames[j])
        } else {
            frames[i].to_string()
        });
        i = j + 1;
    }
    if out.is_empty() {
        "—".into()
    } else {
        out.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// Attributes as the `infer` stage writes them (`InferenceAttrs`, with `null` for a
    /// non-finite float and fields the page does not read).
    fn attrs() -> serde_json::Map<String, Json> {
        let est = |v: f64, w: f64| json!({ "value": v, "low": v - w, "high": v + w });
        let v = json!({
            "sequences": [
                { "id": "params=1", "node": "project/params=1", "digest": "00" },
                { "id": "params=0", "node": "project/params=0", "digest": "00" },
            ],
            "estimates": {
                "params=0": { "atwood": est(0.52, 0.05), "g": est(1.4, 0.1), "ka0": est(0.1, 0.02),
                              "misfit": 3.5, "simulations": 40, "forecast_psnr": 30.0,
                              "forecast_volume_psnr": 24.0 },
                "params=1": { "atwood": est(0.79, 0.02), "g": est(0.95, 0.1), "ka0": est(0.2, 0.05),
                              "misfit": 2.0, "simulations": 35, "forecast_psnr": 26.0,
                              "forecast_volume_psnr": null },
            },
            "correlation": {},
            "truth": {
                "params=0": { "atwood": 0.5, "g": 1.0, "ka0": 0.1 },
                "params=1": { "atwood": 0.8, "g": 1.0, "ka0": 0.2 },
            },
            "baselines": {
                "params=0": { "nearest": { "params": {}, "forecast_psnr": 25.0,
                                            "forecast_volume_psnr": 20.0, "label": "params=2" },
                              "linear": { "params": {}, "forecast_psnr": null,
                                           "forecast_volume_psnr": null } },
                "params=1": { "nearest": { "params": {}, "forecast_psnr": 27.0,
                                            "forecast_volume_psnr": 21.0 } },
            },
            "history": {},
            "observed_frames": { "params=0": [0, 1, 2, 5], "params=1": [0] },
            "forecast_nr": 16,
            "infer_config": {},
            "metrics": {},
        });
        let Json::Object(m) = v else { unreachable!() };
        m
    }

    #[test]
    fn the_stage_attributes_read_in_sequence_order_with_truth_and_baselines() {
        let v = view_of("infer", &attrs()).unwrap();
        let ids: Vec<&str> = v.sequences.iter().map(|s| s.sequence.as_str()).collect();
        assert_eq!(ids, ["params=1", "params=0"]);
        let s0 = &v.sequences[1];
        assert_eq!(s0.parameters[1].truth, Some(1.0));
        assert_eq!(s0.parameters[1].estimate, 1.4);
        assert_eq!(s0.observed_frames, [0, 1, 2, 5]);
        assert_eq!(s0.simulations, 40);
        assert_eq!(s0.baselines[0].unwrap().psnr, 25.0);
        assert!(s0.baselines[1].unwrap().psnr.is_nan());
        assert!(v.sequences[0].forecast.volume_psnr.is_nan());
        assert_eq!(v.sequences[0].baselines[1], None);
        // An estimate without its interval is an error naming the attribute.
        let mut bad = attrs();
        bad["estimates"]["params=0"]["g"]
            .as_object_mut()
            .unwrap()
            .remove("low");
        let e = view_of("infer", &bad).unwrap_err().to_string();
        assert!(e.contains("estimates.params=0.g"), "{e}");
    }

    #[test]
    fn coverage_counts_intervals_that_contain_the_truth() {
        let v = view_of("infer", &attrs()).unwrap();
        // params=0: A 0.52±0.05 ∋ 0.5, g 1.4±0.1 ∌ 1.0, ka0 ∋; params=1: A 0.79±0.02 ∋ 0.8,
        // g 0.95±0.1 ∋ 1.0, ka0 ∋.
        assert_eq!(v.coverage(), (5, 6));
        let h = headlines(&v);
        assert_eq!(h[0].value, "5 / 6");
        assert_eq!(h[1].value, "28.0 dB");
        assert!(
            h[1].detail.contains("nearest training sequence 26.0 dB"),
            "{}",
            h[1].detail
        );
        assert_eq!(frame_list(&[0, 1, 2, 5, 7, 8]), "0–2, 5, 7–8");
    }

    #[test]
    fn the_page_part_draws_recovery_and_forecasts_and_marks_misses() {
        let dir = tempfile::tempdir().unwrap();
        let plan =
            crate::Plan::build(crate::pipelines::quick(), &crate::registry::standard()).unwrap();
        let cache = crate::cache::Cache::open(&dir.path().join("cache")).unwrap();
        let options = super::super::ReportOptions::default();
        let mut cx = super::super::Context {
            plan: &plan,
            cache: &cache,
            keys: vec![None; plan.nodes.len()],
            artifacts: vec![None; plan.nodes.len()],
            options: &options,
            headlines: Vec::new(),
            warnings: Vec::new(),
            facts: Vec::new(),
            run: None,
            dir: dir.path().join("out"),
            cache_href: "../cache".into(),
            figures: 0,
            files: Vec::new(),
        };
        let h = render(&mut cx, &view_of("infer", &attrs()).unwrap());
        assert!(cx.warnings.is_empty(), "{:?}", cx.warnings);
        assert_eq!(cx.figures, 2);
        assert!(
            h.contains("figures/infer-recovery.svg") && h.contains("figures/infer-forecast.svg")
        );
        // g = 1.4 ± 0.1 misses 1.0: marked.
        assert!(
            h.contains(r#"<td class="num bad">1.4 [1.3, 1.5]</td>"#),
            "{h}"
        );
        let svg =
            std::fs::read_to_string(dir.path().join("out/figures/infer-recovery.svg")).unwrap();
        assert!(
            svg.contains("coverage 1/2"),
            "g's panel counts one interval of two"
        );
        let bars =
            std::fs::read_to_string(dir.path().join("out/figures/infer-forecast.svg")).unwrap();
        assert!(
            bars.contains("nearest training sequence") && bars.contains("recovered parameters")
        );
    }
}
