//! Line charts: labelled series on labelled axes, linear or logarithmic, with a legend.

use plotters::prelude::*;

use crate::Figure;
use crate::axes::{self, Axis, Rect, Scale, Side};
use crate::canvas::{self, Area, DrawError, hline, vline};
use crate::colour::{Rgb, series_colour};
use crate::error::PlotError;
use crate::legend::{Legend, Marker, Swatch};
use crate::range::{Finite, pad};

const FIGURE: &str = "line chart";

/// A series' points as drawn: `None` where the line breaks.
pub(crate) type Gapped = Vec<Option<(f64, f64)>>;

/// One labelled curve.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    label: String,
    points: Vec<(f64, f64)>,
    markers: Option<bool>,
    colour: Option<Rgb>,
}

impl Series {
    /// A series labelled `label` (shown in the legend) through `points` `(x, y)`, in order; a
    /// point that is not finite breaks the line.
    pub fn new(label: impl Into<String>, points: impl IntoIterator<Item = (f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points: points.into_iter().collect(),
            markers: None,
            colour: None,
        }
    }

    /// Whether to mark each point (default: when the series has at most 40 points).
    #[must_use]
    pub fn markers(mut self, yes: bool) -> Self {
        self.markers = Some(yes);
        self
    }

    /// A colour of its own (default: the next of the colour-blind-safe palette).
    #[must_use]
    pub fn colour(mut self, c: Rgb) -> Self {
        self.colour = Some(c);
        self
    }
}

/// Several series on shared axes.
///
/// ```
/// use sdt_plot::{Figure, LineChart, Series};
///
/// let svg = LineChart::new("number of views", "PSNR (dB)")
///     .title("View sparsity")
///     .log_x(true)
///     .series(Series::new("MLP field", [(2.0, 24.1), (4.0, 28.0), (8.0, 33.5), (16.0, 35.2)]))
///     .series(Series::new("voxel grid", [(2.0, 21.3), (4.0, 25.2), (8.0, 30.9), (16.0, 34.0)]))
///     .to_svg()
///     .unwrap();
/// assert!(svg.contains("MLP field") && svg.contains("voxel grid") && svg.contains("PSNR (dB)"));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct LineChart {
    title: Option<String>,
    x_label: String,
    y_label: String,
    series: Vec<Series>,
    log_x: bool,
    log_y: bool,
    x_range: Option<(f64, f64)>,
    y_range: Option<(f64, f64)>,
    size: (u32, u32),
    /// Notes from the figure that built this chart (a histogram's binning).
    pub(crate) notes: Vec<String>,
}

impl LineChart {
    /// A chart with axes `x_label` and `y_label` (quantity and units).
    pub fn new(x_label: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self {
            title: None,
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            log_x: false,
            log_y: false,
            x_range: None,
            y_range: None,
            size: (640, 400),
            notes: Vec::new(),
        }
    }

    /// The chart's title.
    #[must_use]
    pub fn title(mut self, title: impl Into<String>) -> Self {
        self.title = Some(title.into());
        self
    }

    /// Adds a series.
    #[must_use]
    pub fn series(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    /// A logarithmic x axis (points with `x ≤ 0` are left out, with a note).
    #[must_use]
    pub fn log_x(mut self, yes: bool) -> Self {
        self.log_x = yes;
        self
    }

    /// A logarithmic y axis (points with `y ≤ 0` are left out, with a note).
    #[must_use]
    pub fn log_y(mut self, yes: bool) -> Self {
        self.log_y = yes;
        self
    }

    /// A fixed x range (default: the data's).
    #[must_use]
    pub fn x_range(mut self, lo: f64, hi: f64) -> Self {
        self.x_range = Some((lo, hi));
        self
    }

    /// A fixed y range (default: the data's, padded by 5 %).
    #[must_use]
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }

