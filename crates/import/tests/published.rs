//! The GR-ConvNet authors' published Cornell model (`../shared/weights`, see its README),
//! read from the pickled whole module and from the plain state dict: both give the same
//! 100 tensors under gtpcl's names, and damage to the file is refused by name.
#![allow(clippy::print_stdout, clippy::print_stderr)] // tests report figures to whoever runs them

use gtpcl_import::{read_published, torchfile, Architecture, SourceFormat};
use std::path::PathBuf;

/// A file of `../shared/weights`; absent, the test skips (fails where
/// `GTPCL_REQUIRE_SHARED_DATA=1`, see `gtpcl_testing`).
fn weights(name: &str) -> Option<PathBuf> {
    gtpcl_testing::shared_file(&format!("weights/{name}"))
}

#[test]
fn the_pickled_module_and_the_state_dict_agree() {
    let (Some(pt), Some(st)) = (
        weights("grconvnet3-cornell-rgbd-ch16.pt"),
        weights("grconvnet3-cornell-rgbd-ch16.state_dict.safetensors"),
    ) else {
        return;
    };
    let a = read_published(&pt).unwrap();
    let b = read_published(&st).unwrap();
    assert_eq!(a.format, SourceFormat::TorchLegacy);
    assert_eq!(b.format, SourceFormat::Safetensors);
    assert_eq!(a.mapped.architecture, Architecture::GrConvNet { in_channels: 4, channels: 16 });
    assert_eq!(a.mapped.root_class.as_deref(), Some("inference.models.grconvnet3.GenerativeResnet"));
    assert_eq!(a.mapped.architecture, b.mapped.architecture);
    assert_eq!(a.mapped.tensors.len(), 100);
    assert_eq!(a.mapped.dropped.len(), 15, "num_batches_tracked of 15 batch norms");
    assert_eq!(a.mapped.tensors, b.mapped.tensors);
    let params: usize =
        a.mapped.tensors.iter().filter(|(n, _)| !n.contains("running_")).map(|(_, t)| t.numel()).sum();
    assert_eq!(params, 479_156, "the authors' layer table");
    assert_eq!(a.sha256.len(), 64);
}

#[test]
fn a_damaged_published_file_is_refused_by_name() {
    let Some(pt) = weights("grconvnet3-cornell-rgbd-ch16.pt") else { return };
    let bytes = std::fs::read(&pt).unwrap();
    for cut in [1, 40, 300, 5_000, bytes.len() / 2, bytes.len() - 1] {
        let e = torchfile::read("cut.pt", &bytes[..cut]).unwrap_err().to_string();
        assert!(e.starts_with("cut.pt: ") && (e.contains("truncated") || e.contains("pickle")), "{cut}: {e}");
    }
    // A flipped byte in the pickled object is an error or a different, still readable file.
    let mut b = bytes.clone();
    b[1200] ^= 0x5a;
    if let Err(e) = torchfile::read("flip.pt", &b) {
        assert!(e.to_string().starts_with("flip.pt: "), "{e}");
    }
}
