//! Reconstruction results, from `evaluate` artifacts: the field beside every classical baseline
//! on held-out and training sequences, per sequence, by view angle, through fine-tuning, over
//! the number of views, and as slices against the ground truth.

mod figures;

use sdt_field::{CaseMetrics, EvaluationMetrics};

use super::html::{Cell, Table, esc, num};
use super::{Context, Section};
use crate::Error;
use crate::artifact::ArtifactReader;
use crate::plan::{NodeIdx, Plan};
use crate::schema;
use crate::schema::evaluation::{CaseEntry, Evaluation, EvaluationAttrs};
use crate::schema::projections::Projections;

/// One `evaluate` node's artifact, read.
#[derive(Debug, Clone)]
pub struct EvalNode {
    /// The node.
    pub node: NodeIdx,
    /// Its id.
    pub id: String,
    /// Its attributes (the cases, in `metrics.cases` order).
    pub attrs: EvaluationAttrs,
    /// Every number.
    pub metrics: EvaluationMetrics,
}

/// The two groups of cases an evaluation scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    /// Held-out sequences, with their fine-tuned codes.
    HeldOut,
    /// Training sequences, at their held-out views and times.
    Training,
}

impl Group {
    fn role(self) -> &'static str {
        match self {
            Group::HeldOut => "held_out",
            Group::Training => "training",
        }
    }

    /// How the page names it.
    pub fn name(self) -> &'static str {
        match self {
            Group::HeldOut => "held-out sequences",
            Group::Training => "training sequences",
        }
    }
}

impl EvalNode {
    /// The cases of `group`, each with its entry and its metrics.
    pub fn cases(&self, group: Group) -> Vec<(usize, &CaseEntry, &CaseMetrics)> {
        self.attrs
            .cases
            .iter()
            .zip(&self.metrics.cases)
            .enumerate()
            .filter(|(_, (e, _))| e.role == group.role())
            .map(|(k, (e, m))| (k, e, m))
            .collect()
    }

    /// The model's name as the page shows it.
    pub fn field_name(&self) -> String {
        format!("field ({})", self.attrs.model)
    }
}

/// Every cached evaluation of the plan, in plan order.
///
/// # Errors
/// When an evaluation's metrics cannot be read, or do not match its cases.
pub fn read_all(plan: &Plan, artifacts: &[Option<ArtifactReader>]) -> Result<Vec<EvalNode>, Error> {
    let mut out = Vec::new();
    for (n, a) in artifacts.iter().enumerate() {
        let Some(a) = a else { continue };
        if plan.nodes[n].output != schema::evaluation::TYPE {
            continue;
        }
        let ev = Evaluation::open(a)?;
        let metrics = ev.metrics()?;
        let ids: Vec<&str> = ev.attrs.cases.iter().map(|c| c.id.as_str()).collect();
        let mids: Vec<&str> = metrics
            .cases
            .iter()
            .map(|c| c.sequence_id.as_str())
            .collect();
        if ids != mids {
            return Err(Error::Failed(format!(
                "{}: its cases {ids:?} and its metrics' cases {mids:?} differ",
                plan.nodes[n].id
            )));
        }
        out.push(EvalNode {
            node: n,
            id: plan.nodes[n].id.clone(),
            attrs: ev.attrs,
            metrics,
        });
    }
    Ok(out)
}

/// The mean of the finite values (NaN when there are none).
pub fn mean(values: impl IntoIterator<Item = f64>) -> f64 {
    let (s, k) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((0.0, 0usize), |(s, k), v| (s + v, k + 1));
    if k == 0 { f64::NAN } else { s / k as f64 }
}

/// One method's scores over a group of cases (means over the cases).
#[derive(Debug, Clone, PartialEq)]
pub struct MethodScores {
    /// `field (default)`, or a baseline's name.
    pub name: String,
    /// Whether it is the field.
    pub field: bool,
    /// Volume PSNR inside the support (dB), over the frames with fitted views.
    pub volume_psnr: f64,
    /// Volume SSIM inside the support, same frames.
    pub volume_ssim: f64,
    /// Volume PSNR over the whole box (dB), same frames.
    pub box_psnr: f64,
    /// PSNR in the spheres' neighbourhoods (dB; NaN without spheres).
    pub region_psnr: f64,
    /// PSNR of held-out views (dB): rendered by the field, reprojected from a baseline's volume.
    pub view_psnr: f64,
}

