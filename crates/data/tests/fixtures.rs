//! Fixtures in the real layouts, written by the tests themselves: a Cornell folder with
//! cpos and PCD files, a Jacquard folder, an ivalab folder, REGRAD V1 as released and
//! CBRGD's scene folders; then every
//! bad-input case (NaN row, truncated PNG / TIFF, odd number of lines, missing depth,
//! empty label file, non-UTF-8) must give a typed error naming the file (and line), or
//! a reported drop, never a panic or a silent zero.

use gtpcl_data::formats::regrad::RegradOptions;
use gtpcl_data::formats::{BadSamples, Dataset, Labels, LoadOptions, ScanOptions};
use gtpcl_data::image::{DepthImage, GrayImage, RgbImage};
use gtpcl_data::inspect::inspect;
use gtpcl_data::split::{make_split, SplitKind};
use gtpcl_data::{io, DataError, Format};
use std::path::Path;

fn rgb(w: usize, h: usize) -> RgbImage {
    let mut img = RgbImage::new(w, h);
    for (i, v) in img.data.iter_mut().enumerate() {
        *v = (i * 7 % 251) as u8;
    }
    img
}

fn write(p: &Path, bytes: &[u8]) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, bytes).unwrap();
}

/// A Cornell folder `01/` with pcd0100 (cpos + depth TIFF) and pcd0101 (cpos + PCD only).
fn cornell(root: &Path) {
    let d = root.join("01");
    for n in ["0100", "0101"] {
        write(&d.join(format!("pcd{n}r.png")), &io::encode_rgb_png(&rgb(640, 480)).unwrap());
        write(
            &d.join(format!("pcd{n}cpos.txt")),
            b"300.0 200.0\n340.0 200.0\n340.0 220.0\n300.0 220.0\nNaN NaN\n1 1\n2 2\n3 3\n",
        );
    }
    let depth = DepthImage::from_raw(640, 480, vec![0.7; 640 * 480]);
    write(&d.join("pcd0100d.tiff"), &io::encode_depth_tiff(&depth, -1.0, io::DepthCompression::Lzw).unwrap());
    let mut pcd = String::from("# .PCD v.7 - Point Cloud Data file format\nVERSION .7\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\nTYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n");
    for (i, idx) in [0usize, 641, 1000].iter().enumerate() {
        pcd.push_str(&format!("{} 0 {} 4.2108e+06 {idx}\n", 100 * i, 600.0));
    }
    write(&d.join("pcd0101.txt"), pcd.as_bytes());
    write(&root.join("z.txt"), b"100 7 a\n101 7 a\n");
}

fn jacquard(root: &Path) {
    let d = root.join("objA");
    write(&d.join("0_objA_RGB.png"), &io::encode_rgb_png(&rgb(64, 64)).unwrap());
    let depth = DepthImage::from_raw(
        64,
        64,
        (0..64 * 64).map(|i| if i % 10 == 0 { f32::NAN } else { 1.5 }).collect(),
    );
    write(
        &d.join("0_objA_perfect_depth.tiff"),
        &io::encode_depth_tiff(&depth, -1.0, io::DepthCompression::Lzw).unwrap(),
    );
    write(
        &d.join("0_objA_stereo_depth.tiff"),
        &io::encode_depth_tiff(&depth, -1.0, io::DepthCompression::Lzw).unwrap(),
    );
    write(
        &d.join("0_objA_mask.png"),
        &io::encode_gray_png(&GrayImage::from_raw(64, 64, vec![255; 64 * 64])).unwrap(),
    );
    write(&d.join("0_objA_grasps.txt"), b"32;32;10;20;8\r\n30;30;-45;16;6\r\n");
}

const ALL: LoadOptions = LoadOptions { rgb: true, depth: true, mask: true, labels: Labels::Required };

#[test]
fn cornell_fixture_reads_cpos_tiff_and_pcd() {
    let t = tempfile::tempdir().unwrap();
    cornell(t.path());
    let ds = Dataset::open(t.path(), ScanOptions::default()).unwrap();
    assert_eq!(ds.format, Format::Cornell);
    assert_eq!(ds.samples.len(), 2);
    assert_eq!(ds.samples[0].object_id.as_deref(), Some("7"), "object ids from z.txt");
    let s = ds.load(0, &ALL).unwrap();
    assert_eq!(s.rects.len(), 1);
    assert_eq!(s.dropped.len(), 1, "NaN rectangle dropped and reported");
    assert_eq!(s.dropped[0].line, 5);
    assert!(s.dropped[0].path.ends_with("pcd0100cpos.txt"));
    assert_eq!(s.depth.as_ref().unwrap().range(), Some((0.7, 0.7)));
    // pcd0101 has no TIFF: depth comes from the point cloud, holes left for inpainting.
    let s = ds.load(1, &ALL).unwrap();
    let d = s.depth.unwrap();
    assert_eq!((d.width, d.height), (640, 480));
    assert!((d.data[641] - (100.0f32.powi(2) + 600.0f32.powi(2)).sqrt() / 1000.0).abs() < 1e-6);
    assert_eq!(d.holes(), 640 * 480 - 3);
}

