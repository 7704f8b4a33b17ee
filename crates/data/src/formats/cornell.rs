//! Cornell grasp dataset, raw layout (SPEC §2).
//!
//! Folders `01`..`10` hold `pcdNNNNr.png` (640×480 RGB), `pcdNNNNcpos.txt` (positive
//! rectangles: 4 lines of `x y` each, x = column), `pcdNNNNd.tiff` (float32 depth in
//! metres) and `pcdNNNN.txt` (ASCII PCD point cloud, `x y z rgb index` per point).
//! A rectangle with a `NaN` coordinate is dropped whole and reported. Object ids come
//! from a `z.txt` at the root (`image_id object_id ...` per line) when present.

use super::{data_lines, ParsedLabels};
use super::{parse_f64, walk};
use crate::error::{DataError, Result};
use crate::image::DepthImage;
use crate::io;
use crate::sample::{Dropped, Format, SampleRef};
use gtpcl_grasp::GraspRect;
use std::collections::HashMap;
use std::path::Path;

/// Width and height of a Cornell frame.
pub const FRAME_SIZE: (usize, usize) = (640, 480);

/// `pcdNNNNr.png` → `NNNN`.
pub fn parse_rgb_name(name: &str) -> Option<u32> {
    let digits = name.strip_prefix("pcd")?.strip_suffix("r.png")?;
    (digits.len() == 4 && digits.bytes().all(|b| b.is_ascii_digit())).then(|| digits.parse().ok())?
}

/// Finds every `pcdNNNNr.png` under `root` (two folders down) and its companions.
pub fn scan(root: &Path) -> Result<Vec<SampleRef>> {
    let objects = match root.join("z.txt") {
        p if p.is_file() => parse_z(&p, &io::read_text(&p)?)?,
        _ => HashMap::new(),
    };
    let mut out = Vec::new();
    walk(root, 2, &mut |p| {
        let Some(name) = p.file_name().and_then(|n| n.to_str()) else {
            return;
        };
        let Some(num) = parse_rgb_name(name) else {
            return;
        };
        let stem = format!("pcd{num:04}");
        let sib = |s: &str| Some(p.with_file_name(format!("{stem}{s}"))).filter(|q| q.is_file());
        out.push(SampleRef {
            format: Format::Cornell,
            id: stem.clone(),
            object_id: objects.get(&num).cloned(),
            rgb: Some(p.to_path_buf()),
            depth: sib("d.tiff"),
            point_cloud: sib(".txt"),
            labels: sib("cpos.txt"),
            mask: None,
            scene: None,
        });
    })?;
    Ok(out)
}

/// Parses `z.txt`: `image_id object_id ...` per line → image number → object id.
pub fn parse_z(path: &Path, text: &str) -> Result<HashMap<u32, String>> {
    let mut map = HashMap::new();
    for (i, line) in text.lines().enumerate() {
        let mut f = line.split_whitespace();
        let Some(img) = f.next() else { continue };
        let obj = f.next().ok_or_else(|| DataError::parse(path, i + 1, "expected `image_id object_id`"))?;
        let img: u32 = img
            .parse()
            .map_err(|_| DataError::parse(path, i + 1, format!("image id `{img}` is not an integer")))?;
        map.insert(img, obj.to_string());
    }
    Ok(map)
}

/// Parses a `cpos.txt`: groups of 4 `x y` lines. Returns the rectangles with the line
/// of their first corner, and the ones dropped for a `NaN`.
pub fn parse_cpos(path: &Path, text: &str) -> Result<ParsedLabels> {
    let mut pts: Vec<(usize, [f64; 2])> = Vec::new();
    for (line, l) in data_lines(text) {
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() != 2 {
            return Err(DataError::parse(path, line, format!("expected `x y`, found {} fields", f.len())));
        }
        let x = parse_f64(path, line, "x", f[0])?;
        let y = parse_f64(path, line, "y", f[1])?;
        pts.push((line, [x, y]));
    }
    if !pts.len().is_multiple_of(4) {
        let (line, _) = pts[pts.len() - pts.len() % 4];
        return Err(DataError::parse(
            path,
            line,
            format!(
                "{} corner lines is not a multiple of 4: the rectangle starting here is incomplete",
                pts.len()
            ),
        ));
    }
    let mut rects = Vec::new();
    let mut dropped = Vec::new();
    for c in pts.chunks(4) {
        let corners = [c[0].1, c[1].1, c[2].1, c[3].1];
        let r = GraspRect { corners };
        if r.is_finite() {
            rects.push((c[0].0, r));
        } else {
            dropped.push(Dropped { path: path.to_path_buf(), line: c[0].0, reason: "NaN coordinate".into() });
        }
    }
    Ok((rects, dropped))
}

