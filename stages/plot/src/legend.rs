//! Legends: a column of swatches and labels, sized before it is drawn.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::canvas::{Area, DrawError};
use crate::colour::Rgb;
use crate::text;

/// A point marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Marker {
    Circle,
    Square,
    TriangleUp,
    Diamond,
    TriangleDown,
}

impl Marker {
    /// The `i`-th marker of the cycle (so series stay apart in grey print too).
    pub fn nth(i: usize) -> Self {
        [
            Self::Circle,
            Self::Square,
            Self::TriangleUp,
            Self::Diamond,
            Self::TriangleDown,
        ][i % 5]
    }

    /// Draws the marker centred at `(x, y)`, `r` pixels from centre to edge.
    pub fn draw(
        self,
        area: &Area<'_>,
        (x, y): (i32, i32),
        r: i32,
        c: Rgb,
    ) -> Result<(), DrawError> {
        let style = c.plotters().filled();
        match self {
            Self::Circle => area.draw(&Circle::new((x, y), r, style)),
            Self::Square => {
                let s = r * 4 / 5;
                area.draw(&Rectangle::new([(x - s, y - s), (x + s, y + s)], style))
            }
            Self::TriangleUp => area.draw(&Polygon::new(
                vec![
                    (x, y - r - 1),
                    (x - r - 1, y + r - 1),
                    (x + r + 1, y + r - 1),
                ],
                style,
            )),
            Self::TriangleDown => area.draw(&Polygon::new(
                vec![
                    (x, y + r + 1),
                    (x - r - 1, y - r + 1),
                    (x + r + 1, y - r + 1),
                ],
                style,
            )),
            Self::Diamond => area.draw(&Polygon::new(
                vec![(x, y - r - 1), (x + r, y), (x, y + r + 1), (x - r, y)],
                style,
            )),
        }
    }
}

/// What an entry shows beside its label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Swatch {
    /// A line, with a marker in its middle or not.
    Line(Rgb, Option<Marker>),
    /// A filled square (bars, categories).
    Patch(Rgb),
}

/// A legend: an optional heading and one entry a line.
#[derive(Debug, Clone, Default)]
pub(crate) struct Legend {
    pub heading: Option<String>,
    pub entries: Vec<(String, Swatch)>,
}

const ROW: i32 = 20;
const SWATCH_W: i32 = 26;

impl Legend {
    /// Width and height it takes.
    pub fn size(&self) -> (i32, i32) {
        let labels = text::max_width(self.entries.iter().map(|e| &e.0), text::TICK);
        let heading = self
            .heading
            .as_ref()
            .map_or(0, |h| text::width(h, text::TICK));
        let w = (SWATCH_W + 8 + labels).max(heading);
        let h = ROW * (self.entries.len() as i32 + i32::from(self.heading.is_some()));
        (w, h)
    }

    /// Draws it with its top-left corner at `(x, y)`.
    pub fn draw(&self, area: &Area<'_>, (x, mut y): (i32, i32)) -> Result<(), DrawError> {
        if let Some(h) = &self.heading {
            area.draw(&Text::new(
                h.as_str(),
                (x, y + ROW / 2),
                text::bold(text::TICK, HPos::Left, VPos::Center),
            ))?;
            y += ROW;
        }
        for (label, swatch) in &self.entries {
            let cy = y + ROW / 2;
            match *swatch {
                Swatch::Line(c, marker) => {
                    area.draw(&PathElement::new(
                        vec![(x, cy), (x + SWATCH_W, cy)],
                        c.plotters().stroke_width(2),
                    ))?;
                    if let Some(m) = marker {
                        m.draw(area, (x + SWATCH_W / 2, cy), 4, c)?;
                    }
                }
                Swatch::Patch(c) => {
                    let s = 7;
                    let cx = x + SWATCH_W / 2;
                    area.draw(&Rectangle::new(
                        [(cx - s, cy - s), (cx + s, cy + s)],
                        c.plotters().filled(),
                    ))?;
                    area.draw(&Rectangle::new(
                        [(cx - s, cy - s), (cx + s, cy + s)],
                        RGBColor(60, 60, 60).stroke_width(1),
                    ))?;
                }
            }
            area.draw(&Text::new(
                label.as_str(),
                (x + SWATCH_W + 8, cy),
                text::style(text::TICK, HPos::Left, VPos::Center),
            ))?;
            y += ROW;
        }
        Ok(())
    }
}
