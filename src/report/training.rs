//! Training, from `model` artifacts: the loss and batch PSNR over the iterations.

use sdt_plot::{Figure, LineChart, Series};

use super::html::{esc, num};
use super::{Context, Section};
use crate::Error;
use crate::schema;
use crate::schema::model::Model;

/// The section.
pub struct Training;

impl Section for Training {
    fn id(&self) -> &'static str {
        "training"
    }

    fn title(&self) -> &'static str {
        "Training"
    }

    fn render(&self, cx: &mut Context<'_>) -> Result<Option<String>, Error> {
        let models: Vec<(usize, schema::model::ModelAttrs, schema::model::History)> = cx
            .of_type(schema::model::TYPE)
            .into_iter()
            .map(|(n, a)| {
                let m = Model::open(a)?;
                Ok((n, m.attrs.clone(), m.history()?))
            })
            .collect::<Result<_, Error>>()?;
        if models.is_empty() {
            return Ok(None);
        }
        let mut h = String::new();
        for (n, attrs, hist) in &models {
            let id = cx.plan.nodes[*n].id.clone();
            let link = cx.artifact_link(*n, &id);
            let last_psnr = hist.psnr.last().copied().unwrap_or(f64::NAN);
            h.push_str(&format!(
                "<p>{link}: the <code>{}</code> field trained for {} iterations on {} sequence{} \
                 (seed {}). The last batch's PSNR is {} dB (peak: the largest training \
                 projection value, {}).</p>\n",
                esc(&attrs.model),
                attrs.iterations,
                attrs.sequence_ids.len(),
                if attrs.sequence_ids.len() == 1 {
                    ""
                } else {
                    "s"
                },
                attrs.seed,
                num(last_psnr, 1),
                super::html::sig(attrs.peak),
            ));
            if hist.iteration.len() < 2 {
                continue;
            }
            let it: Vec<f64> = hist.iteration.iter().map(|&i| f64::from(i)).collect();
            let loss = LineChart::new("training iteration", "loss of the batch")
                .title(format!("Training loss of {id}"))
                .log_y(hist.loss.iter().all(|&l| l > 0.0))
                .series(Series::new(
                    "loss",
                    it.iter().copied().zip(hist.loss.iter().copied()),
                ));
            let psnr = LineChart::new("training iteration", "PSNR of the batch (dB)")
                .title(format!("Training PSNR of {id}"))
                .series(Series::new(
                    "batch PSNR",
                    it.iter().copied().zip(hist.psnr.iter().copied()),
                ));
            let a = cx.figure(
                &format!("{id}-loss"),
                loss.to_svg(),
                "training loss",
                "<b>Training loss</b> of the batch at each progress report (projection misfit \
                 plus the model's regularisation).",
            );
            let b = cx.figure(
                &format!("{id}-psnr"),
                psnr.to_svg(),
                "training PSNR",
                "<b>Training PSNR</b> of the batch's rendered projections against the recorded \
                 ones (training views only).",
            );
            h.push_str(&format!("<div class=\"figure-grid\">{a}{b}</div>\n"));
        }
        Ok(Some(h))
    }
}
