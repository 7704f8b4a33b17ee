//! One path from image bytes to grasps, shared by `gtpcl predict` and the HTTP service:
//! check the headers against a size limit, decode RGB (PNG or JPEG) and depth (16-bit PNG in
//! depth units, or float32 TIFF in metres), optionally crop, run the network, and — when
//! intrinsics and depth are given — add each grasp's camera-frame pose and its approach
//! (pre-grasp) pose, and with a camera pose (extrinsics) both in the robot's base frame.

use crate::engine::{Detector, Prediction};
use gtpcl_data::image::{DepthImage, RgbImage};
use gtpcl_data::io::{depth_png_from_bytes, depth_tiff_from_bytes, image_header, rgb_from_bytes, ImageKind};
use gtpcl_data::{Format, Modality, Sample};
use gtpcl_grasp::camera::{depth_at, grasp_pose, GraspPose, Intrinsics, DEPTH_WINDOW};
use gtpcl_grasp::frames::{approach_pose, CameraPose, Extrinsics, DEFAULT_APPROACH_M};
use gtpcl_grasp::geometry::check_max_opening_mm;
use gtpcl_grasp::postprocess::PostprocessConfig;
use gtpcl_grasp::{FieldError, Grasp};
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// A request that cannot be served, naming the field at fault (a client error).
#[derive(Debug, Error, Clone, PartialEq)]
#[error("{error}")]
pub struct RequestError {
    /// The field (`rgb`, `depth`, `intrinsics.fx`, `crop`, `grasps`, …) and what is wrong.
    pub error: FieldError,
    /// The input is larger than a limit (rather than invalid).
    pub too_large: bool,
}

impl From<FieldError> for RequestError {
    fn from(error: FieldError) -> Self {
        RequestError { error, too_large: false }
    }
}

fn bad(field: &str, msg: impl Into<String>) -> RequestError {
    FieldError::new(field, msg).into()
}

/// A crop of the source image, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Crop {
    /// Left column.
    pub x: usize,
    /// Top row.
    pub y: usize,
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
}

/// What to detect and how to report it.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectOptions {
    /// Most grasps to return (1..=100).
    pub grasps: usize,
    /// Camera intrinsics of the full (uncropped) image, for poses.
    pub intrinsics: Option<Intrinsics>,
    /// Camera-to-base transform, for poses in the robot's base frame (needs intrinsics).
    pub extrinsics: Option<CameraPose>,
    /// How far back along the approach axis the pre-grasp pose lies, metres.
    pub approach_m: f64,
    /// Metres per unit of a 16-bit depth PNG (0.001 for millimetres).
    pub depth_scale: f32,
    /// Use only this part of the image.
    pub crop: Option<Crop>,
    /// Largest accepted image, pixels (width × height).
    pub max_pixels: u64,
    /// The gripper's widest opening, mm: a grasp whose pose is wider is narrowed to it, as
    /// the gripper opens no wider (needs intrinsics and depth, which give the scale).
    pub max_opening_mm: Option<f64>,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            grasps: 5,
            intrinsics: None,
            extrinsics: None,
            approach_m: DEFAULT_APPROACH_M,
            depth_scale: 0.001,
            crop: None,
            max_pixels: 4096 * 4096,
            max_opening_mm: None,
        }
    }
}

/// One detected grasp: the planar grasp in source-image pixels (centre, angle in radians
/// counter-clockwise on screen, opening, jaw, quality — flattened into the same JSON
/// object), its camera-frame pose and approach pose when intrinsics and depth were
/// given, and both in the robot's base frame when extrinsics were given too.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectedGrasp {
    /// The grasp.
    #[serde(flatten)]
    pub grasp: Grasp,
    /// Camera-frame pose (with intrinsics and depth, when the centre has depth).
    pub pose: Option<GraspPose>,
    /// Camera-frame pre-grasp pose: `pose` moved back along its approach axis.
    #[serde(default)]
    pub approach: Option<GraspPose>,
    /// `pose` in the robot's base frame (with extrinsics).
    #[serde(default)]
    pub base_pose: Option<GraspPose>,
    /// `approach` in the robot's base frame (with extrinsics).
    #[serde(default)]
    pub base_approach: Option<GraspPose>,
}

