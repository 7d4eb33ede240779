//! What the radiographs say without a flow solver: the Atwood number from the attenuation
//! contrast, the interface amplitude of every observed frame, and the linear-theory fit
//! `a(t) = a0·cosh(σ t)` (the second baseline, and the inference's starting point).

use ndarray::Array2;
use sdt_hydro::bessel::j0;
use sdt_xray::{Geometry, abel_row};
use serde::{Deserialize, Serialize};

use crate::observation::ObservedData;
use crate::params::{Bounds, PhysParams};
use crate::setup::KnownSetup;

/// The linear-theory baseline of one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinearFit {
    /// `(A from contrast, g = σ²/(A k), k·a0)`, clamped into the bounds.
    pub params: PhysParams,
    /// The fitted growth rate σ.
    pub growth_rate: f64,
    /// The fitted initial amplitude a0 (length units).
    pub a0: f64,
    /// Observed frame times.
    pub times: Vec<f64>,
    /// Interface amplitude of the J0(k r) mode measured from each observed frame.
    pub amplitudes: Vec<f64>,
    /// How many (leading) frames were in the linear regime and fitted.
    pub frames_used: usize,
}

/// Where the detector's pixels are, in the lab frame (parallel beam exact; cone beam scaled to
/// the axis by the magnification).
struct PixelFrame {
    u: Vec<f64>,
    v: Vec<f64>,
    dv: f64,
}

impl PixelFrame {
    fn new(setup: &KnownSetup) -> Option<Self> {
        let geometry = setup.acquisition.geometry(&setup.flow).ok()?;
        let det = geometry.detector().clone();
        let mag = match &geometry {
            Geometry::Parallel(_) => 1.0,
            Geometry::Cone(c) => c.magnification(),
        };
        let vc = det.v_centre.unwrap_or(0.0);
        Some(Self {
            u: (0..det.nu).map(|i| det.u_centre(i) / mag).collect(),
            v: (0..det.nv).map(|i| vc + det.v_offset(i) / mag).collect(),
            dv: det.dv / mag,
        })
    }
}

/// A = (ρ_h/ρ_l − 1)/(ρ_h/ρ_l + 1) from the mean line integral above and below the interface
/// in the earliest observed frame (same columns, so the chord lengths cancel; so does κ).
pub(crate) fn contrast_atwood(data: &ObservedData, setup: &KnownSetup) -> Option<f64> {
    let px = PixelFrame::new(setup)?;
    let first = earliest(data)?;
    let img = data.mean_line_integrals(first);
    let kept = data.kept_pixels(first);
    let (h, z0, r) = (
        setup.flow.height,
        setup.flow.interface_z(),
        setup.flow.radius,
    );
    let heavy = |v: f64| v > z0 + 0.35 * (h - z0) && v < h - 0.1 * (h - z0);
    let light = |v: f64| v > 0.1 * z0 && v < z0 - 0.35 * z0;
    let (mut sh, mut sl) = (0.0, 0.0);
    for (iu, &u) in px.u.iter().enumerate() {
        if u.abs() > 0.7 * r {
            continue;
        }
        let (mut ch, mut nh, mut cl, mut nl, mut ok) = (0.0, 0, 0.0, 0, true);
        for (iv, &v) in px.v.iter().enumerate() {
            let (is_h, is_l) = (heavy(v), light(v));
            if !(is_h || is_l) {
                continue;
            }
            ok &= kept[[iv, iu]];
            if is_h {
                ch += img[[iv, iu]];
                nh += 1;
            } else {
                cl += img[[iv, iu]];
                nl += 1;
            }
        }
        if ok && nh > 0 && nl > 0 {
            sh += ch / f64::from(nh);
            sl += cl / f64::from(nl);
        }
    }
    let ratio = sh / sl;
    (ratio.is_finite() && ratio > 1.0).then(|| (ratio - 1.0) / (ratio + 1.0))
}

fn earliest(data: &ObservedData) -> Option<usize> {
    (0..data.frames.len()).min_by(|&a, &b| data.frames[a].time.total_cmp(&data.frames[b].time))
}

