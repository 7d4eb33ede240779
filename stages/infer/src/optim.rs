//! Small derivative-free optimisers: a Levenberg–Marquardt trust region on a Gauss–Newton model
//! (whose derivatives the caller builds by finite differences) and Nelder–Mead, both with box
//! bounds, both deterministic.

use serde::{Deserialize, Serialize};

/// A local quadratic model of the objective at a point: value, gradient, and a positive
/// semi-definite curvature matrix (Gauss–Newton or Fisher), row-major `n × n`.
#[derive(Debug, Clone, PartialEq)]
pub struct Quadratic {
    /// Objective value.
    pub f: f64,
    /// Gradient.
    pub gradient: Vec<f64>,
    /// Curvature, row-major.
    pub hessian: Vec<f64>,
}

/// The result of a minimisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Minimum {
    /// The minimiser.
    pub x: Vec<f64>,
    /// The objective there.
    pub f: f64,
    /// Iterations (accepted steps for Levenberg–Marquardt, simplex updates for Nelder–Mead).
    pub iterations: usize,
    /// Objective evaluations (each local model counts once).
    pub evaluations: usize,
    /// True when the step (or simplex) fell below the tolerance before the iteration limit.
    pub converged: bool,
}

/// Options of [`levenberg_marquardt`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LmOptions {
    /// Accepted steps at most (default 8).
    pub max_iterations: usize,
    /// Initial Marquardt damping λ, relative to the curvature's diagonal (default 1e-3).
    pub initial_damping: f64,
    /// Trial steps per iteration before giving up (default 6).
    pub max_tries: usize,
}

impl Default for LmOptions {
    fn default() -> Self {
        Self {
            max_iterations: 8,
            initial_damping: 1e-3,
            max_tries: 6,
        }
    }
}

/// Cholesky solve of `a x = b` for a symmetric positive-definite `n × n` matrix (row-major).
/// `None` if `a` is not positive definite.
#[must_use]
pub fn solve_spd(a: &[f64], b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = a[i * n + j] - (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    let mut y = vec![0.0; n];
    for i in 0..n {
        y[i] = (b[i] - (0..i).map(|k| l[i * n + k] * y[k]).sum::<f64>()) / l[i * n + i];
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        x[i] = (y[i] - (i + 1..n).map(|k| l[k * n + i] * x[k]).sum::<f64>()) / l[i * n + i];
    }
    Some(x)
}

/// Inverse of a symmetric positive-definite matrix (row-major), `None` if it is not.
#[must_use]
pub fn invert_spd(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut inv = vec![0.0; n * n];
    for j in 0..n {
        let e: Vec<f64> = (0..n).map(|i| if i == j { 1.0 } else { 0.0 }).collect();
        let col = solve_spd(a, &e)?;
        for i in 0..n {
            inv[i * n + j] = col[i];
        }
    }
    Some(inv)
}

fn clamp(x: &[f64], lo: &[f64], hi: &[f64]) -> Vec<f64> {
    x.iter()
        .zip(lo.iter().zip(hi))
        .map(|(&v, (&l, &h))| v.clamp(l, h))
        .collect()
}

/// Minimises `f` from `x0` inside `[lo, hi]` with a Levenberg–Marquardt trust region.
///
/// `local(x)` gives the objective's quadratic model at `x` (value, gradient, Gauss–Newton
/// curvature); `value(x)` the objective alone (`+∞` where it cannot be evaluated). Each
/// iteration solves `(H + λ·diag H) δ = −g`, evaluates the projected trial point, accepts it if
/// it lowers the objective (then λ shrinks when the model predicted the decrease well), and
/// otherwise raises λ tenfold. It stops when an accepted step is within `tolerance` in every
/// coordinate, when no trial step lowers the objective, or after `max_iterations`.
///
/// # Errors
/// The first error of `local` or `value`.
pub fn levenberg_marquardt<E>(
    x0: &[f64],
    lo: &[f64],
    hi: &[f64],
    tolerance: &[f64],
    opts: &LmOptions,
    mut local: impl FnMut(&[f64]) -> Result<Quadratic, E>,
    mut value: impl FnMut(&[f64]) -> Result<f64, E>,
) -> Result<Minimum, E> {
    let n = x0.len();
    let mut x = clamp(x0, lo, hi);
    let mut q = local(&x)?;
    let mut evaluations = 1;
    let mut lambda = opts.initial_damping;
    let mut iterations = 0;
    let mut converged = false;
    'outer: while iterations < opts.max_iterations {
        let dmax = (0..n).map(|i| q.hessian[i * n + i]).fold(0.0f64, f64::max);
        let mut accepted = false;
        for _ in 0..opts.max_tries {
            let mut a = q.hessian.clone();
            for i in 0..n {
                let d = q.hessian[i * n + i]
                    .max(1e-12 * dmax)
                    .max(f64::MIN_POSITIVE);
                a[i * n + i] += lambda * d;
            }
            let minus_g: Vec<f64> = q.gradient.iter().map(|g| -g).collect();
            let Some(delta) = solve_spd(&a, &minus_g) else {
                lambda *= 10.0;
                continue;
            };
            let trial: Vec<f64> = x.iter().zip(&delta).map(|(a, b)| a + b).collect();
            let trial = clamp(&trial, lo, hi);
            let step: Vec<f64> = trial.iter().zip(&x).map(|(a, b)| a - b).collect();
            let small = step.iter().zip(tolerance).all(|(s, t)| s.abs() <= *t);
            let hs: Vec<f64> = (0..n)
                .map(|i| (0..n).map(|j| q.hessian[i * n + j] * step[j]).sum())
                .collect();
            let predicted = -(0..n)
                .map(|i| q.gradient[i] * step[i] + 0.5 * step[i] * hs[i])
                .sum::<f64>();
            if !(predicted > 0.0) {
                if small {
                    converged = true;
                    break 'outer;
                }
                lambda *= 10.0;
                continue;
            }
            let f_new = value(&trial)?;
            evaluations += 1;
            if f_new < q.f {
                let ratio = (q.f - f_new) / predicted;
                lambda *= if ratio > 0.75 {
                    1.0 / 3.0
                } else if ratio < 0.25 {
                    2.0
                } else {
                    1.0
                };
                x = trial;
                iterations += 1;
                accepted = true;
                if small {
                    converged = true;
                    q.f = f_new;
                    break 'outer;
                }
                q = local(&x)?;
                evaluations += 1;
                break;
            }
            if small {
                converged = true;
                break 'outer;
            }
            lambda *= 10.0;
        }
        if !accepted {
            converged = true;
            break;
        }
    }
    Ok(Minimum {
        x,
        f: q.f,
        iterations,
        evaluations,
        converged,
    })
}

