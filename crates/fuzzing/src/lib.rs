//! The bodies of gtpcl's fuzz targets: one per parser of data that comes from outside
//! (dataset label files, point clouds, images, config files, checkpoints, service
//! requests). Each body feeds the bytes to the same function the program uses and
//! checks what must hold for *any* input:
//!
//! - it returns — no panic, no overflow, no allocation beyond the format's limits;
//! - an error names the file (or, for a request, the field) it is about;
//! - a success is sound: label rectangles have finite corners, image buffers match
//!   their stated size, depth is positive or a NaN hole, a header's size agrees with the
//!   decoded image, an accepted config survives the JSON round trip its run directory
//!   and checkpoints rely on.
//!
//! The cargo-fuzz crate in `fuzz/` wraps each [`Target`] in a libFuzzer entry point;
//! [`seeds`] builds their seed corpora in the real formats; the tests below run every
//! target over every seed and over each input fuzzing has found (`fuzz/regressions/`),
//! so a crash once found stays a test.
#![deny(missing_docs)]

pub mod seeds;

use gtpcl_data::formats::{cornell, ivalab, jacquard, regrad, ParsedLabels};
use gtpcl_data::io;
use gtpcl_data::split::Split;
use gtpcl_data::Modality;
use gtpcl_infer::request::decode_inputs;
use gtpcl_learn::checkpoint;
use gtpcl_learn::config::TrainConfig;
use gtpcl_serve::{parse_request, ServeConfig};
use std::collections::HashSet;
use std::path::Path;

/// One fuzz target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Target {
    /// Cornell `pcdNNNNcpos.txt` rectangles (and `z.txt` object ids).
    CornellCpos,
    /// Cornell ASCII point clouds (`pcdNNNN.txt`) → depth.
    CornellPcd,
    /// Jacquard `*_grasps.txt`.
    JacquardGrasps,
    /// ivalab Cornell crops' annotations (`cls xmin ymin xmax ymax`).
    IvalabAnnotations,
    /// REGRAD grasp JSON.
    RegradGrasps,
    /// PNG / TIFF / JPEG headers, RGB PNG or JPEG, 16-bit depth PNG, float depth TIFF.
    Images,
    /// Training config TOML.
    TrainConfig,
    /// Checkpoint files: safetensors header, tensors, config / model card / state.
    Checkpoint,
    /// Published PyTorch checkpoints (`gtpcl import`): legacy and zip `torch.save`
    /// files, their pickles, and the authors' names.
    TorchCheckpoint,
    /// Saved split JSON.
    Split,
    /// The service's `POST /v1/grasps` body, up to the network's input.
    ServiceRequest,
}

impl Target {
    /// Every target.
    pub const ALL: [Target; 11] = [
        Target::CornellCpos,
        Target::CornellPcd,
        Target::JacquardGrasps,
        Target::IvalabAnnotations,
        Target::RegradGrasps,
        Target::Images,
        Target::TrainConfig,
        Target::Checkpoint,
        Target::TorchCheckpoint,
        Target::Split,
        Target::ServiceRequest,
    ];