/// A baseline's name as a reader knows it.
pub fn baseline_name(b: sdt_field::Baseline) -> String {
    let raw = serde_json::to_value(b)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_else(|| format!("{b:?}"));
    let (method, support) = match raw.strip_suffix("_support") {
        Some(m) => (m.to_string(), true),
        None => (raw.clone(), false),
    };
    let method = match method.as_str() {
        "fbp" => "FBP".to_string(),
        "sirt" => "SIRT".to_string(),
        "cgls" => "CGLS".to_string(),
        "abel" => "Abel inversion".to_string(),
        other => other.replace('_', " "),
    };
    if support {
        format!("{method} + support")
    } else {
        method
    }
}

/// The field's and every baseline's scores over `cases`: the field first, then the baselines
/// by decreasing volume PSNR.
pub fn method_scores(
    field: &str,
    cases: &[(usize, &CaseEntry, &CaseMetrics)],
) -> Vec<MethodScores> {
    if cases.is_empty() {
        return Vec::new();
    }
    let regions = |r: &[f64]| mean(r.iter().copied());
    let mut out = vec![MethodScores {
        name: field.to_string(),
        field: true,
        volume_psnr: mean(cases.iter().map(|c| c.2.volume.fitted_frames.psnr)),
        volume_ssim: mean(cases.iter().map(|c| c.2.volume.fitted_frames.ssim)),
        box_psnr: mean(cases.iter().map(|c| c.2.volume.fitted_frames_box.psnr)),
        // Over the fitted frames, as the volume scores and the baselines (evaluations made
        // before `region_psnr_fitted` existed have only the mean over every frame).
        region_psnr: mean(cases.iter().map(|c| {
            let v = &c.2.volume;
            regions(if v.region_psnr_fitted.is_empty() {
                &v.region_psnr
            } else {
                &v.region_psnr_fitted
            })
        })),
        view_psnr: mean(cases.iter().map(|c| c.2.heldout.psnr)),
    }];
    let mut methods: Vec<sdt_field::Baseline> = Vec::new();
    for c in cases {
        for b in &c.2.baselines {
            if !methods.contains(&b.method) {
                methods.push(b.method);
            }
        }
    }
    let mut baselines: Vec<MethodScores> = methods
        .into_iter()
        .map(|m| {
            let of = |f: &dyn Fn(&sdt_field::BaselineMetrics) -> f64| {
                mean(
                    cases
                        .iter()
                        .flat_map(|c| c.2.baselines.iter().filter(|b| b.method == m).map(f)),
                )
            };
            MethodScores {
                name: baseline_name(m),
                field: false,
                volume_psnr: of(&|b| b.volume.mean.psnr),
                volume_ssim: of(&|b| b.volume.mean.ssim),
                box_psnr: of(&|b| b.volume.mean_box.psnr),
                region_psnr: of(&|b| regions(&b.volume.region_psnr)),
                view_psnr: of(&|b| b.volume.heldout_psnr),
            }
        })
        .collect();
    baselines.sort_by(|a, b| b.volume_psnr.total_cmp(&a.volume_psnr));
    out.extend(baselines);
    out
}

/// The best baseline (highest volume PSNR) of a group's scores.
pub fn best_baseline(scores: &[MethodScores]) -> Option<&MethodScores> {
    scores
        .iter()
        .filter(|s| !s.field && s.volume_psnr.is_finite())
        .max_by(|a, b| a.volume_psnr.total_cmp(&b.volume_psnr))
}

