//! Image panels: 2D arrays side by side, each group of panels on one colour scale with a colour
//! bar.

use ndarray::{Array2, ArrayView2, Zip};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::axes::{self, Axis, Rect, Scale, Side};
use crate::canvas::{self, Area, DrawError, Layers};
use crate::colour::Colormap;
use crate::error::PlotError;
use crate::range::{Degenerate, Finite};
use crate::raster::{self, Placed, Raster};
use crate::{Figure, text};

const FIGURE: &str = "image panels";

/// The outer edges of an image in the caller's units: `x` across columns, `y` across rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extent {
    /// Left and right edges (of the first and last columns).
    pub x: (f64, f64),
    /// Edges of the first and last rows (bottom and top with [`Origin::Lower`]).
    pub y: (f64, f64),
}

impl Extent {
    /// An extent from its `x` and `y` edges.
    #[must_use]
    pub fn new(x: (f64, f64), y: (f64, f64)) -> Self {
        Self { x, y }
    }

    /// Pixel units: `x` in `[0, cols]`, `y` in `[0, rows]`.
    #[must_use]
    pub fn pixels(rows: usize, cols: usize) -> Self {
        Self::new((0.0, cols as f64), (0.0, rows as f64))
    }

    fn check(&self) -> Result<(), PlotError> {
        for (name, (a, b)) in [("extent.x", self.x), ("extent.y", self.y)] {
            if !(a.is_finite() && b.is_finite() && a < b) {
                return Err(PlotError::invalid(
                    FIGURE,
                    name,
                    (a, b),
                    "finite edges with the first below the second",
                ));
            }
        }
        Ok(())
    }
}

/// Where row 0 of an image is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Origin {
    /// At the bottom, rows going up (physical `[z, r]` and `[v, u]` arrays).
    #[default]
    Lower,
    /// At the top, rows going down (tables).
    Upper,
}

/// How a colour scale's range is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum RangeMode {
    /// From the smallest to the largest finite value of all panels of the group.
    #[default]
    Auto,
    /// `[-m, m]` with `m` the largest finite magnitude (for errors: 0 in the middle).
    Symmetric,
    /// A given range; values outside it take the end colours.
    Fixed(f64, f64),
}

/// A colour scale shared by a group of panels, drawn as one colour bar.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourScale {
    label: String,
    colormap: Colormap,
    range: RangeMode,
}

impl ColourScale {
    /// A sequential scale (viridis, from the data's minimum to its maximum) labelled `label`
    /// (quantity and units, e.g. `"density (g/cm³)"`).
    pub fn sequential(label: impl Into<String>) -> Self {
        Self {
            label: label.into(),
            colormap: Colormap::Viridis,
            range: RangeMode::Auto,
        }
    }

    /// A diverging scale (blue–white–red, symmetric about 0), for errors.
    pub fn diverging(label: impl Into<String>) -> Self {
        Self {
            label: label.into(),
            colormap: Colormap::BlueRed,
            range: RangeMode::Symmetric,
        }
    }

    /// Another colour map.
    #[must_use]
    pub fn colormap(mut self, map: Colormap) -> Self {
        self.colormap = map;
        self
    }

    /// Another way of choosing the range.
    #[must_use]
    pub fn range(mut self, range: RangeMode) -> Self {
        self.range = range;
        self
    }
}

/// One image of a figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    title: String,
    data: Array2<f64>,
    extent: Option<Extent>,
    labels: Option<(String, String)>,
}

impl Panel {
    /// A panel titled `title` showing `data` (`[row, col]`, see the crate docs for the origin).
    pub fn new<A: Copy + Into<f64>>(title: impl Into<String>, data: ArrayView2<'_, A>) -> Self {
        Self {
            title: title.into(),
            data: data.mapv(Into::into),
            extent: None,
            labels: None,
        }
    }

    /// An extent of its own (e.g. the x–z slice beside an x–y slice).
    #[must_use]
    pub fn extent(mut self, extent: Extent) -> Self {
        self.extent = Some(extent);
        self
    }

    /// Axis labels of its own.
    #[must_use]
    pub fn axis_labels(mut self, x: impl Into<String>, y: impl Into<String>) -> Self {
        self.labels = Some((x.into(), y.into()));
        self
    }
}

