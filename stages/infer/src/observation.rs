//! The observed radiographs, the mask that says which of them the inference may see, and the
//! gate through which the inference reads them.

use ndarray::{Array2, Array4, ArrayView2};

use crate::error::InferError;
use crate::misfit::{Stats, SymmetryMask};
use crate::setup::KnownSetup;

/// One sequence's radiographs as the `project` stage records them, plus what may be seen.
///
/// The arrays cover every frame and view of the sequence; only the `(t, view)` images with
/// `observed[t, view] = true` are ever read by the inference (the others may hold anything:
/// held-out later frames, held-out views, or noise). `times` are the physical frame times of all
/// frames; the forecast is made at each of them.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Physical frame times `[t]` (simulation units, the `time` array of the artifacts).
    pub times: Vec<f64>,
    /// Detector records `[t, view, v, u]` in the acquisition's output quantity (line integrals
    /// `−ln(N/I0)` or counts).
    pub projections: Array4<f32>,
    /// `[t, view]`: true where the inference may look.
    pub observed: Array2<bool>,
}

impl Observation {
    /// An observation that sees `views` of the first `frames` frames.
    ///
    /// # Errors
    /// [`InferError::Observation`] if the shapes disagree or a view index is out of range.
    pub fn first_frames(
        times: Vec<f64>,
        projections: Array4<f32>,
        frames: usize,
        views: &[usize],
    ) -> Result<Self, InferError> {
        let (nt, nviews, _, _) = projections.dim();
        if let Some(v) = views.iter().find(|&&v| v >= nviews) {
            return Err(InferError::Observation(format!(
                "view {v} is out of range: the projections have {nviews} views"
            )));
        }
        let observed =
            Array2::from_shape_fn((nt, nviews), |(t, v)| t < frames && views.contains(&v));
        let obs = Self {
            times,
            projections,
            observed,
        };
        obs.check_shapes()?;
        Ok(obs)
    }

    /// Frames with at least one observed view, in order.
    #[must_use]
    pub fn observed_frames(&self) -> Vec<usize> {
        (0..self.observed.nrows())
            .filter(|&t| self.observed.row(t).iter().any(|&o| o))
            .collect()
    }

    /// Frames with no observed view (the forecast targets), in order.
    #[must_use]
    pub fn unobserved_frames(&self) -> Vec<usize> {
        (0..self.observed.nrows())
            .filter(|&t| !self.observed.row(t).iter().any(|&o| o))
            .collect()
    }

    /// A copy whose unobserved images are replaced by `fill(t, view, v, u)`: what the inference
    /// must not be able to tell apart from the original.
    #[must_use]
    pub fn with_unobserved(&self, mut fill: impl FnMut(usize, usize, usize, usize) -> f32) -> Self {
        let mut out = self.clone();
        for ((t, view, v, u), x) in out.projections.indexed_iter_mut() {
            if !self.observed[[t, view]] {
                *x = fill(t, view, v, u);
            }
        }
        out
    }

    fn check_shapes(&self) -> Result<(), InferError> {
        let (nt, nviews, _, _) = self.projections.dim();
        if self.times.len() != nt {
            return Err(InferError::Observation(format!(
                "{} times for {nt} frames of projections",
                self.times.len()
            )));
        }
        if self.observed.dim() != (nt, nviews) {
            return Err(InferError::Observation(format!(
                "mask `observed` has shape {:?}, the projections [t, view] are {:?}",
                self.observed.dim(),
                (nt, nviews)
            )));
        }
        if let Some(t) = self.times.iter().find(|t| !(t.is_finite() && **t >= 0.0)) {
            return Err(InferError::Observation(format!(
                "frame time {t} is not finite and ≥ 0"
            )));
        }
        Ok(())
    }
}

/// One observed view, in the misfit's space, with the pixels the misfit keeps.
#[derive(Debug, Clone)]
pub(crate) struct ObservedView {
    /// Line integrals `[v, u]` as recorded, converted to line integrals where the record holds
    /// counts (for the start and the baseline).
    pub line_integrals: Vec<f64>,
    /// The misfit's observed quantity `[v, u]` (counts for Poisson noise, the record otherwise).
    pub y: Vec<f32>,
    /// Pixels the misfit uses (false: flagged by the symmetry mask).
    pub keep: Vec<bool>,
}