#[test]
fn jacquard_fixture_and_stereo_holes() {
    let t = tempfile::tempdir().unwrap();
    jacquard(t.path());
    let ds = Dataset::open(t.path(), ScanOptions::default()).unwrap();
    let s = ds.load(0, &ALL).unwrap();
    assert_eq!(s.object_id.as_deref(), Some("objA"));
    assert_eq!(s.rects.len(), 2);
    assert!(s.mask.is_some());
    assert_eq!(s.depth.unwrap().holes(), 410);
}

#[test]
fn extra_labels_reach_training_targets_only_warped_like_the_images_own() {
    use gtpcl_data::pipeline::{make_example, PipelineConfig};
    use gtpcl_data::Modality;
    use gtpcl_grasp::Grasp;
    let t = tempfile::tempdir().unwrap();
    jacquard(t.path());
    let mut ds = Dataset::open(t.path(), ScanOptions::default()).unwrap();
    let cfg = PipelineConfig { size: 32, modality: Modality::Rgb, label_ratio: 0.5, ..Default::default() };
    let positives = |ds: &Dataset, training| {
        let ex = make_example(ds, 0, &cfg, 3, training).unwrap();
        (ex.targets.quality.iter().filter(|&&q| q > 0.0).count(), ex.view.rects.len())
    };
    let (own, _) = positives(&ds, true);
    // A pseudo-label away from the image's own rectangles (source pixels of the 64² image).
    let extra = Grasp::new(12.0, 50.0, 0.0, 14.0, 6.0).to_rect();
    ds.extra_labels.insert(ds.samples[0].id.clone(), vec![extra]);
    let (with, rects) = positives(&ds, true);
    assert!(with > own, "the extra rectangle adds positive pixels ({own} -> {with})");
    assert_eq!(rects, 2, "the view's rectangles (scoring, pictures) stay the image's own");
    let plain = Dataset { extra_labels: Default::default(), ..ds.clone() };
    assert_eq!(positives(&ds, false), positives(&plain, false), "validation views ignore them");
}

#[test]
fn ivalab_fixture() {
    let t = tempfile::tempdir().unwrap();
    write(
        &t.path().join("iv/images/pcd0100r_preprocessed_1.png"),
        &io::encode_rgb_png(&rgb(224, 224)).unwrap(),
    );
    write(&t.path().join("iv/annotations/pcd0100r_preprocessed_1.txt"), b"10 90 100 130 120\n");
    let ds = Dataset::open(&t.path().join("iv"), ScanOptions::default()).unwrap();
    assert_eq!(ds.format, Format::Ivalab);
    assert_eq!(ds.load(0, &LoadOptions { depth: false, ..ALL }).unwrap().rects.len(), 1);
}

fn depth_png_mm(w: u32, h: u32, mm: u16) -> Vec<u8> {
    let d = DepthImage::from_raw(w as usize, h as usize, vec![mm as f32 / 1000.0; (w * h) as usize]);
    io::encode_depth_png(&d, 1e-3).unwrap()
}

const CAMERA: &str = r#"{"intrinisic": [200.0, 0.0, 64.0, 0.0, 200.0, 48.0, 0.0, 0.0, 1.0],
  "extrinsic": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1.2], [0, 0, 0, 1]]}"#;

