//! The experiments' unit tests: each experiment's arms, what a recipe's settings reach,
//! refusals, means and spreads.

use super::*;

#[test]
fn a_recipes_test_time_augmentation_reaches_the_runs_but_not_the_shared_stages() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../recipes/cornell-folders.toml"))
            .unwrap();
    let plain: super::recipe::Recipe = toml::from_str(&text).unwrap();
    let with: super::recipe::Recipe = toml::from_str(&format!("tta = \"d4\"\n{text}")).unwrap();
    let (a, b) = (plain.experiment(Path::new("s")), with.experiment(Path::new("s")));
    assert_eq!((a.base.eval.tta, b.base.eval.tta), (crate::tta::Tta::Off, crate::tta::Tta::D4));
    // Off is not written: configs made before the option keep their form and hashes.
    assert!(!serde_json::to_string(&a.base).unwrap().contains("tta"));
    // The synthetic stage, shared by every run and keyed by its settings, is the same job.
    let s = a.synth.as_ref().unwrap();
    assert_eq!(hash_of(&synth_config(s, &a.base, 0)), hash_of(&synth_config(s, &b.base, 0)));
}

#[test]
fn a_levelled_recipe_levels_every_stage_and_keeps_the_plain_stages_keys() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../recipes/jacquard-loo.toml"))
            .unwrap();
    let plain: super::recipe::Recipe = toml::from_str(&text).unwrap();
    let level: super::recipe::Recipe =
        toml::from_str(&text.replace("batch_size = 8\n", "batch_size = 8\nlevel_depth = true\n")).unwrap();
    level.validate().unwrap();
    let (a, b) = (plain.experiment(Path::new("s")), level.experiment(Path::new("s")));
    assert!(!a.base.data.level_depth && b.base.data.level_depth);
    // PCL, the synthetic stage and the runs all level; each is another job than the plain one.
    let (sa, sb) = (
        synth_config(a.synth.as_ref().unwrap(), &a.base, 0),
        synth_config(b.synth.as_ref().unwrap(), &b.base, 0),
    );
    assert!(sb.data.level_depth && sb.data.pipeline(0, true).level_depth);
    assert_ne!(hash_of(&sa), hash_of(&sb));
    let (pa, pb) = (pcl_config(&a, &a.base, DEFAULT_ETA, 0), pcl_config(&b, &b.base, DEFAULT_ETA, 0));
    assert!(!pa.level_depth && pb.level_depth);
    // Off is not written: the plain stages keep the keys they had before the setting.
    assert!(!serde_json::to_string(&sa).unwrap().contains("level_depth"));
    assert!(!serde_json::to_string(&pa).unwrap().contains("level_depth"));
    // An RGB recipe cannot level, and says which field.
    let rgb: super::recipe::Recipe = toml::from_str(
        &text
            .replace("batch_size = 8\n", "batch_size = 8\nlevel_depth = true\n")
            .replace("\"rgbd\"", "\"rgb\""),
    )
    .unwrap();
    let e = rgb.validate().unwrap_err().to_string();
    assert!(e.contains("data.level_depth") && e.contains("rgb"), "{e}");
}

use crate::pcl::DEFAULT_ETA;
use gtpcl_data::Modality;
use gtpcl_nets::NetworkConfig;

fn base() -> ExperimentConfig {
    ExperimentConfig {
        kind: Kind::Strategy,
        base: TrainConfig::new("d".into()),
        seeds: 1,
        train_steps: 1,
        pcl_steps: 1,
        pcl_dir: None,
        sparse_ratio: 0.3,
        folds: None,
        budget_minutes: None,
        synth: None,
        schedule: None,
        recipe: None,
        shared: None,
    }
}

#[test]
fn every_experiment_has_the_papers_arms() {
    let count = |k: Kind| arms(&ExperimentConfig { kind: k, ..base() }).len();
    assert_eq!(count(Kind::Attention), 6);
    assert_eq!(count(Kind::Components), 4);
    assert_eq!(count(Kind::Eta), 4);
    assert_eq!(count(Kind::Strategy), 9);
    assert_eq!(count(Kind::Ratio), 20);
    assert_eq!(count(Kind::Maps), 2);
    assert_eq!(count(Kind::Arms), 5);
    let with_synth = ExperimentConfig {
        kind: Kind::Arms,
        synth: Some(SynthPretrain {
            dir: "s".into(),
            steps: 1,
            minutes: None,
            finetune_lr: None,
            finetune_loss_pixels: None,
        }),
        ..base()
    };
    let all = arms(&with_synth);
    assert_eq!(all.len(), 15);
    assert_eq!(all.iter().filter(|a| a.synth).count(), 10);
    assert_eq!(all.iter().filter(|a| a.zero_shot).count(), 5);
    let gt_pcl = all.iter().filter(|a| a.synth && a.row == "GT-PCL").count();
    assert_eq!(gt_pcl, 2, "GT-PCL gets the synthetic bridge too, encoder frozen");
    assert!(all.iter().filter(|a| a.synth && a.row == "GT-PCL").all(|a| a.pcl == Some((DEFAULT_ETA, true))));
    for a in &all {
        a.cfg.validate().unwrap_or_else(|e| panic!("{} / {}: {e}", a.row, a.column));
    }
    for a in arms(&base()) {
        a.cfg.validate().unwrap_or_else(|e| panic!("{} / {}: {e}", a.row, a.column));
        assert_eq!(a.cfg.data.label_ratio, 0.3);
    }
    let strat = arms(&base());
    let d = strat.iter().find(|a| a.column == "D").unwrap();
    assert_eq!(d.cfg.data.modality, Modality::Depth);
    assert!(matches!(&d.cfg.network, NetworkConfig::Gt(g) if g.in_channels == 1));
}

#[test]
fn folds_need_pcl_images_outside_them() {
    let e = ExperimentConfig { kind: Kind::Arms, folds: Some(Folds::LeaveOneObjectOut), ..base() };
    let err = check(&e).unwrap_err().to_string();
    assert!(err.contains("pcl_dir"), "{err}");
    check(&ExperimentConfig { pcl_dir: Some("u".into()), ..e }).unwrap();
    assert_eq!(Folds::KFold { folds: 5 }.split(3), SplitKind::KFold { folds: 5, fold: 3, seed: 0 });
}

#[test]
fn a_recipe_experiment_without_its_recipe_is_refused() {
    let err = check(&ExperimentConfig { kind: Kind::Recipe, ..base() }).unwrap_err().to_string();
    assert!(err.contains("experiment.recipe"), "{err}");
}

#[test]
fn means_and_spreads() {
    assert_eq!(mean_std(&[1.0, 3.0]), (2.0, 2f64.sqrt()));
    assert_eq!(mean_std(&[5.0]), (5.0, 0.0));
}
