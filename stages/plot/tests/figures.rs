//! Figures read back as a reader's browser would get them: parsed as XML, their text collected,
//! their embedded PNGs decoded.

use base64::Engine as _;
use ndarray::{Array2, Array3};
use sdt_plot::{
    CategoricalMaps, Category, ColourScale, Estimate, Extent, Figure, GroupedBars, ImagePanels,
    LineChart, Panel, ParameterRecovery, PlotError, RangeMode, RecoveryPanel, Rgb, Series,
};

/// An embedded image: its `class`, its `data-*` attributes and its decoded RGB pixels.
struct Embedded {
    class: String,
    data: Vec<(String, String)>,
    width: usize,
    height: usize,
    rgb: Vec<[u8; 3]>,
}

impl Embedded {
    fn attr(&self, name: &str) -> &str {
        self.data
            .iter()
            .find(|(k, _)| k == name)
            .map_or_else(|| panic!("no data-{name}"), |(_, v)| v.as_str())
    }
    fn num(&self, name: &str) -> f64 {
        self.attr(name).parse().expect("a number")
    }
    fn px(&self, row: usize, col: usize) -> [u8; 3] {
        self.rgb[row * self.width + col]
    }
    fn variance(&self) -> f64 {
        let v: Vec<f64> = self
            .rgb
            .iter()
            .map(|p| p.iter().map(|&c| f64::from(c)).sum())
            .collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64
    }
}

fn decode(png_bytes: &[u8]) -> (usize, usize, Vec<[u8; 3]>) {
    let mut dec = png::Decoder::new(std::io::Cursor::new(png_bytes));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size().expect("a size")];
    let info = reader.next_frame(&mut buf).expect("a frame");
    assert_eq!(
        info.color_type,
        png::ColorType::Rgb,
        "indexed PNG expands to RGB"
    );
    let rgb = buf[..info.buffer_size()]
        .chunks(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    (info.width as usize, info.height as usize, rgb)
}

/// Every `<image>` and every text node of a figure, after checking it is well-formed XML.
fn read(svg: &str) -> (Vec<Embedded>, Vec<String>) {
    let doc = roxmltree::Document::parse(svg).expect("well-formed SVG");
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg");
    assert_eq!(
        root.tag_name().namespace(),
        Some("http://www.w3.org/2000/svg")
    );
    let mut images = Vec::new();
    let mut texts = Vec::new();
    for node in doc.descendants() {
        match node.tag_name().name() {
            "image" => {
                let href = node.attribute("href").expect("an href");
                let b64 = href
                    .strip_prefix("data:image/png;base64,")
                    .expect("an embedded PNG, nothing fetched");
                let bytes = base64::engine::general_purpose::STANDARD
                    .decode(b64)
                    .expect("base64");
                let (width, height, rgb) = decode(&bytes);
                images.push(Embedded {
                    class: node.attribute("class").unwrap_or_default().to_owned(),
                    data: node
                        .attributes()
                        .filter_map(|a| {
                            a.name()
                                .strip_prefix("data-")
                                .map(|k| (k.to_owned(), a.value().to_owned()))
                        })
                        .collect(),
                    width,
                    height,
                    rgb,
                });
            }
            "text" | "title" => {
                let t: String = node
                    .descendants()
                    .filter(roxmltree::Node::is_text)
                    .filter_map(|n| n.text())
                    .collect();
                texts.push(t.trim().to_owned());
            }
            _ => {}
        }
    }
    (images, texts)
}

fn of_class<'a>(images: &'a [Embedded], class: &str) -> Vec<&'a Embedded> {
    images.iter().filter(|i| i.class == class).collect()
}

fn has(texts: &[String], s: &str) -> bool {
    texts.iter().any(|t| t == s)
}

/// A smooth 2D field with an interface, `[z, r]`.
fn field(n: usize, shift: f64) -> Array2<f64> {
    Array2::from_shape_fn((n, n), |(i, j)| {
        let (z, r) = (i as f64 / n as f64, j as f64 / n as f64);
        1.0 + 2.0 / (1.0 + (-(z - 0.5 - 0.1 * (6.0 * r).cos() - shift) / 0.03).exp())
    })
}

