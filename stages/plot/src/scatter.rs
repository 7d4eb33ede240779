//! Parameter recovery: recovered against true values with intervals and the identity line, one
//! panel a parameter.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::axes::{self, Axis, Rect, Scale, Side};
use crate::canvas::{self, Area, DrawError, vline};
use crate::colour::series_colour;
use crate::error::PlotError;
use crate::line::{clip, grid};
use crate::range::{Finite, pad};
use crate::{Figure, text};

const FIGURE: &str = "parameter recovery";

/// One recovered parameter value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The value the data were made with.
    pub truth: f64,
    /// The recovered value (posterior mean, maximum likelihood, ...).
    pub value: f64,
    /// An interval around it (e.g. a 90 % credible interval), if any.
    pub interval: Option<(f64, f64)>,
}

impl Estimate {
    /// An estimate without an interval.
    #[must_use]
    pub fn new(truth: f64, value: f64) -> Self {
        Self {
            truth,
            value,
            interval: None,
        }
    }

    /// With the interval `[lo, hi]`.
    #[must_use]
    pub fn interval(mut self, lo: f64, hi: f64) -> Self {
        self.interval = Some((lo.min(hi), lo.max(hi)));
        self
    }

    fn finite(&self) -> bool {
        self.truth.is_finite()
            && self.value.is_finite()
            && self
                .interval
                .is_none_or(|(a, b)| a.is_finite() && b.is_finite())
    }
}

/// The estimates of one parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct RecoveryPanel {
    name: String,
    estimates: Vec<Estimate>,
}

impl RecoveryPanel {
    /// A panel for the parameter `name` (e.g. `"Atwood number A"`, with units if it has any).
    pub fn new(name: impl Into<String>, estimates: impl IntoIterator<Item = Estimate>) -> Self {
        Self {
            name: name.into(),
            estimates: estimates.into_iter().collect(),
        }
    }
}

/// Recovered against true values, one square panel a parameter, with the identity line, the
/// intervals as error bars and the RMSE and interval coverage written in each panel.
///
/// ```
/// use sdt_plot::{Estimate, Figure, ParameterRecovery, RecoveryPanel};
///
/// let svg = ParameterRecovery::new()
///     .panel(RecoveryPanel::new("Atwood number A", [
///         Estimate::new(0.1, 0.12).interval(0.08, 0.15),
///         Estimate::new(0.5, 0.47).interval(0.41, 0.52),
///     ]))
///     .to_svg()
///     .unwrap();
/// assert!(svg.contains("true Atwood number A") && svg.contains("coverage 2/2"));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterRecovery {
    title: Option<String>,
    panels: Vec<RecoveryPanel>,
    columns: usize,
    panel_size: u32,
}

impl Default for ParameterRecovery {
    fn default() -> Self {
        Self::new()
    }
}

impl ParameterRecovery {
    /// An empty figure (three panels a row, 220 px each).
    #[must_use]
    pub fn new() -> Self {
        Self {
            title: None,
            panels: Vec::new(),
            columns: 3,
            panel_size: 220,
        }
    }

    /// The figure's title.
    #[must_use]
    pub fn title(mut self, title: impl Into<String>) -> Self {
        self.title = Some(title.into());
        self
    }

    /// Adds a parameter's panel.
    #[must_use]
    pub fn panel(mut self, p: RecoveryPanel) -> Self {
        self.panels.push(p);
        self
    }

    /// Panels a row (default 3, at least 1).
    #[must_use]
    pub fn columns(mut self, n: usize) -> Self {
        self.columns = n;
        self
    }

    /// Side of each square panel in pixels (default 220; 100 to 1000).
    #[must_use]
    pub fn panel_size(mut self, px: u32) -> Self {
        self.panel_size = px;
        self
    }
}

/// A panel's common range for both axes.
fn panel_range(p: &RecoveryPanel) -> (f64, f64) {
    let mut f = Finite::of([]);
    for e in p.estimates.iter().filter(|e| e.finite()) {
        f.add(e.truth);
        f.add(e.value);
        if let Some((a, b)) = e.interval {
            f.add(a);
            f.add(b);
        }
    }
    pad(f.span().0, 0.08)
}

/// `RMSE …` and, when every estimate has an interval, `coverage k/n`.
fn summary(est: &[Estimate]) -> Vec<String> {
    if est.is_empty() {
        return vec!["no finite estimates".to_owned()];
    }
    let n = est.len();
    let mse = est.iter().map(|e| (e.value - e.truth).powi(2)).sum::<f64>() / n as f64;
    let mut lines = vec![format!("n = {n}, RMSE {}", text::value(mse.sqrt(), 2))];
    if est.iter().all(|e| e.interval.is_some()) {
        let inside = est
            .iter()
            .filter(|e| {
                e.interval
                    .is_some_and(|(a, b)| a <= e.truth && e.truth <= b)
            })
            .count();
        lines.push(format!("coverage {inside}/{n}"));
    }
    lines
}

const MARGIN: i32 = 12;
const COL_GAP: i32 = 28;

