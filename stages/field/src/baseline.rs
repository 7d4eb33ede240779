//! Classical reconstructions of a sequence from the views a fit of it sees: FBP/FDK, SIRT, CGLS
//! (plain and constrained to the support) and the Abel inversion, all from `sdt-xray`. They are
//! computed once per sequence (the engine's `baseline` stage) and scored by [`crate::evaluate`]
//! beside the field, on the same views.
//!
//! ```
//! let cfg: sdt_field::BaselineConfig =
//!     serde_json::from_str(r#"{"methods": ["fbp_support", "abel"], "iterations": 10}"#).unwrap();
//! cfg.validate().unwrap();
//! assert_eq!(cfg.abel_lambda, 1e-3);
//! ```

use ndarray::{Array3, Array4, s};
use sdt_volume::LiftedSequence;
use sdt_xray::{
    AbelInversion, Filter, Geometry, IterOptions, LinearOperator, VolumeProjector, cgls, fbp, fdk,
    rows_to_grid, sirt,
};
use serde::{Deserialize, Serialize};

use crate::problem::truth_views;
use crate::{Baseline, FieldError, ParamError, Sequence, Support};

impl Baseline {
    /// Every method, in the order of the default configuration.
    pub const ALL: [Baseline; 7] = [
        Baseline::Fbp,
        Baseline::FbpSupport,
        Baseline::Sirt,
        Baseline::SirtSupport,
        Baseline::Cgls,
        Baseline::CglsSupport,
        Baseline::Abel,
    ];

    /// Its name in pipeline files and metrics (`"fbp_support"`, …).
    pub fn name(self) -> &'static str {
        match self {
            Baseline::Fbp => "fbp",
            Baseline::FbpSupport => "fbp_support",
            Baseline::Cgls => "cgls",
            Baseline::CglsSupport => "cgls_support",
            Baseline::Sirt => "sirt",
            Baseline::SirtSupport => "sirt_support",
            Baseline::Abel => "abel",
        }
    }
}

/// Which baselines to reconstruct, and their constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineConfig {
    /// The methods. Default every one: `["fbp", "fbp_support", "sirt", "sirt_support", "cgls",
    /// "cgls_support", "abel"]`.
    pub methods: Vec<Baseline>,
    /// Iterations of the iterative methods. Default 30, range 1..=10_000.
    pub iterations: usize,
    /// Regularisation weight λ of the Abel inversion. Default 1e-3, range [0, 1e6].
    pub abel_lambda: f64,
}

impl Default for BaselineConfig {
    fn default() -> Self {
        Self {
            methods: Baseline::ALL.to_vec(),
            iterations: 30,
            abel_lambda: 1e-3,
        }
    }
}

impl BaselineConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// A [`ParamError`] naming the TOML key.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(1..=10_000).contains(&self.iterations) {
            return Err(ParamError::new("iterations", self.iterations, "1..=10000"));
        }
        if !(self.abel_lambda.is_finite() && (0.0..=1e6).contains(&self.abel_lambda)) {
            return Err(ParamError::new(
                "abel_lambda",
                self.abel_lambda,
                "a number in [0, 1000000]",
            ));
        }
        let mut seen = Vec::new();
        for m in &self.methods {
            if seen.contains(m) {
                return Err(ParamError::new(
                    "methods",
                    m.name(),
                    "each method at most once",
                ));
            }
            seen.push(*m);
        }
        Ok(())
    }
}

/// One method's reconstruction of a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct BaselineVolumes {
    /// The method.
    pub method: Baseline,
    /// Per frame, the views it was reconstructed from (none: the frame is NaN).
    pub views: Vec<Vec<usize>>,
    /// Attenuation volumes `[t, z, y, x]`.
    pub volumes: Array4<f32>,
}

/// Reconstructs every frame of `seq` that has views in `views[t]` with each method of `cfg`
/// (frames without views are NaN). Abel is skipped in a cone beam.
///
/// # Errors
/// Invalid configuration, `views` not one list per frame or naming a view out of range, or a
/// failing reconstruction.
pub fn reconstruct_baselines(
    cfg: &BaselineConfig,
    seq: &Sequence,
    views: &[Vec<usize>],
) -> Result<Vec<BaselineVolumes>, FieldError> {
    cfg.validate()?;
    let nt = seq.num_frames();
    let n = seq.geometry.num_views();
    if views.len() != nt || views.iter().flatten().any(|&v| v >= n) {
        return Err(FieldError::Data(format!(
            "sequence `{}`: baseline views must be one list per frame ({nt}) of views below {n}",
            seq.id
        )));
    }
    let g = seq.grid;
    let support = Support::new(&g, seq.radius);
    let mut out = Vec::with_capacity(cfg.methods.len());
    for &method in &cfg.methods {
        if method == Baseline::Abel && matches!(seq.geometry, Geometry::Cone(_)) {
            continue;
        }
        let mut volumes = Array4::<f32>::from_elem((nt, g.nz, g.ny, g.nx), f32::NAN);
        for (t, v) in views.iter().enumerate() {
            if v.is_empty() {
                continue;
            }
            let vol = baseline_volume(method, seq, t, v, cfg, &support)?;
            volumes.slice_mut(s![t, .., .., ..]).assign(&vol);
        }
        out.push(BaselineVolumes {
            method,
            views: views.to_vec(),
            volumes,
        });
    }
    Ok(out)
}

