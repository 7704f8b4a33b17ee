//! PCL's unit tests: settings, pairs and masks, the loss, a short pre-training.

use super::*;
use gtpcl_data::transform::{Affine, Augmentation};

fn affine(shift: [f64; 2], turns: u8, zoom: f64) -> Affine {
    let aug = Augmentation { shift, quarter_turns: turns, zoom };
    gtpcl_data::transform::view_affine(224, 224, gtpcl_data::Framing::Resize, &[], &aug, 224)
}

#[test]
fn identical_views_pair_exactly_the_diagonal() {
    let a = affine([0.0, 0.0], 0, 1.0);
    let m = positives(&a, &a, 224, 0.4);
    let n = 28 * 28;
    for i in 0..n {
        for j in 0..n {
            assert_eq!(m[i * n + j], (i == j) as u8, "({i}, {j})");
        }
    }
}

#[test]
fn a_shift_by_one_cell_moves_the_positive() {
    let a = affine([0.0, 0.0], 0, 1.0);
    let b = affine([8.0, 0.0], 0, 1.0);
    let (ca, _) = cell_centres(&a, 224);
    let (cb, _) = cell_centres(&b, 224);
    // The shift moves content by 8 px in the view: find which way and check the mask.
    let dx = cb[0][0] - ca[0][0];
    assert!((dx.abs() - 8.0).abs() < 1e-9, "one cell in source pixels: {dx}");
    let m = positives(&a, &b, 224, 0.4);
    let n = 28 * 28;
    let (i, j) = if dx > 0.0 { (5 * 28 + 10, 5 * 28 + 9) } else { (5 * 28 + 9, 5 * 28 + 10) };
    assert_eq!(m[i * n + j], 1);
    assert_eq!(m[i * n + i], 0, "the same cell index is no longer positive");
    assert_eq!(m[i * n..(i + 1) * n].iter().map(|&v| v as usize).sum::<usize>(), 1);
}

#[test]
fn a_quarter_turn_maps_cells_by_the_rotation() {
    let a = affine([0.0, 0.0], 0, 1.0);
    let b = affine([0.0, 0.0], 1, 1.0);
    let m = positives(&a, &b, 224, 0.4);
    let n = 28 * 28;
    let (ca, _) = cell_centres(&a, 224);
    let (cb, _) = cell_centres(&b, 224);
    for i in [0usize, 27, 5 * 28 + 3, n - 1] {
        let js: Vec<usize> = (0..n).filter(|&j| m[i * n + j] == 1).collect();
        assert_eq!(js.len(), 1, "cell {i}");
        let (p, q) = (ca[i], cb[js[0]]);
        assert!((p[0] - q[0]).abs() < 1e-6 && (p[1] - q[1]).abs() < 1e-6, "same source point");
        assert_ne!(js[0], i, "the turn moves cell {i}");
    }
    // Zoomed-in view 2: each of its cells is half as big in the source, so several
    // of them fall within η of one view-1 cell.
    let z = affine([0.0, 0.0], 0, 0.5);
    let mz = positives(&a, &z, 224, 0.4);
    let most =
        (0..n).map(|i| mz[i * n..(i + 1) * n].iter().map(|&v| v as usize).sum::<usize>()).max().unwrap();
    assert!(most >= 2, "{most}");
}

#[test]
fn info_nce_prefers_matching_cells_and_ignores_cells_without_positives() {
    let o = Tensor::eye(4, (Kind::Float, Device::Cpu)).unsqueeze(0); // (1, 4, 4)
    let pos = Tensor::eye(4, (Kind::Bool, Device::Cpu)).unsqueeze(0);
    let good = info_nce(&o, &o, &pos, 0.3).double_value(&[]);
    let shuffled = o.roll([1], [1]);
    let bad = info_nce(&o, &shuffled, &pos, 0.3).double_value(&[]);
    assert!(good < bad, "{good} < {bad}");
    let _ = pos.get(0).get(3).fill_(0);
    let o2 = o.set_requires_grad(true);
    let l = info_nce(&o2, &o, &pos, 0.3);
    l.backward();
    assert!(o2.grad().isfinite().all().int64_value(&[]) == 1, "finite gradients");
    assert!(
        (momentum_at(0.99, 0, 10) - 0.99).abs() < 1e-12 && (momentum_at(0.99, 10, 10) - 1.0).abs() < 1e-12
    );
}

#[test]
fn pcl_refuses_what_training_refuses() {
    let ok = PclConfig::new("d".into(), Modality::Rgbd);
    ok.validate().unwrap();
    let big = PclConfig { size: 4096, ..ok.clone() };
    assert!(big.validate().unwrap_err().to_string().contains("size"));
    let mut bad = ok.clone();
    bad.optim.beta2 = 1.0;
    assert!(bad.validate().unwrap_err().to_string().contains("optim.beta2"));
}

