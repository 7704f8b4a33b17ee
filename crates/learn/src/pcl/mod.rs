//! Pixel-wise Contrastive Learning (SPEC §6): the encoder learns without labels by
//! matching the 28 × 28 feature cells of two augmented views of the same image.
//!
//! Each image gives two views (random shift, zoom in [0.5, 1], quarter turns; colour
//! jitter for RGB) with their exact source → view affine maps. The online branch is the
//! GT encoder and a projector (1×1 conv C→512 → BN → ReLU → 1×1 conv 512→128),
//! L2-normalised per cell; the target branch is an exponential moving average of both
//! (momentum rising from 0.99 to 1 on a cosine schedule) without gradients. Cell (u, v)
//! covers pixels 8u…8u+7 × 8v…8v+7 of its view; its centre (8u + 3.5, 8v + 3.5) maps
//! back to source pixels, and `d_ij = ‖c_i − c'_j‖ / max(bin diagonal of view 1, of view
//! 2)` in source pixels. Cells closer than η (0.4) are positives; the loss is InfoNCE
//! with temperature τ (0.3) over all cells of the other view, averaged over the cells
//! that have a positive, symmetric in the two views.
//!
//! The output `encoder.safetensors` holds the online encoder under GT's names, so
//! `gtpcl train --frozen-encoder` (GT-PCL) or `--init-encoder` (GT-PCL[J]) loads it.

mod pairs;

pub use pairs::{cell_centres, colour_jitter, pair_picture, positives, PairBatch};
use pairs::{make_pair_batch, make_view_pair};

use crate::adam::Adam;
use crate::config::{OptimConfig, Runtime, Schedule};
use crate::error::{LearnError, Result};
use crate::loader::{batches, epoch_order, Loader};
use crate::run::{files, set_threads, EpochRow, MetricRow, PhaseMs, Progress, StepRow};
use gtpcl_data::sparse::keyed_seed;
use gtpcl_data::split::Split;
use gtpcl_data::transform::AugmentConfig;
use gtpcl_data::{Dataset, Format, JacquardDepth, Modality, ScanOptions};
use gtpcl_nets::gt::{GtConfig, GtEncoder};
use gtpcl_nets::precision::with_precision;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

/// Pixels per feature cell (the encoder's stride).
pub const CELL: usize = 8;

/// The positive threshold η of the normalised cell distance (SPEC §6: 0.4).
pub const DEFAULT_ETA: f64 = 0.4;

/// Everything that decides a PCL run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PclConfig {
    /// Image folder (labels are not read).
    pub dir: PathBuf,
    /// Layout; detected when absent.
    #[serde(default)]
    pub format: Option<Format>,
    /// Jacquard depth file.
    #[serde(default)]
    pub jacquard_depth: JacquardDepth,
    /// A split file (`gtpcl dataset split`): pre-train on its training and validation
    /// images only, so that its held-out images stay unseen (PCL on a fold's own
    /// images). Absent: every image of `dir`.
    #[serde(default)]
    pub split_file: Option<PathBuf>,
    /// Input channels.
    #[serde(default)]
    pub modality: Modality,
    /// View side (224).
    pub size: usize,
    /// View augmentation.
    pub augment: AugmentConfig,
    /// Colour jitter strength for RGB: brightness, contrast and saturation factors are
    /// drawn from `[1 − j, 1 + j]` (0.4).
    pub colour_jitter: f64,
    /// The encoder (its `in_channels` must match the modality).
    pub encoder: GtConfig,
    /// Projector hidden width (512).
    pub projector_hidden: i64,
    /// Projector output width (128).
    pub projector_out: i64,
    /// Positive threshold η of the normalised cell distance (0.4).
    pub eta: f64,
    /// InfoNCE temperature τ (0.3).
    pub tau: f64,
    /// Starting EMA momentum of the target (0.99; rises to 1).
    pub momentum: f64,
    /// Adam.
    pub optim: OptimConfig,
    /// Epochs and step budget.
    pub schedule: Schedule,
    /// Seed.
    pub seed: u64,
    /// Threads, workers, device.
    pub runtime: Runtime,
    /// Level the table out of the views' depth, as the supervised stages that follow do
    /// (left out of the JSON when off, so other configs hash as before).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub level_depth: bool,
}

impl PclConfig {
    /// SPEC §6 defaults for a folder and modality.
    pub fn new(dir: PathBuf, modality: Modality) -> Self {
        PclConfig {
            dir,
            format: None,
            jacquard_depth: JacquardDepth::default(),
            split_file: None,
            modality,
            size: gtpcl_grasp::encoding::INPUT_SIZE,
            augment: AugmentConfig::default(),
            colour_jitter: 0.4,
            encoder: GtConfig::paper(modality.channels() as i64),
            projector_hidden: 512,
            projector_out: 128,
            eta: DEFAULT_ETA,
            tau: 0.3,
            momentum: 0.99,
            optim: OptimConfig::default(),
            schedule: Schedule { epochs: 30, ..Default::default() },
            seed: 0,
            runtime: Runtime::default(),
            level_depth: false,
        }
    }

