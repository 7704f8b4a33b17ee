//! REGRAD, V1 release: the relation part's views with the grasp part's 2D grasps (SPEC §2).
//!
//! Tree: `<split>/<scene>/<view>/` (splits `train`, `seen_valid`, `seen_test`,
//! `unseen_valid`, `test`; views 1–9) holding `rgb.jpg` (8-bit), `depth.png` (uint16,
//! millimetres) and `camera_info.json` (`{"intrinisic": [9 numbers, row-major K],
//! "extrinsic": 4×4 camera-to-world}`; the key really is spelt so, and `intrinsic` is read
//! too). The grasp part's `<view>.json` is looked for, in this order: beside the view
//! folder (`<split>/<scene>/<view>.json`, the grasp part unpacked into the same tree),
//! inside the view folder, and under a second root given for the grasp part
//! ([`RegradOptions::grasp_root`], the same relative path). A view without one is normal
//! (the release does not promise grasps on every view): it is scanned without labels.
//! The root may be the release's root, one split folder or one scene folder.
//!
//! Ids are `<split>/<scene>/<view>` relative to the root; a view's object id is its scene
//! (`<split>/<scene>`), so that object-wise splits keep a scene's nine views together.
//!
//! A rectangle is `[obj_id, [[cx, cy], [w, h], θ_deg], [vertical, center, antipodal,
//! score]]`: OpenCV 3.x `minAreaRect` of the four projected inner finger edges, θ_deg in
//! [−90, 0) the angle of the `w` side, clockwise on screen (y down). One side is the
//! gripper's fixed 0.12 m opening, the other the 0.06 m finger seen from the camera, and
//! neither is promised to be `w`. **Our rule** (the release leaves it open): the opening
//! is the side whose length is nearer, by ratio, to 0.12 m projected at the view's depth
//! at the rectangle's centre (`0.12 · fx / z`, z the nearest valid depth within 3 px);
//! where no depth or intrinsics are at hand, the longer side (the opening is twice the
//! finger). The angle in SPEC §1's frame is then −θ_deg (w the opening) or −(θ_deg + 90°)
//! (h the opening). Rectangles whose vertical score is below
//! [`RegradOptions::min_vertical`] (0.5, the release description's filter) or is not a
//! number are dropped and reported. Python's `json` writes `NaN` and `Infinity` for
//! non-finite floats; they are read as such (not a parse error) and dropped like any other
//! non-finite value.

use super::walk;
use super::ParsedLabels;
use crate::error::{DataError, Result};
use crate::image::DepthImage;
use crate::io;
use crate::sample::{Dropped, Format, SampleRef};
use gtpcl_grasp::Grasp;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The release's split folders.
pub const SPLITS: [&str; 5] = ["train", "seen_valid", "seen_test", "unseen_valid", "test"];

/// The gripper's fixed opening, metres.
pub const OPENING_M: f64 = 0.12;

/// The view's RGB, depth and camera file names.
const RGB: &str = "rgb.jpg";
const DEPTH: &str = "depth.png";
const CAMERA: &str = "camera_info.json";

/// Settings of the REGRAD reader.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RegradOptions {
    /// Root of the grasp part when it is not unpacked into the relation part's tree.
    pub grasp_root: Option<PathBuf>,
    /// Rectangles with a lower vertical score are dropped (0.5; 0 keeps every one with a
    /// vertical score, a NaN score is dropped whatever the threshold).
    pub min_vertical: f64,
}

impl Default for RegradOptions {
    fn default() -> Self {
        RegradOptions { grasp_root: None, min_vertical: 0.5 }
    }
}

impl RegradOptions {
    /// Whether these are the defaults.
    pub fn is_default(&self) -> bool {
        *self == RegradOptions::default()
    }

    /// Checks the threshold.
    pub fn validate(&self) -> Result<()> {
        if (0.0..=1.0).contains(&self.min_vertical) {
            Ok(())
        } else {
            Err(DataError::invalid("regrad.min_vertical", format!("{} is not in [0, 1]", self.min_vertical)))
        }
    }
}

/// The release split a view id lies in (its first folder), if it is one of [`SPLITS`].
pub fn release_split(id: &str) -> Option<&'static str> {
    let first = id.split('/').next()?;
    SPLITS.into_iter().find(|s| *s == first)
}

