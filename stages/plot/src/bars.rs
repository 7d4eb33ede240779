//! Grouped bars with value labels: a metric for several methods (series) over several groups.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::axes::{self, Axis, Rect, Scale, Side};
use crate::canvas::{self, hline, vline};
use crate::colour::series_colour;
use crate::error::PlotError;
use crate::legend::{Legend, Swatch};
use crate::line::grid;
use crate::range::Finite;
use crate::{Figure, text};

const FIGURE: &str = "grouped bars";

/// Bars of one value per (group, series), grouped along the x axis, each labelled with its value.
///
/// ```
/// use sdt_plot::{Figure, GroupedBars};
///
/// let svg = GroupedBars::new("held-out-view PSNR (dB)", ["symmetric", "symmetry-broken"])
///     .title("Methods by family")
///     .series("MLP field", [35.3, 32.0])
///     .series("voxel grid", [33.1, 30.4])
///     .to_svg()
///     .unwrap();
/// assert!(svg.contains("35.3") && svg.contains("symmetry-broken"));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct GroupedBars {
    title: Option<String>,
    y_label: String,
    groups: Vec<String>,
    series: Vec<(String, Vec<f64>)>,
    significant: usize,
    y_range: Option<(f64, f64)>,
    size: (u32, u32),
}

impl GroupedBars {
    /// Bars of the quantity `y_label` (with units) over `groups` (e.g. families).
    pub fn new<S: Into<String>>(
        y_label: impl Into<String>,
        groups: impl IntoIterator<Item = S>,
    ) -> Self {
        Self {
            title: None,
            y_label: y_label.into(),
            groups: groups.into_iter().map(Into::into).collect(),
            series: Vec::new(),
            significant: 3,
            y_range: None,
            size: (640, 380),
        }
    }

    /// The chart's title.
    #[must_use]
    pub fn title(mut self, title: impl Into<String>) -> Self {
        self.title = Some(title.into());
        self
    }

    /// One series (e.g. a method): a value for each group, in order; NaN for "not measured".
    #[must_use]
    pub fn series(
        mut self,
        label: impl Into<String>,
        values: impl IntoIterator<Item = f64>,
    ) -> Self {
        self.series
            .push((label.into(), values.into_iter().collect()));
        self
    }

    /// Significant digits of the value labels (default 3; 1 to 8).
    #[must_use]
    pub fn significant_digits(mut self, n: usize) -> Self {
        self.significant = n;
        self
    }

    /// A fixed y range (default: from 0, or the lowest value if negative, to above the highest).
    #[must_use]
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }

    /// Width and height in pixels (default 640 × 380; 200 to 4000 each; widened when the group
    /// names need it).
    #[must_use]
    pub fn size(mut self, width: u32, height: u32) -> Self {
        self.size = (width, height);
        self
    }

    fn check(&self) -> Result<(), PlotError> {
        if self.groups.is_empty() || self.series.is_empty() {
            return Err(PlotError::empty(FIGURE, "no group or no series"));
        }
        for (label, v) in &self.series {
            if v.len() != self.groups.len() {
                return Err(PlotError::ShapeMismatch {
                    figure: FIGURE,
                    what: format!("series `{label}`"),
                    expected: vec![self.groups.len()],
                    got: vec![v.len()],
                });
            }
        }
        if !(1..=8).contains(&self.significant) {
            return Err(PlotError::invalid(
                FIGURE,
                "significant_digits",
                self.significant,
                "1 to 8",
            ));
        }
        for (name, v) in [("width", self.size.0), ("height", self.size.1)] {
            if !(200..=4000).contains(&v) {
                return Err(PlotError::invalid(FIGURE, name, v, "200 to 4000 pixels"));
            }
        }
        if let Some((lo, hi)) = self.y_range
            && !(lo.is_finite() && hi.is_finite() && lo < hi)
        {
            return Err(PlotError::invalid(
                FIGURE,
                "y_range",
                (lo, hi),
                "finite, low below high",
            ));
        }
        Ok(())
    }
}

const MARGIN: i32 = 12;

