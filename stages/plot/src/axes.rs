//! Axes drawn by hand on plotters' primitives: a frame, outward ticks on whole pixels, tick labels
//! with shared decimals, and axis labels whose room is computed before anything is drawn.

use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::canvas::{Area, DrawError, hline, vline};
use crate::text;

/// Tick length, and the gap between a tick and its label or a label and the next.
pub(crate) const TICK_LEN: i32 = 5;
pub(crate) const GAP: i32 = 4;

/// A linear or logarithmic map from data values onto `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Scale {
    pub lo: f64,
    pub hi: f64,
    pub log: bool,
}

impl Scale {
    pub fn linear((lo, hi): (f64, f64)) -> Self {
        Self { lo, hi, log: false }
    }

    pub fn log((lo, hi): (f64, f64)) -> Self {
        Self { lo, hi, log: true }
    }

    /// Where `v` lies on the axis, 0 at `lo` and 1 at `hi` (not clamped).
    pub fn frac(&self, v: f64) -> f64 {
        if self.log {
            (v.ln() - self.lo.ln()) / (self.hi.ln() - self.lo.ln())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        }
    }

    /// Tick values inside the axis, about `max` of them at most.
    pub fn ticks(&self, max: usize) -> Vec<f64> {
        let (lo, hi) = (self.lo.min(self.hi), self.lo.max(self.hi));
        if !(hi - lo).is_finite() || hi <= lo {
            // A span past f64's range (data near ±1e308): just the ends, when they are numbers.
            return [lo, hi].into_iter().filter(|v| v.is_finite()).collect();
        }
        let eps = (hi - lo).abs() * 1e-9;
        let inside = |v: &f64| *v >= lo - eps && *v <= hi + eps;
        let mut t: Vec<f64> = if self.log {
            log_ticks(lo, hi, max)
        } else {
            RangedCoordf64::from(lo..hi).key_points(max.max(2))
        };
        t.retain(inside);
        t.sort_by(f64::total_cmp);
        t.dedup();
        t
    }

    /// Labels of `ticks` (from [`Scale::ticks`]).
    pub fn labels(&self, ticks: &[f64]) -> Vec<String> {
        if self.log {
            ticks.iter().map(|v| text::log_tick_label(*v)).collect()
        } else {
            text::tick_labels(ticks)
        }
    }
}

/// Powers of ten in `[lo, hi]` (every n-th when there are many), with 2× and 5× between them
/// when there are fewer than three.
fn log_ticks(lo: f64, hi: f64, max: usize) -> Vec<f64> {
    let (a, b) = (lo.log10().ceil() as i32, hi.log10().floor() as i32);
    let decades: Vec<i32> = (a..=b).collect();
    if decades.len() >= 3 {
        let step = decades.len().div_ceil(max.max(2));
        return decades
            .iter()
            .filter(|&&e| ((e - a) as usize).is_multiple_of(step))
            .map(|&e| 10f64.powi(e))
            .collect();
    }
    let mut t = Vec::new();
    for e in (a - 1)..=(b + 1) {
        for m in [1.0, 2.0, 5.0] {
            t.push(m * 10f64.powi(e));
        }
    }
    t
}

/// The data rectangle of a plot, in figure pixels (`x1`, `y1` exclusive).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Rect {
    pub x0: i32,
    pub y0: i32,
    pub x1: i32,
    pub y1: i32,
}

impl Rect {
    pub fn new(x0: i32, y0: i32, w: i32, h: i32) -> Self {
        Self {
            x0,
            y0,
            x1: x0 + w,
            y1: y0 + h,
        }
    }
    pub fn w(&self) -> i32 {
        self.x1 - self.x0
    }
    pub fn h(&self) -> i32 {
        self.y1 - self.y0
    }
    /// The pixel column of `v` on `xs`.
    pub fn x(&self, xs: &Scale, v: f64) -> i32 {
        self.x0 + (xs.frac(v) * f64::from(self.w())).round() as i32
    }
    /// The pixel row of `v` on `ys` (upwards).
    pub fn y(&self, ys: &Scale, v: f64) -> i32 {
        self.y1 - (ys.frac(v) * f64::from(self.h())).round() as i32
    }
    pub fn px(&self, xs: &Scale, ys: &Scale, (x, y): (f64, f64)) -> (i32, i32) {
        (self.x(xs, x), self.y(ys, y))
    }
}

/// One axis as drawn: its scale, its label and whether tick values are written.
#[derive(Debug, Clone)]
pub(crate) struct Axis<'a> {
    pub scale: Scale,
    pub label: Option<&'a str>,
    pub tick_labels: bool,
    pub max_ticks: usize,
    /// Ticks only at whole numbers (indices).
    pub integer: bool,
    /// The label as drawn: its lines and their size (see [`Axis::fit_to`]).
    lines: Vec<String>,
    label_px: u32,
}

