//! The linear-operator interface shared by projectors and reconstruction.

/// A linear map `A: R^domain → R^range` with its exact adjoint `Aᵀ`.
///
/// `adjoint` is the transpose of the same discrete operator that `forward` applies (the same
/// weights), so `⟨A x, y⟩ = ⟨x, Aᵀ y⟩` up to floating-point rounding. Implementations are
/// multithreaded and deterministic: results do not depend on the number of threads.
pub trait LinearOperator: Sync {
    /// Length of `x`.
    fn domain_len(&self) -> usize;
    /// Length of `y`.
    fn range_len(&self) -> usize;
    /// `y = A x` (overwrites `y`).
    fn forward(&self, x: &[f32], y: &mut [f32]);
    /// `x = Aᵀ y` (overwrites `x`).
    fn adjoint(&self, y: &[f32], x: &mut [f32]);
}

/// `⟨a, b⟩` accumulated in f64.
#[must_use]
pub fn dot_f64(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| f64::from(x) * f64::from(y))
        .sum()
}

/// Relative mismatch `|⟨A x, y⟩ − ⟨x, Aᵀ y⟩| / max(|⟨A x, y⟩|, tiny)` of an operator on given vectors.
#[must_use]
pub fn adjoint_mismatch(op: &dyn LinearOperator, x: &[f32], y: &[f32]) -> f64 {
    let mut ax = vec![0.0; op.range_len()];
    op.forward(x, &mut ax);
    let mut aty = vec![0.0; op.domain_len()];
    op.adjoint(y, &mut aty);
    let l = dot_f64(&ax, y);
    let r = dot_f64(x, &aty);
    (l - r).abs() / l.abs().max(1e-300)
}

/// Transposes a row-major `rows × cols` matrix into `cols × rows`, in parallel blocks.
pub(crate) fn transpose(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    use rayon::prelude::*;
    const B: usize = 32;
    assert_eq!(src.len(), rows * cols);
    assert_eq!(dst.len(), rows * cols);
    // Each output block-row (B output rows = B source columns) is written by one task. Each
    // source row's B values are read contiguously and scattered into the block: reading down a
    // column instead strides by `cols`, a power of two for the usual grids, and every read of a
    // block lands in the same cache set (that order cost 4-5 ns an element at 64³).
    dst.par_chunks_mut(B * rows)
        .enumerate()
        .for_each(|(cb, out)| {
            let c0 = cb * B;
            let c1 = (c0 + B).min(cols);
            for r in 0..rows {
                for (k, &v) in src[r * cols + c0..r * cols + c1].iter().enumerate() {
                    out[k * rows + r] = v;
                }
            }
        });
}

#[cfg(test)]
mod tests {
    #[test]
    fn transpose_matches_definition() {
        let (r, c) = (37, 70);
        let src: Vec<f32> = (0..r * c).map(|i| i as f32).collect();
        let mut dst = vec![0.0; r * c];
        super::transpose(&src, r, c, &mut dst);
        for i in 0..r {
            for j in 0..c {
                assert_eq!(dst[j * r + i], src[i * c + j]);
            }
        }
    }
}
