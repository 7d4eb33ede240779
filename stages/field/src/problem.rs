//! The data a fit sees, and the batches drawn from it.

use ndarray::{Array3, s};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::data::Sequence;

/// The data a fit sees: latent row `i` belongs to `sequences[i]`, which contributes the views
/// `views[i][frame]` of each frame.
pub(crate) struct Problem<'a> {
    pub sequences: Vec<&'a Sequence>,
    pub views: Vec<Vec<Vec<usize>>>,
    pub peak: f64,
}

impl Problem<'_> {
    /// `(row, frame)` of every frame with views.
    pub(crate) fn frames(&self) -> Vec<(usize, usize)> {
        let mut out = vec![];
        for (i, v) in self.views.iter().enumerate() {
            for (t, views) in v.iter().enumerate() {
                if !views.is_empty() {
                    out.push((i, t));
                }
            }
        }
        out
    }

    /// `(row, frame, view)` of every image.
    pub(crate) fn images(&self) -> Vec<(usize, usize, usize)> {
        let mut out = vec![];
        for (i, v) in self.views.iter().enumerate() {
            for (t, views) in v.iter().enumerate() {
                out.extend(views.iter().map(|&view| (i, t, view)));
            }
        }
        out
    }
}

/// `n` distinct items of `items` drawn from `rng` (all of them, in order, if there are no more).
pub(crate) fn pick<T: Copy>(items: &[T], n: usize, rng: &mut ChaCha8Rng) -> Vec<T> {
    if n >= items.len() {
        return items.to_vec();
    }
    // Partial Fisher–Yates: n distinct items.
    let mut idx: Vec<usize> = (0..items.len()).collect();
    for i in 0..n {
        let j = rng.random_range(i..items.len());
        idx.swap(i, j);
    }
    idx[..n].iter().map(|&i| items[i]).collect()
}

/// The frames' images of `seq` for `views`, `[views, nv, nu]`.
pub(crate) fn truth_views(seq: &Sequence, t: usize, views: &[usize]) -> Array3<f32> {
    let det = seq.geometry.detector();
    let mut out = Array3::zeros((views.len(), det.nv, det.nu));
    for (k, &v) in views.iter().enumerate() {
        out.slice_mut(s![k, .., ..]).assign(&seq.image(t, v));
    }
    out
}
