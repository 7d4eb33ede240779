//! Plain-data inputs: sequences of projections with their geometry and metadata.

use ndarray::{Array2, Array4, ArrayView3};
use sdt_xray::{Geometry, VolumeGrid};
use serde::{Deserialize, Serialize};

use crate::FieldError;

/// The physical parameters of a Rayleigh–Taylor sequence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PhysicalParams {
    /// Gravity g.
    pub gravity: f64,
    /// Atwood number A; densities are `1 ± A`.
    pub atwood: f64,
    /// Initial amplitude a0.
    pub amplitude: f64,
}

/// A spherical neighbourhood of a perturbation (lab frame, domain units), for region metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// Centre `[x, y, z]`.
    pub centre: [f64; 3],
    /// Radius.
    pub radius: f64,
}

/// The detector's noise, as it reaches the line integrals the fits read: what the `project`
/// stage applied (`model`) and to what it recorded (`output`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Noise {
    /// The noise model (noise-free by default).
    pub model: sdt_xray::NoiseModel,
    /// What the detector recorded (line integrals by default).
    pub output: sdt_xray::Output,
}

impl Noise {
    /// The variance of a recorded line integral `p` to first order, or `None` for noise-free
    /// data: photon counts `N ~ Poisson(I0·e^−p)` give `var p ≈ e^p / I0`; Gaussian noise of
    /// deviation σ on line integrals gives σ², on intensities `I = e^−p` gives `σ²·e^2p`.
    pub fn variance(&self, p: f64) -> Option<f64> {
        use sdt_xray::{NoiseModel, Output};
        match (self.model, self.output) {
            (NoiseModel::None, _) => None,
            (NoiseModel::Poisson { i0 }, _) => Some(p.max(0.0).exp() / i0),
            (NoiseModel::Gaussian { sigma }, _) if sigma <= 0.0 => None,
            (NoiseModel::Gaussian { sigma }, Output::LineIntegral) => Some(sigma * sigma),
            (NoiseModel::Gaussian { sigma }, Output::Intensity) => {
                Some(sigma * sigma * (2.0 * p).exp())
            }
        }
    }
}

/// One dynamic sequence: projections `[t, view, v, u]` of its frames through `geometry`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// Stable identifier (e.g. the sweep point's id).
    pub id: String,
    /// Physical parameters (g, A, a0).
    pub params: PhysicalParams,
    /// Frame times, increasing.
    pub times: Vec<f64>,
    /// The acquisition geometry (all views).
    pub geometry: Geometry,
    /// The volume grid the frames live on.
    pub grid: VolumeGrid,
    /// Radius of the material cylinder (`R`).
    pub radius: f64,
    /// Attenuation κ (μ = κ ρ).
    pub attenuation: f64,
    /// Height of the unperturbed interface, for the mixing descriptors.
    pub interface_height: f64,
    /// Projections `[t, view, v, u]`.
    pub projections: Array4<f32>,
    /// Which `(t, view)` pairs may be used for training or fitting, `[t, view]`.
    pub usable: Array2<bool>,
    /// Neighbourhoods of embedded perturbations (empty for symmetric sequences).
    pub regions: Vec<Region>,
    /// The detector's noise (what `residual_solve_discrepancy` measures misfits against).
    pub noise: Noise,
}

impl Sequence {
    /// Number of frames.
    pub fn num_frames(&self) -> usize {
        self.times.len()
    }

    /// Checks shapes, the mask and the geometry.
    ///
    /// # Errors
    /// [`FieldError::Data`] naming the sequence and what is wrong.
    pub fn validate(&self) -> Result<(), FieldError> {
        let bad = |m: String| Err(FieldError::Data(format!("sequence `{}`: {m}", self.id)));
        let nt = self.times.len();
        if nt == 0 {
            return bad("has no frames".into());
        }
        if self.times.windows(2).any(|w| w[1] <= w[0]) || self.times.iter().any(|t| !t.is_finite())
        {
            return bad("frame times must be finite and strictly increasing".into());
        }
        if let Err(e) = self.geometry.validate() {
            return bad(format!("geometry: {e}"));
        }
        let [nv_views, nv, nu] = self.geometry.shape();
        let shape = self.projections.shape();
        if shape != [nt, nv_views, nv, nu] {
            return bad(format!(
                "projections have shape {shape:?}, expected [t, view, v, u] = {:?}",
                [nt, nv_views, nv, nu]
            ));
        }
        if self.usable.shape() != [nt, nv_views] {
            return bad(format!(
                "usable mask has shape {:?}, expected {:?}",
                self.usable.shape(),
                [nt, nv_views]
            ));
        }
        if !self.usable.iter().any(|&u| u) {
            return bad("no (t, view) pair is marked usable".into());
        }
        for ((t, v), &u) in self.usable.indexed_iter() {
            if u && self
                .projections
                .slice(ndarray::s![t, v, .., ..])
                .iter()
                .any(|p| !p.is_finite())
            {
                return bad(format!(
                    "projection (t = {t}, view = {v}) has non-finite values"
                ));
            }
        }
        if !(self.radius > 0.0 && self.attenuation > 0.0) {
            return bad("radius and attenuation must be > 0".into());
        }
        if self.grid.nx < 2 || self.grid.ny < 2 || self.grid.nz < 2 {
            return bad("the volume grid needs at least 2 voxels per axis".into());
        }
        Ok(())
    }

