//! The bad-input matrix: every kind of outside input × every fault (truncated, empty,
//! wrong type, wrong size, NaN / inf values, missing companion file, non-UTF-8, huge
//! dimensions). Each cell writes a good fixture in the real layout, damages one file,
//! runs the loader the program itself uses (dataset scan + sample load, config read +
//! validate + dataset open, checkpoint load, split load, request parse + decode), and
//! asserts a typed error of the expected variant that names the file (with its line,
//! where the format has lines) or the request field. A cell that cannot exist for a
//! kind (non-UTF-8 in a PNG) is listed with the reason, so the table stays complete.
#![allow(clippy::print_stdout, clippy::print_stderr)] // tests report figures to whoever runs them

use gtpcl_data::formats::{Dataset, LoadOptions, ScanOptions};
use gtpcl_data::image::DepthImage;
use gtpcl_data::io::{
    encode_depth_png, encode_depth_tiff, encode_rgb_jpeg, encode_rgb_png, DepthCompression,
};
use gtpcl_data::split::Split;
use gtpcl_data::{DataError, Modality};
use gtpcl_fuzzing::seeds::{checkpoint_bytes, depth_image, rgb_image};
use gtpcl_fuzzing::SPLIT_IDS;
use gtpcl_import::fixture::{legacy_state_dict, zip_state_dict};
use gtpcl_import::ImportError;
use gtpcl_infer::request::decode_inputs;
use gtpcl_learn::checkpoint;
use gtpcl_learn::config::{Preset, TrainConfig};
use gtpcl_learn::import::import_checkpoint;
use gtpcl_learn::LearnError;
use gtpcl_nets::NetError;
use gtpcl_serve::{parse_request, ServeConfig};
use std::collections::HashSet;
use std::fmt;
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    Truncated,
    Empty,
    WrongType,
    WrongSize,
    NonFinite,
    MissingCompanion,
    NonUtf8,
    Huge,
}

const FAULTS: [Fault; 8] = [
    Fault::Truncated,
    Fault::Empty,
    Fault::WrongType,
    Fault::WrongSize,
    Fault::NonFinite,
    Fault::MissingCompanion,
    Fault::NonUtf8,
    Fault::Huge,
];

/// What a loader reported: the typed error's variant, what it names, its message.
#[derive(Debug)]
struct Report {
    variant: &'static str,
    names: String,
    msg: String,
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} naming `{}`: {}", self.variant, self.names, self.msg)
    }
}

fn data(e: DataError) -> Report {
    let msg = e.to_string();
    let (variant, names) = match &e {
        DataError::Io { path, .. } => ("Io", path.display().to_string()),
        DataError::Parse { path, line, .. } => ("Parse", format!("{}:{line}", path.display())),
        DataError::NotText { path, line, .. } => ("NotText", format!("{}:{line}", path.display())),
        DataError::Image { path, .. } => ("Image", path.display().to_string()),
        DataError::Missing { path, .. } => ("Missing", path.display().to_string()),
        DataError::NoLabels { path, .. } => ("NoLabels", path.display().to_string()),
        DataError::Mismatch { path, .. } => ("Mismatch", path.display().to_string()),
        DataError::Layout { path, .. } => ("Layout", path.display().to_string()),
        DataError::Invalid(f) => ("Invalid", f.field.clone()),
        DataError::InFile { path, error } => ("InFile", format!("{}: {}", path.display(), error.field)),
    };
    Report { variant, names, msg }
}

fn learn(e: LearnError) -> Report {
    let msg = e.to_string();
    let (variant, names) = match e {
        LearnError::Data(d) => return data(d),
        LearnError::Config(f) => ("Config", f.field),
        LearnError::ConfigFile { path, .. } => ("ConfigFile", path.display().to_string()),
        LearnError::Checkpoint { path, .. } => ("Checkpoint", path.display().to_string()),
        LearnError::Io { path, .. } => ("Io", path.display().to_string()),
        LearnError::Import(
            ImportError::Io { file, .. }
            | ImportError::Format { file, .. }
            | ImportError::Architecture { file, .. },
        ) => ("Import", file.display().to_string()),
        LearnError::Net(NetError::Weights { path, .. }) => ("Weights", path.display().to_string()),
        other => ("Other", format!("{other:?}")),
    };
    Report { variant, names, msg }
}

// Fixture files, relative to the fixture root.
const JQ_RGB: &str = "jq/objA/0_objA_RGB.png";
const JQ_DEPTH: &str = "jq/objA/0_objA_perfect_depth.tiff";
const JQ_GRASPS: &str = "jq/objA/0_objA_grasps.txt";
const CO_CPOS: &str = "cornell/01/pcd0100cpos.txt";
const CO_TIFF: &str = "cornell/01/pcd0100d.tiff";
const CO_PCD: &str = "cornell/01/pcd0101.txt";
const IV_ANN: &str = "iv/annotations/pcd0100r_preprocessed_1.txt";
// REGRAD V1 as released: a view folder, its grasp file beside it.
const RG_JSON: &str = "rg/train/1/1.json";
const RG_RGB: &str = "rg/train/1/1/rgb.jpg";
const RG_DEPTH: &str = "rg/train/1/1/depth.png";
const RG_CAMERA: &str = "rg/train/1/1/camera_info.json";
const CAMERA: &str = r#"{"intrinisic": [200, 0, 64, 0, 200, 48, 0, 0, 1], "extrinsic": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]]}"#;
// CBRGD: a folder per scene, Cornell-style files without the `r` suffix.
const CB_RGB: &str = "cb/tabletop/0001.png";
const CB_CPOS: &str = "cb/tabletop/0001cpos.txt";
const CB_DEPTH: &str = "cb/tabletop/0001d.tiff";
const CONFIG: &str = "train.toml";
const CKPT: &str = "run/best.safetensors";
const SPLIT: &str = "split.json";
const REQUEST: &str = "request.json";
const PUBLISHED: &str = "published/ggcnn.pt";

