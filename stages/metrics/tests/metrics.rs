//! Known-value tests for PSNR, SSIM (2D and 3D), region metrics and descriptors.

use ndarray::{Array2, Array3, ArrayD, IxDyn};
use sdt_metrics::*;

fn image_pair() -> (Array2<f32>, Array2<f32>) {
    let x = Array2::from_shape_fn((24, 20), |(i, j)| {
        ((0.3 * i as f64).sin() + 0.5 * (0.2 * j as f64).cos()) as f32
    });
    let y = Array2::from_shape_fn((24, 20), |(i, j)| {
        let xv = (0.3 * i as f64).sin() + 0.5 * (0.2 * j as f64).cos();
        (xv + 0.2 * (0.7 * i as f64 + 1.3 * j as f64).sin()) as f32
    });
    (x, y)
}

#[test]
fn psnr_of_a_constant_offset_is_hand_computable() {
    let a = ArrayD::from_elem(IxDyn(&[4, 5, 6]), 0.25f32);
    let b = a.mapv(|v| v + 0.01);
    // MSE = 1e-4 ; peak 2 → 10 log10(4 / 1e-4) = 46.0206 dB.
    let db = psnr(a.view(), b.view(), 2.0).unwrap();
    assert!((db - 10.0 * (4.0f64 / 1e-4).log10()).abs() < 1e-4, "{db}");
    assert_eq!(psnr(a.view(), a.view(), 1.0).unwrap(), f64::INFINITY);
    // Doubling the peak adds 20 log10(2) dB.
    let db2 = psnr(a.view(), b.view(), 4.0).unwrap();
    assert!((db2 - db - 20.0 * 2f64.log10()).abs() < 1e-9);
}

#[test]
fn psnr_rejects_bad_input() {
    let a = ArrayD::<f32>::zeros(IxDyn(&[3, 3]));
    let b = ArrayD::<f32>::zeros(IxDyn(&[3, 4]));
    assert!(matches!(
        psnr(a.view(), b.view(), 1.0),
        Err(MetricsError::ShapeMismatch { .. })
    ));
    assert!(matches!(
        psnr(a.view(), a.view(), 0.0),
        Err(MetricsError::InvalidParameter {
            parameter: "data_range",
            ..
        })
    ));
    assert!(matches!(
        psnr(a.view(), a.view(), f64::NAN),
        Err(MetricsError::InvalidParameter { .. })
    ));
}

#[test]
fn data_range_is_max_minus_min() {
    let (x, _) = image_pair();
    let r = data_range(x.view().into_dyn());
    let lo = x.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    assert_eq!(r, f64::from(hi) - f64::from(lo));
}

#[test]
fn ssim_of_identical_images_is_one() {
    let (x, _) = image_pair();
    let s = ssim_2d(x.view(), x.view(), 2.0).unwrap();
    assert!((s - 1.0).abs() < 1e-12, "{s}");
}

#[test]
fn ssim_of_constant_images_is_the_luminance_term() {
    // Zero variance and covariance: SSIM = (2ab + C1) / (a² + b² + C1) exactly.
    let a = Array2::from_elem((16, 16), 0.5f32);
    let b = Array2::from_elem((16, 16), 0.25f32);
    let c1 = (0.01f64 * 1.0).powi(2);
    let expect = (2.0 * 0.5 * 0.25 + c1) / (0.25 + 0.0625 + c1);
    let s = ssim_2d(a.view(), b.view(), 1.0).unwrap();
    assert!((s - expect).abs() < 1e-12, "{s} vs {expect}");
}

#[test]
fn ssim_matches_scikit_image_2d() {
    // Provenance: scikit-image 0.26.0, numpy 2.4.6, Python 3.11:
    //   i, j = np.meshgrid(np.arange(24), np.arange(20), indexing="ij")
    //   x = (np.sin(0.3*i) + 0.5*np.cos(0.2*j)).astype(np.float32)
    //   y = (x + 0.2*np.sin(0.7*i + 1.3*j)).astype(np.float32)
    //   structural_similarity(x, y, gaussian_weights=True, sigma=1.5,
    //                         use_sample_covariance=False, data_range=2.0)
    //   -> 0.8718109965324402
    // (numpy adds the float32 x to the float64 term before the cast; so does `image_pair`.)
    let (x, y) = image_pair();
    let s = ssim_2d(x.view(), y.view(), 2.0).unwrap();
    assert!((s - 0.871_810_996_532_440_2).abs() < 1e-6, "{s}");
}