/// The geometry of `views` of `geometry` (indices into its views), in the order given.
pub fn restrict(geometry: &Geometry, views: &[usize]) -> Geometry {
    let pick = |a: &[f64]| views.iter().map(|&v| a[v]).collect::<Vec<_>>();
    match geometry {
        Geometry::Parallel(p) => Geometry::Parallel(sdt_xray::ParallelBeam {
            angles: pick(&p.angles),
            detector: p.detector.clone(),
        }),
        Geometry::Cone(c) => Geometry::Cone(sdt_xray::ConeBeam {
            angles: pick(&c.angles),
            ..c.clone()
        }),
    }
}

pub(crate) fn xerr(e: sdt_xray::XrayError) -> FieldError {
    FieldError::Data(e.to_string())
}

/// The reconstruction of frame `t` of `seq` from `views` by `method` (not Abel in a cone beam).
fn baseline_volume(
    method: Baseline,
    seq: &Sequence,
    t: usize,
    views: &[usize],
    cfg: &BaselineConfig,
    support: &Support,
) -> Result<Array3<f32>, FieldError> {
    let g = seq.grid;
    let geo = restrict(&seq.geometry, views).resolved(&g);
    let b: Vec<f32> = truth_views(seq, t, views).iter().copied().collect();
    let iterative = |a: &dyn LinearOperator| match method {
        Baseline::Sirt | Baseline::SirtSupport => {
            sirt(
                a,
                &b,
                None,
                IterOptions {
                    iterations: cfg.iterations,
                    ..IterOptions::default()
                },
            )
            .0
        }
        _ => cgls(a, &b, cfg.iterations).0,
    };
    let flat = match (method, &geo) {
        (Baseline::Fbp | Baseline::FbpSupport, _) => {
            let mut x = match &geo {
                Geometry::Parallel(p) => fbp(&g, p, &b, Filter::RamLak).map_err(xerr)?,
                Geometry::Cone(c) => fdk(&g, c, &b, Filter::RamLak).map_err(xerr)?,
            };
            if method == Baseline::FbpSupport {
                support.apply(&mut x);
            }
            x
        }
        (Baseline::Sirt | Baseline::Cgls, _) => {
            iterative(&VolumeProjector::new(g, &geo).map_err(xerr)?)
        }
        (Baseline::SirtSupport | Baseline::CglsSupport, _) => {
            let a = VolumeProjector::new(g, &geo).map_err(xerr)?;
            iterative(&support.restrict(&a)?)
        }
        (Baseline::Abel, Geometry::Parallel(p)) => {
            let nr = g.nx / 2 + 1;
            let rows = abel_profile(p, &g, &b, views.len(), nr, seq.radius, cfg.abel_lambda, 0.0)?;
            let prof = Array3::from_shape_vec((1, g.nz, nr), rows)
                .map_err(|e| FieldError::Data(e.to_string()))?;
            let lifted = LiftedSequence::from_profiles(g, prof, seq.radius, 3)
                .map_err(|e| FieldError::Data(e.to_string()))?;
            return Ok(lifted.materialize(0));
        }
        (Baseline::Abel, Geometry::Cone(_)) => {
            return Err(FieldError::Data(
                "the Abel inversion needs a parallel beam".into(),
            ));
        }
    };
    Array3::from_shape_vec(g.shape(), flat).map_err(|e| FieldError::Data(e.to_string()))
}

/// The Abel inversion of `count` views `b` (concatenated, each `beam.detector.len()` values) of a
/// frame on grid `g`: the mean of the views' regularised inversions on `nr` radial nodes spaced
/// `radius / (nr − 1)`, smoothing `lambda` and ridge `ridge` ([`AbelInversion::with_ridge`]; 0
/// for the baseline), as a `[z, r]` profile on the grid's rows (`g.nz × nr`, row-major).
///
/// # Errors
/// Fewer than 2 nodes, a bad radius, weight or ridge, or views of the wrong length.
#[allow(clippy::too_many_arguments)]
pub(crate) fn abel_profile(
    beam: &sdt_xray::ParallelBeam,
    g: &sdt_xray::VolumeGrid,
    b: &[f32],
    count: usize,
    nr: usize,
    radius: f64,
    lambda: f64,
    ridge: f64,
) -> Result<Vec<f32>, FieldError> {
    let det = &beam.detector;
    if count == 0 || b.len() != count * det.len() || nr < 2 {
        return Err(FieldError::Data(format!(
            "an Abel inversion needs at least one view of {} values and 2 radial nodes \
             (got {} values for {count} views, {nr} nodes)",
            det.len(),
            b.len()
        )));
    }
    let dr = radius / (nr - 1) as f64;
    let inv = AbelInversion::with_ridge(det, nr, dr, lambda, ridge).map_err(xerr)?;
    let mut mean = vec![0.0f32; det.nv * nr];
    for view in b.chunks_exact(det.len()) {
        let prof = inv.invert(view).map_err(xerr)?;
        for (m, v) in mean.iter_mut().zip(prof) {
            *m += v / count as f32;
        }
    }
    Ok(rows_to_grid(&mean, det, g, nr))
}