/// The result of [`detect`].
#[derive(Debug, Clone)]
pub struct Detection {
    /// Grasps, best first.
    pub grasps: Vec<DetectedGrasp>,
    /// Width and height of the image as given (before any crop): the frame of the grasps.
    pub image_size: (usize, usize),
    /// The square the network saw, in the image as given (source pixels).
    pub window: gtpcl_data::Window,
    /// The network's view, maps and grasps (for pictures).
    pub prediction: Prediction,
    /// The decoded (and cropped) input the grasps of `prediction` refer to.
    pub sample: Sample,
}

fn check_size(field: &str, bytes: &[u8], max_pixels: u64) -> Result<(ImageKind, u32, u32), RequestError> {
    let (kind, w, h) =
        image_header(Path::new(field), bytes).map_err(|e| bad(field, strip(e.to_string(), field)))?;
    if w == 0 || h == 0 {
        return Err(bad(field, format!("the image is {w}×{h} pixels")));
    }
    if w as u64 * h as u64 > max_pixels {
        let msg = format!("{w}×{h} pixels is more than the limit of {max_pixels}");
        return Err(RequestError { too_large: true, ..bad(field, msg) });
    }
    Ok((kind, w, h))
}

/// Data errors name a path; here the "path" is the field name, said once.
fn strip(msg: String, field: &str) -> String {
    msg.strip_prefix(&format!("{field}: ")).map(str::to_string).unwrap_or(msg)
}

fn crop_rgb(img: RgbImage, c: &Crop) -> RgbImage {
    let mut out = Vec::with_capacity(c.width * c.height * 3);
    for y in c.y..c.y + c.height {
        let row = (y * img.width + c.x) * 3;
        out.extend_from_slice(&img.data[row..row + c.width * 3]);
    }
    RgbImage::from_raw(c.width, c.height, out)
}

fn crop_depth(img: DepthImage, c: &Crop) -> DepthImage {
    let mut out = Vec::with_capacity(c.width * c.height);
    for y in c.y..c.y + c.height {
        let row = y * img.width + c.x;
        out.extend_from_slice(&img.data[row..row + c.width]);
    }
    DepthImage::from_raw(c.width, c.height, out)
}

/// A request's images, checked, decoded and cropped: everything [`detect`] does before
/// the network runs (kept apart so it can be tested and fuzzed without a model).
#[derive(Debug, Clone)]
pub struct DecodedInputs {
    /// The network's input sample (only the channels the modality uses).
    pub sample: Sample,
    /// Width and height of the image as given (before any crop).
    pub image_size: (usize, usize),
    /// Top-left corner of the crop in the full image (0, 0 without a crop).
    pub offset: (f64, f64),
    /// The cropped depth, kept when intrinsics ask for poses.
    pub depth_for_pose: Option<DepthImage>,
    /// The checked camera-to-base transform, when extrinsics were given.
    pub extrinsics: Option<Extrinsics>,
}

