//! Jacquard layout (SPEC §2): one folder per object holding, per scene,
//! `<scene>_<object>_RGB.png`, `_perfect_depth.tiff`, `_stereo_depth.tiff`, `_mask.png`
//! and `_grasps.txt` (`x;y;theta_deg;opening;jaws` per line). Jacquard's angle sign is
//! flipped relative to SPEC §1, so θ = −theta_deg·π/180. The synthetic scenes add a
//! `_scene.json` side file.

use super::{data_lines, ParsedLabels};
use super::{parse_f64, walk};
use crate::error::{DataError, Result};
use crate::sample::{Dropped, Format, JacquardDepth, SampleRef};
use gtpcl_grasp::Grasp;
use std::path::Path;

/// Finds every `*_RGB.png` (three folders down) and its companions. The object id is
/// the folder name, the image id the file prefix (`<scene>_<object>`).
pub fn scan(root: &Path, depth: JacquardDepth) -> Result<Vec<SampleRef>> {
    let mut out = Vec::new();
    walk(root, 3, &mut |p| {
        let Some(name) = p.file_name().and_then(|n| n.to_str()) else {
            return;
        };
        let Some(prefix) = name.strip_suffix("_RGB.png") else {
            return;
        };
        let sib = |s: &str| Some(p.with_file_name(format!("{prefix}{s}"))).filter(|q| q.is_file());
        let object = p
            .parent()
            .filter(|d| d != &root)
            .and_then(|d| d.file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .or_else(|| prefix.split_once('_').map(|(_, o)| o.to_string()));
        out.push(SampleRef {
            format: Format::Jacquard,
            id: prefix.to_string(),
            object_id: object,
            rgb: Some(p.to_path_buf()),
            depth: sib(match depth {
                JacquardDepth::Perfect => "_perfect_depth.tiff",
                JacquardDepth::Stereo => "_stereo_depth.tiff",
            }),
            point_cloud: None,
            labels: sib("_grasps.txt"),
            mask: sib("_mask.png"),
            scene: sib("_scene.json"),
        });
    })?;
    Ok(out)
}

/// Parses a `grasps.txt`; lines with a NaN value are dropped and reported.
pub fn parse_grasps(path: &Path, text: &str) -> Result<ParsedLabels> {
    let mut rects = Vec::new();
    let mut dropped = Vec::new();
    for (line, l) in data_lines(text) {
        let f: Vec<&str> = l.split(';').collect();
        if f.len() != 5 {
            return Err(DataError::parse(
                path,
                line,
                format!("expected `x;y;theta;opening;jaws`, found {} fields", f.len()),
            ));
        }
        let mut v = [0.0; 5];
        for (k, name) in ["x", "y", "theta", "opening", "jaws"].iter().enumerate() {
            v[k] = parse_f64(path, line, name, f[k])?;
        }
        if v.iter().any(|x| !x.is_finite()) {
            dropped.push(Dropped { path: path.to_path_buf(), line, reason: "non-finite value".into() });
            continue;
        }
        if v[3] <= 0.0 || v[4] <= 0.0 {
            dropped.push(Dropped {
                path: path.to_path_buf(),
                line,
                reason: format!("opening {} and jaws {} must be positive", v[3], v[4]),
            });
            continue;
        }
        let g = Grasp::new(v[0], v[1], -v[2].to_radians(), v[3], v[4]);
        rects.push((line, g.to_rect()));
    }
    Ok((rects, dropped))
}

/// Formats one grasp as a Jacquard line `x;y;theta_deg;opening;jaws` (the flipped sign
/// undone), the format of the Jacquard benchmark's submissions.
pub fn format_grasp(g: &Grasp) -> String {
    format!("{:.2};{:.2};{:.2};{:.2};{:.2}", g.x, g.y, -g.angle.to_degrees(), g.opening, g.jaw)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_sign_is_flipped() {
        let (r, d) = parse_grasps(Path::new("g.txt"), "100;50;30;40;10\r\n\r\n").unwrap();
        assert!(d.is_empty());
        let g = r[0].1.to_grasp();
        assert!((g.angle.to_degrees() + 30.0).abs() < 1e-9);
        assert!((g.x - 100.0).abs() < 1e-9 && (g.opening - 40.0).abs() < 1e-9);
        assert_eq!(format_grasp(&g), "100.00;50.00;30.00;40.00;10.00");
    }

    #[test]
    fn bad_lines() {
        let e = parse_grasps(Path::new("g.txt"), "1;2;3;4;5\n1;2;3;4\n").unwrap_err();
        assert!(e.to_string().starts_with("g.txt:2: expected"), "{e}");
        let (r, d) = parse_grasps(Path::new("g.txt"), "1;2;nan;4;5\n1;2;3;0;5\n").unwrap();
        assert!(r.is_empty());
        assert_eq!(d.iter().map(|d| d.line).collect::<Vec<_>>(), [1, 2]);
    }
}
