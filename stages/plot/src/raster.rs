//! Colour-mapped rasters embedded as indexed PNGs in `<image>` elements.

use base64::Engine as _;
use ndarray::ArrayView2;

use crate::colour::{Colormap, LEVELS, Rgb};

/// An 8-bit indexed raster, row 0 at the top.
#[derive(Debug, Clone)]
pub(crate) struct Raster {
    pub width: usize,
    pub height: usize,
    pub index: Vec<u8>,
    pub palette: Vec<Rgb>,
}

impl Raster {
    /// `data` colour-mapped on `[lo, hi]` (`lo < hi`) into [`LEVELS`] equal bins, non-finite
    /// values to the map's missing colour; with `lower_origin`, row 0 of `data` at the bottom.
    pub fn mapped(
        data: ArrayView2<'_, f64>,
        (lo, hi): (f64, f64),
        map: Colormap,
        lower_origin: bool,
    ) -> Self {
        let (rows, cols) = data.dim();
        let mut index = Vec::with_capacity(rows * cols);
        let scale = LEVELS as f64 / (hi - lo);
        for r in 0..rows {
            let src = if lower_origin { rows - 1 - r } else { r };
            index.extend(data.row(src).iter().map(|&v| {
                if v.is_finite() {
                    // `as` saturates, and the clamp keeps values outside [lo, hi] at the ends.
                    (((v - lo) * scale).floor().clamp(0.0, (LEVELS - 1) as f64)) as u8
                } else {
                    LEVELS as u8
                }
            }));
        }
        let mut palette = map.levels();
        palette.push(map.missing().0);
        Self {
            width: cols,
            height: rows,
            index,
            palette,
        }
    }

    /// A vertical colour-bar gradient: one column, the top row the highest level.
    pub fn gradient(map: Colormap) -> Self {
        Self {
            width: 1,
            height: LEVELS,
            index: (0..LEVELS as u8).rev().collect(),
            palette: map.levels(),
        }
    }

    /// PNG bytes (8-bit indexed, best compression, deterministic).
    pub fn png(&self) -> Result<Vec<u8>, png::EncodingError> {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Indexed);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_palette(
            self.palette
                .iter()
                .flat_map(|c| [c.0, c.1, c.2])
                .collect::<Vec<u8>>(),
        );
        enc.set_compression(png::Compression::High);
        let mut w = enc.write_header()?;
        w.write_image_data(&self.index)?;
        w.finish()?;
        Ok(out)
    }
}

/// Block means of `data` over `factor × factor` blocks (ignoring non-finite values; a block with
/// none is NaN), for rasters much larger than the panel that shows them.
pub(crate) fn downsample(data: ArrayView2<'_, f64>, factor: usize) -> ndarray::Array2<f64> {
    let (rows, cols) = data.dim();
    let (nr, nc) = (rows.div_ceil(factor), cols.div_ceil(factor));
    ndarray::Array2::from_shape_fn((nr, nc), |(i, j)| {
        let block = data.slice(ndarray::s![
            i * factor..((i + 1) * factor).min(rows),
            j * factor..((j + 1) * factor).min(cols)
        ]);
        let (sum, n) = block
            .iter()
            .filter(|v| v.is_finite())
            .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
        if n == 0 { f64::NAN } else { sum / n as f64 }
    })
}

/// A raster placed on the figure, with the attributes that say what it shows.
#[derive(Debug, Clone)]
pub(crate) struct Placed {
    pub raster: Raster,
    /// Left, top, width, height in figure pixels.
    pub rect: (i32, i32, i32, i32),
    /// `class` of the `<image>`: `panel`, `colorbar` or `categorical`.
    pub class: &'static str,
    /// Further `data-*` attributes (name without the prefix, value).
    pub data: Vec<(&'static str, String)>,
}

impl Placed {
    /// The `<image>` element.
    pub fn element(&self) -> Result<String, png::EncodingError> {
        let png = self.raster.png()?;
        let (x, y, w, h) = self.rect;
        let mut s = format!(
            r#"<image class="{}" x="{x}" y="{y}" width="{w}" height="{h}" preserveAspectRatio="none" image-rendering="optimizeSpeed" style="image-rendering:pixelated""#,
            self.class
        );
        for (k, v) in &self.data {
            s.push_str(&format!(r#" data-{k}="{}""#, crate::text::escape(v)));
        }
        s.push_str(r#" href="data:image/png;base64,"#);
        base64::engine::general_purpose::STANDARD.encode_string(&png, &mut s);
        s.push_str("\"/>\n");
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn mapping_puts_the_extremes_in_the_end_bins_and_nan_in_the_missing_slot() {
        let a = array![[0.0, 1.0], [f64::NAN, 0.5]];
        let r = Raster::mapped(a.view(), (0.0, 1.0), Colormap::Viridis, false);
        assert_eq!(r.index, vec![0, (LEVELS - 1) as u8, LEVELS as u8, 127]);
        let lower = Raster::mapped(a.view(), (0.0, 1.0), Colormap::Viridis, true);
        assert_eq!(lower.index[..2], [LEVELS as u8, 127], "row 0 at the bottom");
        assert_eq!(r.palette.len(), LEVELS + 1);
    }

    #[test]
    fn downsampling_averages_blocks_and_skips_nan() {
        let a = array![[1.0, 3.0, 5.0], [f64::NAN, 5.0, 7.0]];
        let d = downsample(a.view(), 2);
        assert_eq!(d.dim(), (1, 2));
        assert_eq!(d[[0, 0]], 3.0);
        assert_eq!(d[[0, 1]], 6.0);
    }
}
