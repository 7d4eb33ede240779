//! PNG figures drawn directly into 8-bit grayscale rasters (no fonts): image grids, curves, bars.

use ndarray::ArrayView2;

/// A grayscale raster, row-major.
#[derive(Debug, Clone)]
pub struct Raster {
    /// Width.
    pub w: usize,
    /// Height.
    pub h: usize,
    /// Pixels.
    pub px: Vec<u8>,
}

impl Raster {
    /// A raster filled with `v`.
    pub fn new(w: usize, h: usize, v: u8) -> Self {
        Self {
            w,
            h,
            px: vec![v; w * h],
        }
    }
    fn set(&mut self, x: i64, y: i64, v: u8) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.px[y as usize * self.w + x as usize] = v;
        }
    }
    /// A line from `(x0, y0)` to `(x1, y1)` (Bresenham).
    pub fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), v: u8) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            self.set(x, y, v);
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }
    /// Paste an image scaled to `[lo, hi]`, each pixel drawn `scale × scale`, top row = highest v.
    pub fn paste(
        &mut self,
        img: ArrayView2<f32>,
        x0: usize,
        y0: usize,
        lo: f32,
        hi: f32,
        scale: usize,
    ) {
        let (nv, nu) = img.dim();
        let span = (hi - lo).max(f32::MIN_POSITIVE);
        for v in 0..nv {
            for u in 0..nu {
                let g = (((img[[v, u]] - lo) / span).clamp(0.0, 1.0) * 255.0).round() as u8;
                for a in 0..scale {
                    for b in 0..scale {
                        self.set(
                            (x0 + u * scale + b) as i64,
                            (y0 + (nv - 1 - v) * scale + a) as i64,
                            g,
                        );
                    }
                }
            }
        }
    }
    /// PNG bytes.
    pub fn png(&self) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.w as u32, self.h as u32);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().expect("in-memory PNG header");
            wr.write_image_data(&self.px).expect("in-memory PNG data");
        }
        out
    }
}

/// Images in a grid (`cols` per row), each scaled to the shared `[lo, hi]`.
pub fn image_grid(images: &[ArrayView2<f32>], cols: usize, lo: f32, hi: f32) -> Vec<u8> {
    let (nv, nu) = images.first().map_or((1, 1), |i| i.dim());
    let scale = (128 / nv.max(nu)).clamp(1, 8);
    let pad = 4;
    let rows = images.len().div_ceil(cols.max(1));
    let (cw, ch) = (nu * scale + pad, nv * scale + pad);
    let mut r = Raster::new(cols * cw + pad, rows * ch + pad, 255);
    for (k, img) in images.iter().enumerate() {
        r.paste(
            *img,
            pad + (k % cols) * cw,
            pad + (k / cols) * ch,
            lo,
            hi,
            scale,
        );
    }
    r.png()
}

/// Curves `(x, y)` on shared axes (each curve a darker gray), with a frame and the `y` range
/// mapped to the plot height; no text (the numbers are in the metrics JSON).
pub fn curves(series: &[Vec<(f64, f64)>], w: usize, h: usize) -> Vec<u8> {
    let mut r = Raster::new(w, h, 255);
    let pts = series.iter().flatten();
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in pts.filter(|p| p.1.is_finite()) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let m = 10i64;
    let (wi, hi) = (w as i64, h as i64);
    r.line((m, hi - m), (wi - m, hi - m), 0);
    r.line((m, m), (m, hi - m), 0);
    if x1 <= x0 || y1 < y0 {
        return r.png();
    }
    let ys = if y1 > y0 { y1 - y0 } else { 1.0 };
    let map = |(x, y): (f64, f64)| {
        (
            m + ((x - x0) / (x1 - x0) * (wi - 2 * m) as f64) as i64,
            hi - m - ((y - y0) / ys * (hi - 2 * m) as f64) as i64,
        )
    };
    for (k, s) in series.iter().enumerate() {
        let shade = (120 * k / series.len().max(1)) as u8;
        let valid: Vec<_> = s.iter().copied().filter(|p| p.1.is_finite()).collect();
        for pair in valid.windows(2) {
            r.line(map(pair[0]), map(pair[1]), shade);
        }
    }
    r.png()
}

/// Bars of `values` (heights relative to the largest), left to right.
pub fn bars(values: &[f64], w: usize, h: usize) -> Vec<u8> {
    let mut r = Raster::new(w, h, 255);
    let top = values
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        .max(1e-12);
    let n = values.len().max(1);
    let bw = w / n;
    for (k, &v) in values.iter().enumerate() {
        let bh = if v.is_finite() {
            ((v.max(0.0) / top) * (h - 10) as f64) as usize
        } else {
            0
        };
        for x in k * bw + 2..(k + 1) * bw - 2 {
            for y in h - bh..h {
                r.px[y * w + x] = 60;
            }
        }
    }
    r.png()
}