    /// Width and height of the whole figure in pixels (default 640 × 400; 200 to 4000 each).
    #[must_use]
    pub fn size(mut self, width: u32, height: u32) -> Self {
        self.size = (width, height);
        self
    }

    /// The points each series draws (finite, and positive on log axes), and notes on the rest.
    fn usable(&self) -> (Vec<Gapped>, Vec<String>) {
        let mut notes = Vec::new();
        let kept = self
            .series
            .iter()
            .map(|s| {
                let (mut bad, mut nonpositive) = (0, 0);
                let pts = s
                    .points
                    .iter()
                    .map(|&(x, y)| {
                        if !(x.is_finite() && y.is_finite()) {
                            bad += 1;
                            None
                        } else if (self.log_x && x <= 0.0) || (self.log_y && y <= 0.0) {
                            nonpositive += 1;
                            None
                        } else {
                            Some((x, y))
                        }
                    })
                    .collect();
                if bad > 0 {
                    notes.push(format!("{}: {bad} non-finite point(s) left out", s.label));
                }
                if nonpositive > 0 {
                    notes.push(format!(
                        "{}: {nonpositive} point(s) ≤ 0 left out of the log axis",
                        s.label
                    ));
                }
                pts
            })
            .collect();
        (kept, notes)
    }
}

/// A range for an axis: the given one, or the data's (`padding` of its length each side on a
/// linear axis, a factor on a log one).
fn axis_range(
    given: Option<(f64, f64)>,
    data: Finite,
    log: bool,
    padding: f64,
    name: &'static str,
) -> Result<(f64, f64), PlotError> {
    if let Some((lo, hi)) = given {
        if !(lo.is_finite() && hi.is_finite() && lo < hi && (!log || lo > 0.0)) {
            return Err(PlotError::invalid(
                FIGURE,
                name,
                (lo, hi),
                "finite, low below high (and positive on a log axis)",
            ));
        }
        return Ok((lo, hi));
    }
    if log {
        let (lo, hi) = if data.any() {
            (data.min, data.max)
        } else {
            (1.0, 10.0)
        };
        let (lo, hi) = if hi > lo {
            (lo, hi)
        } else {
            (lo / 2.0, hi * 2.0)
        };
        let f = (hi / lo).powf(padding);
        Ok((lo / f, hi * f))
    } else {
        let (span, _) = data.span();
        Ok(pad(span, padding))
    }
}

/// Clips the segment `a`–`b` to `r` (Liang–Barsky), in pixel space.
pub(crate) fn clip(a: (f64, f64), b: (f64, f64), r: Rect) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let edges = [
        (-dx, a.0 - f64::from(r.x0)),
        (dx, f64::from(r.x1) - a.0),
        (-dy, a.1 - f64::from(r.y0)),
        (dy, f64::from(r.y1) - a.1),
    ];
    for (p, q) in edges {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    (t0 <= t1).then_some((
        (a.0 + t0 * dx, a.1 + t0 * dy),
        (a.0 + t1 * dx, a.1 + t1 * dy),
    ))
}

/// The pixel position of a data point, unrounded.
fn at(r: Rect, xs: &Scale, ys: &Scale, (x, y): (f64, f64)) -> (f64, f64) {
    (
        f64::from(r.x0) + xs.frac(x) * f64::from(r.w()),
        f64::from(r.y1) - ys.frac(y) * f64::from(r.h()),
    )
}

fn round((x, y): (f64, f64)) -> (i32, i32) {
    (x.round() as i32, y.round() as i32)
}

