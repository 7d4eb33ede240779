//! Train → finetune → evaluate on tiny synthetic data.

mod common;

use sdt_field::*;

fn training_set(n: usize) -> TrainingSet {
    let times = [0.0, 0.5, 1.0];
    let seqs = [(0.3, 0.05), (0.5, 0.08)]
        .iter()
        .enumerate()
        .map(|(i, &(a, amp))| common::restrict(common::sequence(&format!("s{i}"), n, a, amp, &times, 8, None).0, 4))
        .collect();
    TrainingSet { sequences: seqs }
}

#[test]
fn physics_model_trains_and_finetunes() {
    let set = training_set(16);
    let cfg = TrainConfig { iterations: 60, report_every: 20, ..TrainConfig::quick(ModelKind::Default) };
    let mut reports = vec![];
    let t0 = std::time::Instant::now();
    let model = train(&cfg, &set, None, &mut |p| reports.push(*p)).unwrap();
    eprintln!("train {:.1}s {:?}", t0.elapsed().as_secs_f64(), reports.last());
    assert_eq!(reports.len(), 3);
    assert!(reports[2].psnr > reports[0].psnr, "{reports:?}");
    let (held, _) = common::sequence("held", 16, 0.4, 0.06, &[0.0, 0.5, 1.0], 8, None);
    let ft = FinetuneConfig { iterations: 60, record_every: 20, ..FinetuneConfig::default() };
    let t0 = std::time::Instant::now();
    let fit = finetune(&ft, &model, &held).unwrap();
    eprintln!("finetune {:.1}s {:?}", t0.elapsed().as_secs_f64(), fit.progression);
    let first = fit.progression.first().unwrap().psnr;
    let last = fit.progression.last().unwrap().psnr;
    assert!(last > first + 3.0, "{:?}", fit.progression);
}

#[test]
fn paper_model_trains_and_finetunes() {
    let set = training_set(16);
    let cfg = TrainConfig { iterations: 60, report_every: 20, ..TrainConfig::quick(ModelKind::Paper) };
    let mut reports = vec![];
    let t0 = std::time::Instant::now();
    let model = train(&cfg, &set, None, &mut |p| reports.push(*p)).unwrap();
    eprintln!("train {:.1}s {:?}", t0.elapsed().as_secs_f64(), reports);
    let (held, _) = common::sequence("held", 16, 0.4, 0.06, &[0.0, 0.5, 1.0], 8, None);
    let ft = FinetuneConfig { iterations: 40, record_every: 20, ..FinetuneConfig::default() };
    let t0 = std::time::Instant::now();
    let fit = finetune(&ft, &model, &held).unwrap();
    eprintln!("finetune {:.1}s {:?}", t0.elapsed().as_secs_f64(), fit.progression);
    assert!(fit.progression.last().unwrap().psnr > fit.progression[0].psnr, "{:?}", fit.progression);
}