fn comparison(n: usize) -> (Array2<f64>, Array2<f64>, ImagePanels) {
    let truth = field(n, 0.0);
    let recon = field(n, 0.02).mapv(|v| 0.9 * v + 0.05);
    let fig = ImagePanels::comparison(
        truth.view(),
        recon.view(),
        "density (g/cm³)",
        ("r (domain units)", "z (domain units)"),
        Extent::new((0.0, 1.0), (0.0, 2.0)),
    )
    .expect("same shapes")
    .title("Frame 7");
    (truth, recon, fig)
}

#[test]
fn comparison_panels_are_not_blank_and_carry_title_labels_ticks_and_colour_bars() {
    let (_, _, fig) = comparison(64);
    let svg = fig.to_svg().unwrap();
    let (images, texts) = read(&svg);
    let panels = of_class(&images, "panel");
    assert_eq!(panels.len(), 3);
    for p in &panels {
        assert_eq!(
            (p.width, p.height),
            (64, 64),
            "one PNG pixel per data pixel"
        );
        assert!(p.variance() > 100.0, "{} is blank", p.attr("title"));
    }
    assert_eq!(of_class(&images, "colorbar").len(), 2);
    for t in [
        "Frame 7",
        "ground truth",
        "reconstruction",
        "reconstruction − truth",
        "r (domain units)",
        "z (domain units)",
        "density (g/cm³)",
        "error: density (g/cm³)",
        "0.0",
        "0.5",
        "1.0",
        "2.0",
    ] {
        assert!(has(&texts, t), "no text {t:?} in {texts:?}");
    }
}

#[test]
fn truth_and_reconstruction_share_one_colour_range_and_the_error_is_centred_at_zero() {
    let (truth, recon, fig) = comparison(48);
    let (images, _) = read(&fig.to_svg().unwrap());
    let bars = of_class(&images, "colorbar");
    let lo = truth
        .iter()
        .chain(&recon)
        .copied()
        .fold(f64::INFINITY, f64::min);
    let hi = truth
        .iter()
        .chain(&recon)
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!((bars[0].num("vmin"), bars[0].num("vmax")), (lo, hi));
    for p in &of_class(&images, "panel")[..2] {
        assert_eq!(
            (p.num("vmin"), p.num("vmax")),
            (lo, hi),
            "{}",
            p.attr("title")
        );
    }
    let err = (&recon - &truth).iter().fold(0.0f64, |m, e| m.max(e.abs()));
    assert_eq!((bars[1].num("vmin"), bars[1].num("vmax")), (-err, err));

    // Colours: the smallest value of either panel is the bottom of the bar, the largest its top.
    let gradient = bars[0];
    assert_eq!((gradient.width, gradient.height), (1, 255));
    let (bottom, top) = (gradient.px(254, 0), gradient.px(0, 0));
    let panel_px = |k: usize, (row, col): (usize, usize)| {
        let p = of_class(&images, "panel")[k];
        // Row 0 of the data is the bottom row of the picture.
        p.px(p.height - 1 - row, col)
    };
    let argmax = |a: &Array2<f64>| {
        a.indexed_iter()
            .max_by(|x, y| x.1.total_cmp(y.1))
            .map(|(i, _)| i)
            .unwrap()
    };
    let argmin = |a: &Array2<f64>| {
        a.indexed_iter()
            .min_by(|x, y| x.1.total_cmp(y.1))
            .map(|(i, _)| i)
            .unwrap()
    };
    // The truth holds the maximum (recon is scaled by 0.9), the reconstruction the minimum.
    assert_eq!(panel_px(0, argmax(&truth)), top);
    assert_eq!(panel_px(1, argmin(&recon)), bottom);
    assert_ne!(
        panel_px(1, argmax(&recon)),
        top,
        "recon's max is below the shared top"
    );
    // Zero error is the middle of the diverging bar: near white.
    let mid = bars[1].px(127, 0);
    assert!(mid.iter().all(|&c| c > 230), "{mid:?}");
}