/// Images side by side in one row: groups of panels, each group on one colour scale whose colour
/// bar follows its last panel.
///
/// ```
/// use ndarray::Array2;
/// use sdt_plot::{ColourScale, Extent, Figure, ImagePanels, Panel};
///
/// let views: Vec<Array2<f32>> = (0..4)
///     .map(|k| Array2::from_shape_fn((16, 24), |(v, u)| ((u + k * v) % 7) as f32))
///     .collect();
/// let svg = ImagePanels::new("u (domain units)", "v (domain units)", Extent::new((-1.5, 1.5), (0.0, 2.0)))
///     .title("Radiographs of one volume")
///     .group(
///         ColourScale::sequential("line integral (domain units)").colormap(sdt_plot::Colormap::Greys),
///         views.iter().enumerate().map(|(k, v)| Panel::new(format!("θ = {}°", 45 * k), v.view())),
///     )
///     .to_svg()
///     .unwrap();
/// assert_eq!(svg.matches(r#"class="panel""#).count(), 4);
/// assert_eq!(svg.matches(r#"class="colorbar""#).count(), 1);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ImagePanels {
    title: Option<String>,
    x_label: String,
    y_label: String,
    extent: Extent,
    origin: Origin,
    groups: Vec<(ColourScale, Vec<Panel>)>,
    panel_height: u32,
    equal_aspect: bool,
}

impl ImagePanels {
    /// A figure whose panels have axes `x_label`, `y_label` (quantity and units) over `extent`.
    pub fn new(x_label: impl Into<String>, y_label: impl Into<String>, extent: Extent) -> Self {
        Self {
            title: None,
            x_label: x_label.into(),
            y_label: y_label.into(),
            extent,
            origin: Origin::Lower,
            groups: Vec::new(),
            panel_height: 240,
            equal_aspect: true,
        }
    }

    /// Ground truth, reconstruction and their difference: the first two on one sequential scale
    /// labelled `value_label`, the error (reconstruction − truth) on a diverging scale.
    ///
    /// # Errors
    /// [`PlotError::ShapeMismatch`] when the two arrays differ in shape.
    pub fn comparison<A: Copy + Into<f64>>(
        truth: ArrayView2<'_, A>,
        reconstruction: ArrayView2<'_, A>,
        value_label: &str,
        (x_label, y_label): (&str, &str),
        extent: Extent,
    ) -> Result<Self, PlotError> {
        if truth.dim() != reconstruction.dim() {
            return Err(PlotError::ShapeMismatch {
                figure: FIGURE,
                what: "reconstruction".to_owned(),
                expected: truth.shape().to_vec(),
                got: reconstruction.shape().to_vec(),
            });
        }
        let mut error = Array2::<f64>::zeros(truth.dim());
        Zip::from(&mut error)
            .and(&truth)
            .and(&reconstruction)
            .for_each(|e, &t, &r| *e = r.into() - t.into());
        Ok(Self::new(x_label, y_label, extent)
            .group(
                ColourScale::sequential(value_label),
                [
                    Panel::new("ground truth", truth),
                    Panel::new("reconstruction", reconstruction),
                ],
            )
            .group(
                ColourScale::diverging(format!("error: {value_label}")),
                [Panel::new("reconstruction − truth", error.view())],
            ))
    }

    /// The figure's title.
    #[must_use]
    pub fn title(mut self, title: impl Into<String>) -> Self {
        self.title = Some(title.into());
        self
    }

    /// Where row 0 is drawn (default [`Origin::Lower`]).
    #[must_use]
    pub fn origin(mut self, origin: Origin) -> Self {
        self.origin = origin;
        self
    }

    /// Height of each image in pixels (default 240; 32 to 2000).
    #[must_use]
    pub fn panel_height(mut self, px: u32) -> Self {
        self.panel_height = px;
        self
    }

    /// Whether a panel's width follows its extent's aspect ratio (default) or equals its height.
    #[must_use]
    pub fn equal_aspect(mut self, yes: bool) -> Self {
        self.equal_aspect = yes;
        self
    }

    /// A group of panels on one colour scale.
    #[must_use]
    pub fn group(mut self, scale: ColourScale, panels: impl IntoIterator<Item = Panel>) -> Self {
        self.groups.push((scale, panels.into_iter().collect()));
        self
    }
}

/// A panel with everything layout and drawing need.
struct Laid<'a> {
    panel: &'a Panel,
    rect: Rect,
    /// Blocks of `factor × factor` data pixels are averaged into one.
    factor: usize,
    x_axis: Axis<'a>,
    y_axis: Axis<'a>,
}

/// A group's resolved colour range.
struct Resolved {
    range: (f64, f64),
    notes: Vec<String>,
}