/// One observed frame.
#[derive(Debug, Clone)]
pub(crate) struct ObservedFrame {
    /// Its physical time.
    pub time: f64,
    /// Its observed views.
    pub views: Vec<ObservedView>,
}

/// The only view of an [`Observation`] that the inference has: its observed images.
#[derive(Debug, Clone)]
pub(crate) struct ObservedData {
    pub frames: Vec<ObservedFrame>,
    pub nv: usize,
    pub nu: usize,
    pub stats: Stats,
    /// Pixels kept by the symmetry mask.
    pub kept: usize,
    /// Pixels observed.
    pub total: usize,
}

impl ObservedData {
    /// Reads the observed images (and nothing else) of `obs`.
    pub fn new(
        obs: &Observation,
        setup: &KnownSetup,
        stats: Stats,
        mask: Option<&SymmetryMask>,
    ) -> Result<Self, InferError> {
        obs.check_shapes()?;
        let geometry = setup.acquisition.geometry(&setup.flow)?;
        let [nviews, nv, nu] = geometry.shape();
        let (_, pv, pnv, pnu) = obs.projections.dim();
        if (pv, pnv, pnu) != (nviews, nv, nu) {
            return Err(InferError::Observation(format!(
                "projections are [view, v, u] = {:?} but the acquisition gives {:?}",
                (pv, pnv, pnu),
                (nviews, nv, nu)
            )));
        }
        let mirror_ok = geometry.detector().offset_u == 0.0;
        let mut frames = Vec::new();
        let (mut kept, mut total) = (0usize, 0usize);
        for t in obs.observed_frames() {
            let mut views = Vec::new();
            for view in 0..nviews {
                if !obs.observed[[t, view]] {
                    continue;
                }
                let image = obs.projections.slice(ndarray::s![t, view, .., ..]);
                let record: Vec<f32> = image.iter().copied().collect();
                let line_integrals: Vec<f64> =
                    record.iter().map(|&r| stats.line_integral(r)).collect();
                let y: Vec<f32> = record.iter().map(|&r| stats.observed(r)).collect();
                let keep = match mask {
                    Some(m) if mirror_ok => {
                        let var: Vec<f64> = record
                            .iter()
                            .map(|&r| stats.line_integral_variance(r))
                            .collect();
                        m.keep(&line_integrals, &var, nv, nu)
                    }
                    _ => vec![true; nv * nu],
                };
                kept += keep.iter().filter(|&&k| k).count();
                total += nv * nu;
                views.push(ObservedView {
                    line_integrals,
                    y,
                    keep,
                });
            }
            frames.push(ObservedFrame {
                time: obs.times[t],
                views,
            });
        }
        let distinct = {
            let mut ts: Vec<f64> = frames.iter().map(|f| f.time).collect();
            ts.sort_by(f64::total_cmp);
            ts.dedup();
            ts.len()
        };
        if distinct < 2 {
            return Err(InferError::Observation(format!(
                "{distinct} observed frame time(s): the inference needs at least 2 distinct times"
            )));
        }
        Ok(Self {
            frames,
            nv,
            nu,
            stats,
            kept,
            total,
        })
    }

    /// The first observed frame's mean line integrals over its observed views, `[v, u]`.
    pub fn mean_line_integrals(&self, frame: usize) -> Array2<f64> {
        let f = &self.frames[frame];
        let mut out = Array2::<f64>::zeros((self.nv, self.nu));
        for v in &f.views {
            let img = ArrayView2::from_shape((self.nv, self.nu), &v.line_integrals[..])
                .expect("images are nv × nu");
            out += &img;
        }
        out / f.views.len() as f64
    }

    /// `[v, u]` true where every observed view of `frame` keeps the pixel.
    pub fn kept_pixels(&self, frame: usize) -> Array2<bool> {
        let f = &self.frames[frame];
        Array2::from_shape_fn((self.nv, self.nu), |(v, u)| {
            f.views.iter().all(|w| w.keep[v * self.nu + u])
        })
    }
}
