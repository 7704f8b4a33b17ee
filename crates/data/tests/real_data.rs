//! Reads every real sample in `../shared/data` (the project's sibling folder) and checks
//! counts and value ranges. Set `GTPCL_SHARED_DATA` to point elsewhere. Where the data is
//! absent each test skips with a message, and fails instead where `GTPCL_REQUIRE_SHARED_DATA=1`
//! (CI sets it; see `gtpcl_testing`).

use gtpcl_data::formats::{BadSamples, Dataset, Labels, LoadOptions, ScanOptions};
use gtpcl_data::pipeline::{make_example, PipelineConfig};
use gtpcl_data::{DataError, Format, JacquardDepth};
use gtpcl_testing::shared_data;

#[test]
fn jacquard_samples_all_load() {
    let Some(dir) = shared_data("jacquard-samples") else { return };
    let ds = Dataset::open(&dir, ScanOptions::default()).unwrap();
    assert_eq!(ds.format, Format::Jacquard);
    assert_eq!(ds.samples.len(), 28);
    let objects: std::collections::HashSet<_> =
        ds.samples.iter().map(|s| s.object_id.clone().unwrap()).collect();
    assert_eq!(objects.len(), 6);
    let (good, bad) = ds.load_all(&LoadOptions::default(), BadSamples::Stop, |_, _| {}).unwrap();
    assert!(bad.is_empty());
    let mut total = 0;
    for s in &good {
        assert_eq!(s.size(), Some((1024, 1024)), "{}", s.id);
        let d = s.depth.as_ref().unwrap();
        let (lo, hi) = d.range().unwrap();
        assert!(lo > 0.3 && hi < 3.0 && lo < hi, "{}: depth {lo}..{hi}", s.id);
        assert_eq!(d.holes(), 0, "perfect depth has no holes");
        assert!(!s.rects.is_empty());
        for r in &s.rects {
            let g = r.to_grasp();
            assert!((0.0..1024.0).contains(&g.x) && (0.0..1024.0).contains(&g.y));
            assert!(g.opening > 0.0 && g.opening < 400.0 && g.jaw > 0.0);
        }
        total += s.rects.len() + s.dropped.len();
    }
    assert!(total > 1000, "{total} grasps");
}

/// Jacquard's camera is tilted: its table is a ramp of about 14 cm from the image's top to its
/// bottom. Levelled, the table's rows lie within a few millimetres of each other, and the
/// objects keep their height above it.
#[test]
fn jacquard_tables_come_out_level() {
    use gtpcl_data::transform::{make_view, Augmentation};
    use gtpcl_data::{Frame, Framing};
    let Some(dir) = shared_data("jacquard-samples") else { return };
    let ds = Dataset::open(&dir, ScanOptions::default()).unwrap();
    let size = 128;
    // The median depth of each band of 16 rows (the table dominates every band).
    let bands = |d: &[f32]| -> Vec<f32> {
        d.chunks(16 * size)
            .map(|b| {
                let mut v = b.to_vec();
                v.sort_by(f32::total_cmp);
                v[v.len() / 2]
            })
            .collect()
    };
    for i in [0, 9, 27] {
        let s = ds.load(i, &LoadOptions::default()).unwrap();
        let plain = Frame::protocol(Framing::Resize);
        let level = Frame { level_depth: true, ..plain };
        let (a, b) = (
            make_view(&s, plain, &Augmentation::NONE, size).unwrap(),
            make_view(&s, level, &Augmentation::NONE, size).unwrap(),
        );
        let want = b.input(gtpcl_data::Modality::Rgbd).unwrap();
        let (da, db) = (a.depth.unwrap(), b.depth.unwrap());
        let (ra, rb) = (bands(&da), bands(&db));
        let span = |r: &[f32]| {
            r.iter().cloned().fold(f32::MIN, f32::max) - r.iter().cloned().fold(f32::MAX, f32::min)
        };
        assert!(ra[0] - ra[7] > 0.10, "{}: the table's ramp {ra:?}", s.id);
        assert!(span(&rb) < 0.005, "{}: levelled rows {rb:?}", s.id);
        // The levelled view's nearest point is the top of an object (the tilted view's is the
        // table's near edge); it keeps its height above the table around it (the band's median,
        // within the 1.75 cm that the ramp spans in a band).
        let k = db.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1)).unwrap().0;
        let (ha, hb) = (ra[k / size / 16] - da[k], rb[k / size / 16] - db[k]);
        assert!(hb > 0.02 && (ha - hb).abs() < 0.015, "{}: object height {ha} → {hb}", s.id);
        // A training pipeline that levels frames its views so (its depth channel, normalised).
        let cfg = PipelineConfig { size, augment: None, level_depth: true, ..Default::default() };
        let ex = make_example(&ds, i, &cfg, 0, false).unwrap();
        assert_eq!(ex.input, want, "{}", s.id);
    }
}