    /// The target's name (its cargo-fuzz binary and corpus folder).
    pub fn name(self) -> &'static str {
        match self {
            Target::CornellCpos => "cornell_cpos",
            Target::CornellPcd => "cornell_pcd",
            Target::JacquardGrasps => "jacquard_grasps",
            Target::IvalabAnnotations => "ivalab_annotations",
            Target::RegradGrasps => "regrad_grasps",
            Target::Images => "images",
            Target::TrainConfig => "train_config",
            Target::Checkpoint => "checkpoint",
            Target::TorchCheckpoint => "torch_checkpoint",
            Target::Split => "split",
            Target::ServiceRequest => "service_request",
        }
    }

    /// The target called `name`.
    pub fn from_name(name: &str) -> Option<Target> {
        Target::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Runs the target on one input; panics when an invariant breaks.
    pub fn run(self, data: &[u8]) {
        match self {
            Target::CornellCpos => {
                let path = Path::new("fuzz/01/pcd0100cpos.txt");
                if let Some(text) = text(path, data) {
                    labels(path, cornell::parse_cpos(path, &text));
                    let z = Path::new("fuzz/01/z.txt");
                    if let Err(e) = cornell::parse_z(z, &text) {
                        names(&e.to_string(), z);
                    }
                }
            }
            Target::CornellPcd => pcd(data),
            Target::JacquardGrasps => {
                let path = Path::new("fuzz/obj/0_obj_grasps.txt");
                if let Some(text) = text(path, data) {
                    labels(path, jacquard::parse_grasps(path, &text));
                }
            }
            Target::IvalabAnnotations => {
                let path = Path::new("fuzz/annotations/pcd0100r.txt");
                if let Some(text) = text(path, data) {
                    labels(path, ivalab::parse_annotations(path, &text));
                }
            }
            Target::RegradGrasps => {
                // The same bytes as a view's grasps (with a depth for the opening rule)
                // and as its camera_info.json.
                let path = Path::new("fuzz/view/0.json");
                if let Some(text) = text(path, data) {
                    let depth = gtpcl_data::image::DepthImage::from_raw(4, 4, vec![0.8; 16]);
                    let view = regrad::ViewGeometry { fx: Some(1791.38), depth: Some(&depth) };
                    labels(path, regrad::parse_grasps(path, &text, view, &Default::default()));
                    let cam = Path::new("fuzz/view/camera_info.json");
                    match regrad::parse_camera(cam, &text) {
                        Ok(c) => assert!(c.fx() > 0.0 && c.k.iter().all(|v| v.is_finite()), "{c:?}"),
                        Err(e) => names(&e.to_string(), cam),
                    }
                }
            }
            Target::Images => images(data),
            Target::TrainConfig => train_config(data),
            Target::Checkpoint => checkpoint_file(data),
            Target::TorchCheckpoint => torch_checkpoint(data),
            Target::Split => split(data),
            Target::ServiceRequest => service_request(data),
        }
    }
}

/// Panics unless the error message `msg` names `path`.
fn names(msg: &str, path: &Path) {
    let shown = path.display().to_string();
    assert!(msg.contains(&shown), "the error does not name {shown}: {msg}");
}

/// The bytes as UTF-8 text, or `None` after checking that the error names the file.
fn text(path: &Path, data: &[u8]) -> Option<String> {
    match io::text_from_bytes(path, data.to_vec()) {
        Ok(t) => Some(t),
        Err(e) => {
            names(&e.to_string(), path);
            None
        }
    }
}

/// Checks a label parser's result: errors name the file, kept rectangles are finite,
/// every line number points into the file.
fn labels(path: &Path, r: gtpcl_data::Result<ParsedLabels>) {
    match r {
        Err(e) => names(&e.to_string(), path),
        Ok((rects, dropped)) => {
            for (line, r) in &rects {
                assert!(*line >= 1, "line 0 for {r:?}");
                assert!(r.corners.iter().flatten().all(|v| v.is_finite()), "line {line}: {r:?}");
                let g = r.to_grasp();
                assert!(g.opening.is_finite() && g.jaw.is_finite() && g.angle.is_finite(), "{g:?}");
            }
            for d in &dropped {
                assert_eq!(d.path, path);
                assert!(d.line >= 1 && !d.reason.is_empty(), "{d:?}");
            }
        }
    }
}

/// The PCD target: the first two bytes choose the frame (1..=64 each), the rest is the
/// file.
fn pcd(data: &[u8]) {
    let path = Path::new("fuzz/01/pcd0100.txt");
    let (w, h, rest) = match data {
        [a, b, rest @ ..] => (1 + (*a as usize % 64), 1 + (*b as usize % 64), rest),
        _ => return,
    };
    let Some(text) = text(path, rest) else { return };
    match cornell::depth_from_pcd(path, &text, w, h) {
        Err(e) => names(&e.to_string(), path),
        Ok(d) => {
            assert_eq!((d.width, d.height, d.data.len()), (w, h, w * h));
            depth_values(&d.data);
        }
    }
}

fn depth_values(v: &[f32]) {
    assert!(v.iter().all(|&x| x.is_nan() || (x.is_finite() && x > 0.0)), "depth must be > 0 or a NaN hole");
}

