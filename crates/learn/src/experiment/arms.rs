//! The arms of each experiment: one training config per cell of the paper's table
//! (row × column), with the PCL encoder or synthetic pre-training it starts from.

use crate::config::{Preset, Strategy, TrainConfig};
use crate::pcl::DEFAULT_ETA;
use gtpcl_data::Modality;
use gtpcl_nets::gt::{Attention, FeedForward, GtConfig};
use gtpcl_nets::NetworkConfig;

use super::{ExperimentConfig, Kind};

/// One cell of the table.
#[derive(Debug, Clone)]
pub(super) struct Arm {
    pub(super) row: String,
    pub(super) column: String,
    pub(super) cfg: TrainConfig,
    /// PCL η when the arm starts from a PCL encoder, with how it uses it (frozen).
    pub(super) pcl: Option<(f64, bool)>,
    /// Whether the arm starts from supervised pre-training on synthetic scenes.
    pub(super) synth: bool,
    /// Whether the arm is that pre-trained model scored as it is (no real labels).
    pub(super) zero_shot: bool,
    /// Its own supervised step budget (a recipe's arm), instead of the experiment's.
    pub(super) steps: Option<u64>,
    /// Its own synthetic-stage step budget (a recipe's arm).
    pub(super) synth_steps: Option<u64>,
    /// Self-training from a teacher arm's fine-tuned run of the same seed and fold.
    pub(super) self_training: Option<super::recipe::SelfTraining>,
}

/// The table's column of a recipe's arms after the real labels.
pub(super) const FINE_TUNED: &str = "fine-tuned";
/// The table's column of a recipe's synthetic stage scored as it is.
pub(super) const ZERO_SHOT: &str = "zero-shot";

pub(super) fn gt_of(cfg: &TrainConfig) -> GtConfig {
    match &cfg.network {
        NetworkConfig::Gt(g) => g.clone(),
        _ => GtConfig::default(),
    }
}

fn with_gt(base: &TrainConfig, f: impl Fn(&mut GtConfig)) -> TrainConfig {
    let mut c = base.clone();
    let mut g = gt_of(base);
    g.in_channels = c.data.modality.channels() as i64;
    f(&mut g);
    c.network = NetworkConfig::Gt(g);
    c
}

fn with_modality(base: &TrainConfig, m: Modality) -> TrainConfig {
    let mut c = with_gt(base, |_| {});
    c.data.modality = m;
    with_gt(&c, |g| g.in_channels = m.channels() as i64)
}

pub(super) fn ratio_label(r: f64) -> String {
    format!("r = {r}")
}