impl<'a> Axis<'a> {
    pub fn new(scale: Scale, label: &'a str) -> Self {
        let label = (!label.is_empty()).then_some(label);
        Self {
            scale,
            label,
            tick_labels: true,
            max_ticks: 6,
            integer: false,
            lines: label.map(str::to_owned).into_iter().collect(),
            label_px: text::LABEL,
        }
    }

    pub fn bare(scale: Scale) -> Self {
        Self::new(scale, "").unlabelled()
    }

    pub fn max_ticks(mut self, n: usize) -> Self {
        self.max_ticks = n;
        self
    }

    /// Ticks only at whole numbers.
    pub fn integer(mut self) -> Self {
        self.integer = true;
        self
    }

    /// Without tick labels or an axis label.
    pub fn unlabelled(mut self) -> Self {
        self.tick_labels = false;
        self.label = None;
        self.lines.clear();
        self
    }

    /// Fits the label into `avail` pixels along the axis: a smaller size, then two lines
    /// (broken at the space nearest the middle) if it must.
    pub fn fit_to(mut self, avail: i32) -> Self {
        let Some(label) = self.label else {
            return self;
        };
        self.lines = vec![label.to_owned()];
        self.label_px = text::LABEL;
        if text::width(label, text::LABEL) <= avail {
            return self;
        }
        self.label_px = text::SMALL;
        if text::width(label, text::SMALL) <= avail {
            return self;
        }
        let mid = label.len() / 2;
        if let Some(cut) = label
            .char_indices()
            .filter(|(_, c)| *c == ' ')
            .map(|(i, _)| i)
            .min_by_key(|i| i.abs_diff(mid))
        {
            self.lines = vec![label[..cut].to_owned(), label[cut + 1..].to_owned()];
        }
        self
    }

    pub fn ticks(&self) -> (Vec<f64>, Vec<String>) {
        let mut t = self.scale.ticks(self.max_ticks);
        if self.integer {
            t.retain(|v| v.fract() == 0.0);
        }
        let l = self.scale.labels(&t);
        (t, l)
    }

    /// Widths of the first and last tick labels (0 without tick labels).
    pub fn end_label_widths(&self) -> (i32, i32) {
        if !self.tick_labels {
            return (0, 0);
        }
        let (_, l) = self.ticks();
        let w = |s: Option<&String>| s.map_or(0, |s| text::width(s, text::TICK));
        (w(l.first()), w(l.last()))
    }

    fn label_room(&self) -> i32 {
        if self.lines.is_empty() {
            0
        } else {
            GAP + self.lines.len() as i32 * line(self.label_px)
        }
    }

    /// Room below the frame for the ticks, their labels and the axis label.
    pub fn height_below(&self) -> i32 {
        let mut h = 1 + TICK_LEN;
        if self.tick_labels {
            h += GAP + line(text::TICK);
        }
        h + self.label_room()
    }

    /// Room beside the frame (left or right) for the ticks, their labels and the axis label.
    pub fn width_beside(&self) -> i32 {
        let mut w = 1 + TICK_LEN;
        if self.tick_labels {
            w += GAP + text::max_width(&self.ticks().1, text::TICK);
        }
        w + self.label_room()
    }

    /// Minor tick values of a log axis (2× to 9× each power of ten) that are not major ticks.
    fn minor_ticks(&self, major: &[f64]) -> Vec<f64> {
        if !self.scale.log {
            return Vec::new();
        }
        let (lo, hi) = (
            self.scale.lo.min(self.scale.hi),
            self.scale.lo.max(self.scale.hi),
        );
        let mut t = Vec::new();
        for e in (lo.log10().floor() as i32)..=(hi.log10().ceil() as i32) {
            for m in 2..=9 {
                let v = f64::from(m) * 10f64.powi(e);
                if v >= lo && v <= hi && !major.iter().any(|x| (x / v - 1.0).abs() < 1e-9) {
                    t.push(v);
                }
            }
        }
        t
    }
}

/// The height of a line of text at `px`.
pub(crate) fn line(px: u32) -> i32 {
    (f64::from(px) * 1.25).ceil() as i32
}

/// Length of a minor tick.
const MINOR_LEN: i32 = 3;

/// A one-pixel frame just outside `r`, so that it covers no data pixel.
pub(crate) fn frame(area: &Area<'_>, r: Rect) -> Result<(), DrawError> {
    let c = text::INK;
    hline(area, r.x0 - 1, r.x1 + 1, r.y0 - 1, c)?;
    hline(area, r.x0 - 1, r.x1 + 1, r.y1, c)?;
    vline(area, r.x0 - 1, r.y0 - 1, r.y1 + 1, c)?;
    vline(area, r.x1, r.y0 - 1, r.y1 + 1, c)
}