/// The image target: the same bytes through the header reader and every decoder (RGB
/// as PNG or JPEG, depth as 16-bit PNG or float TIFF).
fn images(data: &[u8]) {
    let path = Path::new("fuzz/0_obj_image");
    let header = io::image_header(path, data);
    if let Err(e) = &header {
        names(&e.to_string(), path);
    }
    let size = |w: usize, h: usize| {
        if let Ok((_, hw, hh)) = &header {
            assert_eq!((*hw as usize, *hh as usize), (w, h), "the header's size differs from the image's");
        }
    };
    match io::rgb_from_bytes(path, data) {
        Err(e) => names(&e.to_string(), path),
        Ok(i) => {
            assert_eq!(i.data.len(), i.width * i.height * 3);
            size(i.width, i.height);
        }
    }
    match io::depth_png_from_bytes(path, data, 0.001) {
        Err(e) => names(&e.to_string(), path),
        Ok(d) => {
            assert_eq!(d.data.len(), d.width * d.height);
            depth_values(&d.data);
            size(d.width, d.height);
        }
    }
    match io::depth_tiff_from_bytes(path, data) {
        Err(e) => names(&e.to_string(), path),
        Ok(d) => {
            assert_eq!(d.data.len(), d.width * d.height);
            depth_values(&d.data);
            size(d.width, d.height);
        }
    }
}

/// The TOML target: parse, validate, and an accepted config must survive the JSON
/// round trip (it is written as `config.json` and into every checkpoint).
fn train_config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(c) = TrainConfig::from_toml_str(text) else { return };
    if c.validate().is_ok() {
        let json = c.to_json();
        let back: TrainConfig = serde_json::from_str(&json)
            .unwrap_or_else(|e| panic!("an accepted config does not read back from its JSON: {e}\n{json}"));
        assert_eq!(back, c, "the JSON round trip changed the config");
    }
}

/// The checkpoint target: header and tensors, then metadata, then libtorch tensors.
fn checkpoint_file(data: &[u8]) {
    let path = Path::new("fuzz/run/best.safetensors");
    match checkpoint::parse(path, data) {
        Err(e) => names(&e.to_string(), path),
        Ok(raw) => {
            if let Err(e) = raw.decode(path) {
                names(&e.to_string(), path);
            }
            let sizes: Vec<(String, usize)> = raw
                .tensors
                .iter()
                .map(|(n, d, s, _)| (n.clone(), s.iter().product::<usize>() * d.size()))
                .collect();
            let tensors = checkpoint::load_tensors_from(raw);
            for (name, bytes) in sizes {
                let t = &tensors[&name];
                assert_eq!(t.numel() * t.kind().elt_size_in_bytes(), bytes, "{name}");
            }
        }
    }
}

fn torch_checkpoint(data: &[u8]) {
    let file = "fuzz/published.pt";
    match gtpcl_import::torchfile::read(file, data) {
        Err(e) => names(&e.to_string(), Path::new(file)),
        Ok(f) => {
            for (name, t) in &f.tensors {
                assert_eq!(t.numel(), t.shape.iter().product::<usize>(), "{name}");
            }
            match gtpcl_import::published::map(file, &f) {
                Err(e) => names(&e.to_string(), Path::new(file)),
                Ok(m) => assert!(m.tensors.len() + m.dropped.len() <= f.tensors.len()),
            }
        }
    }
}

/// Ids the split target's files may name.
pub const SPLIT_IDS: [&str; 6] = ["0_a", "1_a", "2_b", "3_b", "4_c", "5_c"];

fn split(data: &[u8]) {
    let path = Path::new("fuzz/run/split.json");
    let Some(text) = text(path, data) else { return };
    let known: HashSet<&str> = SPLIT_IDS.into_iter().collect();
    match Split::from_json(path, &text, &known) {
        Err(e) => names(&e.to_string(), path),
        Ok(s) => {
            let train: HashSet<&String> = s.train.iter().collect();
            assert!(s.test.iter().all(|id| !train.contains(id) && known.contains(id.as_str())));
        }
    }
}

/// Largest image the service target accepts, pixels (the service's own default is
/// 4096²; a smaller limit keeps each run fast and exercises the same check).
pub const FUZZ_MAX_PIXELS: u64 = 1 << 20;