/// Draws `points` as a polyline clipped to `r`, broken at gaps (`None`).
pub(crate) fn polyline(
    area: &Area<'_>,
    r: Rect,
    (xs, ys): (&Scale, &Scale),
    points: &[Option<(f64, f64)>],
    style: ShapeStyle,
) -> Result<(), DrawError> {
    let mut path: Vec<(i32, i32)> = Vec::new();
    let flush = |path: &mut Vec<(i32, i32)>| {
        if path.len() > 1 {
            area.draw(&PathElement::new(m4(&std::mem::take(path)), style))
        } else {
            path.clear();
            Ok(())
        }
    };
    for pair in points.windows(2) {
        match (pair[0], pair[1]) {
            (Some(p), Some(q)) => match clip(at(r, xs, ys, p), at(r, xs, ys, q), r) {
                Some((a, b)) => {
                    let (a, b) = (round(a), round(b));
                    if path.last() != Some(&a) {
                        flush(&mut path)?;
                        path.push(a);
                    }
                    path.push(b);
                }
                None => flush(&mut path)?,
            },
            _ => flush(&mut path)?,
        }
    }
    flush(&mut path)
}

/// Keeps, of each run of points in one pixel column, the first, the lowest, the highest and the
/// last, in their order (M4, Jugel et al. 2014): the drawn line is the same, the path of a dense
/// series is at most four points a column.
pub(crate) fn m4(path: &[(i32, i32)]) -> Vec<(i32, i32)> {
    let mut out: Vec<(i32, i32)> = Vec::with_capacity(path.len().min(4096));
    let mut i = 0;
    while i < path.len() {
        let mut j = i;
        while j + 1 < path.len() && path[j + 1].0 == path[i].0 {
            j += 1;
        }
        let run = &path[i..=j];
        let lowest = (0..run.len()).min_by_key(|&k| run[k].1).unwrap_or(0);
        let highest = (0..run.len()).max_by_key(|&k| run[k].1).unwrap_or(0);
        let mut keep = [0, lowest, highest, run.len() - 1];
        keep.sort_unstable();
        for k in keep {
            if out.last() != Some(&run[k]) {
                out.push(run[k]);
            }
        }
        i = j + 1;
    }
    out
}

const MARGIN: i32 = 12;
const GRID: RGBColor = RGBColor(228, 228, 228);

/// Light grid lines at the ticks of both axes, inside `r`.
pub(crate) fn grid(
    area: &Area<'_>,
    r: Rect,
    x: Option<&Axis<'_>>,
    y: &Axis<'_>,
) -> Result<(), DrawError> {
    for t in x.map(|x| x.ticks().0).unwrap_or_default() {
        let px = r.x(&x.expect("ticks only with an axis").scale, t);
        if px > r.x0 && px < r.x1 - 1 {
            vline(area, px, r.y0, r.y1, GRID)?;
        }
    }
    for t in y.ticks().0 {
        let py = r.y(&y.scale, t);
        if py > r.y0 && py < r.y1 - 1 {
            hline(area, r.x0, r.x1, py, GRID)?;
        }
    }
    Ok(())
}