/// Whether `dir` is a view folder of the relation part.
pub fn is_view(dir: &Path) -> bool {
    dir.join(CAMERA).is_file() && (dir.join(RGB).is_file() || dir.join(DEPTH).is_file())
}

/// Finds every view folder under `root` (up to three folders down, or `root` itself).
pub fn scan(root: &Path, opts: &RegradOptions) -> Result<Vec<SampleRef>> {
    let mut views = Vec::new();
    if is_view(root) {
        views.push(root.to_path_buf());
    }
    walk(root, 3, &mut |p| {
        if p.file_name().is_some_and(|n| n == CAMERA) {
            if let Some(v) = p.parent().filter(|v| v != &root && is_view(v)) {
                views.push(v.to_path_buf());
            }
        }
    })?;
    // Names come from the absolute path, so that a root given as `.` still has one.
    let root_abs = root.canonicalize().unwrap_or_else(|_| root.to_path_buf());
    let name_of = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned());
    let mut out = Vec::new();
    for v in views {
        let rel = v.strip_prefix(root).unwrap_or(&v);
        let rel_s = rel.to_string_lossy().replace('\\', "/");
        let view = if v == root { name_of(&root_abs) } else { name_of(&v) }.unwrap_or_default();
        let json = format!("{view}.json");
        let beside = if v == root { root_abs.with_file_name(&json) } else { v.with_file_name(&json) };
        let mut cands = vec![beside, v.join(&json)];
        if let Some(g) = &opts.grasp_root {
            cands.push(if rel.as_os_str().is_empty() {
                g.join(&json)
            } else {
                g.join(rel).with_file_name(&json)
            });
        }
        let file = |n: &str| Some(v.join(n)).filter(|p| p.is_file());
        out.push(SampleRef {
            format: Format::Regrad,
            id: if rel_s.is_empty() { view.clone() } else { rel_s },
            // The scene: the view's parent below the root, or the root itself when it is
            // a scene folder.
            object_id: rel
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .map(|p| p.to_string_lossy().replace('\\', "/"))
                .or_else(|| (v != root).then(|| name_of(&root_abs)).flatten()),
            rgb: file(RGB),
            depth: file(DEPTH),
            point_cloud: None,
            labels: cands.into_iter().find(|p| p.is_file()),
            mask: None,
            scene: None,
        });
    }
    Ok(out)
}

/// A view's camera: row-major intrinsics K and the camera-to-world transform.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// Row-major 3×3 intrinsics.
    pub k: [f64; 9],
    /// Row-major 4×4 camera-to-world transform.
    pub extrinsic: [[f64; 4]; 4],
}

impl CameraInfo {
    /// Focal length along x, pixels.
    pub fn fx(&self) -> f64 {
        self.k[0]
    }
}

/// Parses `camera_info.json`.
pub fn parse_camera(path: &Path, text: &str) -> Result<CameraInfo> {
    let v: Value = serde_json::from_str(&non_finite_as_null(text))
        .map_err(|e| DataError::parse(path, e.line(), format!("invalid JSON: {e}")))?;
    let k_val = v
        .get("intrinisic")
        .or_else(|| v.get("intrinsic"))
        .ok_or_else(|| DataError::in_file(path, "intrinisic", "missing (9 numbers, row-major K)"))?;
    let flat: Vec<f64> = match k_val.as_array() {
        Some(rows) if rows.iter().all(Value::is_array) => {
            rows.iter().flat_map(|r| r.as_array().into_iter().flatten()).map(number).collect()
        }
        Some(a) => a.iter().map(number).collect(),
        None => Vec::new(),
    };
    let k: [f64; 9] = flat
        .try_into()
        .map_err(|_| DataError::in_file(path, "intrinisic", "expected 9 numbers (row-major K)"))?;
    if !(k.iter().all(|x| x.is_finite()) && k[0] > 0.0 && k[4] > 0.0) {
        return Err(DataError::in_file(
            path,
            "intrinisic",
            format!("needs finite values and positive fx, fy (got fx {}, fy {})", k[0], k[4]),
        ));
    }
    let mut extrinsic = [[0.0; 4]; 4];
    let rows = v.get("extrinsic").and_then(Value::as_array).filter(|r| r.len() == 4);
    let bad_ext = || DataError::in_file(path, "extrinsic", "expected a 4×4 matrix of finite numbers");
    for (i, row) in rows.ok_or_else(bad_ext)?.iter().enumerate() {
        let r = row.as_array().filter(|r| r.len() == 4).ok_or_else(bad_ext)?;
        for (j, x) in r.iter().enumerate() {
            extrinsic[i][j] = Some(number(x)).filter(|x| x.is_finite()).ok_or_else(bad_ext)?;
        }
    }
    Ok(CameraInfo { k, extrinsic })
}

