//! Writes one example of every figure to a folder (default: `<temp>/sdt-plot-gallery`) and
//! prints each file's size, for looking at them:
//!
//! ```text
//! cargo run -p sdt-plot --release --example gallery -- /tmp/gallery
//! rsvg-convert /tmp/gallery/comparison.svg -o /tmp/comparison.png
//! ```

use std::f64::consts::PI;
use std::path::PathBuf;

use ndarray::{Array2, Array3};
use sdt_plot::{
    CategoricalMaps, Category, Colormap, ColourScale, Estimate, Extent, Figure, GroupedBars,
    Histogram, ImagePanels, LineChart, Panel, ParameterRecovery, RecoveryPanel, Rgb, Series,
};

/// A Rayleigh–Taylor-like density frame `[z, r]`: heavy fluid above a perturbed interface.
fn frame(n: usize, amplitude: f64, width: f64) -> Array2<f64> {
    Array2::from_shape_fn((n, n), |(iz, ir)| {
        let (r, z) = ((ir as f64 + 0.5) / n as f64, (iz as f64 + 0.5) / n as f64);
        let k = 3.8317;
        let interface = 0.5 + amplitude * bessel_j0(k * r);
        1.0 + 2.0 / (1.0 + (-(z - interface) / width).exp())
    })
}

/// J0 by its power series (enough terms for arguments below 5).
fn bessel_j0(x: f64) -> f64 {
    let mut term = 1.0;
    let mut sum = 1.0;
    for k in 1..30 {
        term *= -(x * x / 4.0) / (k as f64 * k as f64);
        sum += term;
    }
    sum
}