/// Checks the options against a model of modality `m`, then checks, decodes and crops
/// the images. Every fault is a [`RequestError`] naming its field.
pub fn decode_inputs(
    m: Modality,
    rgb: Option<&[u8]>,
    depth: Option<&[u8]>,
    opts: &DetectOptions,
) -> Result<DecodedInputs, RequestError> {
    if !(1..=100).contains(&opts.grasps) {
        return Err(bad("grasps", format!("{} is not in 1..=100", opts.grasps)));
    }
    if !(opts.depth_scale.is_finite() && opts.depth_scale > 0.0) {
        return Err(bad("depth_scale", format!("{} must be a positive number", opts.depth_scale)));
    }
    if let Some(k) = &opts.intrinsics {
        k.validate()?;
    }
    if m.uses_rgb() && rgb.is_none() {
        return Err(bad(
            "rgb",
            format!("this model takes {} input and needs an RGB image (PNG or JPEG)", m.name()),
        ));
    }
    if m.uses_depth() && depth.is_none() {
        return Err(bad("depth", format!("this model takes {} input and needs a depth image", m.name())));
    }
    if opts.intrinsics.is_some() && depth.is_none() {
        return Err(bad("depth", "camera-frame poses (intrinsics given) need a depth image"));
    }
    let extrinsics = match &opts.extrinsics {
        Some(_) if opts.intrinsics.is_none() => {
            return Err(bad(
                "extrinsics",
                "robot-frame poses need the camera's intrinsics (and a depth image)",
            ));
        }
        Some(e) => Some(e.to_extrinsics().map_err(|e| bad(&format!("extrinsics.{}", e.field), e.msg))?),
        None => None,
    };
    if let Some(mm) = opts.max_opening_mm {
        check_max_opening_mm(mm).map_err(|e| bad(&e.field, e.msg))?;
        if opts.intrinsics.is_none() {
            return Err(bad(
                "max_opening_mm",
                "needs the camera's intrinsics and a depth image, which give a grasp's width in millimetres",
            ));
        }
    }
    if !(opts.approach_m.is_finite() && opts.approach_m >= 0.0) {
        return Err(bad("approach_distance", format!("{} m must be a number ≥ 0", opts.approach_m)));
    }
    // The two images decode at once (PNG and TIFF decoding are single-threaded): the
    // file → grasps path waits for the slower of the two, not their sum.
    let decode_rgb = || -> Result<Option<RgbImage>, RequestError> {
        Ok(match rgb {
            Some(b) => {
                let (kind, _, _) = check_size("rgb", b, opts.max_pixels)?;
                if !matches!(kind, ImageKind::Png | ImageKind::Jpeg) {
                    return Err(bad("rgb", "must be a PNG or a JPEG"));
                }
                Some(
                    rgb_from_bytes(Path::new("rgb"), b)
                        .map_err(|e| bad("rgb", strip(e.to_string(), "rgb")))?,
                )
            }
            None => None,
        })
    };
    let decode_depth = || -> Result<Option<DepthImage>, RequestError> {
        Ok(match depth {
            Some(b) => {
                let (kind, _, _) = check_size("depth", b, opts.max_pixels)?;
                let d = match kind {
                    ImageKind::Png => depth_png_from_bytes(Path::new("depth"), b, opts.depth_scale),
                    ImageKind::Tiff => depth_tiff_from_bytes(Path::new("depth"), b),
                    ImageKind::Jpeg => {
                        return Err(bad(
                            "depth",
                            "a JPEG cannot hold depth: give a 16-bit PNG or a float32 TIFF",
                        ))
                    }
                };
                let d = d.map_err(|e| bad("depth", strip(e.to_string(), "depth")))?;
                gtpcl_data::io::check_some_depth(Path::new("depth"), &d)
                    .map_err(|e| bad("depth", strip(e.to_string(), "depth")))?;
                Some(d)
            }
            None => None,
        })
    };
    let (rgb_img, depth_img) = match (rgb, depth) {
        (Some(_), Some(_)) => std::thread::scope(|s| {
            let r = s.spawn(decode_rgb);
            let d = decode_depth();
            (r.join().unwrap_or_else(|p| std::panic::resume_unwind(p)), d)
        }),
        _ => (decode_rgb(), decode_depth()),
    };
    let (rgb_img, depth_img) = (rgb_img?, depth_img?); // an RGB error is reported first
    let full = match (&rgb_img, &depth_img) {
        (Some(r), Some(d)) if (r.width, r.height) != (d.width, d.height) => {
            return Err(bad(
                "depth",
                format!("is {}×{} but the RGB image is {}×{}", d.width, d.height, r.width, r.height),
            ));
        }
        (Some(r), _) => (r.width, r.height),
        (None, Some(d)) => (d.width, d.height),
        (None, None) => return Err(bad("rgb", "give an RGB image, a depth image or both")),
    };
    let (rgb_img, depth_img, offset) = match &opts.crop {
        Some(c) => {
            let inside =
                |at: usize, len: usize, side: usize| at.checked_add(len).is_some_and(|end| end <= side);
            if c.width < 32
                || c.height < 32
                || !inside(c.x, c.width, full.0)
                || !inside(c.y, c.height, full.1)
            {
                return Err(bad(
                    "crop",
                    format!(
                        "{}×{} at ({}, {}) must be at least 32×32 and inside the {}×{} image",
                        c.width, c.height, c.x, c.y, full.0, full.1
                    ),
                ));
            }
            (rgb_img.map(|i| crop_rgb(i, c)), depth_img.map(|i| crop_depth(i, c)), (c.x as f64, c.y as f64))
        }
        None => (rgb_img, depth_img, (0.0, 0.0)),
    };
    let depth_for_pose = opts.intrinsics.and(depth_img.clone());
    let sample = Sample {
        id: "request".into(),
        object_id: None,
        format: Format::Jacquard,
        rgb: if m.uses_rgb() { rgb_img } else { None },
        depth: if m.uses_depth() { depth_img } else { None },
        mask: None,
        rects: Vec::new(),
        dropped: Vec::new(),
    };
    Ok(DecodedInputs { sample, image_size: full, offset, depth_for_pose, extrinsics })
}