fn service_request(data: &[u8]) {
    let cfg = ServeConfig { max_pixels: FUZZ_MAX_PIXELS, ..ServeConfig::default() };
    let gtpcl_serve::Inputs { rgb, depth, opts, .. } = match parse_request(data, &cfg) {
        Ok(x) => x,
        Err(e) => {
            assert!((400..500).contains(&e.status) && !e.error.is_empty(), "{e:?}");
            return;
        }
    };
    for m in [Modality::Rgb, Modality::Depth, Modality::Rgbd] {
        match decode_inputs(m, rgb.as_deref(), depth.as_deref(), &opts) {
            Err(e) => assert!(!e.error.field.is_empty() && !e.error.msg.is_empty(), "{e:?}"),
            Ok(d) => {
                let (w, h) = d.image_size;
                assert!(w as u64 * h as u64 <= FUZZ_MAX_PIXELS);
                let s = &d.sample;
                assert_eq!(s.rgb.is_some(), m.uses_rgb());
                assert_eq!(s.depth.is_some(), m.uses_depth());
                if let Some(i) = &s.rgb {
                    assert_eq!(i.data.len(), i.width * i.height * 3);
                    assert!(d.offset.0 as usize + i.width <= w && d.offset.1 as usize + i.height <= h);
                }
                if let Some(i) = &s.depth {
                    assert_eq!(i.data.len(), i.width * i.height);
                    assert!(d.offset.0 as usize + i.width <= w && d.offset.1 as usize + i.height <= h);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for t in Target::ALL {
            assert_eq!(Target::from_name(t.name()), Some(t));
        }
        assert_eq!(Target::from_name("nope"), None);
    }

    /// Every seed runs clean, and every target has seeds (those from the real samples
    /// when `../shared/data` is there; where it is not, they are skipped with a message, or
    /// the test fails where `GTPCL_REQUIRE_SHARED_DATA=1`).
    #[test]
    fn every_seed_runs_clean() {
        let seeds = seeds::seeds(gtpcl_testing::shared_data("").as_deref()).unwrap();
        for t in Target::ALL {
            let mine: Vec<_> = seeds.iter().filter(|s| s.target == t).collect();
            assert!(mine.len() >= 2, "{}: {} seeds", t.name(), mine.len());
            for s in mine {
                t.run(&s.bytes);
            }
        }
    }

    /// Each input fuzzing found (`fuzz/regressions/<target>/`) runs clean now.
    #[test]
    fn regressions_run_clean() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/regressions");
        let mut n = 0;
        for t in Target::ALL {
            let dir = root.join(t.name());
            let Ok(rd) = std::fs::read_dir(&dir) else { continue };
            for e in rd {
                let p = e.unwrap().path();
                let bytes = std::fs::read(&p).unwrap();
                let r = std::panic::catch_unwind(|| t.run(&bytes));
                assert!(r.is_ok(), "{} fails again", p.display());
                n += 1;
            }
        }
        assert!(root.is_dir(), "{} is missing", root.display());
        #[allow(clippy::print_stderr)] // tells whoever runs the test how many were replayed
        {
            eprintln!("{n} regression inputs");
        }
    }

    /// Every target is a cargo-fuzz binary with its entry point, and `scripts/fuzz.sh`
    /// runs it: adding a target without wiring it up fails here.
    #[test]
    fn every_target_is_wired_into_cargo_fuzz_and_the_script() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let manifest = std::fs::read_to_string(root.join("fuzz/Cargo.toml")).unwrap();
        let script = std::fs::read_to_string(root.join("scripts/fuzz.sh")).unwrap();
        for t in Target::ALL {
            let n = t.name();
            assert!(manifest.contains(&format!("name = \"{n}\"")), "{n} is not a bin of fuzz/Cargo.toml");
            let body = std::fs::read_to_string(root.join(format!("fuzz/fuzz_targets/{n}.rs"))).unwrap();
            assert!(
                body.contains(&format!("Target::{t:?}.run")),
                "fuzz_targets/{n}.rs does not run Target::{t:?}"
            );
            assert!(
                script.split(|c: char| !(c.is_alphanumeric() || c == '_')).any(|w| w == n),
                "{n} missing from scripts/fuzz.sh"
            );
        }
        assert_eq!(manifest.matches("[[bin]]").count(), Target::ALL.len());
    }

    /// The checks themselves bite: a broken invariant panics.
    #[test]
    fn checks_can_fail() {
        assert!(std::panic::catch_unwind(|| names("some error", Path::new("x/y.txt"))).is_err());
        assert!(std::panic::catch_unwind(|| depth_values(&[1.0, -2.0])).is_err());
        assert!(std::panic::catch_unwind(|| depth_values(&[f32::INFINITY])).is_err());
        depth_values(&[f32::NAN, 0.5]);
    }
}
