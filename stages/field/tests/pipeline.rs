//! Train → finetune → evaluate on tiny synthetic data, checkpoints, resume, determinism.

mod common;

use ndarray::{Axis, s};
use sdt_field::*;

fn training_set(n: usize) -> TrainingSet {
    let times = [0.0, 0.5, 1.0];
    let seqs = [(0.3, 0.05), (0.5, 0.08)]
        .iter()
        .enumerate()
        .map(|(i, &(a, amp))| {
            common::restrict(
                common::sequence(&format!("s{i}"), n, a, amp, &times, 8, None).0,
                4,
            )
        })
        .collect();
    TrainingSet { sequences: seqs }
}

fn quiet(_: &TrainProgress) {}

/// The default model trained `iterations` on `training_set(16)`, the quick configuration.
fn default_model(iterations: usize) -> TrainedModel {
    let cfg = TrainConfig {
        iterations,
        report_every: iterations,
        ..TrainConfig::quick(ModelKind::Default)
    };
    train(&cfg, &training_set(16), None, &mut quiet).unwrap()
}

/// A held-out sequence (16³, three frames, 8 views) with a dense off-axis sphere, and its truth.
fn held_sphere() -> (Sequence, ndarray::Array4<f32>) {
    common::sequence(
        "held",
        16,
        0.4,
        0.06,
        &[0.0, 0.5, 1.0],
        8,
        Some([0.3, 0.2, 1.2]),
    )
}

/// An evaluation at 0° and 90°, without figures.
fn two_angles() -> EvaluateConfig {
    EvaluateConfig {
        angles_deg: vec![0.0, 90.0],
        figures: false,
        ..EvaluateConfig::default()
    }
}

/// A fit of `sequence` under `ft`, evaluated on the 0° (fitted) and 90° (unseen) views of
/// [`two_angles`]: its last record's PSNR, the two views' PSNR and the volume PSNR.
fn fit_two_angles(
    model: &TrainedModel,
    sequence: &Sequence,
    truth: &ndarray::Array4<f32>,
    ft: &FinetuneConfig,
) -> (f64, f64, f64, f64) {
    let fit = finetune(ft, model, sequence).unwrap();
    let ev = evaluate_one(&two_angles(), model, sequence, truth, &fit, &[]);
    let c = &ev.metrics.cases[0];
    let (a0, a90) = (&c.angular[0], &c.angular[1]);
    assert!(a0.fitted && !a90.fitted);
    let last = fit.progression.last().unwrap().psnr;
    (last, a0.scores.psnr, a90.scores.psnr, c.volume.mean.psnr)
}

/// `evaluate` on one case, every view not fitted held out, beside `baselines`.
fn evaluate_one(
    cfg: &EvaluateConfig,
    model: &TrainedModel,
    sequence: &Sequence,
    truth: &ndarray::Array4<f32>,
    fit: &FinetuneResult,
    baselines: &[BaselineVolumes],
) -> Evaluation {
    evaluate(
        cfg,
        model,
        &[EvalCase {
            sequence,
            truth: truth.view(),
            fit,
            heldout: None,
            baselines,
            baseline_scores: &[],
        }],
    )
    .unwrap()
}

