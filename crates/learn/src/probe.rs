//! Linear probes of frozen features (issue #13): does a feature map, without any decoder,
//! say where the grasps are on objects it has never seen?
//!
//! For each fold, each feature set (the input pixels themselves, GT's encoder with random
//! weights, GT's encoder with the weights of a PCL run or of any GT checkpoint) is
//! computed once, frozen, on every image of the fold (no augmentation). A ridge
//! regression (the linear probe: one weight per feature channel plus a bias) maps each
//! feature cell — the encoder's stride, 8×8 input pixels — to the share of its pixels
//! that the quality target marks, fitted on the fold's training images with their sparse
//! labels and scored on the held-out images with every label:
//!
//! - **AUC**: how well the probe ranks cells that hold a grasp centre above cells that do
//!   not (0.5 = chance), pooled over the held-out cells;
//! - **peak hit**: the share of held-out images whose strongest cell holds a grasp centre,
//!   beside the chance level (the mean share of such cells per image);
//! - **angle**: a second pair of probes, fitted on the training grasp cells, maps features
//!   to cos 2θ and sin 2θ (the decoder's angle encoding, averaged over the cell's marked
//!   pixels); scored as the share of held-out grasp cells whose angle is within the
//!   rectangle metric's 30°. On Jacquard, whose labels cover most of each object, the
//!   quality probe mostly finds the object; the angle probe asks for grasp geometry.
//!
//! The pixel probe is the floor an encoder must beat: features that do not rank grasps
//! better than a linear function of the raw 8×8 patch hold no grasp information a
//! decoder could use. Probes are linear on purpose (the usual test of representation
//! quality in contrastive learning); features are standardised with the training cells'
//! mean and deviation and the ridge penalty is `ridge × cells` (default 1e-3 per cell).

use crate::checkpoint;
use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use crate::experiment::{fold_ids, mean_std, ExperimentProgress, Folds};
use crate::pcl::CELL;
use crate::run::{prepare_dir, set_threads, write_file};
use crate::train::{open_dataset, positions, resolve_split};
use gtpcl_data::image::RgbImage;
use gtpcl_data::pipeline::{make_example, Example, PipelineConfig};
use gtpcl_data::sparse::keyed_seed;
use gtpcl_grasp::angle_difference;
use gtpcl_grasp::MetricConfig;
use gtpcl_nets::gt::{is_encoder_var, Gt};
use gtpcl_nets::NetworkConfig;
use gtpcl_picture::draw::{colour_map, draw_rect, hstack, viridis, JAW_COLOUR, OPENING_COLOUR};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tch::{nn, Device, Kind, Tensor};

/// Default ridge penalty per training cell.
pub const DEFAULT_RIDGE: f64 = 1e-3;

/// What a probe reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Features {
    /// Each cell's 8×8 input pixels × channels (the floor).
    Pixels,
    /// GT's encoder with its seeded random initial weights.
    Random,
    /// GT's encoder with the encoder weights of a file (a PCL `encoder.safetensors` or
    /// any GT checkpoint).
    Encoder {
        /// The weights.
        path: PathBuf,
    },
}

/// A named feature set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProbeSet {
    /// Its name in tables.
    pub label: String,
    /// What it reads.
    pub features: Features,
}

/// Settings of a probe experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProbeConfig {
    /// Data, modality, size, label ratio, seed and network (GT) of the probes.
    pub base: TrainConfig,
    /// The folds (the base split when `None`).
    pub folds: Option<Folds>,
    /// The feature sets.
    pub sets: Vec<ProbeSet>,
    /// Ridge penalty per training cell.
    pub ridge: f64,
}

/// One feature set on one fold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProbeScore {
    /// The set's label.
    pub label: String,
    /// The fold (`None`: the base split).
    pub fold: Option<usize>,
    /// Feature channels.
    pub dims: usize,
    /// Training images (the fold's training and validation parts).
    pub train_images: usize,
    /// Held-out images.
    pub test_images: usize,
    /// AUC on the training cells (how well the probe fits).
    pub train_auc: f64,
    /// AUC on the held-out cells.
    pub test_auc: f64,
    /// Share of held-out images whose strongest cell holds a grasp centre.
    pub peak_hit: f64,
    /// The chance level of `peak_hit`: mean share of grasp cells per held-out image.
    pub chance: f64,
    /// Share of held-out grasp cells whose probed angle is within the metric's 30° of the
    /// labelled one (NaN without grasp cells; a constant angle scores the share of cells
    /// near the most common one).
    pub angle_hit: f64,
}