/// A deterministic pseudo-random number in [-1, 1) (a hash of the index).
fn noise(i: usize) -> f64 {
    let mut x = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 29;
    (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args().nth(1).map_or_else(
        || std::env::temp_dir().join("sdt-plot-gallery"),
        PathBuf::from,
    );
    std::fs::create_dir_all(&dir)?;
    let mut figures: Vec<(&str, String)> = Vec::new();

    // 1. Truth | reconstruction | error, 128², one shared scale and a diverging error scale.
    let n = 128;
    let truth = frame(n, 0.12, 0.015);
    let recon = {
        let smooth = frame(n, 0.11, 0.03);
        let mut k = 0;
        smooth.mapv(|v| {
            k += 1;
            v + 0.02 * noise(k)
        })
    };
    let fig = ImagePanels::comparison(
        truth.view(),
        recon.view(),
        "density (domain units)",
        ("r (domain units)", "z (domain units)"),
        Extent::new((0.0, 1.0), (0.0, 1.0)),
    )?
    .title("Frame t = 12 of sequence 3 (held-out time)");
    figures.push(("comparison", fig.to_svg()?));

    // 6. A radiograph strip on one grey scale.
    let views: Vec<Array2<f64>> = (0..6)
        .map(|k| {
            let theta = k as f64 * PI / 6.0;
            Array2::from_shape_fn((64, 96), |(v, u)| {
                let (u, v) = (u as f64 / 48.0 - 1.0, v as f64 / 64.0);
                let chord = (1.0 - u * u).max(0.0).sqrt();
                let sphere =
                    ((0.08 - (u - 0.3 * theta.cos()).powi(2) - (v - 0.7).powi(2)).max(0.0)).sqrt();
                2.0 * chord * (1.0 + 1.5 / (1.0 + (-(v - 0.5) / 0.02).exp())) + 6.0 * sphere
            })
        })
        .collect();
    let fig = ImagePanels::new(
        "u (domain units)",
        "v (domain units)",
        Extent::new((-1.0, 1.0), (0.0, 1.333)),
    )
    .title("Radiographs of frame 12, six of 72 views")
    .panel_height(150)
    .group(
        ColourScale::sequential("line integral of μ (domain units)").colormap(Colormap::Greys),
        views
            .iter()
            .enumerate()
            .map(|(k, v)| Panel::new(format!("θ = {}°", 30 * k), v.view())),
    );
    figures.push(("radiographs", fig.to_svg()?));

    // 6c. Orthogonal slices of a volume, each panel with its own extent and axes.
    let (nz, ny, nx) = (96, 64, 64);
    let vol = Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| {
        let (x, y, z) = (
            x as f64 / 32.0 - 1.0,
            y as f64 / 32.0 - 1.0,
            z as f64 / 48.0,
        );
        let r = x.hypot(y);
        if r > 1.0 {
            0.0
        } else {
            let sphere = if (x - 0.3).powi(2) + y.powi(2) + (z - 1.2).powi(2) < 0.04 {
                3.0
            } else {
                0.0
            };
            1.0 + 2.0 / (1.0 + (-(z - 1.0 - 0.15 * bessel_j0(3.8317 * r)) / 0.03).exp()) + sphere
        }
    });
    let xy = vol.index_axis(ndarray::Axis(0), 58).to_owned();
    let xz = vol.index_axis(ndarray::Axis(1), 32).to_owned();
    let fig = ImagePanels::new(
        "x (domain units)",
        "y (domain units)",
        Extent::new((-1.0, 1.0), (-1.0, 1.0)),
    )
    .title("Volume slices through the sphere")
    .panel_height(200)
    .group(
        ColourScale::sequential("density (domain units)").colormap(Colormap::Magma),
        [
            Panel::new("z ≈ 1.2 (x–y)", xy.view()),
            Panel::new("y = 0 (x–z)", xz.view())
                .extent(Extent::new((-1.0, 1.0), (0.0, 2.0)))
                .axis_labels("x (domain units)", "z (domain units)"),
        ],
    );
    figures.push(("slices", fig.to_svg()?));

    // 2a. Fine-tuning progression, two metrics against iterations (log x).
    let iters: Vec<f64> = (0..=12).map(|k| 2f64.powi(k) * 10.0).collect();
    let psnr = |a: f64, b: f64| -> Vec<(f64, f64)> {
        iters
            .iter()
            .map(|&i| (i, a + b * (1.0 - (-i / 800.0).exp())))
            .collect()
    };
    let fig = LineChart::new("fine-tuning iteration", "PSNR on held-out views (dB)")
        .title("Test-time fine-tuning progression")
        .log_x(true)
        .series(Series::new("symmetric, 1 view", psnr(20.0, 14.0)))
        .series(Series::new("symmetric, 4 views", psnr(22.0, 15.5)))
        .series(Series::new("symmetry-broken, 1 view", psnr(18.0, 10.0)))
        .series(Series::new("symmetry-broken, 4 views", psnr(19.0, 13.0)));
    figures.push(("finetune", fig.to_svg()?));

    // 2b. Loss curves: many points, no markers, log y.
    let loss = |scale: f64, seed: usize| -> Vec<(f64, f64)> {
        (1..=2000)
            .map(|i| {
                let i = i as f64 * 8.0;
                (
                    i,
                    scale
                        * (0.02 + 1.0 / (1.0 + i / 300.0))
                        * (1.0 + 0.15 * noise(seed + i as usize)),
                )
            })
            .collect()
    };
    let fig = LineChart::new("training iteration", "loss (mean squared projection error)")
        .title("Training losses")
        .log_y(true)
        .series(Series::new("train", loss(1.0, 0)))
        .series(Series::new("validation", loss(1.3, 99_999)));
    figures.push(("loss", fig.to_svg()?));

    // 2c. View sparsity: PSNR against the number of views for several methods.
    let views_n = [1.0, 2.0, 4.0, 8.0, 16.0, 36.0];
    let curve = |a: f64, b: f64| {
        views_n
            .iter()
            .map(|&v: &f64| (v, a + b * v.ln()))
            .collect::<Vec<_>>()
    };
    let fig = LineChart::new(
        "number of unique view directions",
        "volume PSNR in support (dB)",
    )
    .title("View sparsity")
    .log_x(true)
    .series(Series::new("MLP field (ours)", curve(24.0, 3.2)))
    .series(Series::new("voxel grid + TV", curve(21.0, 3.6)))
    .series(Series::new("FBP", curve(12.0, 5.1)));
    figures.push(("sparsity", fig.to_svg()?));

    // 3. Parameter recovery with intervals.
    let panel = |name: &str, truths: &[f64], bias: f64, spread: f64, seed: usize| {
        RecoveryPanel::new(
            name,
            truths.iter().enumerate().map(|(i, &t)| {
                let v = t * (1.0 + bias) + spread * noise(seed + i);
                Estimate::new(t, v).interval(v - 2.0 * spread, v + 1.5 * spread)
            }),
        )
    };
    let fig = ParameterRecovery::new()
        .title("Recovered parameters of 6 held-out sequences (90 % intervals)")
        .panel(panel(
            "Atwood number A",
            &[0.1, 0.2, 0.33, 0.5, 0.7, 0.9],
            0.02,
            0.03,
            10,
        ))
        .panel(panel(
            "gravity g",
            &[0.5, 1.0, 2.0, 0.5, 1.0, 2.0],
            -0.05,
            0.12,
            20,
        ))
        .panel(panel(
            "k a₀",
            &[0.02, 0.05, 0.1, 0.05, 0.02, 0.1],
            0.0,
            0.006,
            30,
        ));
    figures.push(("recovery", fig.to_svg()?));

    // 4. The split as a picture: [sequence, frame, view] roles.
    let (ns, nt, nv) = (8, 20, 72);
    let roles = Array3::from_shape_fn((ns, nt, nv), |(s, t, v)| -> u8 {
        match s {
            6 => 4,                          // test_sequence
            7 => 5,                          // validation
            _ if t >= 16 => 2,               // test_time
            _ if s == 5 && v % 18 == 0 => 3, // finetune
            _ if v % 9 == 0 => 0,            // train: 8 views
            _ if v % 9 == 4 => 1,            // test_view
            _ => 6,                          // unused
        }
    });
    let fig = CategoricalMaps::new(
        [
            Category::new("train"),
            Category::new("test_view"),
            Category::new("test_time"),
            Category::new("finetune"),
            Category::new("test_sequence"),
            Category::new("validation"),
            Category::new("unused").colour(Rgb(225, 225, 225)),
        ],
        "view",
        "frame",
    )
    .title("Split: role of every (sequence, frame, view)")
    .legend_heading("role (cells, share)")
    .columns(2)
    .maps_of(roles.view(), |s| format!("sequence {s}"));
    figures.push(("split", fig.to_svg()?));

    // 5. Grouped bars with value labels.
    let fig = GroupedBars::new(
        "held-out-view PSNR (dB)",
        ["symmetric", "symmetry-broken", "held-out sequence"],
    )
    .title("Reconstruction quality by family")
    .series("MLP field (ours)", [35.3, 32.0, 30.1])
    .series("voxel grid + TV", [33.1, 30.4, f64::NAN])
    .series("FBP, 8 views", [21.7, 20.9, 21.2])
    .series("paper (MedNeRF)", [35.0, 34.6, 31.0]);
    figures.push(("bars", fig.to_svg()?));

    // 6b. Error distributions of two reconstructions.
    let err_a: Vec<f64> = (&recon - &truth).iter().copied().collect();
    let err_b: Vec<f64> = (0..n * n)
        .map(|i| 0.08 * (noise(7 * i) + noise(7 * i + 3)))
        .collect();
    let fig = Histogram::new("voxel error: reconstruction − truth (domain units)")
        .title("Error distributions, frame 12")
        .bins(60)
        .range(-0.5, 0.5)
        .fraction(true)
        .sample("MLP field (ours)", err_a)
        .sample("voxel grid + TV", err_b);
    figures.push(("histogram", fig.to_svg()?));

    // Degenerate inputs: NaN pixels and a constant error.
    let mut holes = truth.clone();
    for i in 40..60 {
        holes[[i, i]] = f64::NAN;
    }
    let zero = Array2::<f64>::zeros((n, n));
    let fig = ImagePanels::new(
        "r (domain units)",
        "z (domain units)",
        Extent::new((0.0, 1.0), (0.0, 1.0)),
    )
    .title("Degenerate inputs")
    .panel_height(160)
    .group(
        ColourScale::sequential("density"),
        [Panel::new("with NaN", holes.view())],
    )
    .group(
        ColourScale::diverging("error"),
        [Panel::new("perfect", zero.view())],
    );
    figures.push(("degenerate", fig.to_svg()?));

    for (name, svg) in &figures {
        let path = dir.join(format!("{name}.svg"));
        std::fs::write(&path, svg)?;
        println!("{:>8} bytes  {}", svg.len(), path.display());
    }
    Ok(())
}