#[test]
fn row_zero_is_at_the_bottom_by_default() {
    let mut a = Array2::<f64>::zeros((8, 4));
    a.row_mut(0).fill(1.0);
    let fig = ImagePanels::new("x", "y", Extent::pixels(8, 4))
        .group(ColourScale::sequential("v"), [Panel::new("p", a.view())]);
    let (images, _) = read(&fig.to_svg().unwrap());
    let (p, bar) = (
        &of_class(&images, "panel")[0],
        &of_class(&images, "colorbar")[0],
    );
    assert_eq!(
        p.px(7, 0),
        bar.px(0, 0),
        "row 0 (value 1) at the bottom, top colour"
    );
    assert_eq!(p.px(0, 0), bar.px(254, 0));
    let upper = ImagePanels::new("x", "y", Extent::pixels(8, 4))
        .origin(sdt_plot::Origin::Upper)
        .group(ColourScale::sequential("v"), [Panel::new("p", a.view())]);
    let (images, _) = read(&upper.to_svg().unwrap());
    assert_eq!(of_class(&images, "panel")[0].px(0, 0), bar.px(0, 0));
}

#[test]
fn three_panels_of_128_squared_noise_stay_under_150_kb() {
    // Noise is the worst case for PNG compression.
    let mut state = 12345u64;
    let mut noise = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 33) as f64 / (1u64 << 31) as f64
    };
    let truth = Array2::from_shape_fn((128, 128), |_| noise());
    let recon = Array2::from_shape_fn((128, 128), |_| noise());
    let svg = ImagePanels::comparison(
        truth.view(),
        recon.view(),
        "value",
        ("x", "y"),
        Extent::pixels(128, 128),
    )
    .unwrap()
    .to_svg()
    .unwrap();
    assert!(svg.len() < 150_000, "{} bytes", svg.len());
    let smooth = comparison(128).2.to_svg().unwrap();
    assert!(smooth.len() < 80_000, "{} bytes", smooth.len());
}

#[test]
fn large_images_are_shown_as_block_means_with_a_note() {
    let big = field(1024, 0.0);
    let svg = ImagePanels::new("x", "y", Extent::pixels(1024, 1024))
        .panel_height(200)
        .group(
            ColourScale::sequential("v"),
            [Panel::new("big", big.view())],
        )
        .to_svg()
        .unwrap();
    let (images, texts) = read(&svg);
    let p = of_class(&images, "panel")[0];
    assert!(p.width <= 512 && p.width >= 200, "{}", p.width);
    assert!(
        texts.iter().any(|t| t.contains("means of 2×2")),
        "{texts:?}"
    );
}

#[test]
fn nan_constant_and_empty_inputs_draw_with_notes_instead_of_panicking() {
    let nan = Array2::from_elem((16, 16), f64::NAN);
    let constant = Array2::from_elem((16, 16), 2.5_f32);
    let mut holes = field(16, 0.0);
    holes[[3, 3]] = f64::INFINITY;
    holes[[4, 4]] = f64::NAN;
    let svg = ImagePanels::new("x", "y", Extent::pixels(16, 16))
        .group(
            ColourScale::sequential("all nan"),
            [Panel::new("nan", nan.view())],
        )
        .group(
            ColourScale::sequential("flat"),
            [Panel::new("constant", constant.view())],
        )
        .group(
            ColourScale::sequential("holes"),
            [Panel::new("holes", holes.view())],
        )
        .group(
            ColourScale::diverging("zero"),
            [Panel::new("zero", Array2::<f64>::zeros((4, 4)).view())],
        )
        .to_svg()
        .unwrap();
    let (images, texts) = read(&svg);
    let joined = texts.join("\n");
    for note in [
        "nan: 256 non-finite pixels shown grey",
        "all nan: no finite values",
        "flat: every pixel is 2.5",
        "holes: 2 non-finite pixels shown grey",
        "zero: every pixel is 0",
    ] {
        assert!(joined.contains(note), "no note {note:?} in {joined}");
    }
    let bars = of_class(&images, "colorbar");
    let flat = (bars[1].num("vmin"), bars[1].num("vmax"));
    assert!(flat.0 < 2.5 && flat.1 > 2.5, "{flat:?}");
    assert_eq!((bars[3].num("vmin"), bars[3].num("vmax")), (-1.0, 1.0));
    // The NaN panel is all the missing colour, which no level of the map has.
    let p = of_class(&images, "panel")[0];
    assert!(p.rgb.iter().all(|c| *c == [150, 150, 150]));

    let lines = LineChart::new("x", "y")
        .log_x(true)
        .series(Series::new("empty", []))
        .series(Series::new(
            "bad",
            [(f64::NAN, 1.0), (-1.0, 2.0), (0.0, 3.0)],
        ))
        .series(Series::new("flat", [(1.0, 5.0), (10.0, 5.0)]));
    let (_, texts) = read(&lines.to_svg().unwrap());
    let joined = texts.join("\n");
    assert!(
        joined.contains("bad: 1 non-finite point(s) left out"),
        "{joined}"
    );
    assert!(
        joined.contains("bad: 2 point(s) ≤ 0 left out of the log axis"),
        "{joined}"
    );
    let nothing = LineChart::new("x", "y").series(Series::new("nan", [(f64::NAN, f64::NAN)]));
    assert!(
        read(&nothing.to_svg().unwrap())
            .1
            .iter()
            .any(|t| t == "no finite points to draw")
    );

    let bars = GroupedBars::new("v", ["a"]).series("s", [f64::NAN]);
    let (_, texts) = read(&bars.to_svg().unwrap());
    assert!(has(&texts, "n/a") && has(&texts, "no finite values"));

    let extreme = Array2::from_shape_fn((4, 4), |(i, _)| if i == 0 { -1e308 } else { 1e308 });
    let svg = ImagePanels::new("x", "y", Extent::pixels(4, 4))
        .group(
            ColourScale::sequential("v"),
            [Panel::new("extreme", extreme.view())],
        )
        .to_svg()
        .unwrap();
    read(&svg);
    let far = LineChart::new("x", "y").series(Series::new("far", [(0.0, -1e308), (1.0, 1e308)]));
    read(&far.to_svg().unwrap());

    let rec = ParameterRecovery::new().panel(RecoveryPanel::new(
        "A",
        [Estimate::new(f64::NAN, 1.0), Estimate::new(1.0, 1.0)],
    ));
    let (_, texts) = read(&rec.to_svg().unwrap());
    assert!(
        texts
            .iter()
            .any(|t| t.contains("1 non-finite estimate(s) left out"))
    );
}