/// The Abel projection of J0(k r) on r ≤ R at distance `u` from the axis.
fn abel_j0(u: f64, k: f64, radius: f64) -> f64 {
    let nodes = 513;
    let dr = radius / (nodes - 1) as f64;
    abel_row(u, nodes, dr)
        .iter()
        .enumerate()
        .map(|(j, a)| a * j0(k * j as f64 * dr))
        .sum()
}

/// Basis columns of the amplitude regression: the chord 2√(R² − u²) and the Abel projection of
/// J0(k r), for every detector column inside 0.97 R (`None` elsewhere).
struct AmplitudeBasis {
    columns: Vec<Option<(f64, f64)>>,
    band: Vec<bool>,
    dv: f64,
}

impl AmplitudeBasis {
    fn new(setup: &KnownSetup) -> Option<Self> {
        let px = PixelFrame::new(setup)?;
        let (r, h, k) = (
            setup.flow.radius,
            setup.flow.height,
            setup.flow.wavenumber(),
        );
        let columns = px
            .u
            .iter()
            .map(|&u| {
                (u.abs() < 0.97 * r).then(|| (2.0 * (r * r - u * u).sqrt(), abel_j0(u.abs(), k, r)))
            })
            .collect();
        let band = px.v.iter().map(|&v| v > 0.05 * h && v < 0.95 * h).collect();
        Some(Self {
            columns,
            band,
            dv: px.dv,
        })
    }