    /// The sequence with only the views usable in some frame (in view order), its geometry,
    /// projections and mask restricted to them: what training reads of a sequence, without
    /// holding every view's images (a 72-view sequence trained on 8 views keeps a ninth of
    /// them). Frames keep their times; frame `t`'s usable views are the same images at the same
    /// angles, renumbered.
    pub fn with_usable_views_only(self) -> Self {
        let keep = Self::views_in_use(&self.usable);
        if keep.is_empty() || keep.len() == self.usable.ncols() {
            return self;
        }
        let projections = self.projections.select(ndarray::Axis(1), &keep);
        let usable = self.usable.select(ndarray::Axis(1), &keep);
        Self {
            geometry: crate::baseline::restrict(&self.geometry, &keep),
            projections,
            usable,
            ..self
        }
    }

    /// The views that `usable` (`[frame, view]`) marks in some frame, in view order: those
    /// [`Sequence::with_usable_views_only`] keeps.
    pub fn views_in_use(usable: &Array2<bool>) -> Vec<usize> {
        (0..usable.ncols())
            .filter(|&v| usable.column(v).iter().any(|&u| u))
            .collect()
    }

    /// The usable views of frame `t`, in view order.
    pub fn usable_views(&self, t: usize) -> Vec<usize> {
        (0..self.usable.ncols())
            .filter(|&v| self.usable[[t, v]])
            .collect()
    }

    /// The projection of frame `t`, view `v` as `[v, u]`.
    pub fn image(&self, t: usize, view: usize) -> ndarray::ArrayView2<'_, f32> {
        self.projections.slice(ndarray::s![t, view, .., ..])
    }

    /// Projections of frame `t`, `[view, v, u]`.
    pub fn frame(&self, t: usize) -> ArrayView3<'_, f32> {
        self.projections.slice(ndarray::s![t, .., .., ..])
    }

    /// Attenuations of the light and heavy fluids, `κ(1 − A)` and `κ(1 + A)`.
    pub fn fluid_attenuations(&self) -> (f64, f64) {
        (
            self.attenuation * (1.0 - self.params.atwood),
            self.attenuation * (1.0 + self.params.atwood),
        )
    }
}

/// The sequences of a training split.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingSet {
    /// The sequences.
    pub sequences: Vec<Sequence>,
}

impl TrainingSet {
    /// Checks every sequence and that all share one volume grid and detector size.
    ///
    /// # Errors
    /// [`FieldError::Data`].
    pub fn validate(&self) -> Result<(), FieldError> {
        let first = self
            .sequences
            .first()
            .ok_or_else(|| FieldError::Data("the training set is empty".into()))?;
        for s in &self.sequences {
            s.validate()?;
            if s.grid != first.grid {
                return Err(FieldError::Data(format!(
                    "sequence `{}` has grid {:?}, but `{}` has {:?}; all sequences of a split share one grid",
                    s.id, s.grid, first.id, first.grid
                )));
            }
            let (a, b) = (s.geometry.detector(), first.geometry.detector());
            if (a.nu, a.nv) != (b.nu, b.nv) {
                return Err(FieldError::Data(format!(
                    "sequence `{}` has a different detector size",
                    s.id
                )));
            }
        }
        let mut ids: Vec<&str> = self.sequences.iter().map(|s| s.id.as_str()).collect();
        ids.sort_unstable();
        if ids.windows(2).any(|w| w[0] == w[1]) {
            return Err(FieldError::Data("sequence ids must be unique".into()));
        }
        Ok(())
    }

    /// The largest usable projection value (the normalisation peak of the losses).
    pub fn projection_peak(&self) -> f64 {
        let mut peak = 0.0f32;
        for s in &self.sequences {
            for ((t, v), &u) in s.usable.indexed_iter() {
                if u {
                    peak = s.image(t, v).iter().fold(peak, |m, &p| m.max(p));
                }
            }
        }
        f64::from(peak)
    }
}

/// Euclidean distance between two points.
pub(crate) fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}