    /// Rejects impossible settings, naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, m: String| Err(LearnError::config(f, m));
        self.encoder.validate()?;
        if self.encoder.in_channels != self.modality.channels() as i64 {
            return bad("encoder.in_channels", format!("does not match modality {}", self.modality.name()));
        }
        crate::config::check_size(self.size, 32).map_err(|m| LearnError::config("size", m))?;
        crate::config::check_levelling(self.level_depth, self.modality, "level_depth")?;
        if !(self.eta.is_finite() && self.eta > 0.0) {
            return bad("eta", format!("{} must be positive", self.eta));
        }
        if !(self.tau.is_finite() && self.tau > 0.0) {
            return bad("tau", format!("{} must be positive", self.tau));
        }
        if !(0.0..=1.0).contains(&self.momentum) {
            return bad("momentum", format!("{} is not in [0, 1]", self.momentum));
        }
        if !(0.0..1.0).contains(&self.colour_jitter) {
            return bad("colour_jitter", format!("{} is not in [0, 1)", self.colour_jitter));
        }
        if self.projector_hidden < 1 || self.projector_out < 1 {
            return bad("projector", "widths must be at least 1".into());
        }
        self.augment.validate().map_err(|e| LearnError::config("augment", e.to_string()))?;
        self.optim.validate()?;
        if self.schedule.epochs == 0 {
            return bad("schedule.epochs", "must be at least 1".into());
        }
        Ok(())
    }
}

/// The projector: 1×1 conv C→hidden → BN → ReLU → 1×1 conv hidden→out, L2-normalised
/// over channels.
#[derive(Debug)]
pub struct Projector {
    c1: nn::Conv2D,
    bn: nn::BatchNorm,
    c2: nn::Conv2D,
}

impl Projector {
    /// Builds it under `p` (names `projector.0`, `projector.1`, `projector.3`).
    pub fn new(p: &nn::Path, c_in: i64, hidden: i64, out: i64) -> Self {
        let q = p / "projector";
        Projector {
            c1: nn::conv2d(&q / 0, c_in, hidden, 1, Default::default()),
            bn: nn::batch_norm2d(&q / 1, hidden, Default::default()),
            c2: nn::conv2d(&q / 3, hidden, out, 1, Default::default()),
        }
    }

    /// # Shapes
    /// `f`: `(B, C, h, w)` → `(B, h·w, out)`, unit length per cell.
    pub fn forward_t(&self, f: &Tensor, train: bool) -> Tensor {
        let y = self.c2.forward(&self.c1.forward(f).apply_t(&self.bn, train).relu()); // (B, out, h, w)
        let (b, c, h, w) = y.size4().expect("(B, C, h, w)");
        let t = y.permute([0, 2, 3, 1]).reshape([b, h * w, c]); // (B, N, out)
        let norm = t.norm_scalaropt_dim(2.0, [-1], true).clamp_min(1e-12);
        t / norm
    }
}

/// Encoder + projector in one variable store.
pub struct Branch {
    /// The variables.
    pub vs: nn::VarStore,
    /// The GT encoder.
    pub encoder: GtEncoder,
    /// The projector.
    pub projector: Projector,
}

impl Branch {
    /// Builds a branch.
    pub fn new(cfg: &PclConfig, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let encoder = GtEncoder::new(&vs.root(), &cfg.encoder);
        let projector =
            Projector::new(&vs.root(), cfg.encoder.dims[1], cfg.projector_hidden, cfg.projector_out);
        Branch { vs, encoder, projector }
    }

    /// # Shapes
    /// `x`: `(B, C_in, S, S)` → `(B, (S/8)², out)` unit vectors.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        self.projector.forward_t(&self.encoder.forward_t(x, train), train)
    }
}

/// Symmetric-half InfoNCE over cells: `o` online `(B, N, D)`, `t` target `(B, N, D)`,
/// `pos` `(B, N, N)` booleans. Mean over the cells with at least one positive.
pub fn info_nce(o: &Tensor, t: &Tensor, pos: &Tensor, tau: f64) -> Tensor {
    let logits = o.matmul(&t.transpose(1, 2)) / tau; // (B, N, N)
    let all = logits.logsumexp([2], false); // (B, N)
                                            // A large finite fill (not −∞) keeps the gradient of cells without positives at 0.
    let on_pos = logits.masked_fill(&pos.logical_not(), -1e4).logsumexp([2], false); // (B, N)
    let has = pos.any_dim(2, false); // (B, N)
    (all - on_pos).masked_select(&has).mean(Kind::Float)
}