impl Figure for LineChart {
    fn to_svg(&self) -> Result<String, PlotError> {
        if self.series.is_empty() {
            return Err(PlotError::empty(FIGURE, "no series"));
        }
        for (name, v) in [("width", self.size.0), ("height", self.size.1)] {
            if !(200..=4000).contains(&v) {
                return Err(PlotError::invalid(FIGURE, name, v, "200 to 4000 pixels"));
            }
        }
        let (kept, mut notes) = self.usable();
        notes.extend(self.notes.iter().cloned());
        let flat = kept.iter().flatten().flatten();
        let xs = Finite::of(flat.clone().map(|p| p.0));
        let ys = Finite::of(flat.map(|p| p.1));
        if !xs.any() {
            notes.push("no finite points to draw".to_owned());
        }
        // Marked points get room at the ends; bare curves run from edge to edge.
        let marked = self
            .series
            .iter()
            .enumerate()
            .any(|(i, s)| marker(s, i).is_some());
        let x_pad = if marked { 0.03 } else { 0.0 };
        let x_range = axis_range(self.x_range, xs, self.log_x, x_pad, "x_range")?;
        let y_range = axis_range(self.y_range, ys, self.log_y, 0.05, "y_range")?;
        let scale = |log, r| {
            if log { Scale::log(r) } else { Scale::linear(r) }
        };
        let (w, h) = (self.size.0 as i32, self.size.1 as i32);
        let legend = Legend {
            heading: None,
            entries: self
                .series
                .iter()
                .enumerate()
                .map(|(i, s)| (s.label.clone(), Swatch::Line(colour(s, i), marker(s, i))))
                .collect(),
        };
        let (lw, lh) = legend.size();
        let top = canvas::title_height(self.title.as_deref()) + 6;
        let notes_h = canvas::notes_height(notes.len());
        let layout = |right: i32, below: i32| {
            let y_axis = Axis::new(scale(self.log_y, y_range), &self.y_label)
                .max_ticks(((h - top - below) / 50).clamp(3, 8) as usize)
                .fit_to(h - top - below - 60);
            let left = MARGIN + y_axis.width_beside();
            let x_axis = Axis::new(scale(self.log_x, x_range), &self.x_label)
                .max_ticks(((w - right) / 90).clamp(3, 10) as usize)
                .fit_to(w - left - right);
            let bottom = x_axis.height_below() + 8 + below + notes_h;
            let r = Rect::new(
                left,
                top,
                (w - left - right).max(20),
                (h - top - bottom).max(20),
            );
            (r, x_axis, y_axis)
        };
        // The legend goes in a corner of the plot that no curve crosses, or else beside it, or
        // under it when it is too wide to stand beside.
        let inside = layout(MARGIN + 8, 0);
        let (r, x_axis, y_axis, legend_at) = match free_corner(&inside, &kept, (lw + 16, lh + 8)) {
            Some(at) => (inside.0, inside.1, inside.2, at),
            None if lw + 2 * MARGIN + 8 <= w * 3 / 10 => {
                let (r, x, y) = layout(lw + 2 * MARGIN + 8, 0);
                (r, x, y, (r.x1 + MARGIN + 8, r.y0))
            }
            None => {
                let (r, x, y) = layout(MARGIN + 8, lh + 6);
                let at = (r.x0, r.y1 + x.height_below() + 8);
                (r, x, y, at)
            }
        };
        let boxed = legend_at.0 < r.x1 && legend_at.1 < r.y1;

        let svg_title = self.title.clone().unwrap_or_else(|| self.y_label.clone());
        canvas::render(FIGURE, &svg_title, (w, h), |area, layers| {
            if let Some(t) = &self.title {
                canvas::title(area, t, (r.x0 + r.x1) / 2)?;
            }
            grid(area, r, Some(&x_axis), &y_axis)?;
            let scales = (&x_axis.scale, &y_axis.scale);
            for (i, (s, pts)) in self.series.iter().zip(&kept).enumerate() {
                let c = colour(s, i);
                polyline(area, r, scales, pts, c.plotters().stroke_width(2))?;
                if let Some(m) = marker(s, i) {
                    for p in pts.iter().flatten() {
                        let q = r.px(scales.0, scales.1, *p);
                        if q.0 >= r.x0 && q.0 <= r.x1 && q.1 >= r.y0 && q.1 <= r.y1 {
                            m.draw(area, q, 4, c)?;
                        }
                    }
                }
            }
            axes::frame(area, r)?;
            axes::vertical(area, r, &y_axis, Side::Left)?;
            axes::bottom(area, r, &x_axis)?;
            if boxed {
                let (x, y) = legend_at;
                area.draw(&Rectangle::new(
                    [(x - 8, y - 4), (x + lw + 8, y + lh + 4)],
                    WHITE.mix(0.9).filled(),
                ))?;
                area.draw(&Rectangle::new(
                    [(x - 8, y - 4), (x + lw + 8, y + lh + 4)],
                    RGBColor(200, 200, 200).stroke_width(1),
                ))?;
            }
            legend.draw(area, legend_at)?;
            layers.notes.clone_from(&notes);
            Ok(())
        })
    }
}

