//! The image loss `w_mse·MSE + w_ssim·(1 − SSIM)` on projections, differentiable in burn.
//!
//! SSIM is Wang et al.'s (Gaussian window 11, σ 1.5, K1 0.01, K2 0.03, valid region), computed on
//! images normalised by the training peak (data range 1). The separable Gaussian filter is two
//! matrix products with banded matrices, so it runs on any backend.

use burn::prelude::*;

/// Gaussian "valid" filtering matrices for `[b, h, w]` images.
#[derive(Debug, Clone)]
pub(crate) struct SsimFilter {
    gh: Tensor<2>,
    gw_t: Tensor<2>,
    h: usize,
    w: usize,
}

fn gaussian_matrix(n: usize, device: &Device) -> Tensor<2> {
    let k = sdt_metrics::SsimConfig::new(1.0).kernel();
    let m = n + 1 - k.len();
    let mut data = vec![0.0f32; m * n];
    for i in 0..m {
        for (t, &w) in k.iter().enumerate() {
            data[i * n + i + t] = w as f32;
        }
    }
    Tensor::from_data(TensorData::new(data, [m, n]), device)
}

impl SsimFilter {
    /// A filter for images of `h × w` (both ≥ 11).
    pub(crate) fn new(h: usize, w: usize, device: &Device) -> Self {
        Self {
            gh: gaussian_matrix(h, device),
            gw_t: gaussian_matrix(w, device).transpose(),
            h,
            w,
        }
    }

    fn filter(&self, x: Tensor<3>) -> Tensor<3> {
        let b = x.dims()[0];
        let gh = self
            .gh
            .clone()
            .unsqueeze_dim::<3>(0)
            .expand([b, self.h - 10, self.h]);
        let gw = self
            .gw_t
            .clone()
            .unsqueeze_dim::<3>(0)
            .expand([b, self.w, self.w - 10]);
        gh.matmul(x).matmul(gw)
    }

    /// Mean SSIM of each image pair, `[b]`.
    pub(crate) fn ssim(&self, x: Tensor<3>, y: Tensor<3>) -> Tensor<1> {
        let (c1, c2) = (1e-4f32, 9e-4f32);
        let mx = self.filter(x.clone());
        let my = self.filter(y.clone());
        let sxx = self.filter(x.clone() * x.clone()) - mx.clone() * mx.clone();
        let syy = self.filter(y.clone() * y.clone()) - my.clone() * my.clone();
        let sxy = self.filter(x * y) - mx.clone() * my.clone();
        let num = (mx.clone() * my.clone() * 2.0 + c1) * (sxy * 2.0 + c2);
        let den = (mx.clone() * mx + my.clone() * my + c1) * (sxx + syy + c2);
        let b = num.dims()[0];
        (num / den).reshape([b as i32, -1]).mean_dim(1).reshape([b])
    }
}

/// `w_mse·MSE + w_ssim·(1 − mean SSIM)` of normalised images `[b, h, w]`.
pub(crate) fn image_loss(
    pred: Tensor<3>,
    target: Tensor<3>,
    filter: &SsimFilter,
    w_mse: f64,
    w_ssim: f64,
) -> Tensor<1> {
    let mse = (pred.clone() - target.clone()).square().mean();
    if w_ssim == 0.0 {
        return mse * w_mse;
    }
    let ssim = filter.ssim(pred, target).mean();
    mse * w_mse + (ssim.neg() + 1.0) * w_ssim
}