#[test]
fn ssim_matches_scikit_image_3d() {
    // Provenance: scikit-image 0.26.0, numpy 2.4.6:
    //   k, i, j = np.meshgrid(np.arange(14), np.arange(13), np.arange(12), indexing="ij")
    //   a = (np.sin(0.4*k) * np.cos(0.3*i) + 0.1*j).astype(np.float32)
    //   b = (a + 0.15*np.cos(0.9*k + 0.5*i - 0.7*j)).astype(np.float32)
    //   structural_similarity(a, b, gaussian_weights=True, sigma=1.5,
    //                         use_sample_covariance=False, data_range=3.0)
    //   -> 0.9452544152736664
    let f = |k: usize, i: usize, j: usize| {
        (0.4 * k as f64).sin() * (0.3 * i as f64).cos() + 0.1 * j as f64
    };
    let a = Array3::from_shape_fn((14, 13, 12), |(k, i, j)| f(k, i, j) as f32);
    let b = Array3::from_shape_fn((14, 13, 12), |(k, i, j)| {
        let av = f(k, i, j) as f32;
        (f64::from(av) + 0.15 * (0.9 * k as f64 + 0.5 * i as f64 - 0.7 * j as f64).cos()) as f32
    });
    let s = ssim_3d(a.view(), b.view(), 3.0).unwrap();
    assert!((s - 0.945_254_415_273_666_4).abs() < 1e-6, "{s}");
}

#[test]
fn ssim_falls_with_noise_and_rejects_small_inputs() {
    let (x, _) = image_pair();
    let mild = Array2::from_shape_fn(x.dim(), |(i, j)| {
        x[[i, j]] + 0.02 * (((i * 7 + j * 3) % 5) as f32 - 2.0)
    });
    let strong = Array2::from_shape_fn(x.dim(), |(i, j)| {
        x[[i, j]] + 0.2 * (((i * 7 + j * 3) % 5) as f32 - 2.0)
    });
    let s1 = ssim_2d(x.view(), mild.view(), 2.0).unwrap();
    let s2 = ssim_2d(x.view(), strong.view(), 2.0).unwrap();
    assert!(s1 < 1.0 && s2 < s1, "{s1} {s2}");
    let small = Array2::<f32>::zeros((10, 30));
    assert!(matches!(
        ssim_2d(small.view(), small.view(), 1.0),
        Err(MetricsError::TooSmall { .. })
    ));
    let map = ssim_map(
        x.view().into_dyn(),
        mild.view().into_dyn(),
        &SsimConfig::new(2.0),
    )
    .unwrap();
    assert_eq!(map.shape(), &[14, 10]);
}

