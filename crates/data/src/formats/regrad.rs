//! REGRAD 2D grasp labels (SPEC §2): a JSON array per view whose entries are
//! `[obj_id, [[cx, cy], [w, h], θ_deg], scores]`, with w the opening and h the jaw size.
//! The rotated box follows OpenCV's `RotatedRect` convention (angle clockwise on screen,
//! y down), so θ = −θ_deg·π/180 in SPEC §1's frame.
//!
//! Layout read (no REGRAD data is at hand; this is the layout its released views use,
//! flattened): `NAME.json` beside `NAME.png` (1280×960 RGB) and `NAME_depth.png`
//! (16-bit depth in millimetres), anywhere up to two folders down.

use super::walk;
use super::ParsedLabels;
use crate::error::{DataError, Result};
use crate::sample::{Dropped, Format, SampleRef};
use gtpcl_grasp::Grasp;
use serde_json::Value;
use std::path::Path;

/// Finds every `NAME.json` with a `NAME.png` beside it.
pub fn scan(root: &Path) -> Result<Vec<SampleRef>> {
    let mut out = Vec::new();
    walk(root, 2, &mut |p| {
        let Some(name) = p.file_name().and_then(|n| n.to_str()) else {
            return;
        };
        let Some(stem) = name.strip_suffix(".json") else {
            return;
        };
        let rgb = p.with_file_name(format!("{stem}.png"));
        let depth = p.with_file_name(format!("{stem}_depth.png"));
        let rel = p.strip_prefix(root).unwrap_or(p).with_extension("");
        out.push(SampleRef {
            format: Format::Regrad,
            id: rel.to_string_lossy().replace('\\', "/"),
            object_id: p
                .parent()
                .filter(|d| d != &root)
                .and_then(|d| d.file_name())
                .map(|n| n.to_string_lossy().into_owned()),
            rgb: rgb.is_file().then_some(rgb),
            depth: depth.is_file().then_some(depth),
            point_cloud: None,
            labels: Some(p.to_path_buf()),
            mask: None,
            scene: None,
        });
    })?;
    Ok(out)
}

/// Parses a view's grasp JSON; the "line" of a rectangle is its 1-based entry index.
pub fn parse_grasps(path: &Path, text: &str) -> Result<ParsedLabels> {
    let v: Value = serde_json::from_str(text)
        .map_err(|e| DataError::parse(path, e.line(), format!("invalid JSON: {e}")))?;
    let entries =
        v.as_array().ok_or_else(|| DataError::parse(path, 1, "expected a JSON array of grasp entries"))?;
    let mut rects = Vec::new();
    let mut dropped = Vec::new();
    for (i, e) in entries.iter().enumerate() {
        let bad = |msg: &str| DataError::Invalid {
            field: format!("{}: entry {}", path.display(), i + 1),
            msg: format!("{msg}; expected [obj_id, [[cx, cy], [w, h], theta_deg], scores]"),
        };
        let box_ = e.get(1).and_then(Value::as_array).ok_or_else(|| bad("no rotated box"))?;
        let pair = |k: usize| -> Result<(f64, f64)> {
            let a = box_.get(k).and_then(Value::as_array).ok_or_else(|| bad("box part is not a pair"))?;
            match (a.first().and_then(Value::as_f64), a.get(1).and_then(Value::as_f64), a.len()) {
                (Some(x), Some(y), 2) => Ok((x, y)),
                _ => Err(bad("box part is not a pair of numbers")),
            }
        };
        let (cx, cy) = pair(0)?;
        let (w, h) = pair(1)?;
        let t = box_.get(2).and_then(Value::as_f64).ok_or_else(|| bad("no angle"))?;
        if !(w > 0.0 && h > 0.0 && [cx, cy, t].iter().all(|v| v.is_finite())) {
            dropped.push(Dropped {
                path: path.to_path_buf(),
                line: i + 1,
                reason: format!("degenerate box w {w} h {h}"),
            });
            continue;
        }
        rects.push((i + 1, Grasp::new(cx, cy, -t.to_radians(), w, h).to_rect()));
    }
    Ok((rects, dropped))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries() {
        let t = r#"[[3, [[640.0, 480.0], [60.0, 20.0], 30.0], [0.9]], [4, [[10, 10], [0, 5], 0], 1]]"#;
        let (r, d) = parse_grasps(Path::new("v.json"), t).unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!(d.len(), 1);
        let g = r[0].1.to_grasp();
        assert!((g.angle.to_degrees() + 30.0).abs() < 1e-9);
        assert!((g.opening - 60.0).abs() < 1e-9);
    }

    #[test]
    fn malformed() {
        let e = parse_grasps(Path::new("v.json"), "[[1, [[1], [2, 3], 4]]]").unwrap_err();
        assert!(e.to_string().starts_with("v.json: entry 1:"), "{e}");
        let e = parse_grasps(Path::new("v.json"), "[\n[1,\n").unwrap_err();
        assert!(e.to_string().starts_with("v.json:3:"), "{e}");
        assert!(parse_grasps(Path::new("v.json"), "{}").is_err());
    }
}
