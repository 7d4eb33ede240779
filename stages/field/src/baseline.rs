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

/// How many ridges [`abel_profile_discrepancy`] tries: `ridge · 2^−k`, `k < PROFILE_RIDGES`.
pub(crate) const PROFILE_RIDGES: i32 = 16;

/// How [`abel_profile_discrepancy`] sets its goal: the noise share `tau`, and whether the mean
/// view's part that is odd about the axis counts as 3D content (`mirror`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ProfileGoal {
    /// The misfit per pixel a mean view of noise alone is left (about 1 is its expectation).
    pub tau: f64,
    /// Estimate the 3D content of the mean view from its odd part as well as from the views'
    /// spread (where the detector is centred on the axis, `offset_u = 0`).
    pub mirror: bool,
}

/// What [`abel_profile_discrepancy`] chose.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ProfileChoice {
    /// The inversion, as a `[z, r]` profile on the grid's rows.
    pub profile: Vec<f32>,
    /// The ridge taken.
    pub ridge: f64,
    /// The mean view's misfit per pixel (`χ² / pixels`) before the inversion.
    pub before: f64,
    /// The same after it.
    pub after: f64,
    /// The misfit per pixel of the mean view's odd part (about 1/2 for noise alone), under
    /// `mirror` on a detector centred on the axis.
    pub odd: Option<f64>,
}