/// What decides a rectangle's opening side: the focal length and the view's depth.
#[derive(Debug, Clone, Copy, Default)]
pub struct ViewGeometry<'a> {
    /// Focal length along x, pixels.
    pub fx: Option<f64>,
    /// Depth in metres.
    pub depth: Option<&'a DepthImage>,
}

impl ViewGeometry<'_> {
    /// The expected opening in pixels at `(x, y)`: 0.12 m at the nearest valid depth.
    fn expected_opening(&self, x: f64, y: f64) -> Option<f64> {
        let (fx, d) = (self.fx?, self.depth?);
        let (cx, cy) = (x.round() as i64, y.round() as i64);
        let mut best: Option<(i64, f32)> = None;
        for dy in -3..=3i64 {
            for dx in -3..=3i64 {
                let (px, py) = (cx + dx, cy + dy);
                if px < 0 || py < 0 || px >= d.width as i64 || py >= d.height as i64 {
                    continue;
                }
                let z = d.data[py as usize * d.width + px as usize];
                let r = dx * dx + dy * dy;
                if z.is_finite() && z > 0.0 && best.is_none_or(|(b, _)| r < b) {
                    best = Some((r, z));
                }
            }
        }
        best.map(|(_, z)| OPENING_M * fx / z as f64)
    }
}

/// Which side of a `w × h` rectangle is the opening: `true` for `w`.
pub fn w_is_opening(w: f64, h: f64, expected: Option<f64>) -> bool {
    match expected {
        Some(e) => (w / e).ln().abs() <= (h / e).ln().abs(),
        None => w >= h,
    }
}

/// Parses a view's grasp JSON; the "line" of a rectangle is its 1-based entry index.
pub fn parse_grasps(
    path: &Path,
    text: &str,
    view: ViewGeometry<'_>,
    opts: &RegradOptions,
) -> Result<ParsedLabels> {
    let v: Value = serde_json::from_str(&non_finite_as_null(text))
        .map_err(|e| DataError::parse(path, e.line(), format!("invalid JSON: {e}")))?;
    let entries =
        v.as_array().ok_or_else(|| DataError::parse(path, 1, "expected a JSON array of grasp entries"))?;
    let mut rects = Vec::new();
    let mut dropped = Vec::new();
    for (i, e) in entries.iter().enumerate() {
        let bad = |msg: &str| {
            DataError::in_file(
            path,
            format!("entry {}", i + 1),
            format!("{msg}; expected [obj_id, [[cx, cy], [w, h], theta_deg], [vertical, center, antipodal, score]]"),
        )
        };
        let box_ = e.get(1).and_then(Value::as_array).ok_or_else(|| bad("no rotated box"))?;
        let pair = |k: usize| -> Result<(f64, f64)> {
            let a = box_.get(k).and_then(Value::as_array).ok_or_else(|| bad("box part is not a pair"))?;
            match (a.first().map(number), a.get(1).map(number), a.len()) {
                (Some(x), Some(y), 2) if is_number(&a[0]) && is_number(&a[1]) => Ok((x, y)),
                _ => Err(bad("box part is not a pair of numbers")),
            }
        };
        let (cx, cy) = pair(0)?;
        let (w, h) = pair(1)?;
        let t = box_.get(2).filter(|t| is_number(t)).map(number).ok_or_else(|| bad("no angle"))?;
        let vertical = match e.get(2) {
            None => None,
            Some(Value::Array(s)) => match s.first() {
                Some(x) if is_number(x) => Some(number(x)),
                None => None,
                Some(_) => return Err(bad("the vertical score is not a number")),
            },
            Some(_) => return Err(bad("the scores are not a list")),
        };
        let drop = |reason: String| Dropped { path: path.to_path_buf(), line: i + 1, reason };
        if !(w > 0.0 && h > 0.0 && [cx, cy, t, w, h].iter().all(|v| v.is_finite())) {
            dropped.push(drop(format!("degenerate box: centre ({cx}, {cy}), size {w}×{h}, angle {t}")));
            continue;
        }
        match vertical {
            Some(s) if s.is_nan() => {
                dropped.push(drop("vertical score is NaN".into()));
                continue;
            }
            Some(s) if s < opts.min_vertical => {
                dropped.push(drop(format!("vertical score {s} is below {}", opts.min_vertical)));
                continue;
            }
            None if opts.min_vertical > 0.0 => {
                dropped.push(drop("no vertical score to compare with the threshold".into()));
                continue;
            }
            _ => {}
        }
        let g = if w_is_opening(w, h, view.expected_opening(cx, cy)) {
            Grasp::new(cx, cy, -t.to_radians(), w, h)
        } else {
            Grasp::new(cx, cy, -(t + 90.0).to_radians(), h, w)
        };
        rects.push((i + 1, g.to_rect()));
    }
    Ok((rects, dropped))
}