    /// Amplitude of the J0 mode of the interface: the column integral of the line integrals is
    /// κ[C·chord(u) − 2A·Abel(η)(u)], so regressing it on (chord, Abel J0) gives −2Aκ·a.
    fn amplitude(&self, img: &Array2<f64>, kept: &Array2<bool>, atwood: f64, kappa: f64) -> f64 {
        let (mut s11, mut s12, mut s22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (iu, col) in self.columns.iter().enumerate() {
            let Some((c, j)) = *col else { continue };
            let mut m = 0.0;
            let mut ok = true;
            for (iv, &inb) in self.band.iter().enumerate() {
                if inb {
                    m += img[[iv, iu]] * self.dv;
                    ok &= kept[[iv, iu]];
                }
            }
            if !ok {
                continue;
            }
            s11 += c * c;
            s12 += c * j;
            s22 += j * j;
            b1 += c * m;
            b2 += j * m;
        }
        let det = s11 * s22 - s12 * s12;
        let beta = (s11 * b2 - s12 * b1) / det;
        -beta / (2.0 * atwood * kappa)
    }
}

/// The least-squares fit of `a(t) = a0·cosh(σ t)` to amplitudes: `(a0, σ)`.
///
/// For each σ the best a0 is linear; σ is found on a logarithmic grid and refined by golden
/// section. `None` with fewer than two distinct times.
#[must_use]
pub fn fit_cosh(times: &[f64], amplitudes: &[f64]) -> Option<(f64, f64)> {
    let t_max = times.iter().copied().fold(0.0f64, f64::max);
    if times.len() < 2 || t_max <= 0.0 {
        return None;
    }
    let sse = |s: f64| -> (f64, f64) {
        let c: Vec<f64> = times.iter().map(|t| (s * t).cosh()).collect();
        let a0 = c.iter().zip(amplitudes).map(|(c, a)| c * a).sum::<f64>()
            / c.iter().map(|c| c * c).sum::<f64>();
        let e = c
            .iter()
            .zip(amplitudes)
            .map(|(c, a)| (a - a0 * c).powi(2))
            .sum();
        (e, a0)
    };
    let (lo, hi) = ((1e-3f64).ln(), (30.0 / t_max).ln());
    let n = 400;
    let grid: Vec<f64> = (0..=n)
        .map(|i| (lo + (hi - lo) * i as f64 / n as f64).exp())
        .collect();
    let best = (0..=n).min_by(|&a, &b| sse(grid[a]).0.total_cmp(&sse(grid[b]).0))?;
    let (mut a, mut b) = (grid[best.saturating_sub(1)], grid[(best + 1).min(n)]);
    let phi = 0.5 * (5.0f64.sqrt() - 1.0);
    for _ in 0..60 {
        let (c, d) = (b - phi * (b - a), a + phi * (b - a));
        if sse(c).0 < sse(d).0 {
            b = d;
        } else {
            a = c;
        }
    }
    let s = 0.5 * (a + b);
    Some((sse(s).1, s))
}

/// The linear-theory baseline: A from the contrast, the mode amplitude of every observed
/// frame, and `a0·cosh(σ t)` fitted to the frames still in the linear regime (k·a < 0.3, at
/// least the first three).
pub(crate) fn linear_fit(
    data: &ObservedData,
    setup: &KnownSetup,
    bounds: &Bounds,
) -> Option<LinearFit> {
    let atwood = contrast_atwood(data, setup)?;
    let basis = AmplitudeBasis::new(setup)?;
    let kappa = setup.acquisition.project.attenuation;
    let k = setup.flow.wavenumber();
    let mut order: Vec<usize> = (0..data.frames.len()).collect();
    order.sort_by(|&a, &b| data.frames[a].time.total_cmp(&data.frames[b].time));
    let times: Vec<f64> = order.iter().map(|&f| data.frames[f].time).collect();
    let amplitudes: Vec<f64> = order
        .iter()
        .map(|&f| {
            basis.amplitude(
                &data.mean_line_integrals(f),
                &data.kept_pixels(f),
                atwood,
                kappa,
            )
        })
        .collect();
    let linear = amplitudes
        .iter()
        .take_while(|a| (k * a.abs()) < 0.3)
        .count()
        .max(3)
        .min(amplitudes.len());
    let (a0, sigma) = fit_cosh(&times[..linear], &amplitudes[..linear])?;
    let params = bounds.clamp_params(PhysParams::new(
        atwood,
        sigma * sigma / (atwood * k),
        (k * a0).abs(),
    ));
    Some(LinearFit {
        params,
        growth_rate: sigma,
        a0,
        times,
        amplitudes,
        frames_used: linear,
    })
}

/// The linear-theory baseline alone (what [`crate::infer`] reports as `linear`): A from the
/// contrast, the amplitude of every observed frame, and the cosh fit; `None` when the contrast
/// or the fit is not usable (e.g. no frame above and below the interface).
///
/// # Errors
/// A bad setup or configuration, or a malformed observation.
pub fn linear_baseline(
    setup: &KnownSetup,
    observation: &crate::Observation,
    config: &crate::InferConfig,
) -> Result<Option<LinearFit>, crate::InferError> {
    config.validate()?;
    setup.validate()?;
    let stats = crate::misfit::Stats::new(&setup.acquisition.project, config.nominal_sigma);
    let data = ObservedData::new(observation, setup, stats, config.symmetry_mask.as_ref())?;
    Ok(linear_fit(&data, setup, &config.bounds))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn abel_of_j0_integrates_to_zero_volume() {
        // ∫ Abel[f](u) du = 2π ∫ f r dr, and J0(j₁,₁ r/R) displaces no volume.
        let k = sdt_hydro::bessel::J1_FIRST_ZERO;
        let n = 400;
        let du = 2.0 / n as f64;
        let s: f64 = (0..n)
            .map(|i| abel_j0((-1.0 + (i as f64 + 0.5) * du).abs(), k, 1.0) * du)
            .sum();
        assert!(s.abs() < 2e-3, "{s}");
        // On the axis: 2∫ J0(k r) dr.
        let direct: f64 = (0..4000)
            .map(|i| 2.0 * j0(k * (i as f64 + 0.5) / 4000.0) / 4000.0)
            .sum();
        assert!((abel_j0(0.0, k, 1.0) - direct).abs() < 1e-4);
    }

    #[test]
    fn cosh_fit_recovers_exact_data() {
        let times: Vec<f64> = (0..8).map(|i| 0.3 * f64::from(i)).collect();
        let amps: Vec<f64> = times.iter().map(|t| 0.004 * (1.7 * t).cosh()).collect();
        let (a0, s) = fit_cosh(&times, &amps).unwrap();
        assert!(
            (s - 1.7).abs() < 1e-6 && (a0 - 0.004).abs() < 1e-9,
            "{a0} {s}"
        );
    }
}