/// REGRAD V1 as released: `<split>/<scene>/<view>/` with rgb.jpg, depth.png (mm) and
/// camera_info.json (misspelt key); grasp files beside a view, inside one, under a second
/// root, and a view without any.
fn regrad(root: &Path, grasps: &Path) {
    for (split, scene, view) in
        [("train", "1", "1"), ("train", "1", "2"), ("seen_valid", "5", "1"), ("unseen_valid", "9", "3")]
    {
        let v = root.join(split).join(scene).join(view);
        write(&v.join("rgb.jpg"), &io::encode_rgb_jpeg(&rgb(128, 96), 90).unwrap());
        write(&v.join("depth.png"), &depth_png_mm(128, 96, 800));
        write(&v.join("camera_info.json"), CAMERA.as_bytes());
        write(&v.join("segment.jpg"), &io::encode_rgb_jpeg(&rgb(128, 96), 90).unwrap());
    }
    // At 0.8 m and fx 200, the 0.12 m opening is 30 px: the h side of the first box.
    write(
        &root.join("train/1/1.json"),
        br#"[[1.0, [[64.0, 48.0], [12.0, 30.0], -20.0], [0.9, 0.4, 0.7, 2.0]],
             [2.0, [[40.0, 40.0], [28.0, 10.0], -45.0], [NaN, 0.4, 0.7, NaN]],
             [2.0, [[40.0, 40.0], [28.0, 10.0], -45.0], [0.3, 0.4, 0.7, 1.4]]]"#,
    );
    write(&root.join("seen_valid/5/1/1.json"), br#"[[3.0, [[60, 50], [31, 11], -80.0], [0.7, 0, 0, 0.7]]]"#);
    write(&grasps.join("unseen_valid/9/3.json"), br#"[[4.0, [[70, 40], [29, 12], -5.0], [1.0, 0, 0, 1.0]]]"#);
}

fn opts_with(grasps: &Path) -> ScanOptions {
    ScanOptions {
        regrad: RegradOptions { grasp_root: Some(grasps.to_path_buf()), ..Default::default() },
        ..Default::default()
    }
}

#[test]
fn regrad_release_layout() {
    let t = tempfile::tempdir().unwrap();
    let (root, grasps) = (t.path().join("regrad"), t.path().join("grasp-part"));
    regrad(&root, &grasps);
    let ds = Dataset::open(&root, opts_with(&grasps)).unwrap();
    assert_eq!(ds.format, Format::Regrad);
    let ids: Vec<&str> = ds.samples.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(ids, ["seen_valid/5/1", "train/1/1", "train/1/2", "unseen_valid/9/3"]);
    assert_eq!(ds.samples[1].object_id.as_deref(), Some("train/1"), "a view's object is its scene");
    assert!(ds.samples[2].labels.is_none(), "a view without grasps is normal");
    let s = ds.load(1, &ALL).unwrap();
    assert_eq!(s.rects.len(), 1, "NaN and low vertical scores dropped");
    assert_eq!(s.dropped.iter().map(|d| d.line).collect::<Vec<_>>(), [2, 3]);
    let g = s.rects[0].to_grasp();
    assert!((g.opening - 30.0).abs() < 1e-6 && (g.jaw - 12.0).abs() < 1e-6, "{g:?}");
    assert!((g.angle.to_degrees() + 70.0).abs() < 1e-6, "−(−20 + 90) = −70°: {}", g.angle.to_degrees());
    // RGB only: the labels are the same (the depth is read for the opening rule anyway).
    let rgb_only = ds.load(1, &LoadOptions { depth: false, mask: false, ..ALL }).unwrap();
    assert_eq!(rgb_only.rects, s.rects);
    assert_eq!(ds.load(3, &ALL).unwrap().rects.len(), 1, "grasps from the second root");
    // Views without grasps are left out of splits; the release split takes its folders.
    let items = ds.split_items();
    assert_eq!(items.len(), 3);
    let seen = make_split(&items, SplitKind::RegradSeen).unwrap();
    assert_eq!((seen.train, seen.test), (vec!["train/1/1".to_string()], vec!["seen_valid/5/1".to_string()]));
    let unseen = make_split(&items, SplitKind::RegradUnseen).unwrap();
    assert_eq!(unseen.test, ["unseen_valid/9/3"]);
    let r = inspect(&ds, BadSamples::Stop, |_, _| {}).unwrap();
    assert_eq!((r.images, r.modalities.labels, r.labelled_images, r.dropped), (4, 3, 3, 2));
    // Without the second root that view has no grasps; a scene folder alone opens too.
    let ds = Dataset::open(&root, ScanOptions::default()).unwrap();
    assert!(ds.samples[3].labels.is_none());
    let one = Dataset::open(&root.join("train/1"), ScanOptions::default()).unwrap();
    assert_eq!(one.samples.iter().map(|s| s.id.as_str()).collect::<Vec<_>>(), ["1", "2"]);
    assert_eq!(one.samples[0].object_id.as_deref(), Some("1"), "the root scene is the object");
    assert!(one.samples[0].labels.is_some(), "1.json beside the view");
    // A view folder as the root: its grasp file beside it, under the second root too.
    let view = Dataset::open(&root.join("unseen_valid/9/3"), opts_with(&grasps)).unwrap();
    assert_eq!(view.samples[0].id, "3");
    assert!(view.samples[0].labels.is_none(), "the second root's layout is per split, not per view");
    let e = Dataset::open(
        &root,
        ScanOptions {
            regrad: RegradOptions { min_vertical: 2.0, ..Default::default() },
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("min_vertical"), "{e}");
}

#[test]
fn cbrgd_scene_folders() {
    let t = tempfile::tempdir().unwrap();
    let depth = DepthImage::from_raw(640, 480, vec![0.9; 640 * 480]);
    for (scene, n) in [("tabletop", "0001"), ("tabletop", "0002"), ("floor", "0003")] {
        let d = t.path().join(scene);
        write(&d.join(format!("{n}.png")), &io::encode_rgb_png(&rgb(640, 480)).unwrap());
        write(
            &d.join(format!("{n}d.tiff")),
            &io::encode_depth_tiff(&depth, -1.0, io::DepthCompression::Lzw).unwrap(),
        );
        write(&d.join(format!("{n}cpos.txt")), b"300 200\n340 200\n340 220\n300 220\n");
    }
    let ds = Dataset::open(t.path(), ScanOptions::default()).unwrap();
    assert_eq!(ds.format, Format::Cbrgd);
    let ids: Vec<&str> = ds.samples.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(ids, ["floor/0003", "tabletop/0001", "tabletop/0002"]);
    assert_eq!(ds.samples[1].object_id.as_deref(), Some("tabletop"));
    let s = ds.load(1, &ALL).unwrap();
    assert_eq!((s.rects.len(), s.depth.unwrap().range()), (1, Some((0.9, 0.9))));
    // Leave-one-scene-out: fold 0 holds out the first scene by name.
    let split = make_split(&ds.split_items(), SplitKind::LeaveOneObjectOut { fold: 0 }).unwrap();
    assert_eq!(split.test, ["floor/0003"]);
    std::fs::remove_file(t.path().join("floor/0003cpos.txt")).unwrap();
    let e = ds.load(0, &ALL).unwrap_err();
    assert!(e.to_string().contains("0003cpos.txt"), "{e}");
}

fn expect_err(root: &Path, idx: usize, opts: &LoadOptions, file: &str, line: Option<usize>) -> DataError {
    let ds = Dataset::open(root, ScanOptions::default()).unwrap();
    let e = match ds.load(idx, opts) {
        Ok(s) => {
            panic!("expected an error naming {file}, but {} loaded with {} rectangles", s.id, s.rects.len())
        }
        Err(e) => e,
    };
    let msg = e.to_string();
    assert!(msg.contains(file), "`{msg}` should name {file}");
    if let Some(l) = line {
        assert!(msg.contains(&format!("{file}:{l}:")), "`{msg}` should name line {l}");
    }
    e
}

#[test]
fn odd_number_of_corner_lines() {
    let t = tempfile::tempdir().unwrap();
    cornell(t.path());
    write(&t.path().join("01/pcd0100cpos.txt"), b"1 1\n2 2\n3 3\n4 4\n5 5\n6 6\n");
    expect_err(t.path(), 0, &ALL, "pcd0100cpos.txt", Some(5));
}

#[test]
fn non_utf8_label_file() {
    let t = tempfile::tempdir().unwrap();
    cornell(t.path());
    write(&t.path().join("01/pcd0100cpos.txt"), b"1 1\n2 \xfe2\n");
    let e = expect_err(t.path(), 0, &ALL, "pcd0100cpos.txt", Some(2));
    assert!(matches!(e, DataError::NotText { .. }));
}

#[test]
fn empty_label_file() {
    let t = tempfile::tempdir().unwrap();
    jacquard(t.path());
    write(&t.path().join("objA/0_objA_grasps.txt"), b"");
    let e = expect_err(t.path(), 0, &ALL, "0_objA_grasps.txt", None);
    assert!(matches!(e, DataError::NoLabels { dropped: 0, .. }), "{e}");
    // Only NaN rows: the drops are counted in the error.
    cornell(t.path());
    write(&t.path().join("01/pcd0100cpos.txt"), b"NaN 1\n1 1\n1 1\n1 1\n");
    let e = expect_err(t.path(), 0, &ALL, "pcd0100cpos.txt", None);
    assert!(matches!(e, DataError::NoLabels { dropped: 1, .. }), "{e}");
}

#[test]
fn truncated_png_and_tiff() {
    let t = tempfile::tempdir().unwrap();
    jacquard(t.path());
    let p = t.path().join("objA/0_objA_RGB.png");
    let bytes = std::fs::read(&p).unwrap();
    write(&p, &bytes[..bytes.len() / 2]);
    let e = expect_err(t.path(), 0, &ALL, "0_objA_RGB.png", None);
    assert!(matches!(e, DataError::Image { .. }));
    jacquard(t.path());
    let p = t.path().join("objA/0_objA_perfect_depth.tiff");
    let bytes = std::fs::read(&p).unwrap();
    write(&p, &bytes[..bytes.len() / 3]);
    expect_err(t.path(), 0, &ALL, "0_objA_perfect_depth.tiff", None);
}

#[test]
fn missing_depth() {
    let t = tempfile::tempdir().unwrap();
    jacquard(t.path());
    std::fs::remove_file(t.path().join("objA/0_objA_perfect_depth.tiff")).unwrap();
    let e = expect_err(t.path(), 0, &ALL, "0_objA_RGB.png", None);
    assert!(matches!(e, DataError::Missing { what, .. } if what.contains("depth")), "{e}");
    // RGB-only loading still works.
    let ds = Dataset::open(t.path(), ScanOptions::default()).unwrap();
    assert!(ds.load(0, &LoadOptions { depth: false, ..ALL }).is_ok());
}

#[test]
fn wrong_kinds_and_sizes() {
    let t = tempfile::tempdir().unwrap();
    jacquard(t.path());
    // An RGB PNG where the float depth TIFF should be.
    write(&t.path().join("objA/0_objA_perfect_depth.tiff"), &io::encode_rgb_png(&rgb(64, 64)).unwrap());
    expect_err(t.path(), 0, &ALL, "0_objA_perfect_depth.tiff", None);
    // Depth of another size than the RGB image.
    let d = DepthImage::from_raw(32, 32, vec![1.0; 32 * 32]);
    write(
        &t.path().join("objA/0_objA_perfect_depth.tiff"),
        &io::encode_depth_tiff(&d, -1.0, io::DepthCompression::None).unwrap(),
    );
    let e = expect_err(t.path(), 0, &ALL, "0_objA_perfect_depth.tiff", None);
    assert!(matches!(e, DataError::Mismatch { .. }), "{e}");
}

#[test]
fn bad_pcd_lines() {
    let t = tempfile::tempdir().unwrap();
    cornell(t.path());
    write(
        &t.path().join("01/pcd0101.txt"),
        b"VERSION .7\nFIELDS x y z rgb index\nDATA ascii\n1 2 3 4 5\n1 2 3\n",
    );
    expect_err(t.path(), 1, &ALL, "pcd0101.txt", Some(5));
}

#[test]
fn whole_dataset_scan_skips_or_stops() {
    let t = tempfile::tempdir().unwrap();
    cornell(t.path());
    write(&t.path().join("01/pcd0101cpos.txt"), b"1 1\n2 2\n3 3\n");
    let ds = Dataset::open(t.path(), ScanOptions::default()).unwrap();
    let (good, bad) = ds.load_all(&ALL, BadSamples::Skip, |_, _| {}).unwrap();
    assert_eq!((good.len(), bad.len()), (1, 1));
    assert_eq!(bad[0].0, "pcd0101");
    assert!(ds.load_all(&ALL, BadSamples::Stop, |_, _| {}).is_err());
    let r = inspect(&ds, BadSamples::Skip, |_, _| {}).unwrap();
    assert_eq!(r.bad.len(), 1);
    assert!(r.bad[0].1.contains("pcd0101cpos.txt:1:"), "{}", r.bad[0].1);
    assert_eq!(r.dropped, 1);
    assert!(inspect(&ds, BadSamples::Stop, |_, _| {}).is_err());
}

#[test]
fn not_a_dataset() {
    let t = tempfile::tempdir().unwrap();
    write(&t.path().join("readme.md"), b"hello");
    let e = Dataset::open(t.path(), ScanOptions::default()).unwrap_err();
    assert!(matches!(e, DataError::Layout { .. }), "{e}");
    let e = Dataset::open(&t.path().join("nope"), ScanOptions::default()).unwrap_err();
    assert!(e.to_string().contains("nope"));
}