fn resolve(scale: &ColourScale, panels: &[Panel]) -> Result<Resolved, PlotError> {
    let mut all = Finite::of([]);
    let mut notes = Vec::new();
    for p in panels {
        let f = Finite::of(p.data.iter().copied());
        if f.non_finite > 0 {
            notes.push(format!(
                "{}: {} non-finite pixel{} shown {}",
                p.title,
                f.non_finite,
                if f.non_finite == 1 { "" } else { "s" },
                scale.colormap.missing().1
            ));
        }
        all = all.merge(f);
    }
    let (range, why) = match scale.range {
        RangeMode::Auto => all.span(),
        RangeMode::Symmetric => all.symmetric(),
        RangeMode::Fixed(lo, hi) => {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(PlotError::invalid(
                    FIGURE,
                    format!("range of `{}`", scale.label),
                    (lo, hi),
                    "finite, low below high",
                ));
            }
            if all.any() && (all.min < lo || all.max > hi) {
                notes.push(format!(
                    "{}: values outside [{}, {}] shown in the end colours",
                    scale.label,
                    text::short(lo, 3),
                    text::short(hi, 3)
                ));
            }
            ((lo, hi), None)
        }
    };
    match why {
        Some(Degenerate::NoFiniteValue) => {
            notes.push(format!("{}: no finite values", scale.label));
        }
        Some(Degenerate::Constant(c)) => notes.push(format!(
            "{}: every pixel is {}",
            scale.label,
            text::short(c, 6)
        )),
        None => {}
    }
    Ok(Resolved { range, notes })
}

const PANEL_GAP: i32 = 16;
const BAR_GAP: i32 = 14;
const BAR_W: i32 = 16;
const GROUP_GAP: i32 = 24;
const MARGIN: i32 = 12;

impl Figure for ImagePanels {
    fn to_svg(&self) -> Result<String, PlotError> {
        if self.groups.is_empty() || self.groups.iter().any(|g| g.1.is_empty()) {
            return Err(PlotError::empty(FIGURE, "a group with no panel"));
        }
        if !(32..=2000).contains(&self.panel_height) {
            return Err(PlotError::invalid(
                FIGURE,
                "panel_height",
                self.panel_height,
                "32 to 2000 pixels",
            ));
        }
        self.extent.check()?;
        let mut notes = Vec::new();
        let mut ranges = Vec::new();
        for (scale, panels) in &self.groups {
            for p in panels {
                if p.data.is_empty() {
                    return Err(PlotError::empty(FIGURE, format!("panel `{}`", p.title)));
                }
                if let Some(e) = p.extent {
                    e.check()?;
                }
            }
            let r = resolve(scale, panels)?;
            notes.extend(r.notes);
            ranges.push(r.range);
        }

        let ph = self.panel_height as i32;
        let title_h = canvas::title_height(self.title.as_deref());
        let panel_title_h = axes::line(text::LABEL) + 6;
        let top = title_h + panel_title_h;

        // Horizontal layout, left to right. A panel shows y tick labels when it starts a group
        // or its y axis differs from the previous panel's.
        let mut laid: Vec<Vec<Laid<'_>>> = Vec::new();
        let mut bars: Vec<Rect> = Vec::new();
        let mut x = MARGIN;
        let mut below = 0;
        // The previous panel's right edge and the width of its last x tick label.
        let mut previous: Option<(i32, i32)> = None;
        for (gi, (scale, panels)) in self.groups.iter().enumerate() {
            let mut row = Vec::new();
            let mut previous_y: Option<((f64, f64), &str)> = None;
            for p in panels {
                let extent = p.extent.unwrap_or(self.extent);
                let (x_label, y_label) = p
                    .labels
                    .as_ref()
                    .map_or((self.x_label.as_str(), self.y_label.as_str()), |(a, b)| {
                        (a.as_str(), b.as_str())
                    });
                let y_tick_labels = previous_y != Some((extent.y, y_label));
                previous_y = Some((extent.y, y_label));
                let pw = if self.equal_aspect {
                    let aspect = (extent.x.1 - extent.x.0) / (extent.y.1 - extent.y.0);
                    ((f64::from(ph) * aspect).round() as i32).clamp(ph / 4, ph * 4)
                } else {
                    ph
                };
                let y_axis = y_axis(extent, y_label, y_tick_labels, self.origin).fit_to(ph);
                let x_axis = Axis::new(Scale::linear(extent.x), x_label)
                    .max_ticks(((pw / 45) as usize).clamp(3, 6))
                    .fit_to(pw);
                below = below.max(x_axis.height_below());
                let (first_w, last_w) = x_axis.end_label_widths();
                let title_w = text::width(&p.title, text::LABEL);
                let mut x0 = (x + y_axis.width_beside()).max(x + (title_w - pw) / 2 + 4);
                if let Some((x1, w)) = previous {
                    // Edge tick labels of neighbours must not meet.
                    x0 = x0.max(x1 + w / 2 + first_w / 2 + 12);
                }
                let rect = Rect::new(x0, top, pw, ph);
                let factor = reduction(p.data.dim(), rect);
                if factor > 1 {
                    notes.push(format!(
                        "{}: shown as means of {factor}×{factor} pixel blocks",
                        p.title
                    ));
                }
                row.push(Laid {
                    panel: p,
                    rect,
                    factor,
                    x_axis,
                    y_axis,
                });
                x = x0 + pw + ((title_w - pw) / 2).max(0) + PANEL_GAP;
                previous = Some((x0 + pw, last_w));
            }
            let last = row.last().map_or(x, |l| l.rect.x1);
            let bar = Rect::new(last + BAR_GAP, top, BAR_W, ph);
            x = bar.x1 + colour_bar_axis(scale, ranges[gi], ph).width_beside() + GROUP_GAP;
            previous = None;
            bars.push(bar);
            laid.push(row);
        }
        let width = x - GROUP_GAP + MARGIN;
        let height = top + ph + below + 10 + canvas::notes_height(notes.len());
        let width = width.max(
            self.title
                .as_deref()
                .map_or(0, |t| text::width(t, text::TITLE) + 2 * MARGIN),
        );

        let svg_title = self.title.clone().unwrap_or_else(|| "image panels".into());
        canvas::render(FIGURE, &svg_title, (width, height), |area, layers| {
            if let Some(t) = &self.title {
                canvas::title(area, t, width / 2)?;
            }
            for (gi, (scale, _)) in self.groups.iter().enumerate() {
                let range = ranges[gi];
                for l in &laid[gi] {
                    draw_panel(area, layers, l, scale, range, self.origin)?;
                }
                draw_colour_bar(area, layers, bars[gi], scale, range)?;
            }
            layers.notes.clone_from(&notes);
            Ok(())
        })
    }
}