/// Views fitted per frame (mean over the frames that have some) and distinct directions among
/// them, means over `cases`.
pub fn fitted_views(cases: &[(usize, &CaseEntry, &CaseMetrics)]) -> (f64, f64) {
    let per_case = |m: &CaseMetrics| -> (f64, f64) {
        let frames: Vec<usize> = (0..m.fitted_views.len())
            .filter(|&t| !m.fitted_views[t].is_empty())
            .collect();
        (
            mean(frames.iter().map(|&t| m.fitted_views[t].len() as f64)),
            mean(
                frames
                    .iter()
                    .filter_map(|&t| m.unique_fit_directions.get(t))
                    .map(|&d| d as f64),
            ),
        )
    };
    let v: Vec<(f64, f64)> = cases.iter().map(|c| per_case(c.2)).collect();
    (mean(v.iter().map(|x| x.0)), mean(v.iter().map(|x| x.1)))
}

/// Volume PSNR inside the support over the frames without fitted views (a training sequence's
/// held-out later times), mean over `cases`; NaN when every frame had views.
pub fn heldout_time_psnr(cases: &[(usize, &CaseEntry, &CaseMetrics)]) -> f64 {
    mean(cases.iter().map(|c| {
        let m = c.2;
        mean(
            (0..m.fitted_views.len())
                .filter(|&t| m.fitted_views[t].is_empty())
                .filter_map(|t| m.volume.psnr_per_frame.get(t).copied()),
        )
    }))
}

/// The section.
pub struct Reconstruction;

impl Section for Reconstruction {
    fn id(&self) -> &'static str {
        "reconstruction"
    }

    fn title(&self) -> &'static str {
        "Reconstruction"
    }

    fn render(&self, cx: &mut Context<'_>) -> Result<Option<String>, Error> {
        let evals = read_all(cx.plan, &cx.artifacts)?;
        if evals.is_empty() {
            return Ok(None);
        }
        cx.headlines
            .extend(super::summary::result_headlines(&evals));
        let mut h = String::from(READING_NOTE);
        if evals.len() > 1 {
            h.push_str(&figures::sparsity(cx, &evals));
        }
        for ev in &evals {
            if evals.len() > 1 {
                h.push_str(&format!("<h3>{}</h3>\n", cx.artifact_link(ev.node, &ev.id)));
            }
            h.push_str(&comparison_table(ev).render());
            h.push_str(&sequence_table(cx, ev).render());
            h.push_str(&angular_table(ev));
            h.push_str(&figures::progression(cx, ev));
            h.push_str(&figures::slices(cx, ev));
            h.push_str(&figures::fronts(cx, ev));
        }
        Ok(Some(h))
    }
}

const READING_NOTE: &str = "<p class=\"note\">How to read these numbers. Volume scores compare \
the reconstructed attenuation μ with the ground truth <em>inside the support</em> (the material \
cylinder of radius R, full height), where the material is; the whole box, whose air outside the \
cylinder a support-aware method gets right for free, is given for reference. Every PSNR's peak is \
stated: volumes use max − min of the ground truth, views max − min of the sequence's projections. \
Held-out views never include the mirror (θ + 180°) of a fitted view, which carries the same line \
integrals in a parallel beam. The classical baselines see only the fitted views; the field also \
has what training learned. One view cannot fix the depth of an off-axis feature: from a single \
direction, the field's sphere position along the ray is its prior's guess.</p>\n";

/// A group of cases with its methods' scores.
type Scored<'a> = (
    Group,
    Vec<MethodScores>,
    Vec<(usize, &'a CaseEntry, &'a CaseMetrics)>,
);

/// A cell of the comparison: value, digits, and how to read it from any method's scores.
type ScoreCell = (f64, usize, fn(&MethodScores) -> f64);