/// GG-CNN's state dict under its authors' names (every tensor at its real shape, small
/// values), with `conv1.weight` shaped `conv1` and its first value `first`.
fn ggcnn_state_dict(conv1: &[usize], first: f32) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let mut t: Vec<(String, Vec<usize>)> =
        vec![("conv1.weight".into(), conv1.to_vec()), ("conv1.bias".into(), vec![32])];
    for (m, w) in [
        ("conv2", [16, 32, 5, 5]),
        ("conv3", [8, 16, 3, 3]),
        ("convt1", [8, 8, 3, 3]),
        ("convt2", [8, 16, 5, 5]),
        ("convt3", [16, 32, 9, 9]),
    ] {
        let bias = if m.starts_with("convt") { w[1] } else { w[0] };
        t.push((format!("{m}.weight"), w.to_vec()));
        t.push((format!("{m}.bias"), vec![bias]));
    }
    for h in ["pos", "cos", "sin", "width"] {
        t.push((format!("{h}_output.weight"), vec![1, 32, 2, 2]));
        t.push((format!("{h}_output.bias"), vec![1]));
    }
    t.into_iter()
        .map(|(n, s)| {
            let mut v: Vec<f32> = (0..s.iter().product::<usize>()).map(|i| (i % 7) as f32 * 0.01).collect();
            if n == "conv1.weight" {
                v[0] = first;
            }
            (n, s, v)
        })
        .collect()
}

fn torch_file(t: &[(String, Vec<usize>, Vec<f32>)], zip: bool) -> Vec<u8> {
    let refs: Vec<(&str, &[usize], &[f32])> =
        t.iter().map(|(n, s, v)| (n.as_str(), &s[..], &v[..])).collect();
    if zip {
        zip_state_dict(&refs)
    } else {
        legacy_state_dict(&refs)
    }
}

/// `bytes` with the first `from` replaced by `to` (same length).
fn patched(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    let i = bytes.windows(from.len()).position(|w| w == from).expect("pattern in fixture");
    let mut b = bytes.to_vec();
    b[i..i + to.len()].copy_from_slice(to);
    b
}

const PCD_HEADER: &str = "# .PCD v.7 - Point Cloud Data file format\nVERSION .7\nFIELDS x y z rgb index\n\
                          SIZE 4 4 4 4 4\nTYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n";

fn put(root: &Path, rel: &str, bytes: &[u8]) {
    let p = root.join(rel);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, bytes).unwrap();
}

fn remove(root: &Path, rel: &str) {
    std::fs::remove_file(root.join(rel)).unwrap();
}

fn png(w: usize, h: usize) -> Vec<u8> {
    encode_rgb_png(&rgb_image(w, h)).unwrap()
}

fn jpeg(w: usize, h: usize) -> Vec<u8> {
    encode_rgb_jpeg(&rgb_image(w, h), 90).unwrap()
}

fn tiff(w: usize, h: usize) -> Vec<u8> {
    encode_depth_tiff(&depth_image(w, h), -1.0, DepthCompression::Lzw).unwrap()
}

fn tiff_of(values: f32, w: usize, h: usize) -> Vec<u8> {
    encode_depth_tiff(&DepthImage::from_raw(w, h, vec![values; w * h]), values, DepthCompression::None)
        .unwrap()
}

fn half(root: &Path, rel: &str) {
    let b = std::fs::read(root.join(rel)).unwrap();
    put(root, rel, &b[..b.len() / 2]);
}

fn toml(root: &Path, network: &str) -> String {
    format!(
        "seed = 0\n[data]\ndir = \"{}\"\nmodality = \"rgbd\"\nlabel_ratio = 0.3\n[network]\n{network}\n\
         [optim]\nlr = 1e-3\nbatch_size = 8\n",
        root.join("jq").display()
    )
}

