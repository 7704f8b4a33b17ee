//! The ivalab form of Cornell (SPEC §2): `images/<name>.png` (224×224 RGB crops) and
//! `annotations/<name>.txt`, one rectangle per line `cls xmin ymin xmax ymax`. The box
//! is centred on the rectangle centre with width = opening length and height = jaw size;
//! the angle is quantised, θ = ((cls − 1)·10 − 90)°, counter-clockwise on screen (y up),
//! so it is SPEC §1's angle directly.

use super::parse_f64;
use super::{data_lines, ParsedLabels};
use crate::error::{DataError, Result};
use crate::sample::{Dropped, Format, SampleRef};
use gtpcl_grasp::Grasp;
use std::path::Path;

/// Pairs `images/*.png` with `annotations/*.txt`. Ids are the file stems; the object
/// id is unknown (object-wise splits fall back to contiguous id ranges).
pub fn scan(root: &Path) -> Result<Vec<SampleRef>> {
    let images = root.join("images");
    let ann = root.join("annotations");
    let mut out = Vec::new();
    let rd = std::fs::read_dir(&images).map_err(|e| DataError::io(&images, e))?;
    for e in rd.flatten() {
        let p = e.path();
        if p.extension().and_then(|x| x.to_str()) != Some("png") {
            continue;
        }
        let stem = p.file_stem().unwrap().to_string_lossy().into_owned();
        let label = ann.join(format!("{stem}.txt"));
        out.push(SampleRef {
            format: Format::Ivalab,
            id: stem,
            object_id: None,
            rgb: Some(p),
            depth: None,
            point_cloud: None,
            labels: label.is_file().then_some(label),
            mask: None,
            scene: None,
        });
    }
    Ok(out)
}

/// The angle of class `cls`, in radians.
pub fn class_angle(cls: u32) -> f64 {
    ((cls as f64 - 1.0) * 10.0 - 90.0).to_radians()
}

/// Parses an annotation file.
pub fn parse_annotations(path: &Path, text: &str) -> Result<ParsedLabels> {
    let mut rects = Vec::new();
    let mut dropped = Vec::new();
    for (line, l) in data_lines(text) {
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() != 5 {
            return Err(DataError::parse(
                path,
                line,
                format!("expected `cls xmin ymin xmax ymax`, found {} fields", f.len()),
            ));
        }
        let cls: u32 = f[0].parse().ok().filter(|c| (1..=19).contains(c)).ok_or_else(|| {
            DataError::parse(path, line, format!("cls `{}` is not an angle class 1..=19", f[0]))
        })?;
        let mut b = [0.0; 4];
        for (k, name) in ["xmin", "ymin", "xmax", "ymax"].iter().enumerate() {
            b[k] = parse_f64(path, line, name, f[k + 1])?;
        }
        if b.iter().any(|v| !v.is_finite()) || b[2] <= b[0] || b[3] <= b[1] {
            dropped.push(Dropped {
                path: path.to_path_buf(),
                line,
                reason: format!("box {b:?} is empty or not finite"),
            });
            continue;
        }
        let g =
            Grasp::new((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0, class_angle(cls), b[2] - b[0], b[3] - b[1]);
        rects.push((line, g.to_rect()));
    }
    Ok((rects, dropped))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_to_box() {
        let (r, _) = parse_annotations(Path::new("a.txt"), "10 90 100 130 120\n").unwrap();
        let g = r[0].1.to_grasp();
        assert!((g.angle.to_degrees() - 0.0).abs() < 1e-9);
        assert_eq!((g.x, g.y), (110.0, 110.0));
        assert!((g.opening - 40.0).abs() < 1e-9 && (g.jaw - 20.0).abs() < 1e-9);
        assert!((class_angle(3).to_degrees() + 70.0).abs() < 1e-9);
    }

    #[test]
    fn bad_class_and_fields() {
        let e = parse_annotations(Path::new("a.txt"), "1 1 1 2 2\n25 1 1 2 2\n").unwrap_err();
        assert!(e.to_string().starts_with("a.txt:2: cls `25`"), "{e}");
        assert!(parse_annotations(Path::new("a.txt"), "1 1 1 2\n").is_err());
    }
}
