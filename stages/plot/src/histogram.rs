//! Histograms: distributions of several samples on shared bins, drawn as step outlines.

use crate::error::PlotError;
use crate::line::{LineChart, Series};
use crate::range::Finite;
use crate::{Figure, text};

const FIGURE: &str = "histogram";

/// Distributions of one or more samples (errors, densities, recovered parameters) on shared
/// bins, each a step outline labelled with its mean and standard deviation (sizes in a note).
///
/// ```
/// use sdt_plot::{Figure, Histogram};
///
/// let errors: Vec<f64> = (0..1000).map(|i| ((i * 37 % 101) as f64 - 50.0) / 100.0).collect();
/// let svg = Histogram::new("voxel error (domain units)")
///     .sample("MLP field", errors)
///     .to_svg()
///     .unwrap();
/// assert!(svg.contains("MLP field (mean ") && svg.contains("sample sizes: MLP field 1000"));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    title: Option<String>,
    x_label: String,
    samples: Vec<(String, Vec<f64>)>,
    bins: usize,
    range: Option<(f64, f64)>,
    fraction: bool,
    size: (u32, u32),
}

impl Histogram {
    /// A histogram of the quantity `x_label` (with units).
    pub fn new(x_label: impl Into<String>) -> Self {
        Self {
            title: None,
            x_label: x_label.into(),
            samples: Vec::new(),
            bins: 40,
            range: None,
            fraction: false,
            size: (640, 400),
        }
    }

    /// The figure's title.
    #[must_use]
    pub fn title(mut self, title: impl Into<String>) -> Self {
        self.title = Some(title.into());
        self
    }

    /// Adds a sample; values that are not finite are counted in a note and left out.
    #[must_use]
    pub fn sample(
        mut self,
        label: impl Into<String>,
        values: impl IntoIterator<Item = f64>,
    ) -> Self {
        self.samples
            .push((label.into(), values.into_iter().collect()));
        self
    }

    /// Number of equal bins (default 40; 1 to 1000).
    #[must_use]
    pub fn bins(mut self, n: usize) -> Self {
        self.bins = n;
        self
    }

    /// The binned range (default: all finite values); values outside it are counted in a note.
    #[must_use]
    pub fn range(mut self, lo: f64, hi: f64) -> Self {
        self.range = Some((lo, hi));
        self
    }

    /// Fractions of each sample instead of counts, for samples of different sizes.
    #[must_use]
    pub fn fraction(mut self, yes: bool) -> Self {
        self.fraction = yes;
        self
    }

    /// Width and height in pixels (default 640 × 400; 200 to 4000 each).
    #[must_use]
    pub fn size(mut self, width: u32, height: u32) -> Self {
        self.size = (width, height);
        self
    }

    /// The line chart of step outlines this histogram is drawn as.
    fn chart(&self) -> Result<LineChart, PlotError> {
        if self.samples.is_empty() {
            return Err(PlotError::empty(FIGURE, "no sample"));
        }
        if !(1..=1000).contains(&self.bins) {
            return Err(PlotError::invalid(FIGURE, "bins", self.bins, "1 to 1000"));
        }
        let all = Finite::of(self.samples.iter().flat_map(|s| s.1.iter().copied()));
        let (lo, hi) = match self.range {
            Some((lo, hi)) if lo.is_finite() && hi.is_finite() && lo < hi => (lo, hi),
            Some(r) => {
                return Err(PlotError::invalid(
                    FIGURE,
                    "range",
                    r,
                    "finite, low below high",
                ));
            }
            None => all.span().0,
        };
        let width = (hi - lo) / self.bins as f64;
        let mut notes = Vec::new();
        let mut chart = LineChart::new(
            self.x_label.clone(),
            if self.fraction {
                "fraction of the sample"
            } else {
                "count"
            },
        )
        .size(self.size.0, self.size.1);
        let mut top = 0.0f64;
        let mut sizes = Vec::new();
        for (label, values) in &self.samples {
            let mut counts = vec![0usize; self.bins];
            let (mut outside, mut bad) = (0, 0);
            for &v in values {
                if !v.is_finite() {
                    bad += 1;
                } else if v < lo || v > hi {
                    outside += 1;
                } else {
                    let k = (((v - lo) / width).floor() as usize).min(self.bins - 1);
                    counts[k] += 1;
                }
            }
            if bad > 0 {
                notes.push(format!("{label}: {bad} non-finite value(s) left out"));
            }
            if outside > 0 {
                notes.push(format!(
                    "{label}: {outside} value(s) outside [{}, {}] left out",
                    text::short(lo, 3),
                    text::short(hi, 3)
                ));
            }
            let n: usize = counts.iter().sum();
            let scale = if self.fraction && n > 0 {
                1.0 / n as f64
            } else {
                1.0
            };
            let mut steps = vec![(lo, 0.0)];
            for (k, &c) in counts.iter().enumerate() {
                let y = c as f64 * scale;
                top = top.max(y);
                steps.push((lo + k as f64 * width, y));
                steps.push((lo + (k + 1) as f64 * width, y));
            }
            steps.push((hi, 0.0));
            let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
            sizes.push(format!("{label} {}", finite.len()));
            chart = chart.series(Series::new(describe(label, &finite), steps).markers(false));
        }
        notes.push(format!("sample sizes: {}", sizes.join(", ")));
        chart.notes = notes;
        if let Some(t) = &self.title {
            chart = chart.title(t.clone());
        }
        Ok(chart
            .x_range(lo, hi)
            .y_range(0.0, if top > 0.0 { top * 1.08 } else { 1.0 }))
    }
}

/// `label (mean …, s.d. …)`.
fn describe(label: &str, v: &[f64]) -> String {
    let n = v.len();
    if n == 0 {
        return format!("{label} (empty)");
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n.max(2) - 1) as f64;
    format!(
        "{label} (mean {}, s.d. {})",
        text::value(mean, 3),
        text::value(var.sqrt(), 2)
    )
}

impl Figure for Histogram {
    fn to_svg(&self) -> Result<String, PlotError> {
        self.chart()?.to_svg()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_hold_every_value_once_and_the_last_bin_is_closed() {
        let h = Histogram::new("x")
            .bins(4)
            .range(0.0, 4.0)
            .sample("s", [0.0, 0.5, 1.0, 3.99, 4.0, 5.0, f64::NAN]);
        let chart = h.chart().unwrap();
        assert_eq!(
            chart.notes,
            [
                "s: 1 non-finite value(s) left out",
                "s: 1 value(s) outside [0, 4] left out",
                "sample sizes: s 6",
            ]
        );
        let svg = chart.to_svg().unwrap();
        assert!(svg.contains("s (mean 2.42, s.d. 2.2)"), "{svg}");
    }
}
