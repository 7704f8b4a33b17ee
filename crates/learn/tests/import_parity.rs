//! The GR-ConvNet authors' published Cornell model (`../shared/weights`, see its README)
//! imported by `gtpcl import`, fed through gtpcl's own prediction path: on both real
//! Cornell frames our input tensor is the authors' `.input`, and our four raw maps are
//! the maps their module returned in PyTorch, to 1e-4.
#![allow(clippy::print_stdout, clippy::print_stderr)] // tests report figures to whoever runs them

use gtpcl_data::transform::{make_view, Augmentation};
use gtpcl_infer::request::{decode_inputs, DetectOptions};
use gtpcl_learn::import::{import_checkpoint, ImportOptions};
use gtpcl_learn::infer::Predictor;
use gtpcl_testing::{shared_data, shared_file};
use std::path::PathBuf;
use tch::{Device, Tensor};

fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size());
    (a - b).abs().max().double_value(&[])
}

#[test]
fn published_grconvnet_reproduces_the_authors_maps_on_real_frames() {
    let (Some(w), Some(frames)) = (shared_file("weights"), shared_data("cornell-raw-frames/01")) else {
        return;
    };
    let reference: std::collections::HashMap<String, Tensor> =
        Tensor::read_safetensors(w.join("grconvnet3-cornell-rgbd-ch16.reference-outputs.safetensors"))
            .unwrap()
            .into_iter()
            .collect();
    let dir = tempfile::tempdir().unwrap();
    for src in ["grconvnet3-cornell-rgbd-ch16.pt", "grconvnet3-cornell-rgbd-ch16.state_dict.safetensors"] {
        let out = dir.path().join(format!("{src}.gtpcl.safetensors"));
        let r = import_checkpoint(&w.join(src), &out, &ImportOptions::default()).unwrap();
        assert_eq!(r.card.parameters, 479_156);
        let p = Predictor::load(&out, Device::Cpu).unwrap();
        let c = &p.card;
        for frame in ["pcd0100", "pcd0101"] {
            let rgb = std::fs::read(frames.join(format!("{frame}r.png"))).unwrap();
            let depth = std::fs::read(frames.join(format!("{frame}d.tiff"))).unwrap();
            let d = decode_inputs(c.modality, Some(&rgb), Some(&depth), &DetectOptions::default()).unwrap();
            let view = make_view(&d.sample, c.framing, &Augmentation::NONE, c.input_size).unwrap();
            let s = c.input_size as i64;
            let x = Tensor::from_slice(&view.input(c.modality).unwrap()).view([1, 4, s, s]);
            let dx = max_diff(&x, &reference[&format!("{frame}.input")]);
            eprintln!("{src} {frame}: input max abs diff {dx:.2e}");
            assert!(dx < 1e-5, "{src} {frame}: input differs by {dx}");
            let y = p.forward(&x);
            for (name, map) in ["quality", "cos", "sin", "width"].into_iter().zip(y.maps()) {
                let dm = max_diff(map, &reference[&format!("{frame}.{name}")]);
                eprintln!("  {name} max abs diff {dm:.2e}");
                assert!(dm < 1e-4, "{src} {frame} {name}: differs by {dm}");
            }
            // bf16 autocast on the real weights: within 3% of each map's range.
            let bf = Predictor {
                precision: gtpcl_nets::precision::Precision::Bf16,
                ..Predictor::load(&out, Device::Cpu).unwrap()
            };
            let yb = bf.forward(&x);
            for (name, map) in ["quality", "cos", "sin", "width"].into_iter().zip(yb.maps()) {
                let r = &reference[&format!("{frame}.{name}")];
                let range = (r.max() - r.min()).double_value(&[]);
                let rel = max_diff(map, r) / range;
                eprintln!("  {name} bf16: max abs diff / range {rel:.4}");
                assert!(rel < 0.03, "{src} {frame} {name} bf16: {rel}");
            }
        }
    }
}

fn python() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python")
}

/// GG-CNN as its authors ship it, written by `import_formats.py` with PyTorch: every
/// way of saving imports to the authors' padding layout and gives their maps at 300²;
/// a pickle that would run a command is refused and the command never runs.
#[test]
fn published_ggcnn_files_import_in_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/import_formats.py");
    let st = std::process::Command::new(python()).arg(&script).arg(dir.path()).status().unwrap();
    assert!(st.success(), "import_formats.py failed (run scripts/setup.sh)");
    let reference: std::collections::HashMap<String, Tensor> =
        Tensor::read_safetensors(dir.path().join("ggcnn.outputs.safetensors")).unwrap().into_iter().collect();
    for (file, format) in [
        ("ggcnn-module-zip.pt", "torch-zip"),
        ("ggcnn-module-legacy.pt", "torch-legacy"),
        ("ggcnn-state-dict.pth", "torch-zip"),
        ("ggcnn-training.pt", "torch-zip"),
    ] {
        let out = dir.path().join(format!("{file}.gtpcl.safetensors"));
        let r = import_checkpoint(&dir.path().join(file), &out, &ImportOptions::default()).unwrap();
        let src = r.card.source.as_ref().unwrap();
        assert_eq!(src.format, format, "{file}");
        assert_eq!((r.card.input_size, r.card.modality), (300, gtpcl_data::Modality::Depth), "{file}");
        assert_eq!(
            r.card.network,
            gtpcl_nets::NetworkConfig::GgCnn {
                in_channels: 1,
                layout: gtpcl_nets::baselines::GgCnnLayout::Published
            }
        );
        if file.contains("module") {
            assert_eq!(src.class.as_deref(), Some("__main__.GGCNN"), "{file}");
        }
        let p = Predictor::load(&out, Device::Cpu).unwrap();
        let y = p.forward(&reference["input"]);
        for (name, map) in ["quality", "cos", "sin", "width"].into_iter().zip(y.maps()) {
            let dm = max_diff(map, &reference[name]);
            assert!(dm < 1e-5, "{file} {name}: differs by {dm}");
        }
    }
    let e = import_checkpoint(
        &dir.path().join("shell.pt"),
        &dir.path().join("x.safetensors"),
        &Default::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("shell.pt") && e.contains("not a PyTorch file"), "{e}");
    assert!(!dir.path().join("MARKER").exists() && !dir.path().join("x.safetensors").exists());
}