/// Everything a probe experiment wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProbeReport {
    /// Every set × fold.
    pub scores: Vec<ProbeScore>,
    /// The markdown table (mean ± std over folds).
    pub table: String,
}

/// Images of one fold ready for the probes.
struct FoldData {
    train: Vec<Example>,
    test: Vec<Example>,
}

fn load_fold(cfg: &TrainConfig) -> Result<FoldData> {
    let ds = open_dataset(cfg)?;
    let split = resolve_split(&ds, cfg)?;
    let pipe = PipelineConfig {
        augment: None,
        label_ratio: cfg.data.label_ratio,
        ..cfg.data.pipeline(cfg.seed, false)
    };
    let ids: Vec<String> = split.train.iter().chain(&split.val).cloned().collect();
    // Training images with their sparse labels (no augmentation), held-out with all.
    let train = positions(&ds, &ids)?
        .into_iter()
        .map(|i| make_example(&ds, i, &pipe, 0, true))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let test = positions(&ds, &split.test)?
        .into_iter()
        .map(|i| make_example(&ds, i, &pipe, 0, false))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    if train.is_empty() || test.is_empty() {
        return Err(LearnError::config("probe", "the split needs training and held-out images"));
    }
    Ok(FoldData { train, test })
}

/// A frozen feature extractor.
enum Extractor {
    Pixels,
    Encoder(Box<Gt>),
}

impl Extractor {
    fn new(f: &Features, cfg: &TrainConfig, device: Device) -> Result<Self> {
        if matches!(f, Features::Pixels) {
            return Ok(Extractor::Pixels);
        }
        let NetworkConfig::Gt(gt_cfg) = &cfg.network else {
            return Err(LearnError::config("network", "encoder probes read GT's encoder: use a GT network"));
        };
        tch::manual_seed(keyed_seed(cfg.seed, "init") as i64);
        let mut vs = nn::VarStore::new(device);
        let gt = Gt::new(&vs.root(), gt_cfg)?;
        if let Features::Encoder { path } = f {
            let tensors = checkpoint::load_tensors(path)?;
            gtpcl_nets::weights::load_matching(&mut vs, &tensors, path, &is_encoder_var)?;
        }
        Ok(Extractor::Encoder(Box::new(gt)))
    }

    /// # Shapes
    /// `x`: `(B, C, S, S)` → `(B, D, S/8, S/8)`.
    fn forward(&self, x: &Tensor) -> Tensor {
        match self {
            Extractor::Pixels => x.pixel_unshuffle(CELL as i64),
            Extractor::Encoder(gt) => tch::no_grad(|| gt.encoder.forward_t(x, false)),
        }
    }
}

/// The cells of a set of examples.
struct Cells {
    /// Features `(N·h·w, D)`, f64.
    x: Tensor,
    /// Share of each cell's pixels the quality target marks `(N·h·w)`.
    share: Tensor,
    /// cos 2θ and sin 2θ averaged over each cell's marked pixels (0 where none).
    cos: Tensor,
    sin: Tensor,
    /// Whether a cell holds a grasp centre (share > 0).
    positive: Vec<bool>,
}

fn cells(ex: &[Example], f: &Extractor, channels: usize, size: usize, device: Device) -> Cells {
    let s = size as i64;
    let pool =
        |t: &Tensor| t.avg_pool2d([CELL as i64; 2], [CELL as i64; 2], [0, 0], false, true, None::<i64>);
    let map = |chunk: &[Example], get: fn(&Example) -> &Vec<f32>| {
        let v: Vec<f32> = chunk.iter().flat_map(|e| get(e).iter().copied()).collect();
        Tensor::from_slice(&v).view([chunk.len() as i64, 1, s, s]).to_kind(Kind::Double)
    };
    let (mut feats, mut share, mut cos, mut sin) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for chunk in ex.chunks(8) {
        let input: Vec<f32> = chunk.iter().flat_map(|e| e.input.iter().copied()).collect();
        let x =
            Tensor::from_slice(&input).view([chunk.len() as i64, channels as i64, s, s]).to_device(device);
        let y = f.forward(&x).to_kind(Kind::Double).to_device(Device::Cpu); // (b, D, h, w)
        feats.push(y.permute([0, 2, 3, 1]).flatten(0, 2)); // (b·h·w, D)
        let q = map(chunk, |e| &e.targets.quality);
        let sq = pool(&q);
        let denom = sq.clamp_min(1e-12);
        cos.push((pool(&(map(chunk, |e| &e.targets.cos) * &q)) / &denom).flatten(0, -1));
        sin.push((pool(&(map(chunk, |e| &e.targets.sin) * &q)) / &denom).flatten(0, -1));
        share.push(sq.flatten(0, -1));
    }
    let share = Tensor::cat(&share, 0);
    let positive = Vec::<f64>::try_from(&share).expect("f64 cells").into_iter().map(|v| v > 0.0).collect();
    Cells { x: Tensor::cat(&feats, 0), share, cos: Tensor::cat(&cos, 0), sin: Tensor::cat(&sin, 0), positive }
}