/// The field beside every baseline, held-out and training sequences side by side.
fn comparison_table(ev: &EvalNode) -> Table {
    let groups: Vec<Scored<'_>> = [Group::HeldOut, Group::Training]
        .into_iter()
        .map(|g| {
            let cases = ev.cases(g);
            (g, method_scores(&ev.field_name(), &cases), cases)
        })
        .filter(|(_, s, _)| !s.is_empty())
        .collect();
    let cols = 4;
    let mut names: Vec<String> = Vec::new();
    for (_, s, _) in &groups {
        for m in s {
            if !names.contains(&m.name) {
                names.push(m.name.clone());
            }
        }
    }
    let mut head1 = vec![Cell::text("")];
    let mut head2 = vec![Cell::text("method")];
    let mut caption = String::from(
        "<b>Volume and view scores, mean over sequences.</b> Volume PSNR (dB) and SSIM inside the \
         support over the frames with fitted views; region: PSNR in the neighbourhood of each \
         embedded sphere (1.5 × its radius); views: PSNR of held-out views (the field renders \
         them, a baseline's volume is reprojected). Best of each column in bold.",
    );
    for (g, _, cases) in &groups {
        let (views, dirs) = fitted_views(cases);
        head1.push(
            Cell::html(format!(
                "{} <span class=\"muted\">({} · {} view{} per frame, {} direction{})</span>",
                esc(g.name()),
                cases.len(),
                num(views, 0),
                if views == 1.0 { "" } else { "s" },
                num(dirs, 0),
                if dirs == 1.0 { "" } else { "s" },
            ))
            .span(cols)
            .class("group"),
        );
        head2.extend(
            ["volume PSNR", "volume SSIM", "region PSNR", "view PSNR"]
                .into_iter()
                .map(Cell::right),
        );
    }
    if groups.iter().any(|(g, _, _)| *g == Group::Training) {
        caption.push_str(
            " Training sequences are scored at their held-out views and times with the codes \
             training learned; their fitted frames are the training frames.",
        );
    }
    let mut t = Table::new().caption(caption).head(head1).head(head2);
    for name in &names {
        let mut row = vec![Cell::text(name)];
        for (_, scores, _) in &groups {
            let best = |f: fn(&MethodScores) -> f64| {
                scores
                    .iter()
                    .map(f)
                    .filter(|v| v.is_finite())
                    .fold(f64::NEG_INFINITY, f64::max)
            };
            match scores.iter().find(|s| &s.name == name) {
                Some(s) => {
                    let cells: [ScoreCell; 4] = [
                        (s.volume_psnr, 1, |m| m.volume_psnr),
                        (s.volume_ssim, 3, |m| m.volume_ssim),
                        (s.region_psnr, 1, |m| m.region_psnr),
                        (s.view_psnr, 1, |m| m.view_psnr),
                    ];
                    for (v, d, f) in cells {
                        let c = Cell::num(v, d);
                        row.push(if v.is_finite() && v == best(f) {
                            c.class("best")
                        } else {
                            c
                        });
                    }
                }
                None => row.extend((0..cols).map(|_| Cell::text(""))),
            }
        }
        t.row(row);
    }
    t
}