/// The loader's entry: reads the view's camera (when present) and parses the grasp file.
pub(crate) fn load_grasps(
    r: &SampleRef,
    lp: &Path,
    text: &str,
    depth: Option<&DepthImage>,
    opts: &RegradOptions,
) -> Result<ParsedLabels> {
    let cam_path = r.rgb.as_ref().or(r.depth.as_ref()).and_then(|p| p.parent()).map(|d| d.join(CAMERA));
    let fx = match cam_path.filter(|p| p.is_file()) {
        Some(p) => Some(parse_camera(&p, &io::read_text(&p)?)?.fx()),
        None => None,
    };
    parse_grasps(lp, text, ViewGeometry { fx, depth }, opts)
}

fn is_number(v: &Value) -> bool {
    v.is_number() || v.is_null()
}

/// A JSON number as f64; `null` (what `NaN` / `Infinity` were read as) is NaN.
fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// `text` with the bare tokens `NaN`, `Infinity` and `-Infinity` (Python's `json` writes
/// them) replaced by `null` outside strings, so that a JSON parser reads the file.
fn non_finite_as_null(text: &str) -> std::borrow::Cow<'_, str> {
    if !(text.contains("NaN") || text.contains("Infinity")) {
        return text.into();
    }
    let mut out = String::with_capacity(text.len());
    let (mut in_str, mut escaped) = (false, false);
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_str {
            out.push(c);
            rest = &rest[c.len_utf8()..];
            match (escaped, c) {
                (true, _) => escaped = false,
                (false, '\\') => escaped = true,
                (false, '"') => in_str = false,
                _ => {}
            }
            continue;
        }
        if let Some(tok) = ["-Infinity", "Infinity", "NaN"].into_iter().find(|t| rest.starts_with(t)) {
            out.push_str("null");
            rest = &rest[tok.len()..];
            continue;
        }
        in_str = c == '"';
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    out.into()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(t: &str) -> Result<ParsedLabels> {
        parse_grasps(Path::new("v.json"), t, ViewGeometry::default(), &RegradOptions::default())
    }

    #[test]
    fn entries_scores_and_the_longer_side() {
        // w (60) is the longer side: the opening, at −θ.
        let t = r#"[[3.0, [[640.0, 480.0], [60.0, 20.0], -30.0], [0.9, 0.5, 0.5, 1.9]],
                    [4.0, [[10, 10], [0, 5], -10], [0.9, 0, 0, 0]],
                    [5.0, [[100, 100], [20, 60], -30.0], [0.6, 0, 0, 0]],
                    [6.0, [[100, 100], [20, 60], -30.0], [0.2, 0, 0, 0]],
                    [7.0, [[100, 100], [20, 60], -30.0], [NaN, 0, 0, 0]],
                    [8.0, [[NaN, 100], [20, 60], -30.0], [0.9, 0, 0, 0]]]"#;
        let (r, d) = parse(t).unwrap();
        assert_eq!(r.iter().map(|(l, _)| *l).collect::<Vec<_>>(), [1, 3]);
        assert_eq!(d.iter().map(|d| d.line).collect::<Vec<_>>(), [2, 4, 5, 6]);
        assert!(d[1].reason.contains("below 0.5") && d[2].reason.contains("NaN"), "{d:?}");
        let g = r[0].1.to_grasp();
        assert!((g.angle.to_degrees() - 30.0).abs() < 1e-9 && (g.opening - 60.0).abs() < 1e-9);
        // h (60) is the opening: the axis turns by 90°: −(−30 + 90) = −60°.
        let g = r[1].1.to_grasp();
        assert!((g.angle.to_degrees() + 60.0).abs() < 1e-9, "{}", g.angle.to_degrees());
        assert!((g.opening - 60.0).abs() < 1e-9 && (g.jaw - 20.0).abs() < 1e-9);
        let open = RegradOptions { min_vertical: 0.0, ..Default::default() };
        let (r, _) = parse_grasps(Path::new("v.json"), t, ViewGeometry::default(), &open).unwrap();
        assert_eq!(r.len(), 3);
    }

    #[test]
    fn the_depth_decides_the_opening() {
        // fx 1000, depth 2 m: 0.12 m is 60 px. A 30 × 70 box: 70 is nearer 60 (ratio) than 30.
        let d = DepthImage::from_raw(8, 8, vec![2.0; 64]);
        let geo = ViewGeometry { fx: Some(1000.0), depth: Some(&d) };
        assert_eq!(geo.expected_opening(4.0, 4.0), Some(60.0));
        assert!(!w_is_opening(30.0, 70.0, Some(60.0)));
        // At 1 m 0.12 m is 120 px; a 50 × 30 box then opens along w = 50 (the nearer).
        assert!(w_is_opening(50.0, 30.0, Some(120.0)));
        // Only a near side counts, not the longer one: at 8 m (15 px), 14 × 40 opens along w.
        assert!(w_is_opening(14.0, 40.0, Some(15.0)));
        // A hole at the centre: the nearest valid pixel within 3 px is used.
        let mut v = vec![f32::NAN; 64];
        v[4 * 8 + 6] = 4.0;
        let d = DepthImage::from_raw(8, 8, v);
        let geo = ViewGeometry { fx: Some(1000.0), depth: Some(&d) };
        assert_eq!(geo.expected_opening(4.0, 4.0), Some(30.0));
        assert_eq!(ViewGeometry { fx: Some(1000.0), depth: None }.expected_opening(4.0, 4.0), None);
    }

    #[test]
    fn camera_info_with_its_spelling() {
        let t = r#"{"intrinisic": [1791.38, 0, 640, 0, 1791.38, 480, 0, 0, 1],
                    "extrinsic": [[1,0,0,0],[0,1,0,0],[0,0,1,1.5],[0,0,0,1]]}"#;
        let c = parse_camera(Path::new("c.json"), t).unwrap();
        assert_eq!(c.fx(), 1791.38);
        assert_eq!(c.extrinsic[2][3], 1.5);
        let e = parse_camera(Path::new("c.json"), r#"{"intrinisic": [1, 2], "extrinsic": []}"#).unwrap_err();
        assert!(e.to_string().contains("c.json: `intrinisic`") && e.to_string().contains("9 numbers"), "{e}");
        let e = parse_camera(Path::new("c.json"), &t.replace("[0,0,0,1]]", "[0,0,NaN,1]]")).unwrap_err();
        assert!(e.to_string().contains("c.json: `extrinsic`"), "{e}");
    }

    #[test]
    fn non_finite_tokens_outside_strings_only() {
        assert_eq!(
            non_finite_as_null(r#"[NaN, -Infinity, "NaN", "a\"NaN", Infinity]"#),
            r#"[null, null, "NaN", "a\"NaN", null]"#
        );
    }

    #[test]
    fn malformed() {
        let e = parse("[[1, [[1], [2, 3], 4]]]").unwrap_err();
        assert!(e.to_string().starts_with("v.json: `entry 1`:"), "{e}");
        let e = parse("[\n[1,\n").unwrap_err();
        assert!(e.to_string().starts_with("v.json:3:"), "{e}");
        assert!(parse("{}").is_err());
        let e = parse(r#"[[1, [[1, 2], [2, 3], -4], "high"]]"#).unwrap_err();
        assert!(e.to_string().contains("not a list"), "{e}");
    }

    #[test]
    fn release_splits() {
        assert_eq!(release_split("seen_valid/12/3"), Some("seen_valid"));
        assert_eq!(release_split("12/3"), None);
    }
}