/// Rows of `t` where `mask` holds.
fn rows(t: &Tensor, mask: &[bool]) -> Tensor {
    let idx: Vec<i64> = mask.iter().enumerate().filter(|(_, &m)| m).map(|(i, _)| i as i64).collect();
    t.index_select(0, &Tensor::from_slice(&idx))
}

/// A fitted linear probe: standardisation and weights.
struct Probe {
    mean: Tensor,
    std: Tensor,
    w: Tensor,
}

impl Probe {
    /// Fits the ridge probe of `y` (n) on features `x` (n, D), standardised.
    fn fit(x: &Tensor, y: &Tensor, ridge: f64) -> Self {
        let mean = x.mean_dim(0, true, Kind::Double);
        let std = x.std_dim(0, false, true).clamp_min(1e-8);
        let mut p = Probe { mean, std, w: Tensor::zeros([1], (Kind::Double, Device::Cpu)) };
        let a = p.design(x);
        let (n, d) = (a.size()[0] as f64, a.size()[1]);
        let gram = a.tr().matmul(&a) + Tensor::eye(d, (Kind::Double, Device::Cpu)) * (ridge * n);
        p.w = Tensor::linalg_solve(&gram, &a.tr().matmul(&y.unsqueeze(1)), true); // (D+1, 1)
        p
    }

    fn design(&self, x: &Tensor) -> Tensor {
        let z = (x - &self.mean) / &self.std;
        Tensor::cat(&[z, Tensor::ones([x.size()[0], 1], (Kind::Double, Device::Cpu))], 1)
    }

    /// The probe's value of each row of `x` (n, D) → (n).
    fn apply(&self, x: &Tensor) -> Tensor {
        self.design(x).matmul(&self.w).squeeze_dim(1)
    }
}

/// Area under the ROC curve of `scores` for `positive` (ties count one half; 0.5 when a
/// class is missing).
pub fn auc(scores: &[f64], positive: &[bool]) -> f64 {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    // Average ranks over ties (1-based).
    let mut rank = vec![0.0; scores.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && scores[idx[j + 1]] == scores[idx[i]] {
            j += 1;
        }
        let r = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            rank[k] = r;
        }
        i = j + 1;
    }
    let n_pos = positive.iter().filter(|&&p| p).count() as f64;
    let n_neg = positive.len() as f64 - n_pos;
    if n_pos == 0.0 || n_neg == 0.0 {
        return 0.5;
    }
    let sum: f64 = rank.iter().zip(positive).filter(|(_, &p)| p).map(|(r, _)| r).sum();
    (sum - n_pos * (n_pos + 1.0) / 2.0) / (n_pos * n_neg)
}

/// Peak hits and chance over images of `per_image` cells each.
fn peak_hit(scores: &[f64], positive: &[bool], per_image: usize) -> (f64, f64) {
    let images = scores.len() / per_image;
    let (mut hits, mut chance) = (0.0, 0.0);
    for k in 0..images {
        let r = k * per_image..(k + 1) * per_image;
        let best = r.clone().max_by(|&a, &b| scores[a].total_cmp(&scores[b])).expect("cells");
        hits += f64::from(positive[best]);
        chance += positive[r].iter().filter(|&&p| p).count() as f64 / per_image as f64;
    }
    (hits / images as f64, chance / images as f64)
}