/// Detects grasps in an image given as bytes.
pub fn detect(
    p: &mut Detector,
    rgb: Option<&[u8]>,
    depth: Option<&[u8]>,
    opts: &DetectOptions,
) -> Result<Detection, RequestError> {
    let DecodedInputs { sample, image_size: full, offset, depth_for_pose, extrinsics: base } =
        decode_inputs(p.card().modality, rgb, depth, opts)?;
    let mut prediction = p
        .predict(&sample, &PostprocessConfig::default(), opts.grasps)
        .map_err(|e| bad("image", e.to_string()))?;
    let grasps = prediction
        .grasps
        .iter_mut()
        .map(|g| {
            let mut full_g = Grasp { x: g.x + offset.0, y: g.y + offset.1, ..*g };
            let at = match (&opts.intrinsics, &depth_for_pose) {
                (Some(k), Some(d)) => {
                    depth_at(&d.data, d.width, d.height, g.x, g.y, DEPTH_WINDOW).map(|z| (z, k))
                }
                _ => None,
            };
            let mut pose = at.and_then(|(z, k)| grasp_pose(&full_g, z, k).ok());
            if let (Some(mm), Some(p), Some((z, k))) = (opts.max_opening_mm, pose, at) {
                if 1000.0 * p.width_m > mm {
                    // The opening in pixels that spans `mm` at this depth and angle.
                    let at_most = full_g.opening * mm / (1000.0 * p.width_m);
                    (*g, full_g) = (g.with_opening_at_most(at_most), full_g.with_opening_at_most(at_most));
                    pose = grasp_pose(&full_g, z, k).ok();
                }
            }
            let approach = pose.map(|p| approach_pose(&p, opts.approach_m));
            let in_base = |p: Option<GraspPose>| Some(base?.pose_to_base(&p?));
            DetectedGrasp {
                grasp: full_g,
                pose,
                approach,
                base_pose: in_base(pose),
                base_approach: in_base(approach),
            }
        })
        .collect();
    let window = prediction.view.window.offset(offset.0, offset.1);
    Ok(Detection { grasps, image_size: full, window, prediction, sample })
}

#[cfg(test)]
mod tests {
    use super::*;
    use gtpcl_data::io::{encode_depth_tiff, encode_rgb_png, DepthCompression};

    fn inputs() -> (Vec<u8>, Vec<u8>) {
        let rgb = encode_rgb_png(&RgbImage::new(64, 48)).unwrap();
        let d = DepthImage::from_raw(64, 48, vec![0.8; 64 * 48]);
        (rgb, encode_depth_tiff(&d, -1.0, DepthCompression::None).unwrap())
    }

    #[test]
    fn crops_are_checked_without_overflow() {
        let (rgb, depth) = inputs();
        let with = |crop| DetectOptions { crop: Some(crop), ..DetectOptions::default() };
        let ok = decode_inputs(
            Modality::Rgbd,
            Some(&rgb),
            Some(&depth),
            &with(Crop { x: 8, y: 4, width: 40, height: 32 }),
        )
        .unwrap();
        assert_eq!((ok.image_size, ok.offset), ((64, 48), (8.0, 4.0)));
        assert_eq!(ok.sample.rgb.as_ref().map(|i| (i.width, i.height)), Some((40, 32)));
        for c in [
            Crop { x: usize::MAX, y: 0, width: 40, height: 32 },
            Crop { x: 0, y: usize::MAX - 10, width: 40, height: 32 },
            Crop { x: 30, y: 0, width: 40, height: 32 },
            Crop { x: 0, y: 0, width: 31, height: 32 },
        ] {
            let e = decode_inputs(Modality::Rgbd, Some(&rgb), Some(&depth), &with(c)).unwrap_err();
            assert_eq!(e.error.field, "crop", "{c:?}: {e}");
        }
    }

