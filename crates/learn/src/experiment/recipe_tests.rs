//! The recipe file's tests: defaults, the miniature, refusals naming the field, looks.

use super::*;

const RECIPE: &str = r#"
name = "t"
seeds = 2
compare = [["GT-PCL[J]", "GR-ConvNet"]]
[data]
dir = "d"
modality = "rgb"
folds = { kind = "leave-one-folder-out" }
[scenes]
scenes = 40
size = 512
[pcl]
steps = 30
[synthetic]
steps = 50
[finetune]
steps = 20
lr = 1e-4
loss = { kind = "balanced", background_per_positive = 3.0 }
[[arms]]
name = "GT-PCL[J]"
network = "gt-small"
pcl = "joint"
[[arms]]
name = "GR-ConvNet"
network = "gr-conv-net"
steps = 31
"#;

fn parse(text: &str) -> Result<Recipe> {
    let r: Recipe = toml::from_str(text).map_err(|e| LearnError::config("recipe", e.to_string()))?;
    r.validate()?;
    Ok(r)
}

#[test]
fn a_recipe_reads_with_its_defaults_and_scales_down() {
    let r = parse(RECIPE).unwrap();
    assert_eq!(r.data.size, 128);
    assert_eq!(r.data.label_ratio, 0.3);
    assert_eq!(r.pcl.as_ref().unwrap().images, PclImages::Scenes);
    assert_eq!(r.finetune.loss, LossPixels::BALANCED);
    assert_eq!(r.arms[1].steps, Some(31));
    let m = r.miniature();
    assert_eq!((m.seeds, m.data.size, m.scenes.unwrap().scenes), (1, 64, MINIATURE_SCENES));
    assert_eq!((m.finetune.steps, m.arms[1].steps), (MINIATURE_STEPS, Some(MINIATURE_STEPS + 1)));
    assert_eq!(m.name, r.name, "a miniature is the same recipe");
    assert_eq!((r.data.first_folds, m.data.first_folds), (None, Some(1)), "one fold");
    let mut three = r.clone();
    three.data.first_folds = Some(3);
    assert_eq!(three.miniature().data.first_folds, Some(1), "a recipe's own first_folds is cut to one");
}

#[test]
fn the_scenes_look_is_part_of_their_folders_name() {
    let studio = parse(RECIPE).unwrap().scenes.unwrap();
    let lab = parse(&RECIPE.replace("size = 512\n", "size = 512\nappearance = \"lab\"\n")).unwrap();
    let lab = lab.scenes.unwrap();
    assert_eq!((studio.appearance, lab.appearance), (Appearance::Studio, Appearance::Lab));
    let shared = Path::new("s");
    assert_ne!(scenes_dir(shared, &studio), scenes_dir(shared, &lab));
    // Naming the default look keeps the folder of the recipes that do not name it.
    let named = parse(&RECIPE.replace("size = 512\n", "size = 512\nappearance = \"studio\"\n")).unwrap();
    assert_eq!(scenes_dir(shared, &named.scenes.unwrap()), scenes_dir(shared, &studio));
    let err = parse(&RECIPE.replace("size = 512\n", "size = 512\nappearance = \"cornell\"\n")).unwrap_err();
    assert!(err.to_string().contains("cornell"), "{err}");
    // A part of the lab look switched off is another set of scenes; without the lab look, an error.
    let part = "size = 512\nappearance = \"lab\"\nlab = { highlights = false }\n";
    let part = parse(&RECIPE.replace("size = 512\n", part)).unwrap().scenes.unwrap();
    assert!(!part.lab.highlights && part.lab.camera);
    assert_ne!(scenes_dir(shared, &part), scenes_dir(shared, &lab));
    let err = parse(&RECIPE.replace("size = 512\n", "size = 512\nlab = { camera = false }\n")).unwrap_err();
    assert!(err.to_string().contains("scenes.lab"), "{err}");
}

#[test]
fn the_shape_set_is_part_of_the_scenes_folders_name() {
    let shared = Path::new("s");
    let with = |v: &str| parse(&RECIPE.replace("size = 512\n", &format!("size = 512\nshapes = \"{v}\"\n")));
    let default = parse(RECIPE).unwrap().scenes.unwrap();
    assert_eq!(default.shapes, Shapes::Classic);
    // Naming the classic set keeps the folder of the recipes that do not name it.
    assert_eq!(scenes_dir(shared, &with("classic").unwrap().scenes.unwrap()), scenes_dir(shared, &default));
    let thin = with("with-thin").unwrap().scenes.unwrap();
    assert_eq!(thin.shapes, Shapes::WithThin);
    assert_ne!(scenes_dir(shared, &thin), scenes_dir(shared, &default));
    let err = with("thin").unwrap_err().to_string();
    assert!(err.contains("thin") && err.contains("with-thin"), "the error names the choices: {err}");
}