/// [`abel_profile`] of residual views with its ridge chosen by the discrepancy principle on
/// their mean: of the ridges `ridge · 2^−k` (`k < PROFILE_RIDGES`), from `ridge` down, the
/// weakest whose inversion `f` leaves the mean view `b̄` a misfit `Σ (b̄ − A f)² / var̄` of at
/// least `goal` times its pixels (`var̄`, the mean of `var` over the views divided by their
/// count, is what photon noise leaves in a mean of the views); `ridge` itself where even its
/// misfit is under that, the weakest where every one is over it. Only the mean view is what an
/// axisymmetric correction changes. But a mean view's excess over its noise is not only
/// axisymmetric error: a 3D perturbation projects into it too, and any one view is some
/// profile's Abel projection. What tells the two apart is the views' spread about their mean,
/// which no profile changes: `S = Σ_v Σ (b_v − b̄)² / var / (pixels · (views − 1))` is 1 for
/// noise alone, and `S − 1` is about what a 3D perturbation seen from independent directions
/// adds to the mean view's misfit in these units. So `goal = tau + max(0, S − 1)`: a frame
/// whose views agree (an axisymmetric error) hands that error to the data, as the Abel
/// baseline does; one whose views disagree keeps that much misfit for the residual solve; and
/// a fit that already explains its views keeps the prior `ridge` gives it. One view has no
/// spread to judge by and keeps `ridge`.
///
/// Views from nearby directions agree on a 3D perturbation's smooth part too, and so the
/// spread misses it. Under `mirror`, the mean view's odd part about the axis says how much of
/// it there is: no profile projects to an odd view, and a perturbation off the axis splits
/// about evenly between the odd and even parts. With `O` the odd part's misfit per pixel
/// (`Σ (b̄(u) − b̄(−u))² / (2 (var̄(u) + var̄(−u))) / pixels`, 1/2 for noise alone), the even
/// part is to keep its noise share `tau − 1/2` and the 3D content estimated as the larger of
/// `O − 1/2` and `(S − 1) / 2`: `goal = tau − 1/2 + O + max(0, O − 1/2, (S − 1) / 2)`, which
/// is `tau + max(0, S − 1)` where both estimates agree.
///
/// A detector off the axis (`offset_u ≠ 0`) has no mirror column, and there the spread alone
/// sets the goal (`odd` is `None`).
///
/// # Errors
/// As [`abel_profile`], or variances of the wrong length.
#[allow(clippy::too_many_arguments)]
pub(crate) fn abel_profile_discrepancy(
    beam: &sdt_xray::ParallelBeam,
    g: &sdt_xray::VolumeGrid,
    b: &[f32],
    var: &[f64],
    count: usize,
    nr: usize,
    radius: f64,
    lambda: f64,
    ridge: f64,
    goal: ProfileGoal,
) -> Result<ProfileChoice, FieldError> {
    let det = &beam.detector;
    let n = det.len();
    if count == 0 || b.len() != count * n || var.len() != b.len() || nr < 2 {
        return Err(FieldError::Data(format!(
            "a discrepancy Abel inversion needs at least one view of {n} values, a variance per \
             value and 2 radial nodes (got {} values and {} variances for {count} views, {nr} \
             nodes)",
            b.len(),
            var.len()
        )));
    }
    let c = count as f64;
    let mut mean = vec![0.0f64; n];
    let mut mean_var = vec![0.0f64; n];
    for (view, vv) in b.chunks_exact(n).zip(var.chunks_exact(n)) {
        for ((m, s), (&p, &v)) in mean.iter_mut().zip(&mut mean_var).zip(view.iter().zip(vv)) {
            *m += f64::from(p) / c;
            *s += v / (c * c);
        }
    }
    let bar: Vec<f32> = mean.iter().map(|&v| v as f32).collect();
    let pixels = n.max(1) as f64;
    let chi2 = |fit: &[f32]| -> f64 {
        fit.iter()
            .zip(&mean)
            .zip(&mean_var)
            .map(|((&a, &m), &s)| (m - f64::from(a)).powi(2) / s)
            .sum::<f64>()
            / pixels
    };
    let before = chi2(&vec![0.0f32; n]);
    // The views' spread about their mean, in units of their noise (1 for noise alone).
    let spread = (count > 1).then(|| {
        b.chunks_exact(n)
            .zip(var.chunks_exact(n))
            .flat_map(|(view, vv)| {
                view.iter()
                    .zip(vv)
                    .zip(&mean)
                    .map(|((&p, &v), &m)| (f64::from(p) - m).powi(2) / v)
            })
            .sum::<f64>()
            / (pixels * (c - 1.0))
    });
    // The mean view's odd part about the axis (column iu mirrors to nu − 1 − iu).
    let odd = (goal.mirror && det.offset_u == 0.0).then(|| {
        let nu = det.nu;
        (0..n)
            .map(|i| {
                let j = i - i % nu + (nu - 1 - i % nu);
                (mean[i] - mean[j]).powi(2) / (2.0 * (mean_var[i] + mean_var[j]))
            })
            .sum::<f64>()
            / pixels
    });
    let content = spread.map_or(0.0, |s| (s - 1.0).max(0.0));
    let target = match odd {
        Some(o) if spread.is_some() => goal.tau - 0.5 + o + (o - 0.5).max(content / 2.0).max(0.0),
        _ => goal.tau + content,
    };
    let tries = if spread.is_some() { PROFILE_RIDGES } else { 1 };
    let dr = radius / (nr - 1) as f64;
    let mut taken: Option<(Vec<f32>, f64, f64)> = None;
    for k in 0..tries {
        let r = ridge * 2f64.powi(-k);
        let inv = AbelInversion::with_ridge(det, nr, dr, lambda, r).map_err(xerr)?;
        let prof = inv.invert(&bar).map_err(xerr)?;
        let after = chi2(&inv.project(&prof).map_err(xerr)?);
        // The misfit falls as the ridge does: the first under the goal ends the search, the
        // one before it (or `ridge` itself) is the weakest at or over it.
        if after < target && k > 0 {
            break;
        }
        taken = Some((prof, r, after));
        if after < target {
            break;
        }
    }
    let (prof, r, after) = taken.expect("the first ridge is always taken");
    Ok(ProfileChoice {
        profile: rows_to_grid(&prof, det, g, nr),
        ridge: r,
        before,
        after,
        odd,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use sdt_xray::{Detector, ParallelBeam, VolumeGrid};

    /// The radial nodes and the smoothing of the tests' inversions.
    const NR: usize = 25;
    const LAMBDA: f64 = 1e-3;

    /// A uniform draw of zero mean and standard deviation `std`.
    fn uniform(rng: &mut ChaCha8Rng, std: f32) -> f32 {
        std * (rng.random::<f32>() * 2.0 - 1.0) * 3f32.sqrt()
    }

    /// A 4-row frame seen in `views` parallel views, and the exact projection of a profile
    /// that steps from 1 to 0 at radius 0.4 (every view the same: an axisymmetric object).
    fn setup(views: usize) -> (ParallelBeam, VolumeGrid, Vec<f32>, Vec<f32>) {
        let g = VolumeGrid {
            nx: 48,
            ny: 48,
            nz: 4,
            dx: 1.0 / 24.0,
            dy: 1.0 / 24.0,
            dz: 0.1,
            z0: 0.0,
        };
        let det = Detector::matching(&g);
        let beam = ParallelBeam {
            angles: (0..views).map(|k| k as f64 * 0.7).collect(),
            detector: det.clone(),
        };
        let nr = NR;
        let inv = AbelInversion::new(&det, nr, 1.0 / (nr - 1) as f64, 0.0).unwrap();
        let prof: Vec<f32> = (0..g.nz * nr)
            .map(|i| {
                if (i % nr) as f64 / (nr - 1) as f64 <= 0.4 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let view = inv.project(&prof).unwrap();
        (beam, g, prof, view)
    }

    /// [`abel_profile_discrepancy`] at `tau`, with or without `mirror`.
    #[allow(clippy::too_many_arguments)]
    fn choose(
        beam: &ParallelBeam,
        g: &VolumeGrid,
        b: &[f32],
        var: &[f64],
        views: usize,
        ridge: f64,
        tau: f64,
        mirror: bool,
    ) -> Result<ProfileChoice, FieldError> {
        abel_profile_discrepancy(
            beam,
            g,
            b,
            var,
            views,
            NR,
            1.0,
            LAMBDA,
            ridge,
            ProfileGoal { tau, mirror },
        )
    }

    /// The profile solve's discrepancy rule: where the residual views hold an axisymmetric
    /// error far over their noise, it takes a weaker ridge than the prior's, one whose misfit
    /// is at the goal or over it while the next weaker one's is under it, and recovers the
    /// error better than the fixed ridge; where they hold noise only, under the goal, it keeps
    /// the prior's ridge and its inversion (that of [`abel_profile`]); where the views
    /// disagree (3D content) or there is one view, it keeps the prior's ridge too.
    #[test]
    fn the_profile_discrepancy_hands_an_axisymmetric_error_to_the_views_and_keeps_noise_out() {
        let views = 4;
        let (beam, g, prof, view) = setup(views);
        let nr = NR;
        let n = beam.detector.len();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let sigma = 1e-3f32;
        let noisy = |scale: f32, rng: &mut ChaCha8Rng| -> Vec<f32> {
            (0..views * n)
                .map(|i| scale * view[i % n] + uniform(rng, sigma))
                .collect()
        };
        let var = vec![f64::from(sigma * sigma); views * n];
        let (ridge, tau, lambda) = (10.0 / views as f64, 0.9, LAMBDA);
        let to_rows = |p: &[f32]| rows_to_grid(p, &beam.detector, &g, nr);
        let err = |f: &[f32]| -> f64 {
            let t = to_rows(&prof);
            f.iter()
                .zip(&t)
                .map(|(&a, &b)| f64::from(a - b).powi(2))
                .sum::<f64>()
        };
        // A strong axisymmetric error.
        let b = noisy(1.0, &mut rng);
        let fixed = abel_profile(&beam, &g, &b, views, nr, 1.0, lambda, ridge).unwrap();
        for mirror in [false, true] {
            let c = choose(&beam, &g, &b, &var, views, ridge, tau, mirror).unwrap();
            assert!(
                c.before > 100.0 * tau,
                "the error is far over the noise: {}",
                c.before
            );
            assert!(c.ridge < ridge / 100.0, "a much weaker ridge: {}", c.ridge);
            assert!(c.after >= tau, "the goal is not undershot: {}", c.after);
            assert!(
                err(&c.profile) < 0.1 * err(&fixed),
                "{} against {}",
                err(&c.profile),
                err(&fixed)
            );
            // An axisymmetric error has no odd part: what is left there is the noise's half.
            if let Some(o) = c.odd {
                assert!((o - 0.5).abs() < 0.1, "the odd part is noise: {o}");
            }
            assert_eq!(c.odd.is_some(), mirror);
            // The next weaker ridge would go under the goal (unless this is the weakest
            // tried).
            if c.ridge > ridge * 2f64.powi(-(PROFILE_RIDGES - 1)) * 1.5 {
                let next = choose(&beam, &g, &b, &var, views, c.ridge / 2.0, tau, mirror).unwrap();
                assert_eq!(next.ridge, c.ridge / 2.0);
                assert!(
                    next.after < tau,
                    "the next weaker ridge's misfit {} is under the goal",
                    next.after
                );
            }
        }
        // Noise only, half what the noise model says: the mean view's misfit is about 0.5,
        // under the goal.
        let quiet: Vec<f32> = noisy(0.0, &mut rng);
        let loud: Vec<f64> = var.iter().map(|v| 2.0 * v).collect();
        for mirror in [false, true] {
            let c = choose(&beam, &g, &quiet, &loud, views, ridge, tau, mirror).unwrap();
            assert!(c.before < tau, "{}", c.before);
            assert_eq!(c.ridge, ridge);
            let fixed = abel_profile(&beam, &g, &quiet, views, nr, 1.0, lambda, ridge).unwrap();
            let worst = c
                .profile
                .iter()
                .zip(&fixed)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-6, "the fixed ridge's inversion: off by {worst}");
        }
        // Views that disagree (a 3D perturbation, independent from view to view, 30 times
        // the noise): their mean's excess is what the spread predicts, and the prior's
        // ridge stays, where the goal of the noise alone would hand the mean to the data.
        let three_d: Vec<f32> = (0..views * n)
            .map(|_| uniform(&mut rng, 30.0 * sigma))
            .collect();
        for mirror in [false, true] {
            let c = choose(&beam, &g, &three_d, &var, views, ridge, tau, mirror).unwrap();
            assert!(
                c.before > 100.0 * tau,
                "the mean view is far over its noise: {}",
                c.before
            );
            assert_eq!(
                c.ridge, ridge,
                "a 3D perturbation's mean is not handed to the profile"
            );
        }
        // 3D content that every view sees alike (nearby directions, a smooth perturbation):
        // the spread does not see it and hands it to the profile; the odd part does, and the
        // prior's ridge stays.
        let common: Vec<f32> = (0..n).map(|_| uniform(&mut rng, 30.0 * sigma)).collect();
        let alike: Vec<f32> = (0..views * n)
            .map(|i| common[i % n] + uniform(&mut rng, sigma))
            .collect();
        let blind = choose(&beam, &g, &alike, &var, views, ridge, tau, false).unwrap();
        assert!(blind.ridge < ridge, "the spread alone misses it");
        let seen = choose(&beam, &g, &alike, &var, views, ridge, tau, true).unwrap();
        let odd = seen.odd.unwrap();
        assert!(
            odd > 0.3 * seen.before,
            "the odd part holds about half: {odd} of {}",
            seen.before
        );
        assert_eq!(seen.ridge, ridge, "the odd part keeps it for the views");
        // One view has no spread to judge by: the prior's ridge, whatever the error.
        let one = &b[..n];
        for mirror in [false, true] {
            let c = choose(&beam, &g, one, &var[..n], 1, ridge, tau, mirror).unwrap();
            assert_eq!(c.ridge, ridge);
        }
        // Bad variances are refused; a detector off the axis has no mirror, and the spread
        // alone sets the goal there.
        assert!(choose(&beam, &g, &b, &var[1..], views, ridge, tau, false).is_err());
        let mut shifted = beam.clone();
        shifted.detector.offset_u = 0.5 * beam.detector.du;
        let off = choose(&shifted, &g, &alike, &var, views, ridge, tau, true).unwrap();
        assert_eq!(off.odd, None);
        assert_eq!(
            off,
            choose(&shifted, &g, &alike, &var, views, ridge, tau, false).unwrap()
        );
    }
}