/// One probe on one fold, with the held-out probe maps (`h × w` per image).
fn probe_one(
    set: &ProbeSet,
    data: &FoldData,
    cfg: &TrainConfig,
    ridge: f64,
    fold: Option<usize>,
    device: Device,
) -> Result<(ProbeScore, Vec<f64>)> {
    let (channels, size) = (cfg.data.modality.channels(), cfg.data.size);
    let f = Extractor::new(&set.features, cfg, device)?;
    let tr = cells(&data.train, &f, channels, size, device);
    let te = cells(&data.test, &f, channels, size, device);
    let probe = Probe::fit(&tr.x, &tr.share, ridge);
    let str_: Vec<f64> = Vec::try_from(&probe.apply(&tr.x)).expect("f64");
    let ste: Vec<f64> = Vec::try_from(&probe.apply(&te.x)).expect("f64");
    if ste.iter().any(|v| !v.is_finite()) {
        return Err(LearnError::config("probe", format!("{}: the probe gave non-finite values", set.label)));
    }
    let per_image = (size / CELL).pow(2);
    let (hit, chance) = peak_hit(&ste, &te.positive, per_image);
    // The angle probe: cos 2θ and sin 2θ fitted on the training grasp cells, scored on
    // the held-out grasp cells with the rectangle metric's angle criterion.
    let angle_hit = if tr.positive.iter().any(|&p| p) && te.positive.iter().any(|&p| p) {
        let (xp, xq) = (rows(&tr.x, &tr.positive), rows(&te.x, &te.positive));
        let pc = Probe::fit(&xp, &rows(&tr.cos, &tr.positive), ridge);
        let ps = Probe::fit(&xp, &rows(&tr.sin, &tr.positive), ridge);
        let angle = |c: &Tensor, s: &Tensor| -> Vec<f64> { Vec::try_from(&(s.atan2(c) * 0.5)).expect("f64") };
        let pred = angle(&pc.apply(&xq), &ps.apply(&xq));
        let truth = angle(&rows(&te.cos, &te.positive), &rows(&te.sin, &te.positive));
        let limit = MetricConfig::default().angle_threshold_deg.to_radians();
        pred.iter().zip(&truth).filter(|(p, t)| angle_difference(**p, **t) < limit).count() as f64
            / pred.len() as f64
    } else {
        f64::NAN
    };
    let score = ProbeScore {
        label: set.label.clone(),
        fold,
        dims: tr.x.size()[1] as usize,
        train_images: data.train.len(),
        test_images: data.test.len(),
        train_auc: auc(&str_, &tr.positive),
        test_auc: auc(&ste, &te.positive),
        peak_hit: hit,
        chance,
        angle_hit,
    };
    Ok((score, ste))
}

fn table(cfg: &ProbeConfig, scores: &[ProbeScore]) -> String {
    let folds = scores.iter().filter(|s| s.label == cfg.sets[0].label).count();
    let mut t = format!(
        "Linear probe of frozen features → quality, {folds} fold(s), mean ± std over folds \
         (AUC of grasp-centre cells, held-out; peak hit: strongest cell on a grasp centre)\n\n\
         | features | dims | train AUC | held-out AUC | peak hit % | chance % | angle within 30° % |\n\
         |---|---|---|---|---|---|---|\n"
    );
    for set in &cfg.sets {
        let of = |f: fn(&ProbeScore) -> f64| {
            mean_std(&scores.iter().filter(|s| s.label == set.label).map(f).collect::<Vec<_>>())
        };
        let dims = scores.iter().find(|s| s.label == set.label).map_or(0, |s| s.dims);
        let (tr, _) = of(|s| s.train_auc);
        let (te, te_s) = of(|s| s.test_auc);
        let (ph, ph_s) = of(|s| 100.0 * s.peak_hit);
        let (ch, _) = of(|s| 100.0 * s.chance);
        let (ah, ah_s) = of(|s| 100.0 * s.angle_hit);
        t.push_str(&format!(
            "| {} | {dims} | {tr:.3} | {te:.3} ± {te_s:.3} | {ph:.1} ± {ph_s:.1} | {ch:.1} | {ah:.1} ± {ah_s:.1} |\n",
            set.label
        ));
    }
    t
}

/// The first held-out image of a fold with (up to 8 of) its rectangles, its quality
/// target, then each set's probe map (scaled to its own range), each under its name.
fn picture(ex: &Example, maps: &[(String, Vec<f64>)], size: usize) -> RgbImage {
    let h = size / CELL;
    let mut img = ex.view.display_rgb();
    for r in ex.view.rects.iter().step_by(ex.view.rects.len().div_ceil(8).max(1)) {
        draw_rect(&mut img, r, OPENING_COLOUR, JAW_COLOUR);
    }
    let mut panels =
        vec![titled(img, "image"), titled(colour_map(&ex.targets.quality, size, viridis), "target")];
    for (label, m) in maps {
        let cell = &m[..h * h];
        let (lo, hi) = cell.iter().fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        let up: Vec<f32> = (0..size * size)
            .map(|i| ((cell[(i / size / CELL) * h + (i % size) / CELL] - lo) / (hi - lo).max(1e-12)) as f32)
            .collect();
        panels.push(titled(colour_map(&up, size, viridis), label));
    }
    hstack(&panels, 4)
}