#[test]
fn legends_list_every_series_and_category() {
    let labels = ["MLP field", "voxel grid + TV", "FBP", "paper"];
    let mut chart = LineChart::new("views", "PSNR (dB)").title("Sparsity");
    for (k, l) in labels.iter().enumerate() {
        chart = chart.series(Series::new(
            *l,
            (1..6).map(|v| (f64::from(v), 20.0 + k as f64 + f64::from(v))),
        ));
    }
    let (_, texts) = read(&chart.to_svg().unwrap());
    for l in labels.iter().chain(&["Sparsity", "views", "PSNR (dB)"]) {
        assert!(has(&texts, l), "no {l:?} in {texts:?}");
    }

    let mut bars = GroupedBars::new("PSNR (dB)", ["symmetric", "broken"]);
    for (k, l) in labels.iter().enumerate() {
        bars = bars.series(*l, [30.0 + k as f64, 25.125]);
    }
    let (_, texts) = read(&bars.to_svg().unwrap());
    for l in labels
        .iter()
        .chain(&["symmetric", "broken", "31.0", "25.1"])
    {
        assert!(has(&texts, l), "no {l:?} in {texts:?}");
    }

    let roles = Array3::from_shape_fn((2, 3, 4), |(s, t, v)| ((s + t + v) % 3) as u8);
    let grey = Rgb(220, 220, 220);
    let fig = CategoricalMaps::new(
        [
            Category::new("train"),
            Category::new("test_view"),
            Category::new("unused").colour(grey),
        ],
        "view",
        "frame",
    )
    .maps_of(roles.view(), |s| format!("sequence {s}"));
    let (images, texts) = read(&fig.to_svg().unwrap());
    for l in [
        "train (8, 33.3 %)",
        "test_view (8, 33.3 %)",
        "unused (8, 33.3 %)",
        "sequence 0",
        "sequence 1",
        "view",
        "frame",
    ] {
        assert!(has(&texts, l), "no {l:?} in {texts:?}");
    }
    // Upper origin: cell [0, 0] of sequence 0 is code 0 (train), [0, 2] is code 2 (unused).
    let map = of_class(&images, "categorical")[0];
    assert_eq!((map.width, map.height), (4, 3));
    assert_eq!(map.px(0, 2), [grey.0, grey.1, grey.2]);
    assert_ne!(map.px(0, 0), map.px(0, 1));
}