fn y_axis(extent: Extent, label: &str, tick_labels: bool, origin: Origin) -> Axis<'_> {
    let scale = match origin {
        Origin::Lower => Scale::linear(extent.y),
        // Row 0 at the top: the axis runs downwards.
        Origin::Upper => Scale::linear((extent.y.1, extent.y.0)),
    };
    if tick_labels {
        Axis::new(scale, label)
    } else {
        Axis::bare(scale)
    }
}

fn colour_bar_axis(scale: &ColourScale, range: (f64, f64), height: i32) -> Axis<'_> {
    Axis::new(Scale::linear(range), &scale.label)
        .max_ticks(((height / 35) as usize).clamp(4, 7))
        .fit_to(height)
}

/// Rows and columns over the panel's pixels: a factor to average blocks by when the data are
/// more than twice as fine as the screen.
fn reduction(data: (usize, usize), rect: Rect) -> usize {
    let fr = data.0 / (2 * rect.h().max(1) as usize);
    let fc = data.1 / (2 * rect.w().max(1) as usize);
    fr.min(fc).max(1)
}

fn draw_panel(
    area: &Area<'_>,
    layers: &mut Layers,
    l: &Laid<'_>,
    scale: &ColourScale,
    range: (f64, f64),
    origin: Origin,
) -> Result<(), DrawError> {
    let r = l.rect;
    let factor = l.factor;
    let reduced;
    let data = if factor > 1 {
        reduced = raster::downsample(l.panel.data.view(), factor);
        reduced.view()
    } else {
        l.panel.data.view()
    };
    layers.rasters.push(Placed {
        raster: Raster::mapped(data, range, scale.colormap, origin == Origin::Lower),
        rect: (r.x0, r.y0, r.w(), r.h()),
        class: "panel",
        data: vec![
            ("title", l.panel.title.clone()),
            ("vmin", range.0.to_string()),
            ("vmax", range.1.to_string()),
        ],
    });
    area.draw(&Text::new(
        l.panel.title.as_str(),
        ((r.x0 + r.x1) / 2, r.y0 - axes::line(text::LABEL) - 4),
        text::style(text::LABEL, HPos::Center, VPos::Top),
    ))?;
    axes::frame(area, r)?;
    axes::vertical(area, r, &l.y_axis, Side::Left)?;
    axes::bottom(area, r, &l.x_axis)
}

fn draw_colour_bar(
    area: &Area<'_>,
    layers: &mut Layers,
    r: Rect,
    scale: &ColourScale,
    range: (f64, f64),
) -> Result<(), DrawError> {
    layers.rasters.push(Placed {
        raster: Raster::gradient(scale.colormap),
        rect: (r.x0, r.y0, r.w(), r.h()),
        class: "colorbar",
        data: vec![
            ("label", scale.label.clone()),
            ("vmin", range.0.to_string()),
            ("vmax", range.1.to_string()),
        ],
    });
    axes::frame(area, r)?;
    axes::vertical(area, r, &colour_bar_axis(scale, range, r.h()), Side::Right)
}