pub(super) fn arms(e: &ExperimentConfig) -> Vec<Arm> {
    let b = &e.base;
    let sparse = |c: &TrainConfig, r: f64| {
        let mut c = c.clone();
        c.data.label_ratio = r;
        c
    };
    let arm = |row: &str, column: &str, cfg: TrainConfig, pcl: Option<(f64, bool)>| Arm {
        row: row.into(),
        column: column.into(),
        cfg,
        pcl,
        synth: false,
        zero_shot: false,
        steps: None,
        synth_steps: None,
        self_training: None,
    };
    let baseline = |c: &TrainConfig, p: Preset| {
        let mut c = c.clone();
        c.network = p.config(c.data.modality.channels() as i64);
        c.strategy = Strategy::Scratch;
        c
    };
    let mut out = Vec::new();
    match e.kind {
        Kind::Attention => {
            for (col, r) in [("dense", 1.0), ("sparse", e.sparse_ratio)] {
                out.push(arm("SSA", col, sparse(&with_gt(b, |g| g.attention = Attention::Ssa), r), None));
                out.push(arm("GSA", col, sparse(&with_gt(b, |g| g.attention = Attention::Gsa), r), None));
                out.push(arm(
                    "GSA + PCL",
                    col,
                    sparse(&with_gt(b, |g| g.attention = Attention::Gsa), r),
                    Some((DEFAULT_ETA, true)),
                ));
            }
        }
        Kind::Components => {
            for (att, an) in [(Attention::Vit, "ViT attention"), (Attention::Gsa, "shunted attention")] {
                for (ffl, fname) in
                    [(FeedForward::Plain, "plain FFN"), (FeedForward::CrossToken, "cross-token FFL")]
                {
                    let c = sparse(
                        &with_gt(b, |g| {
                            g.attention = att;
                            g.ffl = ffl;
                        }),
                        e.sparse_ratio,
                    );
                    out.push(arm(an, fname, c, Some((DEFAULT_ETA, true))));
                }
            }
        }
        Kind::Eta => {
            for eta in [0.2, 0.3, DEFAULT_ETA, 0.5] {
                out.push(arm(
                    &format!("η = {eta}"),
                    "GT-PCL",
                    sparse(&with_gt(b, |_| {}), e.sparse_ratio),
                    Some((eta, true)),
                ));
            }
        }
        Kind::Strategy => {
            for (m, col) in [(Modality::Rgb, "RGB"), (Modality::Depth, "D"), (Modality::Rgbd, "RGB-D")] {
                let c = sparse(&with_modality(b, m), e.sparse_ratio);
                out.push(arm("GT", col, c.clone(), None));
                out.push(arm("GT-PCL[J]", col, c.clone(), Some((DEFAULT_ETA, false))));
                out.push(arm("GT-PCL", col, c, Some((DEFAULT_ETA, true))));
            }
        }
        Kind::Ratio => {
            for r in [1.0, 0.7, 0.5, 0.3, 0.1] {
                out.push(arm(
                    "GT-PCL",
                    &ratio_label(r),
                    sparse(&with_gt(b, |_| {}), r),
                    Some((DEFAULT_ETA, true)),
                ));
                out.push(arm("GT", &ratio_label(r), sparse(&with_gt(b, |_| {}), r), None));
                for p in [Preset::GrConvNet, Preset::GgCnn] {
                    let c = baseline(&sparse(b, r), p);
                    out.push(arm(c.network.name(), &ratio_label(r), c, None));
                }
            }
        }
        Kind::Arms => {
            let c = sparse(&with_gt(b, |_| {}), e.sparse_ratio);
            let real = "real labels only";
            out.push(arm("GT-PCL", real, c.clone(), Some((DEFAULT_ETA, true))));
            out.push(arm("GT-PCL[J]", real, c.clone(), Some((DEFAULT_ETA, false))));
            out.push(arm("GT", real, c.clone(), None));
            for p in [Preset::GrConvNet, Preset::GgCnn] {
                let b = baseline(&c, p);
                out.push(arm(b.network.name(), real, b, None));
            }
            if e.synth.is_some() {
                let (zero, bridge) = ("synthetic only (zero-shot)", "synthetic → real fine-tuned");
                // GT-PCL's bridge keeps its encoder frozen: the decoder learns from the
                // synthetic labels on the PCL features, then from the real ones; GT-PCL[J]
                // starts from the PCL encoder and trains every weight in both stages.
                for (row, cfg, pcl) in [
                    ("GT-PCL", c.clone(), Some((DEFAULT_ETA, true))),
                    ("GT-PCL[J]", c.clone(), Some((DEFAULT_ETA, false))),
                    ("GT", c.clone(), None),
                    (NetworkConfig::grconvnet(0).name(), baseline(&c, Preset::GrConvNet), None),
                    (NetworkConfig::ggcnn(0).name(), baseline(&c, Preset::GgCnn), None),
                ] {
                    out.push(Arm { synth: true, zero_shot: true, ..arm(row, zero, cfg.clone(), pcl) });
                    out.push(Arm { synth: true, ..arm(row, bridge, cfg, pcl) });
                }
            }
        }
        Kind::Recipe => {
            use super::recipe::PclUse;
            let Some(recipe) = &e.recipe else { return out };
            for ra in &recipe.arms {
                let c = baseline(&sparse(b, e.sparse_ratio), ra.network);
                let pcl = match ra.pcl {
                    PclUse::None => None,
                    PclUse::Joint => Some((DEFAULT_ETA, false)),
                    PclUse::Frozen => Some((DEFAULT_ETA, true)),
                };
                let own = |a: Arm| Arm {
                    steps: ra.steps,
                    synth_steps: ra.synthetic_steps,
                    self_training: ra.self_training.clone(),
                    ..a
                };
                let synth = recipe.synthetic.is_some();
                // A self-training arm's synthetic stage is its network's: scored once, by
                // the arm without self-training.
                if synth && ra.self_training.is_none() {
                    out.push(own(Arm { synth, zero_shot: true, ..arm(&ra.name, ZERO_SHOT, c.clone(), pcl) }));
                }
                out.push(own(Arm { synth, ..arm(&ra.name, FINE_TUNED, c, pcl) }));
            }
        }
        Kind::Maps => {
            let c = sparse(&with_gt(b, |_| {}), e.sparse_ratio);
            out.push(arm("GT", "maps", c.clone(), None));
            out.push(arm("GT-PCL", "maps", c, Some((DEFAULT_ETA, true))));
        }
    }
    out
}