impl Figure for GroupedBars {
    #[allow(clippy::too_many_lines)]
    fn to_svg(&self) -> Result<String, PlotError> {
        self.check()?;
        let (ng, ns) = (self.groups.len(), self.series.len());
        let labels: Vec<Vec<String>> = self
            .series
            .iter()
            .map(|(_, v)| {
                v.iter()
                    .map(|x| text::value(*x, self.significant))
                    .collect()
            })
            .collect();
        let f = Finite::of(self.series.iter().flat_map(|s| s.1.iter().copied()));
        let mut notes = Vec::new();
        if !f.any() {
            notes.push("no finite values".to_owned());
        }
        let legend = Legend {
            heading: None,
            entries: self
                .series
                .iter()
                .enumerate()
                .map(|(i, s)| (s.0.clone(), Swatch::Patch(series_colour(i))))
                .collect(),
        };
        let (lw, _) = legend.size();
        let group_min = text::max_width(&self.groups, text::LABEL) + 16;
        let label_w = text::max_width(labels.iter().flatten(), text::SMALL);
        let (w, h) = (self.size.0 as i32, self.size.1 as i32);
        let top = canvas::title_height(self.title.as_deref()) + 6;
        let right = lw + 2 * MARGIN + 8;
        let bottom = 1
            + axes::TICK_LEN
            + axes::GAP
            + axes::line(text::LABEL)
            + 10
            + canvas::notes_height(notes.len());
        // Value range first with a provisional axis width, then the real one.
        let provisional = Axis::new(Scale::linear((0.0, 1.0)), &self.y_label).width_beside();
        let plot_h = (h - top - bottom).max(40);
        let plot_w = (w - MARGIN - provisional - right).max(ng as i32 * group_min);
        let bar_w = f64::from(plot_w) / ng as f64 * 0.8 / ns as f64;
        let rotate = f64::from(label_w) > bar_w - 2.0;
        // Headroom above the bars for their labels.
        let need = if rotate {
            label_w
        } else {
            axes::line(text::SMALL)
        } + 8;
        let range = self.y_range.unwrap_or_else(|| {
            let (lo, hi) = if f.any() {
                (f.min.min(0.0), f.max.max(0.0))
            } else {
                (0.0, 1.0)
            };
            let hi = if hi > lo { hi } else { lo + 1.0 };
            let room = f64::from(need) / f64::from((plot_h - need).max(1));
            let span = hi - lo;
            (
                if lo < 0.0 { lo - room * span } else { lo },
                hi + room * span,
            )
        });
        let y_axis = Axis::new(Scale::linear(range), &self.y_label)
            .max_ticks((plot_h / 50).clamp(3, 8) as usize);
        let left = MARGIN + y_axis.width_beside();
        let r = Rect::new(left, top, plot_w, plot_h);
        let w = w.max(r.x1 + right);

        let svg_title = self.title.clone().unwrap_or_else(|| self.y_label.clone());
        canvas::render(FIGURE, &svg_title, (w, h), |area, layers| {
            if let Some(t) = &self.title {
                canvas::title(area, t, (r.x0 + r.x1) / 2)?;
            }
            grid(area, r, None, &y_axis)?;
            let ys = &y_axis.scale;
            let base = r.y(ys, 0.0_f64.clamp(range.0, range.1));
            let group_w = f64::from(r.w()) / ng as f64;
            for (g, name) in self.groups.iter().enumerate() {
                let gx = f64::from(r.x0) + g as f64 * group_w;
                for (s, (_, values)) in self.series.iter().enumerate() {
                    let v = values[g];
                    let x0 = (gx + group_w * 0.1 + s as f64 * bar_w).round() as i32;
                    let x1 = (gx + group_w * 0.1 + (s + 1) as f64 * bar_w).round() as i32 - 1;
                    let cx = (x0 + x1) / 2;
                    let label = labels[s][g].as_str();
                    if v.is_finite() {
                        let top_px = r.y(ys, v.clamp(range.0, range.1));
                        let (a, b) = (top_px.min(base), top_px.max(base));
                        area.draw(&Rectangle::new(
                            [(x0, a), (x1, b.max(a + 1))],
                            series_colour(s).plotters().filled(),
                        ))?;
                        let up = v >= 0.0;
                        let y = if up { a - 4 } else { b + 4 };
                        let style = if rotate {
                            text::upward(
                                text::SMALL,
                                if up { HPos::Left } else { HPos::Right },
                                VPos::Center,
                            )
                        } else {
                            text::style(
                                text::SMALL,
                                HPos::Center,
                                if up { VPos::Bottom } else { VPos::Top },
                            )
                        };
                        let x = if rotate { cx - 6 } else { cx };
                        area.draw(&Text::new(label, (x, y), style))?;
                    } else {
                        area.draw(&Text::new(
                            label,
                            (cx, base - 4),
                            text::note(text::SMALL, HPos::Center, VPos::Bottom),
                        ))?;
                    }
                }
                area.draw(&Text::new(
                    name.as_str(),
                    (
                        (gx + group_w / 2.0).round() as i32,
                        r.y1 + 1 + axes::TICK_LEN + axes::GAP,
                    ),
                    text::style(text::LABEL, HPos::Center, VPos::Top),
                ))?;
                if g > 0 {
                    vline(
                        area,
                        gx.round() as i32,
                        r.y1 + 1,
                        r.y1 + 1 + axes::TICK_LEN,
                        text::INK,
                    )?;
                }
            }
            if range.0 < 0.0 && range.1 > 0.0 {
                hline(area, r.x0, r.x1, base, text::INK)?;
            }
            axes::frame(area, r)?;
            axes::vertical(area, r, &y_axis, Side::Left)?;
            legend.draw(area, (r.x1 + MARGIN + 8, r.y0))?;
            layers.notes.clone_from(&notes);
            Ok(())
        })
    }
}