#[test]
fn recovery_panels_report_rmse_and_coverage() {
    let fig = ParameterRecovery::new()
        .title("Recovery")
        .panel(RecoveryPanel::new(
            "Atwood number A",
            [
                Estimate::new(0.1, 0.1).interval(0.05, 0.15),
                Estimate::new(0.5, 0.6).interval(0.55, 0.65),
            ],
        ));
    let (_, texts) = read(&fig.to_svg().unwrap());
    // RMSE = sqrt((0 + 0.01) / 2) = 0.0707; only the first interval holds its truth.
    for t in [
        "Recovery",
        "Atwood number A",
        "true Atwood number A",
        "recovered Atwood number A",
        "n = 2, RMSE 0.071",
        "coverage 1/2",
    ] {
        assert!(has(&texts, t), "no {t:?} in {texts:?}");
    }
}

#[test]
fn the_same_input_gives_the_same_bytes() {
    let a = comparison(32).2.to_svg().unwrap();
    let b = comparison(32).2.to_svg().unwrap();
    assert_eq!(a, b);
    let chart = || {
        LineChart::new("iteration", "loss")
            .log_y(true)
            .series(Series::new(
                "train",
                (1..200).map(|i| (f64::from(i), 1.0 / f64::from(i))),
            ))
            .to_svg()
            .unwrap()
    };
    assert_eq!(chart(), chart());
}

#[test]
fn bad_inputs_are_errors_that_name_the_offender() {
    let a = Array2::<f64>::zeros((4, 4));
    let b = Array2::<f64>::zeros((4, 5));
    let e = ImagePanels::comparison(a.view(), b.view(), "v", ("x", "y"), Extent::pixels(4, 4))
        .unwrap_err();
    assert!(matches!(e, PlotError::ShapeMismatch { .. }));
    assert_eq!(
        e.to_string(),
        "image panels: reconstruction has shape [4, 5], expected [4, 4]"
    );

    let e = ImagePanels::new("x", "y", Extent::new((1.0, 0.0), (0.0, 1.0)))
        .group(ColourScale::sequential("v"), [Panel::new("p", a.view())])
        .to_svg()
        .unwrap_err();
    assert!(
        e.to_string().contains("`extent.x` = (1.0, 0.0) is invalid"),
        "{e}"
    );

    let e = ImagePanels::new("x", "y", Extent::pixels(4, 4))
        .group(
            ColourScale::sequential("v").range(RangeMode::Fixed(2.0, 2.0)),
            [Panel::new("p", a.view())],
        )
        .to_svg()
        .unwrap_err();
    assert!(e.to_string().contains("range of `v`"), "{e}");

    let codes = Array2::from_elem((2, 2), 3u8);
    let e = CategoricalMaps::new([Category::new("a")], "x", "y")
        .map("m", codes.view())
        .to_svg()
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "categorical maps: map `m` holds code 3 at [0, 0], but only 1 categories are defined (codes 0..1)"
    );

    let e = GroupedBars::new("v", ["a", "b"])
        .series("s", [1.0])
        .to_svg()
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "grouped bars: series `s` has shape [1], expected [2]"
    );
    assert!(matches!(
        LineChart::new("x", "y").to_svg(),
        Err(PlotError::Empty { .. })
    ));
}

#[test]
fn dense_series_stay_small_and_keep_their_extremes() {
    // 200 000 points of a noisy loss: M4 keeps at most four a pixel column.
    let pts: Vec<(f64, f64)> = (0..200_000)
        .map(|i| {
            let x = f64::from(i);
            (x, 1.0 / (1.0 + x / 1000.0) + 0.01 * (x * 0.7).sin())
        })
        .collect();
    let svg = LineChart::new("iteration", "loss")
        .series(Series::new("train", pts))
        .to_svg()
        .unwrap();
    assert!(svg.len() < 40_000, "{} bytes", svg.len());
    let doc = roxmltree::Document::parse(&svg).unwrap();
    let line = doc
        .descendants()
        .find(|n| n.tag_name().name() == "polyline" && n.attribute("stroke-width") == Some("2"))
        .expect("the series' line");
    let ys: Vec<i32> = line
        .attribute("points")
        .unwrap()
        .split_whitespace()
        .map(|p| p.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    // The highest point (smallest pixel row) is the first sample's, at the top of the padded range.
    let top = *ys.iter().min().unwrap();
    assert!(
        ys.len() > 500,
        "the curve has its shape: {} points",
        ys.len()
    );
    assert!(top < 80, "{top}");
}
