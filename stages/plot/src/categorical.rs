//! Categorical maps: small multiples of arrays of category codes, with a legend that counts them.

use ndarray::{Array2, ArrayView2, ArrayView3, Axis as NdAxis};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::axes::{self, Axis, Rect, Scale, Side};
use crate::canvas::{self, Area, DrawError, Layers};
use crate::colour::{Rgb, series_colour};
use crate::error::PlotError;
use crate::image::Origin;
use crate::legend::{Legend, Swatch};
use crate::raster::{Placed, Raster};
use crate::{Figure, text};

const FIGURE: &str = "categorical maps";

/// A category: its name in the legend and its colour.
#[derive(Debug, Clone, PartialEq)]
pub struct Category {
    name: String,
    colour: Option<Rgb>,
}

impl Category {
    /// A category named `name`, coloured from the colour-blind-safe palette by its position.
    pub fn new(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            colour: None,
        }
    }

    /// A colour of its own (e.g. light grey for "unused").
    #[must_use]
    pub fn colour(mut self, c: Rgb) -> Self {
        self.colour = Some(c);
        self
    }
}

/// Maps of category codes (`codes[[row, col]]` is an index into the categories), one small
/// panel each, in a grid, with one legend.
///
/// The split of a dataset as a picture: one panel a sequence, frames down, views across, each
/// cell coloured by its role.
///
/// ```
/// use ndarray::Array3;
/// use sdt_plot::{Category, CategoricalMaps, Figure, Rgb};
///
/// // [sequence, frame, view]: role 0 = train, 1 = test_view, 2 = unused.
/// let roles = Array3::from_shape_fn((4, 6, 12), |(s, t, v)| if s == 3 { 2 } else { (v % 3 == 0) as u8 });
/// let svg = CategoricalMaps::new(
///         [Category::new("train"), Category::new("test_view"), Category::new("unused").colour(Rgb(220, 220, 220))],
///         "view",
///         "frame",
///     )
///     .title("Split")
///     .maps_of(roles.view(), |s| format!("sequence {s}"))
///     .to_svg()
///     .unwrap();
/// assert_eq!(svg.matches(r#"class="categorical""#).count(), 4);
/// assert!(svg.contains("test_view"));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct CategoricalMaps {
    title: Option<String>,
    categories: Vec<Category>,
    heading: Option<String>,
    x_label: String,
    y_label: String,
    maps: Vec<(String, Array2<u8>)>,
    columns: usize,
    cell: Option<u32>,
    origin: Origin,
}

