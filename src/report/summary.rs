//! The page around the sections: head, title, contents, the summary at the top (headline numbers
//! and key facts), and the footer.

use std::fmt::Write as _;

use super::html::{esc, num};
use super::reconstruction::{
    EvalNode, Group, best_baseline, fitted_views, heldout_time_psnr, method_scores,
};
use super::{Context, GENERATOR, Headline, Section};
use crate::Error;

/// The style sheet, inlined into the page.
const CSS: &str = include_str!("style.css");

/// What the page ended up holding.
pub struct Written {
    /// Section ids, in page order.
    pub sections: Vec<String>,
    /// The run whose nodes it lists.
    pub run: Option<String>,
}

/// The headline numbers of some evaluations: per evaluation the held-out volume PSNR of the
/// field against the best baseline, the held-out-view PSNR, the sphere-region PSNR and the
/// training sequences' held-out-time volume PSNR.
pub fn result_headlines(evals: &[EvalNode]) -> Vec<Headline> {
    let mut out = Vec::new();
    for ev in evals {
        let of = |s: &str| {
            if evals.len() > 1 {
                format!("{s} ({})", ev.id)
            } else {
                s.to_string()
            }
        };
        let node = Some(ev.id.clone());
        let held = ev.cases(Group::HeldOut);
        let scores = method_scores(&ev.field_name(), &held);
        if let Some(field) = scores.first() {
            let (views, dirs) = fitted_views(&held);
            let against = best_baseline(&scores).map_or_else(
                || "no baseline was run".to_string(),
                |b| format!("best baseline {} {} dB", b.name, num(b.volume_psnr, 1)),
            );
            out.push(Headline {
                label: of("held-out volume PSNR"),
                value: format!("{} dB", num(field.volume_psnr, 1)),
                detail: format!(
                    "{} inside the support vs {against}; {} held-out sequence{}, {} view{} ({} direction{}) per frame",
                    field.name,
                    held.len(),
                    if held.len() == 1 { "" } else { "s" },
                    num(views, 0),
                    if views == 1.0 { "" } else { "s" },
                    num(dirs, 0),
                    if dirs == 1.0 { "" } else { "s" },
                ),
                node: node.clone(),
            });
            let ssim = super::reconstruction::mean(held.iter().map(|c| c.2.heldout.ssim));
            out.push(Headline {
                label: of("held-out-view PSNR"),
                value: format!("{} dB", num(field.view_psnr, 1)),
                detail: format!(
                    "SSIM {}; views of the held-out sequences in directions not fitted",
                    num(ssim, 3)
                ),
                node: node.clone(),
            });
            if field.region_psnr.is_finite() {
                let best = scores
                    .iter()
                    .filter(|s| !s.field && s.region_psnr.is_finite())
                    .max_by(|a, b| a.region_psnr.total_cmp(&b.region_psnr));
                out.push(Headline {
                    label: of("sphere-region PSNR"),
                    value: format!("{} dB", num(field.region_psnr, 1)),
                    detail: best.map_or_else(
                        || "around the embedded spheres".to_string(),
                        |b| {
                            format!(
                                "around the embedded spheres, vs {} {} dB",
                                b.name,
                                num(b.region_psnr, 1)
                            )
                        },
                    ),
                    node: node.clone(),
                });
            }
        }
        let training = ev.cases(Group::Training);
        let later = heldout_time_psnr(&training);
        if later.is_finite() {
            out.push(Headline {
                label: of("held-out-time volume PSNR"),
                value: format!("{} dB", num(later, 1)),
                detail: format!(
                    "the field's volumes of {} training sequence{} at later frames no view shows",
                    training.len(),
                    if training.len() == 1 { "" } else { "s" }
                ),
                node,
            });
        }
    }
    out
}