impl Figure for ParameterRecovery {
    fn to_svg(&self) -> Result<String, PlotError> {
        if self.panels.is_empty() {
            return Err(PlotError::empty(FIGURE, "no parameter panel"));
        }
        if self.columns == 0 {
            return Err(PlotError::invalid(FIGURE, "columns", 0, "at least 1"));
        }
        if !(100..=1000).contains(&self.panel_size) {
            return Err(PlotError::invalid(
                FIGURE,
                "panel_size",
                self.panel_size,
                "100 to 1000 pixels",
            ));
        }
        let s = self.panel_size as i32;
        let mut notes = Vec::new();
        let names: Vec<(String, String)> = self
            .panels
            .iter()
            .map(|p| (format!("true {}", p.name), format!("recovered {}", p.name)))
            .collect();
        let axes: Vec<(Axis<'_>, Axis<'_>)> = self
            .panels
            .iter()
            .zip(&names)
            .map(|(p, (xl, yl))| {
                let dropped = p.estimates.iter().filter(|e| !e.finite()).count();
                if dropped > 0 {
                    notes.push(format!(
                        "{}: {dropped} non-finite estimate(s) left out",
                        p.name
                    ));
                }
                let r = Scale::linear(panel_range(p));
                let n = (s / 36).clamp(3, 8) as usize;
                (Axis::new(r, xl).max_ticks(n), Axis::new(r, yl).max_ticks(n))
            })
            .collect();
        let left = axes.iter().map(|a| a.1.width_beside()).max().unwrap_or(0);
        let below = axes.iter().map(|a| a.0.height_below()).max().unwrap_or(0);
        let title_h = canvas::title_height(self.title.as_deref());
        let panel_title_h = axes::line(text::LABEL) + 8;
        let cols = self.columns.min(self.panels.len()) as i32;
        let rows = self.panels.len().div_ceil(self.columns) as i32;
        let cell_w = left + s + COL_GAP;
        let cell_h = panel_title_h + s + below + 16;
        let w = MARGIN + cols * cell_w - COL_GAP + MARGIN;
        let h = title_h + rows * cell_h + canvas::notes_height(notes.len());
        let w = w.max(
            self.title
                .as_deref()
                .map_or(0, |t| text::width(t, text::TITLE) + 2 * MARGIN),
        );

        let svg_title = self.title.clone().unwrap_or_else(|| FIGURE.to_owned());
        canvas::render(FIGURE, &svg_title, (w, h), |area, layers| {
            if let Some(t) = &self.title {
                canvas::title(area, t, w / 2)?;
            }
            for (k, (p, (xa, ya))) in self.panels.iter().zip(&axes).enumerate() {
                let (c, row) = ((k % self.columns) as i32, (k / self.columns) as i32);
                let r = Rect::new(
                    MARGIN + c * cell_w + left,
                    title_h + row * cell_h + panel_title_h,
                    s,
                    s,
                );
                draw_panel(area, r, p, xa, ya)?;
            }
            layers.notes.clone_from(&notes);
            Ok(())
        })
    }
}

fn draw_panel(
    area: &Area<'_>,
    r: Rect,
    p: &RecoveryPanel,
    xa: &Axis<'_>,
    ya: &Axis<'_>,
) -> Result<(), DrawError> {
    area.draw(&Text::new(
        p.name.as_str(),
        ((r.x0 + r.x1) / 2, r.y0 - axes::line(text::LABEL) - 5),
        text::style(text::LABEL, HPos::Center, VPos::Top),
    ))?;
    grid(area, r, Some(xa), ya)?;
    let (xs, ys) = (&xa.scale, &ya.scale);
    // The identity line, dashed, corner to corner of the common range.
    let a = (f64::from(r.x0), f64::from(r.y1));
    let b = (f64::from(r.x1), f64::from(r.y0));
    let n = 24;
    for i in (0..n).step_by(2) {
        let t0 = f64::from(i) / f64::from(n);
        let t1 = f64::from(i + 1) / f64::from(n);
        let p0 = (a.0 + t0 * (b.0 - a.0), a.1 + t0 * (b.1 - a.1));
        let p1 = (a.0 + t1 * (b.0 - a.0), a.1 + t1 * (b.1 - a.1));
        area.draw(&PathElement::new(
            vec![
                (p0.0.round() as i32, p0.1.round() as i32),
                (p1.0.round() as i32, p1.1.round() as i32),
            ],
            RGBColor(120, 120, 120).stroke_width(1),
        ))?;
    }
    let colour = series_colour(0);
    let est: Vec<Estimate> = p
        .estimates
        .iter()
        .copied()
        .filter(Estimate::finite)
        .collect();
    for e in &est {
        let x = r.x(xs, e.truth);
        if let Some((lo, hi)) = e.interval {
            let (y0, y1) = (f64::from(r.y(ys, hi)), f64::from(r.y(ys, lo)));
            if let Some((p0, p1)) = clip((f64::from(x), y0), (f64::from(x), y1), r) {
                let (top, bottom) = (p0.1.round() as i32, p1.1.round() as i32);
                vline(area, x, top, bottom + 1, colour.plotters())?;
                for cap in [top, bottom] {
                    area.draw(&Rectangle::new(
                        [(x - 3, cap), (x + 4, cap + 1)],
                        colour.plotters().filled(),
                    ))?;
                }
            }
        }
        let q = r.px(xs, ys, (e.truth, e.value));
        area.draw(&Circle::new(q, 4, colour.plotters().filled()))?;
        area.draw(&Circle::new(q, 4, WHITE.stroke_width(1)))?;
    }
    let lines = summary(&est);
    let box_w = text::max_width(&lines, text::SMALL) + 8;
    let box_h = lines.len() as i32 * axes::line(text::SMALL) + 6;
    area.draw(&Rectangle::new(
        [(r.x0 + 2, r.y0 + 2), (r.x0 + 2 + box_w, r.y0 + 2 + box_h)],
        WHITE.mix(0.85).filled(),
    ))?;
    for (i, line) in lines.iter().enumerate() {
        area.draw(&Text::new(
            line.as_str(),
            (r.x0 + 6, r.y0 + 5 + i as i32 * axes::line(text::SMALL)),
            text::style(text::SMALL, HPos::Left, VPos::Top),
        ))?;
    }
    axes::frame(area, r)?;
    axes::vertical(area, r, ya, Side::Left)?;
    axes::bottom(area, r, xa)
}