#[test]
fn the_labels_clearance_is_part_of_the_scenes_folders_name_and_is_checked() {
    let shared = Path::new("s");
    let default = scenes_dir(shared, &parse(RECIPE).unwrap().scenes.unwrap());
    let with = |mm: &str| {
        parse(&RECIPE.replace("size = 512\n", &format!("size = 512\nlabel_clearance_mm = {mm}\n")))
    };
    // The generator's own 5 mm, named, is the same scenes; 10 mm are others.
    assert_eq!(scenes_dir(shared, &with("5.0").unwrap().scenes.unwrap()), default);
    let wide = with("10.0").unwrap().scenes.unwrap();
    assert_eq!(wide.label_clearance_mm, Some(10.0));
    assert_ne!(scenes_dir(shared, &wide), default);
    let err = with("-1.0").unwrap_err().to_string();
    assert!(err.contains("scenes") && err.contains("label_clearance_mm"), "{err}");
}

#[test]
fn a_recipe_that_cannot_run_is_refused_naming_the_field() {
    let err = |text: &str| parse(text).unwrap_err().to_string();
    assert!(err(&RECIPE
        .replace("pcl = \"joint\"", "pcl = \"frozen\"\n[[arms]]\nname = \"GT-PCL[J]\"\nnetwork = \"gt\""))
    .contains("names two arms"));
    assert!(err(&RECIPE.replace("[\"GT-PCL[J]\", \"GR-ConvNet\"]", "[\"GT\", \"GR-ConvNet\"]"))
        .contains("`GT` is not an arm"));
    assert!(err(&RECIPE.replace("network = \"gr-conv-net\"", "network = \"gr-conv-net\"\npcl = \"joint\""))
        .contains("arms.pcl"));
    assert!(err(&RECIPE.replace("[scenes]\nscenes = 40\nsize = 512\n", "")).contains("[scenes]"));
    assert!(err(&RECIPE.replace("steps = 31", "steps = 0")).contains("0 steps"));
    assert!(err(&RECIPE.replace("seeds = 2", "seeds = 2\nsurprise = 1")).contains("surprise"));
    let student = |teacher: &str, extra: &str| {
        format!("{RECIPE}[[arms]]\nname = \"S\"\nnetwork = \"gr-conv-net\"\nself_training = {{ teacher = \"{teacher}\"{extra} }}\n")
    };
    assert!(err(&student("Nobody", "")).contains("arms.self_training.teacher"));
    assert!(err(&student("GR-ConvNet", ", threshold = 0.0")).contains("threshold"));
}

#[test]
fn a_self_training_arm_learns_from_its_teachers_run_of_the_same_seed_and_fold() {
    let text = format!(
        "{}[[arms]]\nname = \"GR-ConvNet + ST\"\nnetwork = \"gr-conv-net\"\n\
         self_training = {{ teacher = \"GR-ConvNet\", per_image = 2 }}\n",
        RECIPE.replace("{ kind = \"leave-one-folder-out\" }", "{ kind = \"k-fold\", folds = 2 }")
    );
    let r = parse(&text).unwrap();
    let out = Path::new("out");
    let jobs = super::super::plan::plan_jobs(&r.experiment(Path::new("shared")), out).unwrap();
    let find = |what: &str| jobs.iter().find(|j| j.job.what == what).unwrap_or_else(|| panic!("{what}"));
    let teacher = find("GR-ConvNet / fine-tuned fold 1 seed 1");
    let student = find("GR-ConvNet + ST / fine-tuned fold 1 seed 1");
    assert!(student.job.depends_on.contains(&teacher.job.index), "the teacher's run comes first");
    assert!(teacher.job.depends_on.iter().all(|d| student.job.depends_on.contains(d)));
    let super::super::plan::Step::Train(cfg) = &student.step else { panic!("a training run") };
    let p = cfg.data.pseudo.as_ref().expect("pseudo-labels");
    assert_eq!(p.teacher, teacher.job.dir.join(files::BEST));
    assert_eq!((p.per_image, p.threshold, p.tta), (2, 0.5, crate::tta::Tta::D4));
    let super::super::plan::Step::Train(tcfg) = &teacher.step else { panic!("a training run") };
    assert_eq!(cfg.strategy, tcfg.strategy, "it starts where its teacher started");
    assert!(tcfg.data.pseudo.is_none());
    assert!(!jobs.iter().any(|j| j.job.what.starts_with("GR-ConvNet + ST / zero-shot")));
}