#[test]
fn jacquard_stereo_depth_has_holes_that_inpaint() {
    let opts = ScanOptions { jacquard_depth: JacquardDepth::Stereo, ..Default::default() };
    let Some(dir) = shared_data("jacquard-samples") else { return };
    let ds = Dataset::open(&dir, opts).unwrap();
    let s = ds.load(0, &LoadOptions::default()).unwrap();
    let d = s.depth.as_ref().unwrap();
    assert!(d.holes() > 0, "stereo depth marks invalid pixels");
    let cfg = PipelineConfig { augment: None, ..Default::default() };
    let ex = make_example(&ds, 0, &cfg, 0, false).unwrap();
    assert!(ex.input.iter().all(|v| v.is_finite()));
    assert_eq!(ex.input.len(), 4 * 224 * 224);
    assert!(ex.input[..224 * 224].iter().all(|v| (-1.0..=1.0).contains(v)));
}

#[test]
fn jacquard_unlabeled_needs_optional_labels() {
    let Some(dir) = shared_data("jacquard-unlabeled") else { return };
    let ds = Dataset::open(&dir, ScanOptions::default()).unwrap();
    assert_eq!(ds.samples.len(), 10);
    let e = ds.load(0, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, DataError::Missing { what: "grasp label file", .. }), "{e}");
    assert!(e.to_string().contains("_grasps.txt"), "{e}");
    let opts = LoadOptions { labels: Labels::Ignore, ..Default::default() };
    let (good, bad) = ds.load_all(&opts, BadSamples::Stop, |_, _| {}).unwrap();
    assert_eq!((good.len(), bad.len()), (10, 0));
    assert!(good.iter().all(|s| s.rects.is_empty() && s.depth.is_some()));
}

#[test]
fn cornell_ivalab_crops_all_load() {
    let Some(dir) = shared_data("cornell-ivalab-rgb224") else { return };
    let ds = Dataset::open(&dir, ScanOptions::default()).unwrap();
    assert_eq!(ds.format, Format::Ivalab);
    assert_eq!(ds.samples.len(), 493);
    let opts = LoadOptions { depth: false, ..Default::default() };
    let (good, bad) = ds.load_all(&opts, BadSamples::Skip, |_, _| {}).unwrap();
    assert_eq!(good.len() + bad.len(), 493);
    assert!(bad.is_empty(), "{:?}", bad.iter().map(|b| b.1.to_string()).collect::<Vec<_>>());
    let mut n = 0;
    for s in &good {
        assert_eq!(s.size(), Some((224, 224)));
        n += s.rects.len();
        for r in &s.rects {
            let g = r.to_grasp();
            assert!(g.opening > 1.0 && g.opening < 224.0, "{}: {g:?}", s.id);
        }
    }
    assert!(n >= 2 * 493, "{n} rectangles");
}

#[test]
fn cornell_raw_frames_load_without_labels() {
    let Some(dir) = shared_data("cornell-raw-frames") else { return };
    let ds = Dataset::open(&dir, ScanOptions::default()).unwrap();
    assert_eq!(ds.format, Format::Cornell);
    assert_eq!(ds.samples.iter().map(|s| s.id.as_str()).collect::<Vec<_>>(), ["pcd0100", "pcd0101"]);
    let e = ds.load(0, &LoadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("pcd0100cpos.txt"), "{e}");
    let opts = LoadOptions { labels: Labels::Optional, ..Default::default() };
    for i in 0..2 {
        let s = ds.load(i, &opts).unwrap();
        assert_eq!(s.size(), Some((640, 480)));
        let (lo, hi) = s.depth.as_ref().unwrap().range().unwrap();
        assert!(lo > 0.0 && hi < 5.0, "{lo}..{hi}");
    }
}