/// One row per case: what it is and how each method did on it.
fn sequence_table(cx: &Context<'_>, ev: &EvalNode) -> Table {
    let training = !ev.cases(Group::Training).is_empty();
    let mut labels = vec![
        "sequence",
        "role",
        "variant",
        "A",
        "g",
        "a₀",
        "field",
        "best baseline",
        "region",
        "whole box",
        "views",
    ];
    if training {
        labels.push("held-out times");
    }
    let mut t = Table::new()
        .class("compact")
        .caption(
            "<b>Per sequence.</b> Volume PSNR (dB) inside the support for the field and for the \
             best baseline on that sequence; region: the field's PSNR around the spheres; whole \
             box: the field's volume PSNR over the box; views: held-out-view PSNR (dB) / SSIM and \
             the distinct held-out directions per frame. Training sequences also give the field's \
             volume PSNR at the held-out later times, which no view shows.",
        )
        .head(labels.into_iter().map(|l| {
            if matches!(l, "sequence" | "role" | "variant" | "best baseline") {
                Cell::text(l)
            } else {
                Cell::right(l)
            }
        }));
    for g in [Group::HeldOut, Group::Training] {
        for (_, e, m) in ev.cases(g) {
            let proj = cx
                .by_id(&e.node, Some(e.digest))
                .and_then(|(_, a)| Projections::open(a).ok());
            let physical = proj.as_ref().and_then(|p| p.attrs.physical);
            let variant = proj
                .as_ref()
                .and_then(|p| p.attrs.variant.clone())
                .unwrap_or_default();
            let best = m
                .baselines
                .iter()
                .filter(|b| b.volume.mean.psnr.is_finite())
                .max_by(|a, b| a.volume.mean.psnr.total_cmp(&b.volume.mean.psnr));
            let phys = |f: fn(&schema::PhysicalParams) -> f64| {
                physical
                    .as_ref()
                    .map_or(Cell::text("—"), |p| Cell::right(super::html::sig(f(p))))
            };
            let mut row = vec![
                Cell::html(cx.artifact_link(cx.plan.node_by_id(&e.node).unwrap_or(ev.node), &e.id)),
                Cell::text(g.name().trim_end_matches(" sequences")),
                Cell::text(&variant),
                phys(|p| p.atwood),
                phys(|p| p.gravity),
                phys(|p| p.amplitude),
                Cell::num(m.volume.fitted_frames.psnr, 1),
                best.map_or(Cell::text("—"), |b| {
                    Cell::html(format!(
                        "{} <span class=\"muted\">{}</span>",
                        num(b.volume.mean.psnr, 1),
                        esc(&baseline_name(b.method))
                    ))
                }),
                Cell::num(mean(m.volume.region_psnr.iter().copied()), 1),
                Cell::num(m.volume.fitted_frames_box.psnr, 1),
                Cell::right(format!(
                    "{} / {} · {}",
                    num(m.heldout.psnr, 1),
                    num(m.heldout.ssim, 3),
                    num(mean(m.heldout_directions.iter().map(|&d| d as f64)), 0)
                )),
            ];
            if training {
                row.push(Cell::num(heldout_time_psnr(&[(0, e, m)]), 1));
            }
            t.row(row);
        }
    }
    t
}

/// PSNR and SSIM by view angle, for the held-out sequences (the paper's angular table).
fn angular_table(ev: &EvalNode) -> String {
    let cases = ev.cases(Group::HeldOut);
    let Some((_, _, first)) = cases.first() else {
        return String::new();
    };
    if first.angular.is_empty() {
        return String::new();
    }
    let per_case = cases.len() <= 4;
    let mut head = vec![
        Cell::right("angle"),
        Cell::right("nearest view"),
        Cell::right("mean PSNR"),
        Cell::right("mean SSIM"),
    ];
    if per_case {
        head.extend(
            cases
                .iter()
                .map(|(_, e, _)| Cell::right(format!("{} PSNR / SSIM", e.id))),
        );
    }
    let mut t = Table::new()
        .class("compact")
        .caption(
            "<b>By view angle</b>, held-out sequences: each angle scored at its nearest view, \
             mean over frames. ◆ marks a direction that was fitted in some frame (the view or \
             its mirror at θ ± 180°), which is not a held-out direction.",
        )
        .head(head);
    for (i, row) in first.angular.iter().enumerate() {
        let rows: Vec<&sdt_field::AngleRow> =
            cases.iter().filter_map(|c| c.2.angular.get(i)).collect();
        let fitted = rows.iter().any(|r| r.fitted_direction);
        let mut cells = vec![
            Cell::right(format!("{}°", num(row.angle_deg, 0))),
            Cell::right(format!(
                "{} ({}°){}",
                row.view,
                num(row.view_angle_deg, 1),
                if fitted { " ◆" } else { "" }
            )),
            Cell::num(mean(rows.iter().map(|r| r.scores.psnr)), 1),
            Cell::num(mean(rows.iter().map(|r| r.scores.ssim)), 3),
        ];
        if per_case {
            cells.extend(rows.iter().map(|r| {
                Cell::right(format!(
                    "{} / {}",
                    num(r.scores.psnr, 1),
                    num(r.scores.ssim, 3)
                ))
            }));
        }
        t.row(cells);
    }
    t.render()
}