/// Options of [`nelder_mead`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct NmOptions {
    /// Objective evaluations at most (default 60).
    pub max_evaluations: usize,
}

impl Default for NmOptions {
    fn default() -> Self {
        Self {
            max_evaluations: 60,
        }
    }
}

/// Minimises `f` inside `[lo, hi]` with the Nelder–Mead simplex (adaptive coefficients of Gao
/// and Han 2012), starting from `x0` and `x0 + step_i e_i`. Stops when the simplex spans less
/// than `tolerance` in every coordinate or after `max_evaluations`.
///
/// # Errors
/// The first error of `f`.
pub fn nelder_mead<E>(
    x0: &[f64],
    step: &[f64],
    lo: &[f64],
    hi: &[f64],
    tolerance: &[f64],
    opts: &NmOptions,
    mut f: impl FnMut(&[f64]) -> Result<f64, E>,
) -> Result<Minimum, E> {
    let n = x0.len();
    let nf = n as f64;
    let (alpha, beta, gamma, delta) =
        (1.0, 1.0 + 2.0 / nf, 0.75 - 1.0 / (2.0 * nf), 1.0 - 1.0 / nf);
    let mut evaluations = 0;
    let mut eval = |x: &[f64], evaluations: &mut usize| -> Result<f64, E> {
        *evaluations += 1;
        f(x)
    };
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(n + 1);
    let x0 = clamp(x0, lo, hi);
    let f0 = eval(&x0, &mut evaluations)?;
    simplex.push((x0.clone(), f0));
    for i in 0..n {
        let mut x = x0.clone();
        x[i] += step[i];
        if x[i] > hi[i] {
            x[i] = x0[i] - step[i];
        }
        let x = clamp(&x, lo, hi);
        let fx = eval(&x, &mut evaluations)?;
        simplex.push((x, fx));
    }
    let mut iterations = 0;
    let mut converged = false;
    while evaluations < opts.max_evaluations {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let spans = (0..n).all(|i| {
            let (mn, mx) = simplex
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (x, _)| {
                    (a.min(x[i]), b.max(x[i]))
                });
            mx - mn <= tolerance[i]
        });
        if spans {
            converged = true;
            break;
        }
        iterations += 1;
        let centroid: Vec<f64> = (0..n)
            .map(|i| simplex[..n].iter().map(|(x, _)| x[i]).sum::<f64>() / nf)
            .collect();
        let worst = simplex[n].clone();
        let towards = |t: f64| -> Vec<f64> {
            let p: Vec<f64> = (0..n)
                .map(|i| centroid[i] + t * (worst.0[i] - centroid[i]))
                .collect();
            clamp(&p, lo, hi)
        };
        let xr = towards(-alpha);
        let fr = eval(&xr, &mut evaluations)?;
        if fr < simplex[0].1 {
            let xe = towards(-alpha * beta);
            let fe = eval(&xe, &mut evaluations)?;
            simplex[n] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[n - 1].1 {
            simplex[n] = (xr, fr);
        } else {
            let (xc, fc) = if fr < worst.1 {
                let xc = towards(-alpha * gamma);
                let fc = eval(&xc, &mut evaluations)?;
                (xc, fc)
            } else {
                let xc = towards(gamma);
                let fc = eval(&xc, &mut evaluations)?;
                (xc, fc)
            };
            if fc < worst.1.min(fr) {
                simplex[n] = (xc, fc);
            } else {
                let best = simplex[0].0.clone();
                for s in simplex.iter_mut().skip(1) {
                    let p: Vec<f64> = (0..n)
                        .map(|i| best[i] + delta * (s.0[i] - best[i]))
                        .collect();
                    let p = clamp(&p, lo, hi);
                    let fp = eval(&p, &mut evaluations)?;
                    *s = (p, fp);
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    let (x, f) = simplex.swap_remove(0);
    Ok(Minimum {
        x,
        f,
        iterations,
        evaluations,
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_and_inverts() {
        let a = [4.0, 2.0, 0.4, 2.0, 3.0, 0.5, 0.4, 0.5, 2.0];
        let b = [1.0, 2.0, 3.0];
        let x = solve_spd(&a, &b).unwrap();
        for i in 0..3 {
            let ax: f64 = (0..3).map(|j| a[i * 3 + j] * x[j]).sum();
            assert!((ax - b[i]).abs() < 1e-12);
        }
        let inv = invert_spd(&a, 3).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let e: f64 = (0..3).map(|k| a[i * 3 + k] * inv[k * 3 + j]).sum();
                assert!((e - f64::from(u8::from(i == j))).abs() < 1e-12);
            }
        }
        assert!(solve_spd(&[1.0, 2.0, 2.0, 1.0], &[1.0, 1.0]).is_none());
    }
}
