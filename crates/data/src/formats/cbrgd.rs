//! CBRGD (SPEC §2): 640×480 RGB-D scenes, read Cornell-style as its one public loader
//! does: a folder per scene holding `NNNN.png` (RGB, no `r` suffix), `NNNNcpos.txt`
//! (Cornell's four-corner rectangles, parsed by [`super::cornell::parse_cpos`]) and
//! `NNNNd.tiff` (float32 depth in metres).
//!
//! Ids are `<scene>/NNNN`; a sample's object id is its scene, so that leave-one-out over
//! object ids is the dataset's leave-one-scene-out protocol (train on six scenes, test
//! on the seventh). Framing follows Cornell's (a crop around the labels), as that loader
//! does.

use super::walk;
use crate::error::Result;
use crate::sample::{Format, SampleRef};
use std::path::Path;

/// `NNNNcpos.txt` → `NNNN` (digits only, any count).
pub fn parse_label_name(name: &str) -> Option<&str> {
    let digits = name.strip_suffix("cpos.txt")?;
    (!digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())).then_some(digits)
}

/// Finds every `NNNN.png` with a `NNNNcpos.txt` or `NNNNd.tiff` beside it, up to two
/// folders down.
pub fn scan(root: &Path) -> Result<Vec<SampleRef>> {
    let mut out = Vec::new();
    walk(root, 2, &mut |p| {
        let Some(digits) = p.file_name().and_then(|n| n.to_str()).and_then(|n| n.strip_suffix(".png")) else {
            return;
        };
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return;
        }
        let sib = |s: &str| Some(p.with_file_name(format!("{digits}{s}"))).filter(|q| q.is_file());
        let (labels, depth) = (sib("cpos.txt"), sib("d.tiff"));
        if labels.is_none() && depth.is_none() {
            return;
        }
        let scene = p
            .parent()
            .and_then(|d| d.strip_prefix(root).ok())
            .filter(|d| !d.as_os_str().is_empty())
            .map(|d| d.to_string_lossy().replace('\\', "/"));
        out.push(SampleRef {
            format: Format::Cbrgd,
            id: match &scene {
                Some(s) => format!("{s}/{digits}"),
                None => digits.to_string(),
            },
            object_id: scene,
            rgb: Some(p.to_path_buf()),
            depth,
            point_cloud: None,
            labels,
            mask: None,
            scene: None,
        });
    })?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_names() {
        assert_eq!(parse_label_name("0042cpos.txt"), Some("0042"));
        assert_eq!(parse_label_name("pcd0042cpos.txt"), None);
        assert_eq!(parse_label_name("cpos.txt"), None);
    }
}