/// A tiny depth-only PCL run (64², a two-stage encoder of one block each).
fn tiny(dir: PathBuf) -> PclConfig {
    let mut cfg = PclConfig::new(dir, Modality::Depth);
    cfg.size = 64;
    cfg.encoder =
        GtConfig { in_channels: 1, dims: [32, 64], depths: [1, 1], heads: [2, 4], ..Default::default() };
    cfg.projector_hidden = 64;
    cfg.optim.lr = 1e-3;
    cfg.optim.batch_size = 5;
    cfg.runtime.threads = Some(1);
    cfg
}

#[test]
fn a_split_file_keeps_the_held_out_images_out_of_pcl() {
    // A copy of the unlabelled Jacquard scenes whose held-out object's files are
    // not images at all: PCL with the split must never open them, PCL without it must
    // fail on them.
    let Some(src) = gtpcl_testing::shared_data("jacquard-unlabeled") else { return };
    let _turn = crate::testing::libtorch_turn();
    let t = tempfile::tempdir().unwrap();
    let data = t.path().join("data");
    let mut objects: Vec<_> = std::fs::read_dir(&src).unwrap().map(|e| e.unwrap().path()).collect();
    objects.sort();
    for (k, o) in objects.iter().enumerate() {
        let to = data.join(o.file_name().unwrap());
        std::fs::create_dir_all(&to).unwrap();
        for f in std::fs::read_dir(o).unwrap() {
            let f = f.unwrap().path();
            let dst = to.join(f.file_name().unwrap());
            if k == 0 {
                std::fs::write(&dst, b"not an image").unwrap();
            } else {
                std::fs::copy(&f, &dst).unwrap();
            }
        }
    }
    let ds = Dataset::open(&data, ScanOptions::default()).unwrap();
    let split = gtpcl_data::split::make_split(
        &ds.split_items(),
        gtpcl_data::split::SplitKind::LeaveOneObjectOut { fold: 0 },
    )
    .unwrap();
    assert!(!split.test.is_empty() && !split.train.is_empty());
    let file = t.path().join("fold0.json");
    split.save(&file).unwrap();
    let mut cfg = tiny(data.clone());
    cfg.schedule.epochs = 1;
    cfg.split_file = Some(file.clone());
    let r = pretrain(&cfg, &t.path().join("with"), false, &mut crate::run::Quiet).unwrap();
    assert_eq!(r.images, split.train.len() + split.val.len());
    cfg.split_file = None;
    let all = pretrain(&cfg, &t.path().join("without"), false, &mut crate::run::Quiet);
    assert!(all.is_err(), "the held-out files are not images");
    let held_out = objects[0].file_name().unwrap().to_string_lossy().into_owned();
    let e = all.unwrap_err().to_string();
    assert!(e.contains(&held_out), "the failure is a held-out file's: {e}");
    // An id the dataset does not have: an error naming the split file.
    let bad = t.path().join("bad.json");
    let mut s = split.clone();
    s.train.push("no-such-scene".into());
    s.save(&bad).unwrap();
    cfg.split_file = Some(bad.clone());
    let e = pretrain(&cfg, &t.path().join("bad"), false, &mut crate::run::Quiet).unwrap_err().to_string();
    assert!(e.contains("bad.json") && e.contains("no-such-scene"), "{e}");
}

#[test]
fn the_loss_falls_on_a_small_run() {
    let Some(dir) = gtpcl_testing::shared_data("jacquard-unlabeled") else { return };
    let _turn = crate::testing::libtorch_turn();
    let mut cfg = tiny(dir);
    cfg.schedule.epochs = 12;
    let t = tempfile::tempdir().unwrap();
    let r = pretrain(&cfg, t.path(), false, &mut crate::run::Quiet).unwrap();
    assert!(r.loss.1 < r.loss.0, "loss {:?}", r.loss);
    // PCL's log is the same typed log as training's.
    let rows = crate::run::read_metrics(&t.path().join(files::METRICS)).unwrap();
    assert!(rows.iter().any(|r| matches!(r, MetricRow::Step(s) if s.momentum.is_some())));
    assert_eq!(rows.iter().filter(|r| matches!(r, MetricRow::Epoch(_))).count(), 12);
    assert!(r.positives_per_cell >= 1.0);
    let enc = crate::checkpoint::load_tensors(&r.encoder).unwrap();
    assert!(enc.contains_key("stem.0.weight") && enc.contains_key("projector.0.weight"));
}