#[test]
fn physics_model_trains_finetunes_and_evaluates_consistently() {
    let set = training_set(16);
    let cfg = TrainConfig {
        iterations: 60,
        report_every: 20,
        ..TrainConfig::quick(ModelKind::Default)
    };
    let mut reports = vec![];
    let model = train(&cfg, &set, None, &mut |p| reports.push(*p)).unwrap();
    assert_eq!(
        reports.iter().map(|r| r.iteration).collect::<Vec<_>>(),
        vec![20, 40, 60]
    );
    assert!(reports[2].psnr > reports[0].psnr, "{reports:?}");
    // A held-out sequence with a dense sphere, fitted from one view per frame.
    let (held, truth) = held_sphere();
    let ft = FinetuneConfig {
        iterations: 60,
        record_every: 20,
        ..FinetuneConfig::default()
    };
    let fit = finetune(&ft, &model, &held).unwrap();
    assert!(fit.views.iter().all(|v| v == &vec![0]));
    let (first, last) = (
        fit.progression[0].psnr,
        fit.progression.last().unwrap().psnr,
    );
    assert!(
        last > first + 3.0,
        "PSNR must rise during fine-tuning: {:?}",
        fit.progression
    );
    // `lr_decay`: with a rate that has fallen a million-fold by the halfway point the codes
    // stop moving there, where the constant rate's still move (no closing profile or residual
    // solve, which would move the last record).
    let frozen_late = finetune(
        &FinetuneConfig {
            lr_decay: 1e-12,
            profile_solve: 0.0,
            residual_solve: 0.0,
            ..ft.clone()
        },
        &model,
        &held,
    )
    .unwrap();
    let late_change = |f: &FinetuneResult| {
        let at = |i: usize| {
            f.progression
                .iter()
                .find(|r| r.iteration == i)
                .unwrap()
                .psnr
        };
        (at(60) - at(40)).abs()
    };
    assert!(
        late_change(&frozen_late) < 1e-3 && late_change(&fit) > 0.05,
        "decayed {:?} constant {:?}",
        frozen_late.progression,
        fit.progression
    );
    assert_eq!(frozen_late.progression[0].psnr, fit.progression[0].psnr);
    // The model's own rate (`lr = 0`): twice the training rate for a fit with the residual (4
    // views 90° apart: 2 directions), the training rate for one without (1 view).
    let short = FinetuneConfig {
        iterations: 10,
        record_every: 10,
        ..ft.clone()
    };
    let lr_train = cfg.physics.lr_latent;
    let fit_at = |views: usize, lr: f64| {
        finetune(
            &FinetuneConfig {
                num_views: views,
                lr,
                ..short.clone()
            },
            &model,
            &held,
        )
        .unwrap()
        .latents
    };
    let own4 = fit_at(4, 0.0);
    assert_eq!(own4, fit_at(4, physics::FINETUNE_RESIDUAL_LR * lr_train));
    assert_ne!(own4, fit_at(4, lr_train));
    assert_eq!(fit_at(1, 0.0), fit_at(1, lr_train));
    // Every baseline from the views the fit saw.
    let baselines = reconstruct_baselines(&BaselineConfig::default(), &held, &fit.views).unwrap();
    let ev = evaluate_one(
        &EvaluateConfig::default(),
        &model,
        &held,
        &truth,
        &fit,
        &baselines,
    );
    let m = &ev.metrics.cases[0];
    let out = &ev.outputs[0];
    // Independent recomputation from the returned arrays.
    let vpeak = f64::from(
        truth.iter().copied().fold(f32::MIN, f32::max)
            - truth.iter().copied().fold(f32::MAX, f32::min),
    );
    assert!((m.volume_peak - vpeak).abs() < 1e-9);
    // The support: voxel centres within R = 1 of the axis, every height.
    let g = held.grid;
    let inside = ndarray::Array3::from_shape_fn(g.shape(), |(_, j, i)| {
        g.x_centre(i).powi(2) + g.y_centre(j).powi(2) <= 1.0
    });
    assert_eq!(m.support_voxels, inside.iter().filter(|&&b| b).count());
    for t in 0..3 {
        let a = truth.index_axis(Axis(0), t);
        let b = out.volumes.index_axis(Axis(0), t);
        let p = sdt_metrics::psnr(a.into_dyn(), b.into_dyn(), vpeak).unwrap();
        assert!(
            (p - m.volume.psnr_per_frame_box[t]).abs() < 1e-9,
            "{p} vs {}",
            m.volume.psnr_per_frame_box[t]
        );
        let s3 = sdt_metrics::ssim_3d(a, b, vpeak).unwrap();
        assert!((s3 - m.volume.ssim_per_frame_box[t]).abs() < 1e-9);
        let ps =
            sdt_metrics::masked_psnr(a.into_dyn(), b.into_dyn(), inside.view().into_dyn(), vpeak)
                .unwrap();
        assert!((ps - m.volume.psnr_per_frame[t]).abs() < 1e-9);
        // At 16³ every SSIM window centre that fits in the box is inside the cylinder.
        assert_eq!(m.volume.ssim_per_frame[t], m.volume.ssim_per_frame_box[t]);
    }
    let ppeak = m.projection_peak;
    let mut sum = 0.0;
    for t in 0..3 {
        let views = &m.heldout_views[t];
        // 8 views 45° apart, 0° fitted: its mirror at 180° (view 4) is not held out.
        assert_eq!(views, &vec![1, 2, 3, 5, 6, 7]);
        let mut pt = 0.0;
        for (k, &v) in views.iter().enumerate() {
            pt += sdt_metrics::psnr(
                held.image(t, v).into_dyn(),
                out.projections.slice(s![t, k, .., ..]).into_dyn(),
                ppeak,
            )
            .unwrap();
        }
        sum += pt / views.len() as f64;
    }
    assert!(
        (sum / 3.0 - m.heldout.psnr).abs() < 1e-9,
        "{} vs {}",
        sum / 3.0,
        m.heldout.psnr
    );
    // Parallel beam over 360° with 8 views: one fitted view is one direction; 0° and 180° share one.
    assert_eq!(m.unique_fit_directions, vec![1, 1, 1]);
    assert_eq!(m.heldout_directions, vec![3, 3, 3]);
    assert_eq!(unique_directions(&held.geometry, &[0, 2, 4, 6]), 2);
    assert_eq!(m.angular.len(), 5);
    assert_eq!(m.angular[0].view, 0);
    assert_eq!(m.angular[4].view, 0, "360° is the 0° view");
    assert!(m.angular[0].fitted);
    assert_eq!(m.angular[2].view, 4);
    assert!(
        !m.angular[2].fitted && m.angular[2].fitted_direction,
        "180° mirrors 0°"
    );
    assert!(!m.angular[1].fitted_direction && !m.angular[3].fitted_direction);
    assert_eq!(m.region_count(), 1);
    // Baselines ran on the same single view and are reported.
    let methods: Vec<_> = m.baselines.iter().map(|b| b.method).collect();
    assert_eq!(
        methods,
        vec![
            Baseline::Fbp,
            Baseline::FbpSupport,
            Baseline::Sirt,
            Baseline::SirtSupport,
            Baseline::Cgls,
            Baseline::CglsSupport,
            Baseline::Abel
        ]
    );
    // The support variants put nothing outside the cylinder; the plain ones do.
    let outside = |b: Baseline| {
        let v = &baselines.iter().find(|x| x.method == b).unwrap().volumes;
        v.indexed_iter()
            .filter(|((_, k, j, i), _)| !inside[[*k, *j, *i]])
            .map(|(_, x)| x.abs())
            .fold(0.0f32, f32::max)
    };
    for (plain, constrained) in [
        (Baseline::Fbp, Baseline::FbpSupport),
        (Baseline::Sirt, Baseline::SirtSupport),
        (Baseline::Cgls, Baseline::CglsSupport),
    ] {
        assert_eq!(outside(constrained), 0.0, "{constrained:?}");
        assert!(outside(plain) > 0.0, "{plain:?}");
    }
    // The Abel inversion of an (almost) symmetric scene from one view beats 3D CGLS from one view.
    let vol = |b: Baseline| {
        m.baselines
            .iter()
            .find(|x| x.method == b)
            .unwrap()
            .volume
            .mean
            .psnr
    };
    assert!(
        vol(Baseline::Abel) > vol(Baseline::Cgls),
        "{:?}",
        m.baselines
    );
    // Figures are SVG documents with their axes labelled, one of them with every method.
    assert!(
        ev.figures.len() >= 8,
        "{:?}",
        ev.figures.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for (name, bytes) in &ev.figures {
        let svg = std::str::from_utf8(bytes).unwrap();
        assert!(name.ends_with(".svg") && svg.starts_with("<svg"), "{name}");
    }
    let methods_figure = ev
        .figures
        .iter()
        .find(|f| f.0 == "held_methods.svg")
        .unwrap();
    let svg = std::str::from_utf8(&methods_figure.1).unwrap();
    assert!(svg.contains("cgls_support") && svg.contains("x (domain units)"));
    // A baseline reconstructed from other views than the fit saw is refused, not scored.
    let other: Vec<Vec<usize>> = fit.views.iter().map(|_| vec![2]).collect();
    let fbp = BaselineConfig {
        methods: vec![Baseline::Fbp],
        ..BaselineConfig::default()
    };
    let wrong = reconstruct_baselines(&fbp, &held, &other).unwrap();
    let refused = evaluate(
        &EvaluateConfig {
            figures: false,
            ..EvaluateConfig::default()
        },
        &model,
        &[EvalCase {
            sequence: &held,
            truth: truth.view(),
            fit: &fit,
            heldout: None,
            baselines: &wrong,
            baseline_scores: &[],
        }],
    )
    .unwrap_err();
    assert!(refused.to_string().contains("other views"), "{refused}");
    let json = ev.metrics_json();
    assert!(
        json["cases"][0]["volume"]["mean"]["psnr"]
            .as_f64()
            .unwrap()
            .is_finite()
    );
}

trait RegionCount {
    fn region_count(&self) -> usize;
}
impl RegionCount for CaseMetrics {
    fn region_count(&self) -> usize {
        self.volume.region_psnr.len()
    }
}

#[test]
fn paper_model_trains_and_finetunes() {
    let set = training_set(16);
    let cfg = TrainConfig {
        iterations: 40,
        report_every: 20,
        paper: PaperConfig {
            width: 32,
            samples_per_ray: 16,
            ..PaperConfig::default()
        },
        ..TrainConfig::quick(ModelKind::Paper)
    };
    let mut reports = vec![];
    let model = train(&cfg, &set, None, &mut |p| reports.push(*p)).unwrap();
    assert!(reports[1].loss < reports[0].loss, "{reports:?}");
    let (held, truth) = common::sequence("held", 16, 0.4, 0.06, &[0.0, 0.5, 1.0], 8, None);
    let ft = FinetuneConfig {
        iterations: 40,
        record_every: 20,
        ..FinetuneConfig::default()
    };
    let fit = finetune(&ft, &model, &held).unwrap();
    assert!(
        fit.progression.last().unwrap().psnr > fit.progression[0].psnr,
        "{:?}",
        fit.progression
    );
    let cfg = EvaluateConfig {
        max_views: 2,
        ..EvaluateConfig::default()
    };
    let ev = evaluate_one(&cfg, &model, &held, &truth, &fit, &[]);
    assert_eq!(ev.metrics.model, ModelKind::Paper);
    // The bytes name their model: they load back as a paper model, bit for bit.
    let bytes = model.to_bytes().unwrap();
    let back = TrainedModel::from_bytes(&bytes).unwrap();
    assert_eq!(back.kind(), ModelKind::Paper);
    assert_eq!(back.layout_json()["model"], "paper");
    assert_eq!(
        back.layout::<paper::PaperLayout>().unwrap().config.width,
        32
    );
    assert!(back.layout::<physics::PhysicsLayout>().is_none());
    assert_eq!(back.to_bytes().unwrap(), bytes);
    assert!(ev.metrics.cases[0].volume.mean.psnr.is_finite());
}

#[test]
fn training_is_deterministic_and_models_round_trip_through_bytes() {
    let set = training_set(12);
    let cfg = TrainConfig {
        iterations: 20,
        ..TrainConfig::quick(ModelKind::Default)
    };
    let a = train(&cfg, &set, None, &mut quiet)
        .unwrap()
        .to_bytes()
        .unwrap();
    let b = train(&cfg, &set, None, &mut quiet)
        .unwrap()
        .to_bytes()
        .unwrap();
    assert_eq!(a, b, "same seed, same bytes");
    let other = TrainConfig {
        seed: 1,
        ..cfg.clone()
    };
    assert_ne!(
        train(&other, &set, None, &mut quiet)
            .unwrap()
            .to_bytes()
            .unwrap(),
        a
    );
    let m = TrainedModel::from_bytes(&a).unwrap();
    assert_eq!(m.kind(), ModelKind::Default);
    assert_eq!(m.layout_json()["model"], "default");
    assert!(m.layout::<physics::PhysicsLayout>().is_some());
    assert_eq!(m.iteration, 20);
    assert_eq!(m.sequence_ids, vec!["s0", "s1"]);
    assert_eq!(m.to_bytes().unwrap(), a);
    assert!(matches!(
        TrainedModel::from_bytes(&a[..a.len() / 2]),
        Err(FieldError::Checkpoint(_))
    ));
    assert!(matches!(
        TrainedModel::from_bytes(b"nonsense"),
        Err(FieldError::Checkpoint(_))
    ));
}

#[test]
fn interrupted_training_resumes_to_the_same_result() {
    let set = training_set(12);
    let dir = std::env::temp_dir().join(format!("sdt-field-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let full_cfg = TrainConfig {
        iterations: 30,
        checkpoint_every: 10,
        ..TrainConfig::quick(ModelKind::Default)
    };
    let full_cfg = TrainConfig {
        report_every: 10,
        ..full_cfg
    };
    let full = train(&full_cfg, &set, None, &mut quiet)
        .unwrap()
        .to_bytes()
        .unwrap();
    // "Crash" after 20 iterations: a run that stops there leaves its checkpoint behind.
    let mut seen = vec![];
    let mut stop_at_20 = |p: &TrainProgress| {
        seen.push(p.iteration);
        if p.iteration == 20 {
            panic!("simulated crash");
        }
    };
    let crashed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        train(&full_cfg, &set, Some(&dir), &mut stop_at_20)
    }));
    assert!(crashed.is_err());
    assert!(dir.join("checkpoint.sdtf").exists());
    let mut first = None;
    let resumed = train(&full_cfg, &set, Some(&dir), &mut |p| {
        first.get_or_insert(p.iteration);
    })
    .unwrap();
    // The checkpoint at 10 was the last written before the crash at 20 (reports come first).
    assert_eq!(first, Some(20));
    assert_eq!(
        resumed.to_bytes().unwrap(),
        full,
        "resumed run = uninterrupted run, bit for bit"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_non_finite_loss_stops_with_a_clear_error_and_keeps_the_checkpoint() {
    let mut set = training_set(12);
    let dir = std::env::temp_dir().join(format!("sdt-field-nan-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = TrainConfig {
        iterations: 10,
        checkpoint_every: 5,
        // A constant rate: the overflowing data below then blow the loss up within the first
        // 5 iterations, before a checkpoint of the poisoned run is due.
        lr_decay: 1.0,
        ..TrainConfig::quick(ModelKind::Default)
    };
    train(&cfg, &set, Some(&dir), &mut quiet).unwrap();
    let good = std::fs::read(dir.join("checkpoint.sdtf")).unwrap();
    // Finite data so large that the rendered projections overflow f32: the loss is not finite.
    set.sequences[0].projections.fill(3.0e38);
    let cfg2 = TrainConfig {
        iterations: 20,
        ..cfg
    };
    let err = train(&cfg2, &set, Some(&dir), &mut quiet).unwrap_err();
    assert!(matches!(err, FieldError::NonFiniteLoss { .. }), "{err}");
    assert!(err.to_string().contains("not finite"), "{err}");
    assert_eq!(
        std::fs::read(dir.join("checkpoint.sdtf")).unwrap(),
        good,
        "the last good checkpoint is kept"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_configuration_names_the_key() {
    let set = training_set(12);
    let cfg = TrainConfig {
        physics: PhysicsConfig {
            residual_stride: 99,
            ..PhysicsConfig::default()
        },
        ..TrainConfig::default()
    };
    match train(&cfg, &set, None, &mut quiet) {
        Err(FieldError::Param(e)) => {
            assert_eq!(e.parameter, "physics.residual_stride");
            assert_eq!(e.value, "99");
        }
        other => panic!("{other:?}"),
    }
    let unknown = serde_json::from_str::<TrainConfig>(r#"{"iteratons": 3}"#);
    assert!(unknown.unwrap_err().to_string().contains("unknown field"));
    let mut bad = set.clone();
    bad.sequences[1].usable.fill(false);
    assert!(matches!(
        train(&TrainConfig::default(), &bad, None, &mut quiet),
        Err(FieldError::Data(_))
    ));
}

#[test]
fn a_symmetric_sequence_fitted_from_one_view_stays_symmetric() {
    // One direction cannot place anything along its rays: by default the residual is not fitted
    // from a single view, so a held-out view at 90° is as good as the fitted 0° one. A weak
    // residual penalty (1e-3, the default before 3) shows what a residual forced onto one view
    // does.
    let set = training_set(16);
    let mut cfg = TrainConfig {
        iterations: 60,
        report_every: 60,
        ..TrainConfig::quick(ModelKind::Default)
    };
    cfg.physics.residual_weight = 1e-3;
    let model = train(&cfg, &set, None, &mut quiet).unwrap();
    let (held, truth) = common::sequence("held", 16, 0.4, 0.06, &[0.0, 0.5, 1.0], 8, None);
    let ecfg = two_angles();
    let angular = |residual: ResidualMode| {
        let ft = FinetuneConfig {
            iterations: 150,
            residual,
            ..FinetuneConfig::default()
        };
        assert_eq!(
            fits_residual(residual, &held, &[vec![0], vec![0, 4]]),
            residual == ResidualMode::Fit
        );
        let fit = finetune(&ft, &model, &held).unwrap();
        let ev = evaluate_one(&ecfg, &model, &held, &truth, &fit, &[]);
        let a = &ev.metrics.cases[0].angular;
        assert!(a[0].fitted && !a[1].fitted);
        (a[0].scores.psnr, a[1].scores.psnr)
    };
    let (p0, p90) = angular(ResidualMode::Auto);
    assert!(p90 > p0 - 1.0, "0°: {p0:.1} dB, 90°: {p90:.1} dB");
    assert_eq!(angular(ResidualMode::Freeze), (p0, p90));
    // Fitting the residual to the one view overfits it: the 90° view falls behind.
    let (f0, f90) = angular(ResidualMode::Fit);
    eprintln!("auto: 0° {p0:.1} dB, 90° {p90:.1} dB; fit: 0° {f0:.1} dB, 90° {f90:.1} dB");
    assert!(
        f90 < f0 - 1.0 && p90 > f90,
        "fit: 0° {f0:.1} dB, 90° {f90:.1} dB"
    );
}

#[test]
fn a_profile_correction_matches_the_views_stays_symmetric_and_is_evaluated_as_fitted() {
    // A model trained 40 iterations cannot reproduce a new sequence; a fit from one view that
    // may also correct the profile (an axisymmetric grid, penalised) matches that view more
    // closely, stays symmetric (a 90° view it never saw improves as much), and `evaluate`
    // renders the stored correction (its fitted view scores as the fit's last record does).
    // The volume is not asserted: at 16³ the data are voxel projections of a voxelised
    // cylinder and the fit's operator is the exact Abel transform of the profile, so matching
    // the views more closely also fits their difference (volume 26.7 → 26.0 dB here).
    let model = default_model(40);
    let (held, truth) = common::sequence("held", 16, 0.4, 0.06, &[0.0, 0.5, 1.0], 8, None);
    let run = |profile_weight: f64| {
        let ft = FinetuneConfig {
            iterations: 120,
            profile_weight,
            ..FinetuneConfig::default()
        };
        fit_two_angles(&model, &held, &truth, &ft)
    };
    let (f_off, e_off, h_off, v_off) = run(0.0);
    let (f_on, e_on, h_on, v_on) = run(1e-4);
    eprintln!(
        "fitted view {f_off:.2} → {f_on:.2} dB (evaluated {e_off:.2} → {e_on:.2}), \
         90° {h_off:.2} → {h_on:.2} dB, volume {v_off:.2} → {v_on:.2} dB"
    );
    assert!(f_on > f_off + 3.0, "fitted view {f_off:.2} → {f_on:.2} dB");
    assert!(e_on > e_off + 3.0, "evaluated {e_off:.2} → {e_on:.2} dB");
    assert!(
        (e_on - f_on).abs() < 1.0,
        "evaluated {e_on:.2}, fitted {f_on:.2} dB"
    );
    assert!(h_on > h_off + 3.0, "90° view {h_off:.2} → {h_on:.2} dB");
}

#[test]
fn a_fit_started_at_the_abel_inversion_starts_at_its_volume() {
    // With `profile_start = "abel"` the profile correction starts as the Abel inversion of the
    // fitted views minus the profile the trained model makes, so a fit that barely moves (one
    // step at a rate of 1e-9) renders the Abel baseline's volume, frame by frame; from zero it
    // renders the model's own, another volume.
    let model = default_model(40);
    let (held, truth) = common::sequence("held", 16, 0.4, 0.06, &[0.0, 0.5, 1.0], 8, None);
    let ecfg = two_angles();
    let abel = BaselineConfig {
        methods: vec![Baseline::Abel],
        ..BaselineConfig::default()
    };
    for num_views in [1, 4] {
        let run = |profile_start: ProfileStart| {
            let ft = FinetuneConfig {
                iterations: 1,
                num_views,
                lr: 1e-9,
                profile_rate: 1e-9,
                profile_start,
                ..FinetuneConfig::default()
            };
            let fit = finetune(&ft, &model, &held).unwrap();
            let baselines = reconstruct_baselines(&abel, &held, &fit.views).unwrap();
            let ev = evaluate_one(&ecfg, &model, &held, &truth, &fit, &baselines);
            let c = ev.metrics.cases[0].clone();
            let b = c.baselines[0].volume.clone();
            (c.volume, b)
        };
        let (field, abel_scores) = run(ProfileStart::Abel);
        let (zero, _) = run(ProfileStart::Zero);
        eprintln!(
            "{num_views} views: Abel {:.2} dB, started at Abel {:.2}, at zero {:.2}",
            abel_scores.mean.psnr, field.mean.psnr, zero.mean.psnr
        );
        for (t, (f, a)) in field
            .psnr_per_frame
            .iter()
            .zip(&abel_scores.psnr_per_frame)
            .enumerate()
        {
            assert!(
                (f - a).abs() < 0.05,
                "{num_views} views, frame {t}: {f:.3} against {a:.3}"
            );
        }
        let apart = zero
            .psnr_per_frame
            .iter()
            .zip(&abel_scores.psnr_per_frame)
            .map(|(z, a)| (z - a).abs())
            .fold(0.0, f64::max);
        assert!(
            apart > 0.3,
            "{num_views} views: from zero {:?}, Abel {:?}",
            zero.psnr_per_frame,
            abel_scores.psnr_per_frame
        );
    }
    // Without a profile correction there is nothing to start: an error that names both keys.
    let err = FinetuneConfig {
        profile_start: ProfileStart::Abel,
        profile_weight: 0.0,
        ..FinetuneConfig::default()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("profile_start") && err.contains("profile_weight"),
        "{err}"
    );
}

#[test]
fn a_fit_that_ends_with_the_profile_solve_matches_its_views_and_stays_symmetric() {
    // `profile_solve` adds, after the last iteration, the Abel inversion of the fitted views'
    // residual (ridge / views) to the profile correction. A 40-iteration model's fit leaves a
    // misfit that a weak ridge takes out of the fitted views; a 90° view that no fit saw
    // improves with them (the correction is axisymmetric); a huge ridge changes nothing; and
    // the fit's last record is the solved state, as `evaluate` renders it.
    let model = default_model(40);
    let (held, truth) = common::sequence("held", 16, 0.4, 0.06, &[0.0, 0.5, 1.0], 8, None);
    let run = |profile_solve: f64| {
        let ft = FinetuneConfig {
            iterations: 30,
            profile_solve,
            ..FinetuneConfig::default()
        };
        let (last, fitted, unseen, _) = fit_two_angles(&model, &held, &truth, &ft);
        (last, fitted, unseen)
    };
    let (l_off, f_off, h_off) = run(0.0);
    let (l_on, f_on, h_on) = run(1e-6);
    let (l_big, f_big, _) = run(1e6);
    eprintln!(
        "fitted view {f_off:.2} → {f_on:.2} dB (ridge 1e6: {f_big:.2}), 90° {h_off:.2} → \
         {h_on:.2} dB, last record {l_off:.2} → {l_on:.2}"
    );
    assert!(f_on > f_off + 3.0, "fitted view {f_off:.2} → {f_on:.2} dB");
    assert!(h_on > h_off + 3.0, "90° view {h_off:.2} → {h_on:.2} dB");
    assert!(
        (f_big - f_off).abs() < 0.05,
        "{f_big:.3} against {f_off:.3}"
    );
    assert!(
        (l_big - l_off).abs() < 0.05,
        "{l_big:.3} against {l_off:.3}"
    );
    assert!(
        l_on > l_off + 3.0 && (l_on - f_on).abs() < 1.0,
        "{l_on:.2}, {f_on:.2}"
    );
    // Without a profile correction (`profile_weight = 0`) there is nothing to solve for: the
    // default solve leaves that fit as it was, to the bit.
    let bare = |profile_solve: f64| {
        let ft = FinetuneConfig {
            iterations: 10,
            profile_weight: 0.0,
            profile_solve,
            ..FinetuneConfig::default()
        };
        ft.validate().unwrap();
        let fit = finetune(&ft, &model, &held).unwrap();
        fit.progression.last().unwrap().psnr
    };
    assert_eq!(
        bare(0.0).to_bits(),
        bare(sdt_field::FINETUNE_PROFILE_SOLVE).to_bits()
    );
}

#[test]
fn a_fit_that_ends_with_the_residual_solve_matches_its_views_and_its_volume_improves() {
    // `residual_solve` adds, after the last iteration, the ridge least-squares solution of the
    // fitted views' residual on the residual's own grid. A sequence with an off-axis sphere
    // (what the axisymmetric profile cannot draw), fitted from two directions (0°, 90° and
    // their mirrors) for a few iterations: a weak ridge takes most of the misfit out of the
    // fitted views, the volume (noise-free data) gets closer to the truth, a huge ridge changes
    // nothing, and a one-view fit (no residual) is the same to the bit.
    let model = default_model(40);
    let (held, truth) = held_sphere();
    let eval = EvaluateConfig {
        angles_deg: vec![0.0, 45.0],
        figures: false,
        ..EvaluateConfig::default()
    };
    let run = |num_views: usize, residual_solve: f64| {
        let ft = FinetuneConfig {
            iterations: 20,
            num_views,
            residual_solve,
            ..FinetuneConfig::default()
        };
        ft.validate().unwrap();
        let fit = finetune(&ft, &model, &held).unwrap();
        let ev = evaluate_one(&eval, &model, &held, &truth, &fit, &[]);
        let c = &ev.metrics.cases[0];
        let last = fit.progression.last().unwrap().psnr;
        (
            last,
            c.angular[1].scores.psnr,
            c.volume.mean.psnr,
            fit.latents,
        )
    };
    let (l_off, u_off, v_off, _) = run(4, 0.0);
    let (l_on, u_on, v_on, _) = run(4, 1e-4);
    let (l_big, _, v_big, _) = run(4, 1e6);
    eprintln!(
        "fitted views {l_off:.2} → {l_on:.2} dB (ridge 1e6: {l_big:.2}), 45° {u_off:.2} → \
         {u_on:.2} dB, volume {v_off:.2} → {v_on:.2} dB (ridge 1e6: {v_big:.2})"
    );
    assert!(l_on > l_off + 3.0, "fitted views {l_off:.2} → {l_on:.2} dB");
    assert!(v_on > v_off, "volume {v_off:.3} → {v_on:.3} dB");
    assert!(
        (l_big - l_off).abs() < 0.05,
        "{l_big:.3} against {l_off:.3}"
    );
    assert!(
        (v_big - v_off).abs() < 0.05,
        "{v_big:.3} against {v_off:.3}"
    );
    let (_, _, _, one_off) = run(1, 0.0);
    let (_, _, _, one_on) = run(1, 1.0);
    assert_eq!(
        one_off, one_on,
        "a one-view fit has no residual to solve for"
    );
    // Negative or non-finite ridges are refused, naming the key.
    for bad in [-1.0, f64::NAN] {
        let err = FinetuneConfig {
            residual_solve: bad,
            ..FinetuneConfig::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(err.contains("residual_solve"), "{err}");
    }
}

#[test]
fn the_discrepancy_principle_keeps_the_residual_solve_out_of_the_noise() {
    // The off-axis sphere sequence with Gaussian noise of σ = 0.1 on its line integrals, the
    // sequence told its noise, fitted from two directions with a weak floor ridge. A fixed
    // ridge fits part of the fitted views' noise (their misfit under σ²); the discrepancy
    // principle leaves them at least the noise's misfit, and the volume closer to the truth.
    // Told nothing of the noise, the fit is the fixed ridge's to the bit.
    use rand::{RngExt, SeedableRng};
    let model = default_model(40);
    let (clean, truth) = held_sphere();
    let sigma = 0.1f64;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut noisy = clean.clone();
    noisy.projections.mapv_inplace(|p| {
        let (u, v) = (1.0 - rng.random::<f64>(), rng.random::<f64>());
        p + (sigma * (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()) as f32
    });
    let unknown = noisy.clone();
    noisy.noise = Noise {
        model: sdt_xray::NoiseModel::Gaussian { sigma },
        output: sdt_xray::Output::LineIntegral,
    };
    let eval = EvaluateConfig {
        angles_deg: vec![0.0],
        figures: false,
        ..EvaluateConfig::default()
    };
    // The rule's own misfits are checked under the default prior; the fitted views' misfit
    // (after the least squares over the residual's time nodes) and the volume under the plain
    // smooth prior (version 13's), on which the thresholds were set, and the volume again under
    // the default.
    let plain = sdt_field::ResidualPrior {
        uniform: 1.0,
        relative: 0.0,
        gradient: 0.0,
        displacement: 0.0,
        shared_uniform: 0.0,
        shared_relative: 0.0,
        shared_displacement: 0.0,
        ..sdt_field::ResidualPrior::default()
    };
    assert!(plain.is_plain());
    // Version 14's prior: each frame's own terms, a ridge per frame.
    let own = sdt_field::ResidualPrior {
        relative: 1.0,
        ..plain
    };
    // The profile solve at its fixed ridge (version 15's), so that only the residual solve's
    // rule differs from run to run.
    let run_full = |seq: &Sequence,
                    discrepancy: f64,
                    prior: sdt_field::ResidualPrior,
                    profile_discrepancy: f64| {
        let ft = FinetuneConfig {
            iterations: 20,
            num_views: 4,
            residual_solve: 1e-3,
            residual_solve_discrepancy: discrepancy,
            residual_solve_prior: prior,
            profile_solve_discrepancy: profile_discrepancy,
            ..FinetuneConfig::default()
        };
        ft.validate().unwrap();
        let fit = finetune(&ft, &model, seq).unwrap();
        let ev = evaluate_one(&eval, &model, seq, &truth, &fit, &[]);
        let last = fit.progression.last().unwrap();
        // The fitted views' mean squared misfit, from their PSNR against the data's peak.
        let mse = fit.peak * fit.peak * 10f64.powf(-last.psnr / 10.0);
        (
            mse,
            ev.metrics.cases[0].volume.mean.psnr,
            fit.latents,
            fit.residual_solve,
        )
    };
    let run_with = |seq: &Sequence, discrepancy: f64, prior: sdt_field::ResidualPrior| {
        run_full(seq, discrepancy, prior, 0.0)
    };
    let run = |seq: &Sequence, discrepancy: f64| run_with(seq, discrepancy, plain);
    let (mse_fixed, vol_fixed, fixed, _) = run(&noisy, 0.0);
    let (mse_rule, vol_rule, _, _) = run(&noisy, 1.0);
    let (_, _, told_nothing, _) = run(&unknown, 1.0);
    let (_, vol_fixed_own, _, _) = run_with(&noisy, 0.0, own);
    let (_, vol_rule_own, _, solves) = run_with(&noisy, 1.0, own);
    assert!(
        vol_rule_own > vol_fixed_own,
        "version 14's prior: volume {vol_fixed_own:.3} → {vol_rule_own:.3} dB"
    );
    // The default prior's shared terms: one solve for all the frames, so one ridge and one
    // count of products for all of them, chosen on their pixels together: the frames' mean
    // misfit after it at the goal or over it (or at the strongest ridge), and the volume
    // better than at the fixed ridge.
    let prior = sdt_field::ResidualPrior::default();
    assert!(prior.has_shared());
    let (_, vol_fixed_default, _, _) = run_with(&noisy, 0.0, prior);
    let (_, vol_rule_default, _, joint) = run_with(&noisy, 1.0, prior);
    assert!(
        vol_rule_default > vol_fixed_default,
        "default prior: volume {vol_fixed_default:.3} → {vol_rule_default:.3} dB"
    );
    assert_eq!(joint.len(), 3, "{joint:?}");
    assert!(
        joint
            .iter()
            .all(|s| s.ridge == joint[0].ridge && s.products == joint[0].products),
        "{joint:?}"
    );
    let mean = |f: fn(&sdt_field::FrameSolve) -> Option<f64>| {
        joint.iter().map(|s| f(s).unwrap()).sum::<f64>() / joint.len() as f64
    };
    let (before, after) = (mean(|s| s.misfit_before), mean(|s| s.misfit_after));
    match joint[0].ridge {
        None => assert!(before < 1.0 && after == before, "{joint:?}"),
        Some(r) => assert!(
            before >= 1.0 && (after >= 1.0 || (r - 1e-3 * 4096.0).abs() < 1e-9),
            "{joint:?}"
        ),
    }
    // The fit records, per fitted frame, the ridge it took and the misfits on either side of
    // the goal: a frame under it before gets no solve, one over it a solve that leaves it (or
    // the strongest ridge).
    assert_eq!(solves.len(), 3, "{solves:?}");
    for s in &solves {
        let (before, after) = (s.misfit_before.unwrap(), s.misfit_after.unwrap());
        // Its cost: no products without a solve, at most the solver's 200 with one.
        let products = s.products.unwrap();
        assert_eq!(s.ridge.is_none(), products == 0, "{s:?}");
        assert!(products <= 200, "{s:?}");
        match s.ridge {
            None => assert!(before < 1.0 && after == before, "{s:?}"),
            // The strongest ridge tried (the floor · 2¹²) may leave less.
            Some(r) => assert!(
                before >= 1.0 && (after >= 1.0 || (r - 1e-3 * 4096.0).abs() < 1e-9),
                "{s:?}"
            ),
        }
    }
    eprintln!(
        "fitted views' misfit {:.3} (fixed) and {:.3} (discrepancy) of σ²; volume {vol_fixed:.2} → \
         {vol_rule:.2} dB",
        mse_fixed / sigma / sigma,
        mse_rule / sigma / sigma
    );
    assert!(
        mse_fixed < 0.93 * sigma * sigma,
        "the weak ridge fits the noise: {mse_fixed}"
    );
    assert!(
        mse_rule > 0.95 * sigma * sigma,
        "{mse_rule} against σ² {}",
        sigma * sigma
    );
    assert!(
        vol_rule > vol_fixed,
        "volume {vol_fixed:.3} → {vol_rule:.3} dB"
    );
    assert_eq!(fixed, told_nothing, "no known noise, no discrepancy rule");
    // Nor the profile solve's (the default's goal): the fixed profile ridge to the bit.
    let default_goal = FinetuneConfig::default().profile_solve_discrepancy;
    assert!(default_goal > 0.0);
    let (_, _, profile_told_nothing, _) = run_full(&unknown, 1.0, plain, default_goal);
    assert_eq!(
        profile_told_nothing, told_nothing,
        "no known noise, no profile discrepancy rule"
    );
    let err = FinetuneConfig {
        residual_solve_discrepancy: -1.0,
        ..FinetuneConfig::default()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(err.contains("residual_solve_discrepancy"), "{err}");
    // A prior of no terms, or a negative weight, is refused by name.
    let prior = |p: sdt_field::ResidualPrior| {
        FinetuneConfig {
            residual_solve_prior: p,
            ..FinetuneConfig::default()
        }
        .validate()
        .unwrap_err()
        .to_string()
    };
    let none = prior(sdt_field::ResidualPrior {
        uniform: 0.0,
        relative: 0.0,
        gradient: 0.0,
        displacement: 0.0,
        displacement_smoothing: 0.15,
        shared_uniform: 0.0,
        shared_relative: 0.0,
        shared_displacement: 0.0,
    });
    assert!(
        none.contains("residual_solve_prior") && none.contains("at least one"),
        "{none}"
    );
    let negative = prior(sdt_field::ResidualPrior {
        displacement: -1.0,
        ..sdt_field::ResidualPrior::default()
    });
    assert!(
        negative.contains("residual_solve_prior.displacement"),
        "{negative}"
    );
    let shared = prior(sdt_field::ResidualPrior {
        shared_relative: -1.0,
        ..sdt_field::ResidualPrior::default()
    });
    assert!(
        shared.contains("residual_solve_prior.shared_relative"),
        "{shared}"
    );
}

#[test]
fn a_fit_that_draws_every_frame_is_the_same_whatever_its_seed() {
    // Six fitted frames: the training batch (4) draws some of them, so the seed chooses which
    // and the fit depends on it; `batch = 6` draws every frame every iteration.
    let model = default_model(20);
    let times = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];
    let (held, _) = common::sequence("held", 16, 0.4, 0.06, &times, 8, None);
    let fit = |batch: usize, seed: u64| {
        let ft = FinetuneConfig {
            iterations: 8,
            num_views: 4,
            batch,
            seed,
            ..FinetuneConfig::default()
        };
        finetune(&ft, &model, &held).unwrap().latents
    };
    assert_eq!(fit(6, 1), fit(6, 2));
    assert_eq!(fit(100, 1), fit(6, 2));
    assert_ne!(fit(0, 1), fit(0, 2));
    let err = FinetuneConfig {
        batch: 5000,
        ..FinetuneConfig::default()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(err.contains("batch") && err.contains("4096"), "{err}");
}

#[test]
fn a_dense_sphere_is_found_from_four_views_and_sharpens_its_region() {
    // A held-out sequence with a dense sphere, fitted from 4 directions (0°, 45°, 90°, 135°) by
    // a model trained on symmetric sequences: detection places an inclusion at the sphere, and
    // the region around it is reconstructed better than by the same model without inclusions.
    let set = training_set(16);
    let centre = [0.3, 0.2, 1.2];
    let (held, truth) = common::sequence("held", 16, 0.4, 0.06, &[0.0, 0.5, 1.0], 8, Some(centre));
    let (sym, _) = common::sequence("sym", 16, 0.4, 0.06, &[0.0, 0.5, 1.0], 8, None);
    let ecfg = EvaluateConfig {
        figures: false,
        ..EvaluateConfig::default()
    };
    let run = |inclusions: usize| {
        let cfg = TrainConfig {
            iterations: 60,
            report_every: 60,
            physics: PhysicsConfig {
                inclusions,
                ..PhysicsConfig::default()
            },
            ..TrainConfig::quick(ModelKind::Default)
        };
        let model = train(&cfg, &set, None, &mut quiet).unwrap();
        let ft = FinetuneConfig {
            iterations: 200,
            num_views: 4,
            ..FinetuneConfig::default()
        };
        let fit = finetune(&ft, &model, &held).unwrap();
        // Symmetric sequences get none: not the training sequences, nor a symmetric held-out
        // one fitted the same way.
        for s in &set.sequences {
            let own = training_latents(&model, s).unwrap();
            assert!(fitted_inclusions(&model, &own).unwrap().is_empty());
        }
        let symmetric = finetune(&ft, &model, &sym).unwrap();
        assert!(fitted_inclusions(&model, &symmetric).unwrap().is_empty());
        let ev = evaluate_one(&ecfg, &model, &held, &truth, &fit, &[]);
        let c = ev.metrics.cases[0].clone();
        assert_eq!(
            c.inclusions.len(),
            fitted_inclusions(&model, &fit).unwrap().len()
        );
        c
    };
    let with = run(1);
    let without = run(0);
    assert!(without.inclusions.is_empty());
    assert_eq!(with.inclusions.len(), 1, "{:?}", with.inclusions);
    let inc = &with.inclusions[0];
    let dx = held.grid.dx;
    assert!(
        inc.centre_error < dx,
        "centre {:?} is {:.3} from the sphere's (voxel {dx})",
        inc.inclusion.centre,
        inc.centre_error
    );
    assert!(
        inc.radius_error.abs() < dx,
        "radius error {}",
        inc.radius_error
    );
    let (rw, ro) = (with.volume.region_psnr[0], without.volume.region_psnr[0]);
    eprintln!("region: {rw:.1} dB with the inclusion, {ro:.1} dB without");
    assert!(
        rw > ro + 3.0,
        "region {rw:.1} dB vs {ro:.1} dB without inclusions"
    );
}

#[test]
fn a_training_sequence_is_refined_from_its_own_codes() {
    // Two symmetric training sequences and one with a dense sphere, 4 training views each.
    let times = [0.0, 0.5, 1.0];
    let centre = [0.3, 0.2, 1.2];
    let (sphere, truth) = common::sequence("sphere", 16, 0.4, 0.06, &times, 8, Some(centre));
    let sphere = common::restrict(sphere, 4);
    let mut set = training_set(16);
    set.sequences.push(sphere.clone());
    let cfg = TrainConfig {
        iterations: 60,
        report_every: 60,
        ..TrainConfig::quick(ModelKind::Default)
    };
    let model = train(&cfg, &set, None, &mut quiet).unwrap();
    let ecfg = EvaluateConfig {
        figures: false,
        ..EvaluateConfig::default()
    };
    let refine = FinetuneConfig {
        iterations: 60,
        record_every: 20,
        num_views: 4,
        sequences: FitSequences::Training,
        ..FinetuneConfig::default()
    };
    let as_new = FinetuneConfig {
        sequences: FitSequences::Test,
        ..refine.clone()
    };
    // The start: a fit that barely moves (1 step at 1e-9, the profile correction's own rate
    // too, and no closing solves) from a training sequence's own codes renders the
    // trained codes' volumes; from the mean a new sequence starts from, it does not.
    let still = |c: &FinetuneConfig| {
        let f = finetune(
            &FinetuneConfig {
                iterations: 1,
                lr: 1e-9,
                profile_rate: 1e-9,
                profile_solve: 0.0,
                residual_solve: 0.0,
                ..c.clone()
            },
            &model,
            &sphere,
        )
        .unwrap();
        evaluate_one(&ecfg, &model, &sphere, &truth, &f, &[]).outputs[0]
            .volumes
            .clone()
    };
    let own = training_latents(&model, &sphere).unwrap();
    let trained = evaluate_one(&ecfg, &model, &sphere, &truth, &own, &[]).outputs[0]
        .volumes
        .clone();
    let gap = |v: &ndarray::Array4<f32>| {
        v.iter()
            .zip(trained.iter())
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()))
    };
    let (d_own, d_mean) = (gap(&still(&refine)), gap(&still(&as_new)));
    assert!(
        d_own < 1e-4 * d_mean.max(1e-3),
        "refinement start {d_own} from the trained volumes, mean start {d_mean}"
    );
    // The refinement fits its views better than training left them, and better than a fit of
    // the same length from the mean.
    let refined = finetune(&refine, &model, &sphere).unwrap();
    let fresh = finetune(&as_new, &model, &sphere).unwrap();
    let (first, last) = (
        refined.progression[0].psnr,
        refined.progression.last().unwrap().psnr,
    );
    assert!(last > first + 0.5, "{:?}", refined.progression);
    assert!(
        first > fresh.progression[0].psnr,
        "own codes fit better than the mean"
    );
    assert!(last > fresh.progression.last().unwrap().psnr);
    // The inclusion training placed is kept (detection fills only the slots still off), and
    // it stays where training put it, near the sphere.
    let placed = fitted_inclusions(&model, &own).unwrap();
    let kept = fitted_inclusions(&model, &refined).unwrap();
    assert_eq!(placed.len(), 1, "training placed the sphere's inclusion");
    assert_eq!(kept.len(), 1);
    let moved = (0..3)
        .map(|i| (placed[0].centre[i] - kept[0].centre[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(moved < sphere.grid.dx, "the inclusion moved {moved}");
    // Only a training sequence of this model can be refined.
    let (other, _) = common::sequence("other", 16, 0.4, 0.06, &times, 8, None);
    let err = finetune(&refine, &model, &other).unwrap_err().to_string();
    assert!(err.contains("not a training sequence"), "{err}");
}

/// Row-sparse training steps a batch's rows with burn's Adam arithmetic, each row counting its
/// own steps: when every batch holds every frame (so every row is stepped every iteration) it
/// is dense training, and with batches of one frame it is not.
#[test]
fn row_sparse_training_with_every_frame_in_every_batch_is_dense_training() {
    let set = training_set(12);
    let losses = |updates: LatentUpdates, frames_per_batch: usize| {
        let cfg = TrainConfig {
            iterations: 12,
            report_every: 1,
            physics: PhysicsConfig {
                latent_updates: updates,
                frames_per_batch,
                ..PhysicsConfig::default()
            },
            ..TrainConfig::quick(ModelKind::Default)
        };
        let mut out = vec![];
        train(&cfg, &set, None, &mut |p| out.push(p.loss)).unwrap();
        out
    };
    let (dense, sparse) = (
        losses(LatentUpdates::All, 64),
        losses(LatentUpdates::Batch, 64),
    );
    assert_eq!(dense.len(), 12);
    for (it, (d, s)) in dense.iter().zip(&sparse).enumerate() {
        assert!(
            (d - s).abs() <= 1e-5 * d.abs(),
            "iteration {it}: dense {d}, row-sparse {s}"
        );
    }
    let (dense, sparse) = (
        losses(LatentUpdates::All, 1),
        losses(LatentUpdates::Batch, 1),
    );
    let first = dense.iter().zip(&sparse).position(|(d, s)| d != s);
    // The first batch is the same; the next one sees a row the sparse run has not stepped.
    assert!(
        matches!(first, Some(i) if i >= 1),
        "dense {dense:?}, sparse {sparse:?}"
    );
}

/// On the relative axis, frames at the same stage of sequences with different time scales share
/// a node; on the absolute axis each time has its own.
#[test]
fn relative_time_puts_the_same_stage_of_every_sequence_on_one_node() {
    let seq = |id: &str, times: &[f64]| {
        common::restrict(common::sequence(id, 12, 0.4, 0.05, times, 8, None).0, 4)
    };
    let set = TrainingSet {
        sequences: vec![seq("slow", &[0.0, 0.5, 1.0]), seq("fast", &[0.0, 0.1, 0.2])],
    };
    let axis = |time_axis: TimeAxisKind| {
        let cfg = TrainConfig {
            iterations: 1,
            physics: PhysicsConfig {
                time_axis,
                ..PhysicsConfig::default()
            },
            ..TrainConfig::quick(ModelKind::Default)
        };
        let m = train(&cfg, &set, None, &mut quiet).unwrap();
        m.layout::<physics::PhysicsLayout>().unwrap().time
    };
    let rel = axis(TimeAxisKind::Relative);
    assert!(rel.relative);
    assert_eq!((rel.nodes, rel.t_min, rel.t_max), (3, 0.0, 1.0));
    // The middle frame of either sequence sits on the middle node.
    for times in [[0.0, 0.5, 1.0], [0.0, 0.1, 0.2]] {
        assert_eq!(rel.weights(rel.key(&times, 1)), (1, 2, 0.0));
    }
    let abs = axis(TimeAxisKind::Absolute);
    assert!(!abs.relative);
    // 0, 0.1, 0.2, 0.5, 1: five distinct times.
    assert_eq!((abs.nodes, abs.t_min, abs.t_max), (5, 0.0, 1.0));
    assert_eq!(abs.key(&[0.0, 0.1, 0.2], 1), 0.1);
}