/// Depth from a Cornell ASCII PCD: each point `x y z rgb index` sets pixel
/// `(index % width, index / width)` to `sqrt(x²+y²+z²) / 1000` metres; pixels without a
/// point are NaN holes (inpainted later).
pub fn depth_from_pcd(path: &Path, text: &str, width: usize, height: usize) -> Result<DepthImage> {
    let mut fields: Vec<String> = ["x", "y", "z", "rgb", "index"].map(String::from).to_vec();
    let mut data = vec![f32::NAN; width * height];
    let mut in_data = false;
    let mut idx = [0usize; 4];
    let mut points = 0usize;
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        if !in_data {
            let mut f = l.split_whitespace();
            match f.next() {
                Some("FIELDS") => fields = f.map(String::from).collect(),
                Some("DATA") => {
                    let kind = f.next().unwrap_or("");
                    if kind != "ascii" {
                        return Err(DataError::parse(
                            path,
                            i + 1,
                            format!("only `DATA ascii` point clouds are read, found `{kind}`"),
                        ));
                    }
                    for (k, name) in ["x", "y", "z", "index"].iter().enumerate() {
                        idx[k] = fields.iter().position(|f| f == name).ok_or_else(|| {
                            DataError::parse(path, i + 1, format!("FIELDS has no `{name}` field"))
                        })?;
                    }
                    in_data = true;
                }
                Some(_) => {}
                None => {}
            }
            continue;
        }
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() != fields.len() {
            return Err(DataError::parse(
                path,
                i + 1,
                format!("expected {} fields, found {}", fields.len(), f.len()),
            ));
        }
        let x = parse_f64(path, i + 1, "x", f[idx[0]])?;
        let y = parse_f64(path, i + 1, "y", f[idx[1]])?;
        let z = parse_f64(path, i + 1, "z", f[idx[2]])?;
        let index = parse_f64(path, i + 1, "index", f[idx[3]])?;
        if !(index >= 0.0 && index.fract() == 0.0 && (index as usize) < width * height) {
            return Err(DataError::parse(
                path,
                i + 1,
                format!("index {index} is outside the {width}×{height} frame"),
            ));
        }
        let d = ((x * x + y * y + z * z).sqrt() / 1000.0) as f32;
        if d.is_finite() && d > 0.0 {
            data[index as usize] = d;
        }
        points += 1;
    }
    if !in_data {
        return Err(DataError::parse(
            path,
            text.lines().count().max(1),
            "no `DATA ascii` line: not a PCD file",
        ));
    }
    if points == 0 {
        return Err(DataError::parse(path, text.lines().count().max(1), "the point cloud has no points"));
    }
    Ok(DepthImage::from_raw(width, height, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpos_drops_nan_rectangles() {
        let t = "10 20\n50 20\n50 40\n10 40\nNaN 1\n2 2\n3 3\n4 4\n";
        let (r, d) = parse_cpos(Path::new("pcd0100cpos.txt"), t).unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].0, 1);
        let g = r[0].1.to_grasp();
        assert_eq!((g.x, g.y, g.opening, g.jaw), (30.0, 30.0, 40.0, 20.0));
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].line, 5);
    }

    #[test]
    fn cpos_errors_name_the_line() {
        let e = parse_cpos(Path::new("c.txt"), "1 2\n3 4\n5 6\n7 8\n9 10\n").unwrap_err();
        assert_eq!(e.to_string().split(':').take(2).collect::<Vec<_>>(), ["c.txt", "5"]);
        let e = parse_cpos(Path::new("c.txt"), "1 2\n3 x\n").unwrap_err();
        assert!(e.to_string().starts_with("c.txt:2: y: `x`"), "{e}");
        let e = parse_cpos(Path::new("c.txt"), "1 2 3\n").unwrap_err();
        assert!(e.to_string().starts_with("c.txt:1:"), "{e}");
    }

    #[test]
    fn pcd_to_depth() {
        let t = "# .PCD v.7\nVERSION .7\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\nPOINTS 2\nDATA ascii\n\
                 300 0 400 0 1\n0 0 1000 0 5\n";
        let d = depth_from_pcd(Path::new("p.txt"), t, 3, 2).unwrap();
        assert_eq!(d.data[1], 0.5);
        assert_eq!(d.data[5], 1.0);
        assert_eq!(d.holes(), 4);
        let bad = depth_from_pcd(Path::new("p.txt"), "DATA ascii\n1 2 3 4 99\n", 3, 2).unwrap_err();
        assert!(bad.to_string().starts_with("p.txt:2: index 99"), "{bad}");
        assert!(depth_from_pcd(Path::new("p.txt"), "garbage\n", 3, 2).is_err());
    }

    #[test]
    fn rgb_names() {
        assert_eq!(parse_rgb_name("pcd0100r.png"), Some(100));
        assert_eq!(parse_rgb_name("pcd100r.png"), None);
        assert_eq!(parse_rgb_name("pcd0100d.tiff"), None);
    }
}