impl CategoricalMaps {
    /// Maps over `categories` (code `k` is the `k`-th), with axes `x_label` across columns and
    /// `y_label` across rows.
    pub fn new(
        categories: impl IntoIterator<Item = Category>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: None,
            categories: categories.into_iter().collect(),
            heading: None,
            x_label: x_label.into(),
            y_label: y_label.into(),
            maps: Vec::new(),
            columns: 4,
            cell: None,
            origin: Origin::Upper,
        }
    }

    /// The figure's title.
    #[must_use]
    pub fn title(mut self, title: impl Into<String>) -> Self {
        self.title = Some(title.into());
        self
    }

    /// A heading over the legend (e.g. `"role"`).
    #[must_use]
    pub fn legend_heading(mut self, heading: impl Into<String>) -> Self {
        self.heading = Some(heading.into());
        self
    }

    /// Adds one map titled `title`.
    #[must_use]
    pub fn map(mut self, title: impl Into<String>, codes: ArrayView2<'_, u8>) -> Self {
        self.maps.push((title.into(), codes.to_owned()));
        self
    }

    /// Adds one map for each slice along the first axis of `codes`, titled `title(index)`.
    #[must_use]
    pub fn maps_of(mut self, codes: ArrayView3<'_, u8>, title: impl Fn(usize) -> String) -> Self {
        for (k, m) in codes.axis_iter(NdAxis(0)).enumerate() {
            self.maps.push((title(k), m.to_owned()));
        }
        self
    }

    /// Panels a row (default 4, at least 1).
    #[must_use]
    pub fn columns(mut self, n: usize) -> Self {
        self.columns = n;
        self
    }

    /// Side of one cell in pixels (default: panels about 240 × 160; 1 to 64).
    #[must_use]
    pub fn cell_size(mut self, px: u32) -> Self {
        self.cell = Some(px);
        self
    }

    /// Where row 0 is drawn (default [`Origin::Upper`], like a table).
    #[must_use]
    pub fn origin(mut self, origin: Origin) -> Self {
        self.origin = origin;
        self
    }

    fn colour(&self, k: usize) -> Rgb {
        self.categories[k]
            .colour
            .unwrap_or_else(|| series_colour(k))
    }

    fn check(&self) -> Result<Vec<usize>, PlotError> {
        if self.categories.is_empty() || self.categories.len() > 255 {
            return Err(PlotError::invalid(
                FIGURE,
                "categories",
                self.categories.len(),
                "1 to 255 categories",
            ));
        }
        if self.maps.is_empty() {
            return Err(PlotError::empty(FIGURE, "no map"));
        }
        if self.columns == 0 {
            return Err(PlotError::invalid(FIGURE, "columns", 0, "at least 1"));
        }
        if let Some(c) = self.cell
            && !(1..=64).contains(&c)
        {
            return Err(PlotError::invalid(FIGURE, "cell_size", c, "1 to 64 pixels"));
        }
        let mut counts = vec![0usize; self.categories.len()];
        for (title, m) in &self.maps {
            if m.is_empty() {
                return Err(PlotError::empty(FIGURE, format!("map `{title}`")));
            }
            for ((i, j), &code) in m.indexed_iter() {
                match counts.get_mut(code as usize) {
                    Some(n) => *n += 1,
                    None => {
                        return Err(PlotError::UnknownCategory {
                            figure: FIGURE,
                            map: title.clone(),
                            code,
                            index: [i, j],
                            categories: self.categories.len(),
                        });
                    }
                }
            }
        }
        Ok(counts)
    }
}

const MARGIN: i32 = 12;
const COL_GAP: i32 = 18;