/// The whole page.
pub fn page(
    cx: &mut Context<'_>,
    sections: &[Box<dyn Section>],
    missing: usize,
) -> Result<(String, Written), Error> {
    let mut bodies: Vec<(&'static str, &'static str, String)> = Vec::new();
    for s in sections {
        match s.render(cx) {
            Ok(Some(body)) => bodies.push((s.id(), s.title(), body)),
            Ok(None) => {}
            Err(e) => {
                let note = cx.warn(format!("section `{}` could not be made: {e}", s.title()));
                bodies.push((s.id(), s.title(), note));
            }
        }
    }
    let spec = &cx.plan.spec;
    let title = cx
        .options
        .title
        .clone()
        .unwrap_or_else(|| format!("sdt report · {}", spec.name));
    let mut h = String::new();
    let _ = write!(
        h,
        "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n{GENERATOR}\n\
         <title>{}</title>\n<style>\n{CSS}</style>\n</head>\n<body>\n",
        esc(&title)
    );
    let _ = write!(
        h,
        "<header class=\"masthead\"><p class=\"kicker\">sdt report</p><h1>{}</h1>",
        esc(&title)
    );
    if let Some(d) = &spec.description {
        let _ = write!(h, "<p class=\"lede\">{}</p>", esc(d));
    }
    let stages = cx.plan.stages.len();
    let nodes = cx.plan.nodes.len();
    let _ = writeln!(
        h,
        "<p class=\"meta\">pipeline <code>{}</code> from <code>{}</code> · {stages} stages · \
         {nodes} nodes{} · sdt {}</p></header>",
        esc(&spec.name),
        esc(&spec.source.name),
        if missing > 0 {
            format!(" · {missing} without an artifact in the cache (not shown)")
        } else {
            String::new()
        },
        env!("CARGO_PKG_VERSION")
    );
    h.push_str("<nav class=\"toc\" aria-label=\"contents\"><ol>");
    h.push_str("<li><a href=\"#summary\">Summary</a></li>");
    for (id, t, _) in &bodies {
        let _ = write!(h, "<li><a href=\"#{id}\">{}</a></li>", esc(t));
    }
    h.push_str("</ol></nav>\n<main>\n");
    let _ = write!(
        h,
        "<section id=\"summary\"><h2>Summary</h2>\n{}</section>\n",
        summary_body(cx)
    );
    for (id, t, body) in &bodies {
        let _ = write!(
            h,
            "<section id=\"{id}\"><h2>{}</h2>\n{body}</section>\n",
            esc(t)
        );
    }
    h.push_str(
        "</main>\n<footer><p>Made by <code>sdt report</code> from the pipeline and the \
         artifacts in its cache; it fetches nothing and needs no network. Figures are SVG files \
         in <code>figures/</code>; links to artifacts point into the cache.</p></footer>\n\
         </body>\n</html>\n",
    );
    let mut ids: Vec<String> = vec!["summary".into()];
    ids.extend(bodies.iter().map(|b| b.0.to_string()));
    Ok((
        h,
        Written {
            sections: ids,
            run: cx.run.clone(),
        },
    ))
}

fn summary_body(cx: &Context<'_>) -> String {
    let mut h = String::new();
    if !cx.headlines.is_empty() {
        h.push_str("<div class=\"cards\">");
        for c in &cx.headlines {
            let _ = write!(
                h,
                "<div class=\"card\"><div class=\"card-label\">{}</div>\
                 <div class=\"card-value\">{}</div><div class=\"card-detail\">{}</div></div>",
                esc(&c.label),
                esc(&c.value),
                esc(&c.detail)
            );
        }
        h.push_str("</div>\n");
    } else {
        h.push_str(
            "<p>No evaluation is cached for this pipeline yet, so there are no reconstruction \
             scores to summarise.</p>\n",
        );
    }
    if !cx.facts.is_empty() {
        h.push_str("<dl class=\"facts\">");
        for (k, v) in &cx.facts {
            let _ = write!(h, "<dt>{}</dt><dd>{v}</dd>", esc(k));
        }
        h.push_str("</dl>\n");
    }
    if !cx.warnings.is_empty() {
        let _ = writeln!(
            h,
            "<p class=\"warning\">{} part{} of this report could not be made; see the notes below.</p>",
            cx.warnings.len(),
            if cx.warnings.len() == 1 { "" } else { "s" }
        );
    }
    h
}
