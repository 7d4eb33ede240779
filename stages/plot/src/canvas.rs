//! The SVG document: a background, the embedded rasters, then plotters' vector layer on top.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::error::PlotError;
use crate::raster::Placed;
use crate::text;

/// The drawing area of a figure's vector layer, in figure pixels.
pub(crate) type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
/// What drawing on an [`Area`] can fail with.
pub(crate) type DrawError = DrawingAreaErrorKind<std::io::Error>;

/// What a figure collects while it draws its vector layer.
#[derive(Debug, Default)]
pub(crate) struct Layers {
    /// Rasters, in painting order (all under the vector layer).
    pub rasters: Vec<Placed>,
    /// Notes written under the figure, one a line.
    pub notes: Vec<String>,
}

/// Height of one note line.
pub(crate) const NOTE_LINE: i32 = 15;

/// Renders a `w × h` figure: `draw` paints the vector layer on the area it is given and
/// records rasters and notes; notes are drawn in the bottom `notes × NOTE_LINE` pixels, which the
/// caller must have left free (see [`notes_height`]).
pub(crate) fn render(
    figure: &'static str,
    title: &str,
    (w, h): (i32, i32),
    draw: impl FnOnce(&Area<'_>, &mut Layers) -> Result<(), DrawError>,
) -> Result<String, PlotError> {
    let (w, h) = (w.max(1), h.max(1));
    let mut vector = String::new();
    let mut layers = Layers::default();
    {
        let root = SVGBackend::with_string(&mut vector, (w as u32, h as u32)).into_drawing_area();
        let drawn = draw(&root, &mut layers).and_then(|()| {
            let n = layers.notes.len() as i32;
            for (k, line) in layers.notes.iter().enumerate() {
                let y = h - (n - k as i32) * NOTE_LINE + 2;
                root.draw(&Text::new(
                    line.as_str(),
                    (8, y),
                    text::note(text::NOTE, HPos::Left, VPos::Top),
                ))?;
            }
            root.present()
        });
        drawn.map_err(|e| PlotError::Drawing {
            figure,
            source: Box::new(e),
        })?;
    }
    let mut out = format!(
        concat!(
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="{font}">"#,
            "\n<title>{title}</title>\n",
            r##"<rect width="{w}" height="{h}" fill="#ffffff"/>"##,
            "\n"
        ),
        w = w,
        h = h,
        font = text::FONT,
        title = text::escape(title),
    );
    for placed in &layers.rasters {
        out.push_str(
            &placed
                .element()
                .map_err(|source| PlotError::Png { figure, source })?,
        );
    }
    out.push_str(&vector);
    out.push_str("</svg>\n");
    Ok(out)
}

/// Pixels to leave at the bottom of a figure for `n` notes.
pub(crate) fn notes_height(n: usize) -> i32 {
    if n == 0 { 0 } else { n as i32 * NOTE_LINE + 6 }
}

/// A crisp horizontal line one pixel high from `x0` to `x1` (exclusive) at row `y`: a filled
/// rectangle on whole pixels, where a 1 px stroke on integer coordinates would blur over two.
pub(crate) fn hline(
    area: &Area<'_>,
    x0: i32,
    x1: i32,
    y: i32,
    c: RGBColor,
) -> Result<(), DrawError> {
    area.draw(&Rectangle::new([(x0, y), (x1, y + 1)], c.filled()))
}

/// A crisp vertical line one pixel wide at column `x` from `y0` to `y1` (exclusive).
pub(crate) fn vline(
    area: &Area<'_>,
    x: i32,
    y0: i32,
    y1: i32,
    c: RGBColor,
) -> Result<(), DrawError> {
    area.draw(&Rectangle::new([(x, y0), (x + 1, y1)], c.filled()))
}

/// A figure title centred at the top, in bold.
pub(crate) fn title(area: &Area<'_>, s: &str, centre_x: i32) -> Result<(), DrawError> {
    area.draw(&Text::new(
        s,
        (centre_x, 10),
        text::bold(text::TITLE, HPos::Center, VPos::Top),
    ))
}

/// Height the title row takes (nothing when there is no title).
pub(crate) fn title_height(title: Option<&str>) -> i32 {
    if title.is_some() { 36 } else { 8 }
}