impl Figure for CategoricalMaps {
    fn to_svg(&self) -> Result<String, PlotError> {
        let counts = self.check()?;
        let total: usize = counts.iter().sum();
        let (rows, cols) = self.maps.iter().fold((0, 0), |(r, c), (_, m)| {
            (r.max(m.nrows()), c.max(m.ncols()))
        });
        let cell = self.cell.map_or_else(
            || (240 / cols.max(1)).min(160 / rows.max(1)).clamp(1, 24) as i32,
            |c| c as i32,
        );
        let (pw, ph) = (cols as i32 * cell, rows as i32 * cell);
        let y_scale = |n: usize| match self.origin {
            Origin::Upper => Scale::linear((n as f64 - 0.5, -0.5)),
            Origin::Lower => Scale::linear((-0.5, n as f64 - 0.5)),
        };
        let n_ticks = |px: i32| ((px / 45) as usize).clamp(2, 6);
        let y_axis = |m: &Array2<u8>, labelled: bool| {
            let a = Axis::new(y_scale(m.nrows()), &self.y_label)
                .max_ticks(n_ticks(m.nrows() as i32 * cell))
                .integer();
            if labelled { a } else { a.unlabelled() }
        };
        let x_axis = |m: &Array2<u8>, labelled: bool| {
            let a = Axis::new(Scale::linear((-0.5, m.ncols() as f64 - 0.5)), &self.x_label)
                .max_ticks(n_ticks(m.ncols() as i32 * cell))
                .integer();
            if labelled { a } else { a.unlabelled() }
        };
        let n = self.maps.len();
        let columns = self.columns.min(n);
        let left = self
            .maps
            .iter()
            .map(|(_, m)| y_axis(m, true).width_beside())
            .max()
            .unwrap_or(0);
        let below = self
            .maps
            .iter()
            .map(|(_, m)| x_axis(m, true).height_below())
            .max()
            .unwrap_or(0);
        let bare_below = 1 + axes::TICK_LEN + 6;
        let title_w = text::max_width(self.maps.iter().map(|m| &m.0), text::TICK);
        let cell_w = (pw + COL_GAP).max(title_w + 8);
        let panel_title_h = axes::line(text::TICK) + 6;
        let grid_rows = n.div_ceil(columns);
        let title_h = canvas::title_height(self.title.as_deref());
        let legend = Legend {
            heading: self.heading.clone(),
            entries: self
                .categories
                .iter()
                .enumerate()
                .map(|(k, c)| {
                    let share = 100.0 * counts[k] as f64 / total.max(1) as f64;
                    (
                        format!("{} ({}, {share:.1} %)", c.name, counts[k]),
                        Swatch::Patch(self.colour(k)),
                    )
                })
                .collect(),
        };
        let (lw, lh) = legend.size();
        // Panels of the last row, or whose column has no panel below them, show the x axis.
        let x_labelled = |k: usize| k + columns >= n;
        let row_h = |row: usize| {
            let last = (0..columns).any(|c| {
                let k = row * columns + c;
                k < n && x_labelled(k)
            });
            panel_title_h + ph + if last { below } else { bare_below } + 8
        };
        let mut row_y = vec![title_h];
        for r in 0..grid_rows {
            row_y.push(row_y[r] + row_h(r));
        }
        let grid_w = left + columns as i32 * cell_w - COL_GAP + (cell_w - pw - COL_GAP).max(0);
        let w = MARGIN + grid_w + 24 + lw + MARGIN;
        let h = row_y[grid_rows].max(title_h + lh + 10) + 4;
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
            for (k, (title, m)) in self.maps.iter().enumerate() {
                let (c, row) = (k % columns, k / columns);
                let r = Rect::new(
                    MARGIN + left + c as i32 * cell_w,
                    row_y[row] + panel_title_h,
                    m.ncols() as i32 * cell,
                    m.nrows() as i32 * cell,
                );
                let y = y_axis(m, c == 0);
                let x = x_axis(m, x_labelled(k));
                self.draw_map(area, layers, r, title, m, (&x, &y))?;
            }
            legend.draw(area, (MARGIN + grid_w + 24, title_h + panel_title_h))?;
            Ok(())
        })
    }
}

impl CategoricalMaps {
    fn draw_map(
        &self,
        area: &Area<'_>,
        layers: &mut Layers,
        r: Rect,
        title: &str,
        m: &Array2<u8>,
        (x, y): (&Axis<'_>, &Axis<'_>),
    ) -> Result<(), DrawError> {
        let rows: Vec<usize> = match self.origin {
            Origin::Upper => (0..m.nrows()).collect(),
            Origin::Lower => (0..m.nrows()).rev().collect(),
        };
        let index = rows
            .iter()
            .flat_map(|&i| m.row(i).to_vec())
            .collect::<Vec<u8>>();
        layers.rasters.push(Placed {
            raster: Raster {
                width: m.ncols(),
                height: m.nrows(),
                index,
                palette: (0..self.categories.len()).map(|k| self.colour(k)).collect(),
            },
            rect: (r.x0, r.y0, r.w(), r.h()),
            class: "categorical",
            data: vec![("title", title.to_owned())],
        });
        area.draw(&Text::new(
            title,
            (r.x0, r.y0 - axes::line(text::TICK) - 3),
            text::style(text::TICK, HPos::Left, VPos::Top),
        ))?;
        axes::frame(area, r)?;
        axes::vertical(area, r, y, Side::Left)?;
        axes::bottom(area, r, x)
    }
}