#[test]
fn gaussian_window_is_normalised_and_symmetric() {
    let k = SsimConfig::new(1.0).kernel();
    assert_eq!(k.len(), 11);
    assert!((k.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    assert!((k[0] - k[10]).abs() < 1e-18 && k[5] > k[4]);
    assert!((k[4] / k[5] - (-0.5f64 / 2.25).exp()).abs() < 1e-14);
}

#[test]
fn masked_psnr_sees_a_small_defect_that_the_whole_volume_hides() {
    let shape = [32, 32, 32];
    let truth = Array3::<f32>::from_elem(shape, 1.0);
    let mask = ball_mask(shape, [16.0, 10.0, 20.0], [3.0, 3.0, 3.0]).unwrap();
    let n = mask.iter().filter(|&&m| m).count();
    // Volume of a radius-3 ball is 113.1 voxels; the lattice count is close.
    assert!(
        (n as f64 - 4.0 / 3.0 * std::f64::consts::PI * 27.0).abs() < 15.0,
        "{n}"
    );
    // Remove the feature: error 0.5 inside the ball only.
    let test = Array3::from_shape_fn(shape, |(k, j, i)| if mask[[k, j, i]] { 0.5 } else { 1.0 });
    let whole = psnr(truth.view().into_dyn(), test.view().into_dyn(), 1.0).unwrap();
    let region = masked_psnr(
        truth.view().into_dyn(),
        test.view().into_dyn(),
        mask.view().into_dyn(),
        1.0,
    )
    .unwrap();
    assert!(
        (region - 10.0 * (1.0f64 / 0.25).log10()).abs() < 1e-9,
        "{region}"
    );
    let expect_whole = 10.0 * (1.0 / (0.25 * n as f64 / 32768.0)).log10();
    assert!((whole - expect_whole).abs() < 1e-6 && whole > region + 20.0);
    let none = Array3::<bool>::from_elem(shape, false);
    assert!(matches!(
        masked_mse(
            truth.view().into_dyn(),
            test.view().into_dyn(),
            none.view().into_dyn()
        ),
        Err(MetricsError::Empty(_))
    ));
}

#[test]
fn descriptors_of_a_linear_ramp() {
    // f̄ rises linearly from 0 at z_i − h to 1 at z_i + h: W = 2h/6, fronts at z_i ± h(1 − 2ε).
    let (nz, nr, dz) = (400usize, 8usize, 0.01f64);
    let (zi, h) = (2.0f64, 0.5f64);
    let frame = Array2::from_shape_fn((nz, nr), |(k, _)| {
        let z = (k as f64 + 0.5) * dz;
        ((z - (zi - h)) / (2.0 * h)).clamp(0.0, 1.0) as f32
    });
    let d = mixing_descriptors(frame.view(), 0.0, dz, zi, 0.05).unwrap();
    assert!((d.mixing_width - h / 3.0).abs() < 2e-3, "{d:?}");
    assert!((d.bubble_height - h * 0.9).abs() < 2e-3, "{d:?}");
    assert!((d.spike_height - h * 0.9).abs() < 2e-3, "{d:?}");
    // A flat interface between pure fluids: no width, fronts within one cell of it.
    let flat = Array2::from_shape_fn(
        (nz, nr),
        |(k, _)| if (k as f64 + 0.5) * dz > zi { 1.0 } else { 0.0 },
    );
    let d = mixing_descriptors(flat.view(), 0.0, dz, zi, 0.05).unwrap();
    assert_eq!(d.mixing_width, 0.0);
    assert!(
        d.bubble_height.abs() < dz && d.spike_height.abs() < dz,
        "{d:?}"
    );
}

#[test]
fn layer_mean_weights_by_radius() {
    // Heavy fluid only in the outer half of the radius: area fraction 1 − (1/2)² = 3/4.
    let frame = Array2::from_shape_fn((3, 100), |(_, j)| if j >= 50 { 1.0 } else { 0.0 });
    for v in layer_mean(frame.view()) {
        assert!((v - 0.75).abs() < 1e-12, "{v}");
    }
}

#[test]
fn azimuthal_average_recovers_a_revolved_profile() {
    // Revolve f(r) = r (r < 1) into a 64³ volume on [−1, 1]² and average it back.
    let n = 64usize;
    let dx = 2.0 / n as f64;
    let vol = Array3::from_shape_fn((4, n, n), |(_, j, i)| {
        let x = (i as f64 + 0.5 - n as f64 / 2.0) * dx;
        let y = (j as f64 + 0.5 - n as f64 / 2.0) * dx;
        let r = (x * x + y * y).sqrt();
        if r < 1.0 { r as f32 } else { 0.0 }
    });
    let nr = 16;
    let frame = azimuthal_average(vol.view(), dx, dx, nr, 1.0 / nr as f64);
    assert_eq!(frame.dim(), (4, nr));
    for b in 2..nr {
        let centre = (b as f64 + 0.5) / nr as f64;
        assert!(
            (f64::from(frame[[1, b]]) - centre).abs() < 0.01,
            "ring {b}: {}",
            frame[[1, b]]
        );
    }
}