    #[test]
    fn options_and_images_are_checked_by_field() {
        let (rgb, depth) = inputs();
        let d = DetectOptions::default();
        let field = |m, rgb: Option<&[u8]>, depth: Option<&[u8]>, o: &DetectOptions| {
            decode_inputs(m, rgb, depth, o).unwrap_err().error.field
        };
        assert_eq!(field(Modality::Rgbd, Some(&rgb), None, &d), "depth");
        assert_eq!(field(Modality::Rgb, None, None, &d), "rgb");
        assert_eq!(
            field(Modality::Rgb, Some(&rgb), None, &DetectOptions { grasps: 0, ..d.clone() }),
            "grasps"
        );
        let nan_scale = DetectOptions { depth_scale: f32::NAN, ..d.clone() };
        assert_eq!(field(Modality::Rgb, Some(&rgb), None, &nan_scale), "depth_scale");
        assert_eq!(field(Modality::Depth, None, Some(&rgb), &d), "depth", "an 8-bit PNG is not depth");
        let small = DetectOptions { max_pixels: 100, ..d.clone() };
        let e = decode_inputs(Modality::Rgb, Some(&rgb), None, &small).unwrap_err();
        assert!(e.too_large && e.error.field == "rgb", "{e}");
        let holes = encode_depth_tiff(
            &DepthImage::from_raw(64, 48, vec![-1.0; 64 * 48]),
            -1.0,
            DepthCompression::None,
        )
        .unwrap();
        let e = decode_inputs(Modality::Depth, None, Some(&holes), &d).unwrap_err();
        assert!(e.error.field == "depth" && e.error.msg.contains("no valid depth"), "{e}");
        assert!(decode_inputs(Modality::Depth, None, Some(&depth), &d).unwrap().sample.rgb.is_none());
    }

    #[test]
    fn rgb_may_be_a_jpeg_and_depth_may_not() {
        let (_, depth) = inputs();
        let mut img = RgbImage::new(64, 48);
        img.data.iter_mut().enumerate().for_each(|(i, v)| *v = (i % 251) as u8);
        let jpeg = gtpcl_data::io::encode_rgb_jpeg(&img, 95).unwrap();
        let d = DetectOptions::default();
        let ok = decode_inputs(Modality::Rgbd, Some(&jpeg), Some(&depth), &d).unwrap();
        assert_eq!(ok.sample.rgb.as_ref().map(|i| (i.width, i.height)), Some((64, 48)));
        let e = decode_inputs(Modality::Depth, None, Some(&jpeg), &d).unwrap_err();
        assert!(e.error.field == "depth" && e.error.msg.contains("JPEG"), "{e}");
        let small = DetectOptions { max_pixels: 100, ..d };
        assert!(decode_inputs(Modality::Rgb, Some(&jpeg), None, &small).unwrap_err().too_large);
    }

    #[test]
    fn camera_poses_parse_in_both_forms_and_are_checked_by_field() {
        let (rgb, depth) = inputs();
        let m: CameraPose = serde_json::from_str("[[1,0,0,0.4],[0,-1,0,0],[0,0,-1,0.9],[0,0,0,1]]").unwrap();
        let q: CameraPose =
            serde_json::from_str(r#"{"position": [0.4, 0, 0.9], "quaternion": [1, 0, 0, 0]}"#).unwrap();
        assert_eq!(m.to_extrinsics().unwrap(), q.to_extrinsics().unwrap());
        let e = serde_json::from_str::<CameraPose>(r#"{"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("4×4 row-major") && e.contains("quaternion"), "{e}");
        let k = Some(Intrinsics { fx: 500.0, fy: 500.0, cx: 32.0, cy: 24.0 });
        let field = |o: DetectOptions| {
            decode_inputs(Modality::Rgbd, Some(&rgb), Some(&depth), &o).map(|_| ()).map_err(|e| e.error.field)
        };
        let d = DetectOptions::default();
        assert_eq!(field(DetectOptions { extrinsics: Some(m), ..d.clone() }), Err("extrinsics".into()));
        assert_eq!(field(DetectOptions { intrinsics: k, extrinsics: Some(m), ..d.clone() }), Ok(()));
        let unnormal = CameraPose::PositionQuaternion(gtpcl_grasp::frames::PositionQuaternion {
            position: [0.0; 3],
            quaternion: [0.0, 0.0, 0.0, 2.0],
        });
        let o = DetectOptions { intrinsics: k, extrinsics: Some(unnormal), ..d.clone() };
        assert_eq!(field(o), Err("extrinsics.quaternion".into()));
        assert_eq!(field(DetectOptions { approach_m: -0.1, ..d }), Err("approach_distance".into()));
    }
}