/// `panel` under a dark strip with `title`.
fn titled(panel: RgbImage, title: &str) -> RgbImage {
    const STRIP: usize = 11;
    let mut out = RgbImage::from_raw(
        panel.width,
        panel.height + STRIP,
        vec![24; panel.width * (panel.height + STRIP) * 3],
    );
    gtpcl_picture::font::draw_text(&mut out, 2, 2, title, [235, 235, 235], 1);
    out.blit(&panel, 0, STRIP);
    out
}

/// Runs every set on every fold and writes `config.json`, `probe.json`, `probe.md` and
/// `probe.png` (fold 0's first held-out image, its labels, each set's probe map) in `out`.
pub fn run_probe(
    cfg: &ProbeConfig,
    out: &Path,
    force: bool,
    progress: &mut dyn ExperimentProgress,
) -> Result<ProbeReport> {
    if cfg.sets.is_empty() {
        return Err(LearnError::config("probe", "no feature sets"));
    }
    if !(cfg.ridge.is_finite() && cfg.ridge > 0.0) {
        return Err(LearnError::config("probe.ridge", format!("{} is not a positive number", cfg.ridge)));
    }
    cfg.base.validate()?;
    prepare_dir(out, force)?;
    write_file(
        &out.join(crate::run::files::CONFIG),
        serde_json::to_string_pretty(cfg).expect("serialises").as_bytes(),
    )?;
    set_threads(cfg.base.runtime.threads);
    let device = cfg.base.runtime.device.resolve()?;
    let folds = fold_ids(cfg.folds, &cfg.base)?;
    let total = folds.len() * cfg.sets.len();
    let mut scores = Vec::new();
    let mut png = None;
    for (k, &fold) in folds.iter().enumerate() {
        let mut fc = cfg.base.clone();
        if let (Some(f), Some(i)) = (cfg.folds, fold) {
            fc.data.split = f.split(i);
        }
        let data = load_fold(&fc)?;
        let mut maps = Vec::new();
        for (j, set) in cfg.sets.iter().enumerate() {
            let what = match fold {
                Some(i) => format!("{} fold {i}", set.label),
                None => set.label.clone(),
            };
            progress.run_start(&what, k * cfg.sets.len() + j + 1, total, false);
            let (s, m) = probe_one(set, &data, &fc, cfg.ridge, fold, device)?;
            scores.push(s);
            maps.push((set.label.clone(), m));
        }
        if k == 0 {
            png = Some(picture(&data.test[0], &maps, fc.data.size));
        }
    }
    let report = ProbeReport { table: table(cfg, &scores), scores };
    write_file(
        &out.join("probe.json"),
        serde_json::to_string_pretty(&report).expect("serialises").as_bytes(),
    )?;
    write_file(&out.join("probe.md"), report.table.as_bytes())?;
    if let Some(img) = png {
        gtpcl_data::io::save_rgb_png(&out.join("probe.png"), &img)?;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auc_by_hand() {
        // Perfect ranking, reversed ranking, all tied.
        assert_eq!(auc(&[0.1, 0.2, 0.9, 0.8], &[false, false, true, true]), 1.0);
        assert_eq!(auc(&[0.9, 0.8, 0.1, 0.2], &[false, false, true, true]), 0.0);
        assert_eq!(auc(&[0.5; 4], &[false, true, false, true]), 0.5);
        // One positive above one of two negatives: 1/2.
        assert_eq!(auc(&[0.3, 0.1, 0.5], &[true, false, false]), 0.5);
        assert_eq!(auc(&[0.3, 0.1], &[true, true]), 0.5);
    }

    #[test]
    fn peak_hits_count_images() {
        // Two images of 3 cells: the first's peak is positive, the second's is not.
        let (hit, chance) =
            peak_hit(&[0.1, 0.9, 0.2, 0.8, 0.1, 0.3], &[false, true, false, false, false, true], 3);
        assert_eq!(hit, 0.5);
        assert!((chance - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn the_ridge_probe_recovers_a_linear_map() {
        let x = Tensor::randn([200, 3], (Kind::Double, Device::Cpu));
        let y = x.select(1, 0) * 2.0 - x.select(1, 2) + 0.5;
        let p = Probe::fit(&x, &y, 1e-9);
        let err = (p.apply(&x) - &y).abs().max().double_value(&[]);
        assert!(err < 1e-6, "{err}");
    }
}