fn request(rgb: &[u8], depth: &[u8], extra: &str) -> Vec<u8> {
    use base64::Engine;
    let e = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
    format!(r#"{{"rgb": "{}", "depth": "{}"{extra}}}"#, e(rgb), e(depth)).into_bytes()
}

/// Every kind's good files.
fn fixtures(root: &Path) {
    put(root, JQ_RGB, &png(64, 64));
    put(root, JQ_DEPTH, &tiff(64, 64));
    put(root, JQ_GRASPS, b"32;32;10;20;8\n30;30;-45;16;6\n");
    for n in ["0100", "0101"] {
        put(root, &format!("cornell/01/pcd{n}r.png"), &png(640, 480));
        put(root, &format!("cornell/01/pcd{n}cpos.txt"), b"300 200\n340 200\n340 220\n300 220\n");
    }
    put(root, CO_TIFF, &tiff(640, 480));
    put(
        root,
        CO_PCD,
        format!("{PCD_HEADER}0 0 600 4.2e6 0\n100 0 600 4.2e6 641\n0 50 700 4.2e6 1000\n").as_bytes(),
    );
    put(root, "iv/images/pcd0100r_preprocessed_1.png", &png(224, 224));
    put(root, IV_ANN, b"10 90 100 130 120\n");
    put(root, RG_RGB, &jpeg(128, 96));
    put(root, RG_DEPTH, &encode_depth_png(&depth_image(128, 96), 0.001).unwrap());
    put(root, RG_CAMERA, CAMERA.as_bytes());
    put(root, RG_JSON, br#"[[1.0, [[64, 48], [30, 10], -15.0], [0.8, 0.5, 0.5, 1.8]]]"#);
    put(root, CB_RGB, &png(64, 48));
    put(root, CB_DEPTH, &tiff(64, 48));
    put(root, CB_CPOS, b"30 20\n40 20\n40 25\n30 25\n");
    put(root, CONFIG, toml(root, "network = \"gt\"\nin_channels = 4").as_bytes());
    put(root, CKPT, &checkpoint_bytes(Preset::GtSmall, Modality::Rgbd).unwrap());
    let split = serde_json::json!({"kind": {"kind": "image-wise", "test_fraction": 0.34, "seed": 0},
        "train": ["0_a", "1_a", "2_b", "3_b"], "test": ["4_c", "5_c"]});
    put(root, SPLIT, split.to_string().as_bytes());
    let req = request(
        &png(48, 40),
        &encode_depth_tiff(&depth_image(48, 40), -1.0, DepthCompression::None).unwrap(),
        "",
    );
    put(root, REQUEST, &req);
    put(root, PUBLISHED, &torch_file(&ggcnn_state_dict(&[32, 1, 9, 9], 0.5), false));
}

fn load_dataset(root: &Path, sub: &str, id: Option<&str>, opts: LoadOptions) -> Result<(), Report> {
    let ds = Dataset::open(&root.join(sub), ScanOptions::default()).map_err(data)?;
    let i = id.map(|id| ds.index_of(id).expect("fixture id")).unwrap_or(0);
    ds.load(i, &opts).map(|_| ()).map_err(data)
}

/// The loader each kind goes through, as the program does.
fn load(kind: &str, root: &Path) -> Result<(), Report> {
    let all = LoadOptions::default();
    match kind {
        "jacquard grasps" | "jacquard rgb" | "jacquard depth" => load_dataset(root, "jq", None, all),
        "cornell cpos" => load_dataset(root, "cornell", Some("pcd0100"), all),
        "cornell pcd" => load_dataset(root, "cornell", Some("pcd0101"), all),
        "ivalab annotations" => load_dataset(root, "iv", None, LoadOptions { depth: false, ..all }),
        "regrad json" | "regrad camera" | "depth png" | "jpeg rgb" => {
            load_dataset(root, "rg", Some("train/1/1"), all)
        }
        "cbrgd scene" => load_dataset(root, "cb", Some("tabletop/0001"), all),
        "train config" => {
            let c = TrainConfig::from_toml_file(&root.join(CONFIG)).map_err(learn)?;
            c.validate().map_err(learn)?;
            Dataset::open(&c.data.dir, ScanOptions::default()).map(|_| ()).map_err(data)
        }
        "checkpoint" => checkpoint::load(&root.join(CKPT)).map(|_| ()).map_err(learn),
        "split" => {
            let known: HashSet<&str> = SPLIT_IDS.into_iter().collect();
            Split::load(&root.join(SPLIT), &known).map(|_| ()).map_err(data)
        }
        "request" => {
            let body = std::fs::read(root.join(REQUEST)).unwrap();
            let cfg = ServeConfig { max_pixels: 1 << 20, ..ServeConfig::default() };
            let gtpcl_serve::Inputs { rgb, depth, opts, .. } =
                parse_request(&body, &cfg).map_err(|e| Report {
                    variant: "Http400",
                    names: e.field.clone().unwrap_or_else(|| "body".into()),
                    msg: e.error.clone(),
                })?;
            decode_inputs(Modality::Rgbd, rgb.as_deref(), depth.as_deref(), &opts).map(|_| ()).map_err(|e| {
                Report {
                    variant: if e.too_large { "TooLarge" } else { "Request" },
                    names: e.error.field,
                    msg: e.error.msg,
                }
            })
        }
        "published checkpoint" => {
            import_checkpoint(&root.join(PUBLISHED), &root.join("imported.safetensors"), &Default::default())
                .map(|_| ())
                .map_err(learn)
        }
        k => panic!("unknown kind {k}"),
    }
}

/// One cell: damage the fixture, expect `variant` naming something that ends with
/// `names` and a message containing `says`.
struct Cell {
    kind: &'static str,
    fault: Fault,
    damage: Box<dyn Fn(&Path)>,
    variant: &'static str,
    names: String,
    says: &'static str,
}

/// A cell that cannot exist, and why.
struct NotApplicable {
    kind: &'static str,
    fault: Fault,
    why: &'static str,
}

fn cell(
    kind: &'static str,
    fault: Fault,
    damage: impl Fn(&Path) + 'static,
    variant: &'static str,
    names: &str,
    says: &'static str,
) -> Cell {
    Cell { kind, fault, damage: Box::new(damage), variant, names: names.to_string(), says }
}

fn na(kind: &'static str, fault: Fault, why: &'static str) -> NotApplicable {
    NotApplicable { kind, fault, why }
}

const KINDS: [&str; 16] = [
    "jacquard grasps",
    "jacquard rgb",
    "jacquard depth",
    "cornell cpos",
    "cornell pcd",
    "ivalab annotations",
    "regrad json",
    "regrad camera",
    "depth png",
    "jpeg rgb",
    "cbrgd scene",
    "train config",
    "checkpoint",
    "published checkpoint",
    "split",
    "request",
];

/// The checkpoint's header JSON rewritten by `f` (the length prefix follows).
fn rewrite_header(root: &Path, f: impl Fn(&str) -> String) {
    let b = std::fs::read(root.join(CKPT)).unwrap();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let header = f(std::str::from_utf8(&b[8..8 + n]).unwrap());
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&b[8 + n..]);
    put(root, CKPT, &out);
}

#[rustfmt::skip] // one cell per line: the table reads as a table
fn cells() -> (Vec<Cell>, Vec<NotApplicable>) {
    use Fault::*;
    let g = "0_objA_grasps.txt";
    let cells = vec![
        // Jacquard grasps.
        cell("jacquard grasps", Truncated, |r| put(r, JQ_GRASPS, b"32;32;10;20;8\n30;30;-4"), "Parse", &format!("{g}:2"), "fields"),
        cell("jacquard grasps", Empty, |r| put(r, JQ_GRASPS, b""), "NoLabels", g, "no grasp rectangles"),
        cell("jacquard grasps", WrongType, |r| put(r, JQ_GRASPS, b"32;32;ten;20;8\n"), "Parse", &format!("{g}:1"), "theta"),
        cell("jacquard grasps", WrongSize, |r| put(r, JQ_GRASPS, b"32;32;10;20\n"), "Parse", &format!("{g}:1"), "4 fields"),
        cell("jacquard grasps", NonFinite, |r| put(r, JQ_GRASPS, b"32;32;NaN;20;8\n32;inf;10;20;8\n"), "NoLabels", g, "2 dropped"),
        cell("jacquard grasps", MissingCompanion, |r| remove(r, JQ_GRASPS), "Missing", g, "grasp label file"),
        cell("jacquard grasps", NonUtf8, |r| put(r, JQ_GRASPS, b"32;32;10;20;8\n\xff\xfe\n"), "NotText", &format!("{g}:2"), "UTF-8"),
        cell("jacquard grasps", Huge, |r| put(r, JQ_GRASPS, b"1e300;32;10;20;8\n32;32;10;1e300;8\n"), "NoLabels", g, "2 dropped"),
        // Jacquard RGB.
        cell("jacquard rgb", Truncated, |r| half(r, JQ_RGB), "Image", "0_objA_RGB.png", "PNG"),
        cell("jacquard rgb", Empty, |r| put(r, JQ_RGB, b""), "Image", "0_objA_RGB.png", "PNG"),
        cell("jacquard rgb", WrongType, |r| put(r, JQ_RGB, &tiff(64, 64)), "Image", "0_objA_RGB.png", "PNG"),
        cell("jacquard rgb", WrongSize, |r| put(r, JQ_RGB, &png(32, 32)), "Mismatch", "0_objA_perfect_depth.tiff", "32×32"),
        cell("jacquard rgb", MissingCompanion, |r| remove(r, JQ_RGB), "Layout", "jq", "no"),
        cell("jacquard rgb", Huge, |r| put(r, JQ_RGB, &png(20_000, 1)), "Image", "0_objA_RGB.png", "limit"),
        // Jacquard depth.
        cell("jacquard depth", Truncated, |r| half(r, JQ_DEPTH), "Image", "0_objA_perfect_depth.tiff", "TIFF"),
        cell("jacquard depth", Empty, |r| put(r, JQ_DEPTH, b""), "Image", "0_objA_perfect_depth.tiff", "TIFF"),
        cell("jacquard depth", WrongType, |r| put(r, JQ_DEPTH, &png(64, 64)), "Image", "0_objA_perfect_depth.tiff", "TIFF"),
        cell("jacquard depth", WrongSize, |r| put(r, JQ_DEPTH, &tiff(32, 32)), "Mismatch", "0_objA_perfect_depth.tiff", "32×32"),
        cell("jacquard depth", NonFinite, |r| put(r, JQ_DEPTH, &tiff_of(f32::INFINITY, 64, 64)), "Image", "0_objA_perfect_depth.tiff", "no valid depth"),
        cell("jacquard depth", MissingCompanion, |r| remove(r, JQ_DEPTH), "Missing", "0_objA_RGB.png", "depth image"),
        cell("jacquard depth", Huge, |r| put(r, JQ_DEPTH, &tiff(20_000, 1)), "Image", "0_objA_perfect_depth.tiff", "16384"),
        // Cornell cpos.
        cell("cornell cpos", Truncated, |r| put(r, CO_CPOS, b"300 200\n340 200\n340 220\n300 220\n1 1\n2 2\n"), "Parse", "pcd0100cpos.txt:5", "4"),
        cell("cornell cpos", Empty, |r| put(r, CO_CPOS, b""), "NoLabels", "pcd0100cpos.txt", "no grasp rectangles"),
        cell("cornell cpos", WrongType, |r| put(r, CO_CPOS, b"abc 200\n"), "Parse", "pcd0100cpos.txt:1", "not a number"),
        cell("cornell cpos", WrongSize, |r| put(r, CO_CPOS, b"300 200 1\n"), "Parse", "pcd0100cpos.txt:1", "3 fields"),
        cell("cornell cpos", NonFinite, |r| put(r, CO_CPOS, b"NaN NaN\nNaN NaN\nNaN NaN\nNaN NaN\ninf 1\n2 2\n3 3\n4 4\n"), "NoLabels", "pcd0100cpos.txt", "2 dropped"),
        cell("cornell cpos", MissingCompanion, |r| remove(r, CO_TIFF), "Missing", "pcd0100r.png", "depth image"),
        cell("cornell cpos", NonUtf8, |r| put(r, CO_CPOS, b"300 200\n\xc3\x28 1\n"), "NotText", "pcd0100cpos.txt:2", "UTF-8"),
        cell("cornell cpos", Huge, |r| put(r, CO_CPOS, b"1e300 200\n1e300 210\n-1e300 210\n-1e300 200\n"), "NoLabels", "pcd0100cpos.txt", "1 dropped"),
        // Cornell point cloud.
        cell("cornell pcd", Truncated, |r| put(r, CO_PCD, format!("{PCD_HEADER}0 0 600 4.2e6 0\n100 0 6").as_bytes()), "Parse", "pcd0101.txt:12", "expected 5 fields"),
        cell("cornell pcd", Empty, |r| put(r, CO_PCD, b""), "Parse", "pcd0101.txt:1", "DATA ascii"),
        cell("cornell pcd", WrongType, |r| put(r, CO_PCD, PCD_HEADER.replace("DATA ascii", "DATA binary").as_bytes()), "Parse", "pcd0101.txt:10", "binary"),
        cell("cornell pcd", WrongSize, |r| put(r, CO_PCD, format!("{PCD_HEADER}0 0 600 4.2e6 307200\n").as_bytes()), "Parse", "pcd0101.txt:11", "outside the 640×480 frame"),
        cell("cornell pcd", NonFinite, |r| put(r, CO_PCD, format!("{PCD_HEADER}nan nan nan 4.2e6 0\ninf 0 1 4.2e6 1\n").as_bytes()), "Image", "pcd0101.txt", "no valid depth"),
        cell("cornell pcd", MissingCompanion, |r| remove(r, CO_PCD), "Missing", "pcd0101r.png", "depth image"),
        cell("cornell pcd", NonUtf8, |r| put(r, CO_PCD, &[format!("{PCD_HEADER}0 0 600 ").as_bytes(), b"\xff 1\n"].concat()), "NotText", "pcd0101.txt:11", "UTF-8"),
        cell("cornell pcd", Huge, |r| put(r, CO_PCD, format!("{PCD_HEADER}0 0 600 4.2e6 1e15\n").as_bytes()), "Parse", "pcd0101.txt:11", "outside"),
        // ivalab annotations.
        cell("ivalab annotations", Truncated, |r| put(r, IV_ANN, b"10 90 100 13"), "Parse", "pcd0100r_preprocessed_1.txt:1", "4 fields"),
        cell("ivalab annotations", Empty, |r| put(r, IV_ANN, b""), "NoLabels", "pcd0100r_preprocessed_1.txt", "no grasp"),
        cell("ivalab annotations", WrongType, |r| put(r, IV_ANN, b"x 90 100 130 120\n"), "Parse", "pcd0100r_preprocessed_1.txt:1", "angle class"),
        cell("ivalab annotations", WrongSize, |r| put(r, IV_ANN, b"10 90 100 130 120 7\n"), "Parse", "pcd0100r_preprocessed_1.txt:1", "6 fields"),
        cell("ivalab annotations", NonFinite, |r| put(r, IV_ANN, b"10 NaN 100 130 120\n10 90 inf 130 120\n"), "NoLabels", "pcd0100r_preprocessed_1.txt", "2 dropped"),
        cell("ivalab annotations", MissingCompanion, |r| remove(r, IV_ANN), "Missing", "pcd0100r_preprocessed_1.txt", "grasp label file"),
        cell("ivalab annotations", NonUtf8, |r| put(r, IV_ANN, b"10 90 100 130 120\n\x80\n"), "NotText", "pcd0100r_preprocessed_1.txt:2", "UTF-8"),
        cell("ivalab annotations", Huge, |r| put(r, IV_ANN, b"10 90 100 1e300 120\n"), "NoLabels", "pcd0100r_preprocessed_1.txt", "1 dropped"),
        // REGRAD JSON.
        cell("regrad json", Truncated, |r| put(r, RG_JSON, b"[[1, [[64, 48], [30"), "Parse", "1.json:1", "invalid JSON"),
        cell("regrad json", Empty, |r| put(r, RG_JSON, b""), "Parse", "1.json:1", "invalid JSON"),
        cell("regrad json", WrongType, |r| put(r, RG_JSON, br#"[["a", "b"]]"#), "InFile", "1.json: entry 1", "no rotated box"),
        cell("regrad json", WrongSize, |r| put(r, RG_JSON, br#"[[1, [[64, 48, 3], [30, 10], -15.0], [0.8]]]"#), "InFile", "1.json: entry 1", "pair"),
        cell("regrad json", NonFinite, |r| put(r, RG_JSON, br#"[[1, [[64, 48], [30, 10], NaN], [0.8]], [1, [[64, 48], [30, 10], -5], [NaN]]]"#), "NoLabels", "1.json", "2 dropped"),
        cell("regrad json", MissingCompanion, |r| remove(r, RG_DEPTH), "Missing", "rgb.jpg", "depth image"),
        cell("regrad json", NonUtf8, |r| put(r, RG_JSON, b"[[1, [[64, 48], [30, 10], -15.0], [\"\xff\"]]]"), "NotText", "1.json:1", "UTF-8"),
        cell("regrad json", Huge, |r| put(r, RG_JSON, br#"[[1, [[64, 48], [1e300, 10], -15.0], [0.8]]]"#), "NoLabels", "1.json", "1 dropped"),
        // REGRAD camera_info.json (read for the opening rule).
        cell("regrad camera", Truncated, |r| half(r, RG_CAMERA), "Parse", "camera_info.json:1", "invalid JSON"),
        cell("regrad camera", Empty, |r| put(r, RG_CAMERA, b""), "Parse", "camera_info.json:1", "invalid JSON"),
        cell("regrad camera", WrongType, |r| put(r, RG_CAMERA, br#"{"intrinisic": "K", "extrinsic": 5}"#), "InFile", "camera_info.json: intrinisic", "9 numbers"),
        cell("regrad camera", WrongSize, |r| put(r, RG_CAMERA, CAMERA.replace("0, 0, 1]", "0]").as_bytes()), "InFile", "camera_info.json: intrinisic", "9 numbers"),
        cell("regrad camera", NonFinite, |r| put(r, RG_CAMERA, CAMERA.replace("[200, 0", "[NaN, 0").as_bytes()), "InFile", "camera_info.json: intrinisic", "positive fx"),
        cell("regrad camera", MissingCompanion, |r| remove(r, RG_CAMERA), "Layout", "rg", "camera_info.json"),
        cell("regrad camera", NonUtf8, |r| put(r, RG_CAMERA, b"{\"intrinisic\": \"\xff\"}"), "NotText", "camera_info.json:1", "UTF-8"),
        // Depth PNG (REGRAD's uint16 millimetres).
        cell("depth png", Truncated, |r| half(r, RG_DEPTH), "Image", "depth.png", "PNG"),
        cell("depth png", Empty, |r| put(r, RG_DEPTH, b""), "Image", "depth.png", "PNG"),
        cell("depth png", WrongType, |r| put(r, RG_DEPTH, &png(128, 96)), "Image", "depth.png", "16-bit grey"),
        cell("depth png", WrongSize, |r| put(r, RG_DEPTH, &encode_depth_png(&depth_image(64, 48), 0.001).unwrap()), "Mismatch", "depth.png", "64×48"),
        cell("depth png", NonFinite, |r| put(r, RG_DEPTH, &encode_depth_png(&DepthImage::from_raw(128, 96, vec![f32::NAN; 128 * 96]), 0.001).unwrap()), "Image", "depth.png", "no valid depth"),
        cell("depth png", MissingCompanion, |r| remove(r, RG_RGB), "Missing", "depth.png", "RGB image"),
        cell("depth png", Huge, |r| put(r, RG_DEPTH, &encode_depth_png(&DepthImage::from_raw(20_000, 1, vec![1.0; 20_000]), 0.001).unwrap()), "Image", "depth.png", "limit"),
        // JPEG RGB (REGRAD's rgb.jpg).
        cell("jpeg rgb", Truncated, |r| { let b = std::fs::read(r.join(RG_RGB)).unwrap(); put(r, RG_RGB, &b[..40]) }, "Image", "rgb.jpg", "JPEG"),
        cell("jpeg rgb", Empty, |r| put(r, RG_RGB, b""), "Image", "rgb.jpg", "PNG or a JPEG"),
        cell("jpeg rgb", WrongType, |r| put(r, RG_RGB, &tiff(128, 96)), "Image", "rgb.jpg", "PNG or a JPEG"),
        cell("jpeg rgb", WrongSize, |r| put(r, RG_RGB, &jpeg(64, 48)), "Mismatch", "depth.png", "64×48"),
        cell("jpeg rgb", MissingCompanion, |r| remove(r, RG_DEPTH), "Missing", "rgb.jpg", "depth image"),
        cell("jpeg rgb", Huge, |r| put(r, RG_RGB, &jpeg(20_000, 1)), "Image", "rgb.jpg", "limit"),
        // CBRGD scene folder (cpos with its PNG and depth TIFF).
        cell("cbrgd scene", Truncated, |r| put(r, CB_CPOS, b"30 20\n40 20\n40 25\n30 25\n1 1\n2 2\n"), "Parse", "0001cpos.txt:5", "4"),
        cell("cbrgd scene", Empty, |r| put(r, CB_CPOS, b""), "NoLabels", "0001cpos.txt", "no grasp rectangles"),
        cell("cbrgd scene", WrongType, |r| put(r, CB_CPOS, b"abc 20\n"), "Parse", "0001cpos.txt:1", "not a number"),
        cell("cbrgd scene", WrongSize, |r| put(r, CB_DEPTH, &tiff(32, 32)), "Mismatch", "0001d.tiff", "32×32"),
        cell("cbrgd scene", NonFinite, |r| put(r, CB_CPOS, b"NaN 20\n40 20\n40 25\n30 25\n"), "NoLabels", "0001cpos.txt", "1 dropped"),
        cell("cbrgd scene", MissingCompanion, |r| remove(r, CB_DEPTH), "Missing", "0001.png", "depth image"),
        cell("cbrgd scene", NonUtf8, |r| put(r, CB_CPOS, b"30 20\n\xc3\x28 1\n"), "NotText", "0001cpos.txt:2", "UTF-8"),
        cell("cbrgd scene", Huge, |r| put(r, CB_RGB, &png(20_000, 1)), "Image", "0001.png", "limit"),
        // Training config.
        cell("train config", Truncated, |r| { let t = toml(r, "network = \"gt\"\nin_channels = 4"); put(r, CONFIG, &t.as_bytes()[..t.find("[network]").unwrap() + 5]) }, "ConfigFile", "train.toml", "line 6"),
        cell("train config", Empty, |r| put(r, CONFIG, b""), "ConfigFile", "train.toml", "missing field `data`"),
        cell("train config", WrongType, |r| put(r, CONFIG, toml(r, "network = \"gt\"\nin_channels = 4").replace("lr = 1e-3", "lr = \"fast\"").as_bytes()), "ConfigFile", "train.toml", "line 10"),
        cell("train config", WrongSize, |r| put(r, CONFIG, toml(r, "network = \"gt\"\nin_channels = 4\ndims = [32, 64, 128]").as_bytes()), "ConfigFile", "train.toml", "invalid length 3"),
        cell("train config", NonFinite, |r| put(r, CONFIG, toml(r, "network = \"gt\"\nin_channels = 4").replace("lr = 1e-3", "lr = nan").as_bytes()), "Config", "optim.lr", "positive"),
        cell("train config", MissingCompanion, |r| std::fs::remove_dir_all(r.join("jq")).unwrap(), "Missing", "jq", "dataset folder"),
        cell("train config", NonUtf8, |r| put(r, CONFIG, &[toml(r, "network = \"gt\"\nin_channels = 4").as_bytes(), b"# \xff\n"].concat()), "NotText", "train.toml:12", "UTF-8"),
        cell("train config", Huge, |r| put(r, CONFIG, toml(r, "network = \"gt\"\nin_channels = 4\ndims = [100000, 128]\nheads = [4, 8]").as_bytes()), "Config", "network.dims[0]", "4096"),
        // Checkpoint.
        cell("checkpoint", Truncated, |r| half(r, CKPT), "Checkpoint", "best.safetensors", "not a safetensors file"),
        cell("checkpoint", Empty, |r| put(r, CKPT, b""), "Checkpoint", "best.safetensors", "not a safetensors file"),
        cell("checkpoint", WrongType, |r| put(r, CKPT, &png(8, 8)), "Checkpoint", "best.safetensors", "not a safetensors file"),
        cell("checkpoint", WrongSize, |r| rewrite_header(r, |h| h.replacen("[2,3]", "[2,4]", 1)), "Checkpoint", "best.safetensors", "not a safetensors file"),
        cell("checkpoint", NonFinite, |r| {
            let mut meta = std::collections::HashMap::new();
            meta.insert("k".to_string(), "v".to_string());
            let t = tch::Tensor::from_slice(&[1.0f32, f32::NAN]);
            put(r, CKPT, &checkpoint::to_bytes(&[("head.weight".into(), t)], meta).unwrap())
        }, "Checkpoint", "best.safetensors", "NaN or infinite"),
        cell("checkpoint", MissingCompanion, |r| rewrite_header(r, |h| h.replacen("gtpcl.config", "gtpcl.conf1g", 1)), "Checkpoint", "best.safetensors", "no `gtpcl.config`"),
        cell("checkpoint", NonUtf8, |r| {
            let mut b = std::fs::read(r.join(CKPT)).unwrap();
            let at = b.windows(12).position(|w| w == b"gtpcl.config").unwrap();
            b[at] = 0xff;
            put(r, CKPT, &b)
        }, "Checkpoint", "best.safetensors", "not a safetensors file"),
        cell("checkpoint", Huge, |r| rewrite_header(r, |h| h.replace(r#"\"dims\":[32,64]"#, r#"\"dims\":[100000,64]"#)), "Checkpoint", "best.safetensors", "dims[0]"),
        // Split file.
        cell("split", Truncated, |r| half(r, SPLIT), "Parse", "split.json:1", "EOF"),
        cell("split", Empty, |r| put(r, SPLIT, b""), "Parse", "split.json:1", "EOF"),
        cell("split", WrongType, |r| put(r, SPLIT, br#"{"kind": {"kind": "image-wise", "test_fraction": 0.3, "seed": 0}, "train": 5, "test": []}"#), "Parse", "split.json:1", "invalid type"),
        cell("split", WrongSize, |r| put(r, SPLIT, br#"{"kind": {"kind": "image-wise", "test_fraction": 0.3, "seed": 0}, "train": ["0_a"], "test": ["0_a"]}"#), "InFile", "split.json: id 0_a", "both"),
        cell("split", NonFinite, |r| put(r, SPLIT, br#"{"kind": {"kind": "image-wise", "test_fraction": 1e999, "seed": 0}, "train": [], "test": []}"#), "Parse", "split.json:1", "out of range"),
        cell("split", MissingCompanion, |r| put(r, SPLIT, br#"{"kind": {"kind": "image-wise", "test_fraction": 0.3, "seed": 0}, "train": ["9_z"], "test": []}"#), "InFile", "split.json: id 9_z", "not in the dataset"),
        cell("split", NonUtf8, |r| put(r, SPLIT, b"{\"kind\": \"\xff\"}"), "NotText", "split.json:1", "UTF-8"),
        // Service request.
        cell("request", Truncated, |r| half(r, REQUEST), "Http400", "depth", "EOF"),
        cell("request", Empty, |r| put(r, REQUEST, b""), "Http400", "body", "EOF"),
        cell("request", WrongType, |r| put(r, REQUEST, &request(&png(48, 40), &tiff(48, 40), r#", "grasps": "five""#)), "Http400", "grasps", "invalid type"),
        cell("request", WrongSize, |r| put(r, REQUEST, &request(&png(48, 40), &tiff(32, 32), "")), "Request", "depth", "32×32"),
        cell("request", NonFinite, |r| put(r, REQUEST, &request(&png(48, 40), &tiff_of(f32::NAN, 48, 40), "")), "Request", "depth", "no valid depth"),
        cell("request", MissingCompanion, |r| {
            use base64::Engine;
            let rgb = base64::engine::general_purpose::STANDARD.encode(png(48, 40));
            let body = format!(r#"{{"rgb": "{rgb}", "intrinsics": {{"fx": 600, "fy": 600, "cx": 24, "cy": 20}}}}"#);
            put(r, REQUEST, body.as_bytes())
        }, "Request", "depth", "needs a depth image"),
        cell("request", NonUtf8, |r| put(r, REQUEST, b"{\"rgb\": \"\xff\xfe\"}"), "Http400", "rgb", "invalid unicode"),
        cell("request", Huge, |r| put(r, REQUEST, &request(&png(1100, 1000), &tiff(1100, 1000), "")), "TooLarge", "rgb", "limit"),
        // Published PyTorch checkpoints (`gtpcl import`), GG-CNN as a legacy-format state dict.
        cell("published checkpoint", Truncated, |r| half(r, PUBLISHED), "Import", "ggcnn.pt", "truncated"),
        cell("published checkpoint", Empty, |r| put(r, PUBLISHED, b""), "Import", "ggcnn.pt", "neither a PyTorch file"),
        cell("published checkpoint", WrongType, |r| put(r, PUBLISHED, &png(8, 8)), "Import", "ggcnn.pt", "neither a PyTorch file"),
        cell("published checkpoint", WrongSize, |r| put(r, PUBLISHED, &torch_file(&ggcnn_state_dict(&[32, 1, 9, 8], 0.5), false)), "Weights", "ggcnn.pt", "has shape"),
        cell("published checkpoint", NonFinite, |r| put(r, PUBLISHED, &torch_file(&ggcnn_state_dict(&[32, 1, 9, 9], f32::NAN), false)), "Import", "ggcnn.pt", "NaN"),
        cell("published checkpoint", MissingCompanion, |r| {
            let z = torch_file(&ggcnn_state_dict(&[32, 1, 9, 9], 0.5), true);
            put(r, PUBLISHED, &patched(&patched(&z, b"archive/data/0", b"archive/data/X"), b"archive/data/0", b"archive/data/X"))
        }, "Import", "ggcnn.pt", "archive/data/0"),
        cell("published checkpoint", NonUtf8, |r| {
            let b = std::fs::read(r.join(PUBLISHED)).unwrap();
            put(r, PUBLISHED, &patched(&b, b"conv1.weight", b"conv\xff.weight"))
        }, "Import", "ggcnn.pt", "not UTF-8"),
        cell("published checkpoint", Huge, |r| put(r, PUBLISHED, &torch_file(&[("conv1.weight".into(), vec![1 << 20, 1 << 20, 9, 9], vec![0.5])], false)), "Import", "ggcnn.pt", "elements"),
    ];
    let na = vec![
        na("jacquard rgb", NonFinite, "8-bit integer pixels hold no NaN or inf"),
        na("jacquard rgb", NonUtf8, "binary format"),
        na("jacquard depth", NonUtf8, "binary format"),
        na("depth png", NonUtf8, "binary format"),
        na("regrad camera", Huge, "no sizes in it: any finite, positive focal length is a legal camera"),
        na("jpeg rgb", NonFinite, "8-bit integer pixels hold no NaN or inf"),
        na("jpeg rgb", NonUtf8, "binary format"),
        na("split", Huge, "a split is a list of ids: no dimension to exceed"),
    ];
    (cells, na)
}

#[test]
fn every_kind_and_fault_gives_a_typed_error_naming_the_file_or_field() {
    let (cells, na) = cells();
    // The matrix is complete: every (kind, fault) is a cell or has a reason not to be.
    for k in KINDS {
        for f in FAULTS {
            let n = cells.iter().filter(|c| c.kind == k && c.fault == f).count()
                + na.iter().filter(|c| c.kind == k && c.fault == f).count();
            assert_eq!(n, 1, "{k} × {f:?}: {n} entries");
        }
    }
    let mut failures = Vec::new();
    let mut table =
        format!("| kind | {} |\n|---|{}\n", FAULTS.map(|f| format!("{f:?}")).join(" | "), "---|".repeat(8));
    for k in KINDS {
        table += &format!("| {k} |");
        for f in FAULTS {
            let Some(c) = cells.iter().find(|c| c.kind == k && c.fault == f) else {
                table += " n/a |";
                continue;
            };
            let t = tempfile::tempdir().unwrap();
            fixtures(t.path());
            load(k, t.path()).unwrap_or_else(|e| panic!("{k}: the good fixture fails: {e}"));
            (c.damage)(t.path());
            let got = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| load(k, t.path())));
            let verdict = match got {
                Err(_) => format!("PANIC (expected {})", c.variant),
                Ok(Ok(())) => format!("loaded (expected {})", c.variant),
                Ok(Err(r)) => {
                    let names_ok = r.names.ends_with(c.names.as_str());
                    if r.variant == c.variant && names_ok && r.msg.contains(c.says) {
                        table += &format!(" {} |", r.variant);
                        continue;
                    }
                    format!("{r} — expected {} naming …{} saying `{}`", c.variant, c.names, c.says)
                }
            };
            table += " FAIL |";
            failures.push(format!("{k} × {f:?}: {verdict}"));
        }
        table += "\n";
    }
    for n in &na {
        table += &format!("\nn/a {} × {:?}: {}", n.kind, n.fault, n.why);
    }
    println!("{table}");
    assert!(failures.is_empty(), "{} cells fail:\n{}", failures.len(), failures.join("\n"));
}