/// The x axis under `r`: ticks, tick labels, the axis label.
pub(crate) fn bottom(area: &Area<'_>, r: Rect, a: &Axis<'_>) -> Result<(), DrawError> {
    let (ticks, labels) = a.ticks();
    let top = r.y1 + 1;
    for t in a.minor_ticks(&ticks) {
        let x = r.x(&a.scale, t).clamp(r.x0 - 1, r.x1);
        vline(area, x, top, top + MINOR_LEN, text::INK)?;
    }
    for (t, l) in ticks.iter().zip(&labels) {
        let x = r.x(&a.scale, *t).clamp(r.x0 - 1, r.x1);
        vline(area, x, top, top + TICK_LEN, text::INK)?;
        if a.tick_labels {
            area.draw(&Text::new(
                l.as_str(),
                (x, top + TICK_LEN + GAP),
                text::style(text::TICK, HPos::Center, VPos::Top),
            ))?;
        }
    }
    let mut y = top
        + TICK_LEN
        + GAP
        + if a.tick_labels {
            line(text::TICK) + GAP
        } else {
            0
        };
    for l in &a.lines {
        area.draw(&Text::new(
            l.as_str(),
            ((r.x0 + r.x1) / 2, y),
            text::style(a.label_px, HPos::Center, VPos::Top),
        ))?;
        y += line(a.label_px);
    }
    Ok(())
}

/// Which side of the frame a vertical axis is drawn on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Side {
    Left,
    Right,
}

/// A y axis beside `r`: ticks, tick labels, the axis label (reading upwards).
pub(crate) fn vertical(
    area: &Area<'_>,
    r: Rect,
    a: &Axis<'_>,
    side: Side,
) -> Result<(), DrawError> {
    let (ticks, labels) = a.ticks();
    let widest = text::max_width(&labels, text::TICK);
    let tick_x = |len: i32| match side {
        Side::Left => r.x0 - 1 - len,
        Side::Right => r.x1 + 1,
    };
    for t in a.minor_ticks(&ticks) {
        let y = r.y(&a.scale, t).clamp(r.y0 - 1, r.y1);
        hline(
            area,
            tick_x(MINOR_LEN),
            tick_x(MINOR_LEN) + MINOR_LEN,
            y,
            text::INK,
        )?;
    }
    for (t, l) in ticks.iter().zip(&labels) {
        let y = r.y(&a.scale, *t).clamp(r.y0 - 1, r.y1);
        let (text_x, h) = match side {
            Side::Left => (r.x0 - 1 - TICK_LEN - GAP, HPos::Right),
            Side::Right => (r.x1 + 1 + TICK_LEN + GAP, HPos::Left),
        };
        hline(
            area,
            tick_x(TICK_LEN),
            tick_x(TICK_LEN) + TICK_LEN,
            y,
            text::INK,
        )?;
        if a.tick_labels {
            area.draw(&Text::new(
                l.as_str(),
                (text_x, y),
                text::style(text::TICK, h, VPos::Center),
            ))?;
        }
    }
    let used = TICK_LEN + GAP + if a.tick_labels { widest + GAP } else { 0 };
    let n = a.lines.len() as i32;
    let lh = line(a.label_px);
    for (i, l) in a.lines.iter().enumerate() {
        // Rotated text with a `Top` anchor occupies one line to the right of its anchor; the
        // first line is the leftmost, as in a paragraph turned to read upwards.
        let x = match side {
            Side::Left => r.x0 - 1 - used - (n - i as i32) * lh,
            Side::Right => r.x1 + 1 + used + i as i32 * lh,
        };
        area.draw(&Text::new(
            l.as_str(),
            (x, (r.y0 + r.y1) / 2),
            text::upward(a.label_px, HPos::Center, VPos::Top),
        ))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_numbers_inside_the_axis() {
        let t = Scale::linear((0.0, 1.0)).ticks(6);
        assert_eq!(t.first(), Some(&0.0));
        assert!(t.len() >= 3 && t.len() <= 7, "{t:?}");
        assert!(
            Scale::linear((0.13, 0.87))
                .ticks(6)
                .iter()
                .all(|v| (0.13..=0.87).contains(v))
        );
        let log = Scale::log((10.0, 20000.0)).ticks(6);
        assert_eq!(log, vec![10.0, 100.0, 1000.0, 10000.0]);
        let short = Scale::log((1.5, 30.0)).ticks(6);
        assert_eq!(short, vec![2.0, 5.0, 10.0, 20.0]);
    }

    #[test]
    fn pixels_map_the_ends_of_the_scale_to_the_ends_of_the_rectangle() {
        let r = Rect::new(10, 20, 100, 50);
        let s = Scale::linear((0.0, 2.0));
        assert_eq!(r.px(&s, &s, (0.0, 0.0)), (10, 70));
        assert_eq!(r.px(&s, &s, (2.0, 2.0)), (110, 20));
    }
}