/// The top-left corner for a legend of `size` (padding included) in the first corner of the
/// plot (upper right, upper left, lower right, lower left) that no curve or marker enters.
fn free_corner(
    (r, x, y): &(Rect, Axis<'_>, Axis<'_>),
    series: &[Gapped],
    (bw, bh): (i32, i32),
) -> Option<(i32, i32)> {
    if bw + 16 > r.w() / 2 + r.w() / 4 || bh + 16 > r.h() / 2 + r.h() / 4 {
        return None;
    }
    let pad = 6;
    let corners = [
        (r.x1 - pad - bw, r.y0 + pad),
        (r.x0 + pad, r.y0 + pad),
        (r.x1 - pad - bw, r.y1 - pad - bh),
        (r.x0 + pad, r.y1 - pad - bh),
    ];
    // Curves sampled every few pixels, markers with their radius.
    let margin = 6.0;
    let hits = |(cx, cy): (i32, i32)| {
        let (x0, y0) = (f64::from(cx) - margin, f64::from(cy) - margin);
        let (x1, y1) = (
            x0 + f64::from(bw) + 2.0 * margin,
            y0 + f64::from(bh) + 2.0 * margin,
        );
        series.iter().any(|pts| {
            let px: Vec<Option<(f64, f64)>> = pts
                .iter()
                .map(|p| p.map(|p| at(*r, &x.scale, &y.scale, p)))
                .collect();
            let inside = |(a, b): (f64, f64)| a >= x0 && a <= x1 && b >= y0 && b <= y1;
            px.iter().flatten().any(|p| inside(*p))
                || px.windows(2).any(|w| match (w[0], w[1]) {
                    (Some(p), Some(q)) => {
                        let steps = ((q.0 - p.0).hypot(q.1 - p.1) / 3.0).ceil().max(1.0) as usize;
                        (0..=steps).any(|k| {
                            let t = k as f64 / steps as f64;
                            inside((p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1)))
                        })
                    }
                    _ => false,
                })
        })
    };
    corners
        .into_iter()
        .find(|c| !hits((c.0 + 8, c.1 + 4)))
        .map(|(x, y)| (x + 8, y + 4))
}

fn colour(s: &Series, i: usize) -> Rgb {
    s.colour.unwrap_or_else(|| series_colour(i))
}

fn marker(s: &Series, i: usize) -> Option<Marker> {
    s.markers
        .unwrap_or(s.points.len() <= 40)
        .then(|| Marker::nth(i))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_keeps_inner_segments_and_cuts_crossing_ones_at_the_edge() {
        let r = Rect::new(0, 0, 10, 10);
        assert_eq!(
            clip((1.0, 1.0), (5.0, 5.0), r),
            Some(((1.0, 1.0), (5.0, 5.0)))
        );
        assert_eq!(
            clip((5.0, 5.0), (15.0, 5.0), r),
            Some(((5.0, 5.0), (10.0, 5.0)))
        );
        assert_eq!(clip((-5.0, 20.0), (-1.0, 30.0), r), None);
    }

    #[test]
    fn m4_keeps_the_ends_and_extremes_of_each_column_in_order() {
        let path = [(0, 5), (0, 9), (0, 1), (0, 4), (1, 3), (2, 2), (2, 2)];
        assert_eq!(
            m4(&path),
            vec![(0, 5), (0, 9), (0, 1), (0, 4), (1, 3), (2, 2)]
        );
        let dense: Vec<(i32, i32)> = (0..1000).map(|i| (i / 100, (i * 37) % 50)).collect();
        let kept = m4(&dense);
        assert!(kept.len() <= 40, "{}", kept.len());
        for col in 0..10 {
            let ys: Vec<i32> = kept.iter().filter(|p| p.0 == col).map(|p| p.1).collect();
            assert_eq!((ys.iter().min(), ys.iter().max()), (Some(&0), Some(&49)));
        }
    }
}
