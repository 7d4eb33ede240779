//! Figures a reader can read: self-contained SVG figures for sdt's reports, drawn from plain
//! arrays and numbers.
//!
//! Every figure is a builder with sensible defaults and one method, [`Figure::to_svg`], that
//! returns a complete SVG document as a `String`: titled, with labelled axes and units, colour
//! bars, legends and notes. Nothing in an output refers to anything outside it (raster data is an
//! embedded PNG), so a report that inlines the SVGs works from `file://` with no network.
//!
//! | figure | for |
//! | --- | --- |
//! | [`ImagePanels`] | 2D arrays side by side on shared colour scales with colour bars: truth, reconstruction and error; a strip of radiographs |
//! | [`LineChart`] | labelled series with a legend, optional log axes: fine-tuning progression, view-sparsity curves, losses |
//! | [`ParameterRecovery`] | recovered against true parameters, with intervals and the identity line, one panel a parameter |
//! | [`CategoricalMaps`] | small multiples of categorical arrays with a legend: a split's roles over frames × views, one panel a sequence |
//! | [`GroupedBars`] | grouped bars with value labels: metrics of several methods over several families |
//! | [`Histogram`] | distributions of several samples on shared bins: voxel errors, densities |
//!
//! # Getting started
//! ```
//! use ndarray::Array2;
//! use sdt_plot::{ColourScale, Extent, Figure, ImagePanels, Panel};
//!
//! let truth = Array2::from_shape_fn((32, 32), |(z, r)| (z as f32 * 0.1).sin() + r as f32 * 0.02);
//! let recon = truth.mapv(|v| v + 0.01);
//! let error = &recon - &truth;
//! let svg = ImagePanels::new("r (domain units)", "z (domain units)", Extent::new((0.0, 1.0), (0.0, 1.0)))
//!     .title("Frame t = 3")
//!     .group(
//!         ColourScale::sequential("density (domain units)"),
//!         [Panel::new("ground truth", truth.view()), Panel::new("reconstruction", recon.view())],
//!     )
//!     .group(ColourScale::diverging("error (domain units)"), [Panel::new("reconstruction − truth", error.view())])
//!     .to_svg()
//!     .unwrap();
//! assert!(svg.starts_with("<svg") && svg.contains("Frame t = 3"));
//! ```
//!
//! ## Design
//! - **plotters draws the vectors; rasters are embedded PNGs.** Text, lines, markers and frames go
//!   through plotters' SVG backend (text stays `<text>` elements, rendered by the reader's
//!   browser). Image data never becomes thousands of `<rect>`s: each panel is colour-mapped to an
//!   8-bit indexed PNG (255 levels of the colour map plus one colour for non-finite values) and
//!   placed as a base64 `<image>` with `image-rendering: pixelated`. The rasters are written
//!   before plotters' layer, so frames, ticks and labels lie on top of them.
//! - **No font files, no font lookup.** plotters is built without `ttf`/`ab_glyph`; layout (how
//!   wide a tick label or a legend is) uses a conservative per-character width estimate for
//!   DejaVu Sans, the widest of the common sans-serif fonts, so narrower fonts only leave more room.
//! - **Deterministic.** No clocks, no hashing of pointers, fixed float formatting: the same input
//!   gives the same bytes.
//! - **Non-finite and degenerate data are drawn, not refused.** NaN and ±inf pixels get the
//!   colour map's "missing" colour and are counted in a note under the figure; a constant image
//!   gets a range around its value and a note; a series point that is not finite breaks its line.
//!
//! Array conventions: an image `a[[row, col]]` has `row` along the vertical axis and `col` along
//! the horizontal one; with [`Origin::Lower`] (the default for images) row 0 is at the bottom, as
//! for `[z, r]` frames and `[v, u]` radiographs. An [`Extent`] gives the outer edges of the first
//! and last pixels in the caller's units.

mod axes;
mod bars;
mod canvas;
mod categorical;
mod colour;
mod error;
mod histogram;
mod image;
mod legend;
mod line;
mod range;
mod raster;
mod scatter;
mod text;

pub use bars::GroupedBars;
pub use categorical::{CategoricalMaps, Category};
pub use colour::{Colormap, Rgb};
pub use error::PlotError;
pub use histogram::Histogram;
pub use image::{ColourScale, Extent, ImagePanels, Origin, Panel, RangeMode};
pub use line::{LineChart, Series};
pub use scatter::{Estimate, ParameterRecovery, RecoveryPanel};

/// A figure that renders to a self-contained SVG document.
pub trait Figure {
    /// The SVG document (UTF-8 text beginning with `<svg`).
    ///
    /// # Errors
    /// [`PlotError`] when the figure's inputs are inconsistent (mismatched shapes, no data, an
    /// invalid parameter) or drawing fails.
    fn to_svg(&self) -> Result<String, PlotError>;
}