/// The EMA momentum at step `k` of `total`: `1 − (1 − m0)·(cos(πk/K) + 1)/2`.
pub fn momentum_at(m0: f64, k: u64, total: u64) -> f64 {
    let f = (std::f64::consts::PI * k as f64 / total.max(1) as f64).cos();
    1.0 - (1.0 - m0) * (f + 1.0) / 2.0
}

/// What a PCL run reports.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PclReport {
    /// Run folder.
    pub dir: PathBuf,
    /// Images used.
    pub images: usize,
    /// Steps.
    pub steps: u64,
    /// Mean loss of the first and the last epoch.
    pub loss: (f64, f64),
    /// Mean positives per cell with a positive.
    pub positives_per_cell: f64,
    /// Seconds.
    pub seconds: f64,
    /// The encoder file.
    pub encoder: PathBuf,
}

/// Name of the encoder file a PCL run writes.
pub const ENCODER_FILE: &str = "encoder.safetensors";
/// The picture of the first image's view pair and its positive cells.
pub const PAIRS_PNG: &str = "pairs.png";

/// Pre-trains an encoder by PCL into `dir` (an existing run is replaced only with `force`).
pub fn pretrain(cfg: &PclConfig, dir: &Path, force: bool, progress: &mut dyn Progress) -> Result<PclReport> {
    let t0 = Instant::now();
    cfg.validate()?;
    crate::run::prepare_dir(dir, force)?;
    let json = serde_json::to_string_pretty(cfg).expect("serialises");
    gtpcl_data::io::write_atomic(&dir.join(files::CONFIG), json.as_bytes())?;
    set_threads(cfg.runtime.threads);
    let device = cfg.runtime.device.resolve()?;
    let ds = Arc::new(
        Dataset::open(
            &cfg.dir,
            ScanOptions { format: cfg.format, jacquard_depth: cfg.jacquard_depth, ..Default::default() },
        )?
        .with_cache(cfg.runtime.cache_mib << 20),
    );
    let images = pcl_images(&ds, cfg)?;
    if images.is_empty() {
        let what = match &cfg.split_file {
            Some(p) => format!("{} has no training images in {}", cfg.dir.display(), p.display()),
            None => format!("{} has no images", cfg.dir.display()),
        };
        return Err(LearnError::config("dir", what));
    }
    // The first image's two views with the positives of three cells: the geometry of
    // the pairs, for people.
    let (v1, v2) = make_view_pair(&ds, images[0], cfg, 0)?;
    gtpcl_data::io::save_rgb_png(&dir.join(PAIRS_PNG), &pair_picture(&v1, &v2, cfg.eta))?;
    tch::manual_seed(keyed_seed(cfg.seed, "pcl-init") as i64);
    let online = Branch::new(cfg, device);
    let mut target = Branch::new(cfg, device);
    target.vs.copy(&online.vs)?;
    let params: Vec<(String, Tensor)> =
        online.vs.variables().into_iter().filter(|(_, t)| t.requires_grad()).collect();
    for (_, t) in target.vs.variables() {
        let _ = t.set_requires_grad(false);
    }
    let mut adam = Adam::new(params, cfg.optim);
    let n = images.len();
    let per_epoch = n.div_ceil(cfg.optim.batch_size) as u64;
    let total = cfg.schedule.max_steps.unwrap_or(u64::MAX).min(per_epoch.saturating_mul(cfg.schedule.epochs));
    let (s, ch, g) = (cfg.size as i64, cfg.modality.channels() as i64, (cfg.size / CELL) as i64);
    let mut rows: Vec<MetricRow> = Vec::new();
    let mut step = 0u64;
    let (mut first, mut last, mut pos_sum, mut pos_n) = (None, 0.0, 0.0, 0.0);
    progress.training_start(total, 0, cfg.optim.batch_size, None);
    'epochs: for epoch in 0..cfg.schedule.epochs {
        let order: Vec<usize> = epoch_order(n, cfg.seed, epoch).into_iter().map(|i| images[i]).collect();
        let all = batches(&order, cfg.optim.batch_size, false);
        progress.epoch_start(epoch, cfg.schedule.epochs, all.len() as u64, 0, cfg.optim.batch_size);
        let (dsc, cfgc) = (ds.clone(), cfg.clone());
        let make = move |_k: usize, items: &[usize]| make_pair_batch(&dsc, items, &cfgc, epoch);
        let loader = Loader::with(all, cfg.runtime.workers, cfg.runtime.prefetch, Arc::new(make));
        let (mut sum, mut count, te, mut imgs) = (0.0, 0u64, Instant::now(), 0usize);
        for b in loader {
            let b = b?;
            imgs += b.len;
            let bl = b.len as i64;
            let x1 = Tensor::from_slice(&b.v1).view([bl, ch, s, s]).to_device(device);
            let x2 = Tensor::from_slice(&b.v2).view([bl, ch, s, s]).to_device(device);
            let p12 =
                Tensor::from_slice(&b.mask).view([bl, g * g, g * g]).to_kind(Kind::Bool).to_device(device);
            let p21 = p12.transpose(1, 2);
            let positives = p12.sum_dim_intlist(&[2i64][..], false, Kind::Float);
            let has = positives.gt(0.0);
            pos_sum += positives.masked_select(&has).sum(Kind::Float).double_value(&[]);
            pos_n += has.sum(Kind::Float).double_value(&[]);
            // bf16 autocast (when asked) covers the encoders; InfoNCE runs on fp32 features.
            let p = cfg.runtime.precision;
            let fwd = |m: &Branch, x: &Tensor| {
                with_precision(p, device, || m.forward_t(x, true)).to_kind(Kind::Float)
            };
            let (t1, t2) = tch::no_grad(|| (fwd(&target, &x1), fwd(&target, &x2)));
            let (o1, o2) = (fwd(&online, &x1), fwd(&online, &x2));
            let loss = (info_nce(&o1, &t2, &p12, cfg.tau) + info_nce(&o2, &t1, &p21, cfg.tau)) * 0.5;
            let value = loss.double_value(&[]);
            if !value.is_finite() {
                return Err(LearnError::NonFinite { value, step: step + 1, epoch });
            }
            adam.zero_grad();
            loss.backward();
            adam.step();
            step += 1;
            let m = momentum_at(cfg.momentum, step, total);
            ema(&target.vs, &online.vs, m);
            sum += value;
            count += 1;
            progress.step(value);
            if step.is_multiple_of(cfg.schedule.log_every) {
                rows.push(MetricRow::Step(StepRow {
                    epoch,
                    step,
                    loss: value,
                    lr: Some(cfg.optim.lr),
                    momentum: Some(m),
                }));
            }
            if step >= total {
                break;
            }
        }
        let mean = sum / count.max(1) as f64;
        first.get_or_insert(mean);
        last = mean;
        let row = EpochRow {
            epoch,
            step,
            train_loss: mean,
            val_top1: None,
            val_topk: None,
            val_strongest_peak: None,
            val_loss: None,
            images_per_s: imgs as f64 / te.elapsed().as_secs_f64().max(1e-9),
            phase_ms: PhaseMs::default(),
        };
        progress.epoch_end(&row);
        rows.push(MetricRow::Epoch(row));
        if step >= total {
            break 'epochs;
        }
    }
    crate::run::write_metrics(&dir.join(files::METRICS), &rows)?;
    let encoder = dir.join(ENCODER_FILE);
    let mut tensors: Vec<(String, Tensor)> = online.vs.variables().into_iter().collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let mut meta = HashMap::new();
    meta.insert("gtpcl.pcl_config".to_string(), serde_json::to_string(cfg).expect("serialises"));
    let bytes = crate::checkpoint::to_bytes(&tensors, meta)?;
    gtpcl_data::io::write_atomic(&encoder, &bytes)?;
    let report = PclReport {
        dir: dir.to_path_buf(),
        images: n,
        steps: step,
        loss: (first.unwrap_or(f64::NAN), last),
        positives_per_cell: pos_sum / pos_n.max(1.0),
        seconds: t0.elapsed().as_secs_f64(),
        encoder,
    };
    let json = serde_json::to_string_pretty(&report).expect("serialises");
    gtpcl_data::io::write_atomic(&dir.join(files::REPORT), json.as_bytes())?;
    Ok(report)
}

/// The dataset positions PCL trains on: every image, or with `split_file` the split's
/// training and validation images (its held-out ones never), in the split's order.
fn pcl_images(ds: &Dataset, cfg: &PclConfig) -> Result<Vec<usize>> {
    let Some(p) = &cfg.split_file else { return Ok((0..ds.samples.len()).collect()) };
    let split = Split::load_for(p, ds)?;
    let ids: Vec<String> = split.train.iter().chain(&split.val).cloned().collect();
    crate::train::positions(ds, &ids)
}

/// `target ← m·target + (1 − m)·online` for every variable (parameters and batch-norm
/// statistics).
fn ema(target: &nn::VarStore, online: &nn::VarStore, m: f64) {
    let on = online.variables();
    tch::no_grad(|| {
        for (name, mut t) in target.variables() {
            if let Some(o) = on.get(&name) {
                if t.kind() == Kind::Float {
                    let _ = t.g_mul_scalar_(m).g_add_(&(o * (1.0 - m)));
                } else {
                    t.copy_(o);
                }
            }
        }
    });
}

#[cfg(test)]
mod tests;
