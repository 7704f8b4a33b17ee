//! `gtpcl export` for every network: GT with each attention (GSA, SSA, ViT) and each
//! feed-forward (cross-token FFL, plain FFN), GR-ConvNet, and GG-CNN in both padding
//! layouts. Each random-initialised network is saved as a checkpoint, traced, converted
//! to ONNX and run by ONNX Runtime (the project's .venv, scripts/setup.sh); its four maps
//! must equal gtpcl's to 1e-4, both in the exporter's own check (Python) and through
//! gtpcl's engines (`gtpcl_infer::onnx::OnnxEngine` beside libtorch's `Predictor`).
#![allow(clippy::print_stdout, clippy::print_stderr)] // tests report figures to whoever runs them

use gtpcl_grasp::postprocess::GraspMaps;
use gtpcl_infer::onnx::{OnnxEngine, OnnxOptions};
use gtpcl_infer::Engine;
use gtpcl_learn::checkpoint;
use gtpcl_learn::export::{export, ExportOptions};
use gtpcl_learn::infer::Predictor;
use gtpcl_nets::baselines::GgCnnLayout;
use gtpcl_nets::gt::{Attention, FeedForward, GtConfig};
use gtpcl_nets::NetworkConfig;
use std::path::{Path, PathBuf};
use tch::Device;

fn save(path: &Path, net: NetworkConfig, size: usize) {
    checkpoint::save_untrained(path, &net, size, 3).unwrap();
}

/// The largest difference between two sets of maps, over all four.
pub fn max_map_diff(a: &GraspMaps, b: &GraspMaps) -> f32 {
    [(&a.quality, &b.quality), (&a.cos, &b.cos), (&a.sin, &b.sin), (&a.opening, &b.opening)]
        .iter()
        .flat_map(|(x, y)| x.iter().zip(y.iter()).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f32::max)
}

#[test]
fn every_network_round_trips_through_onnx_runtime() {
    let python = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    let gt =
        |attention, ffl| NetworkConfig::Gt(GtConfig { in_channels: 4, attention, ffl, ..Default::default() });
    let nets = [
        ("gt-gsa-ffl", gt(Attention::Gsa, FeedForward::CrossToken), 64),
        ("gt-ssa-ffn", gt(Attention::Ssa, FeedForward::Plain), 64),
        ("gt-vit-ffl", gt(Attention::Vit, FeedForward::CrossToken), 64),
        ("gt-gsa-ffn", gt(Attention::Gsa, FeedForward::Plain), 64),
        ("gt-resize", NetworkConfig::Gt(gtpcl_nets::gt::GtConfig::resize(4)), 64),
        ("grconvnet", NetworkConfig::GrConvNet { in_channels: 4, channels: 16 }, 64),
        ("ggcnn", NetworkConfig::GgCnn { in_channels: 4, layout: GgCnnLayout::Spec224 }, 224),
        ("ggcnn-published", NetworkConfig::GgCnn { in_channels: 4, layout: GgCnnLayout::Published }, 300),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (name, net, size) in nets {
        let ckpt = dir.path().join(format!("{name}.safetensors"));
        save(&ckpt, net, size);
        let onnx = dir.path().join(format!("{name}.onnx"));
        let opts = ExportOptions {
            onnx: onnx.clone(),
            torchscript: Some(dir.path().join(format!("{name}.pt"))),
            python: python.clone(),
            opset: 17,
            tolerance: 1e-4,
            int8: None,
        };
        let r = export(&ckpt, &opts).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(onnx.exists() && dir.path().join(format!("{name}.pt")).exists(), "{name}");
        assert_eq!(r.outputs.len(), 4, "{name}");
        assert_eq!(r.inputs[0].1, vec![serde_json::json!(1), 4.into(), size.into(), size.into()], "{name}");
        let worst = r.max_abs_diff.values().cloned().fold(0.0, f64::max);
        eprintln!("{name}: max |ONNX − gtpcl| {worst:.2e}");
        assert!(worst < 1e-4, "{name}: {worst}");
        // The same graph through gtpcl's own ONNX Runtime engine, beside libtorch's.
        let mut torch = Predictor::load(&ckpt, Device::Cpu).unwrap();
        let mut ort = OnnxEngine::load(&onnx, &OnnxOptions::default()).unwrap();
        assert_eq!(Engine::card(&ort), Engine::card(&torch), "{name}: the card rides in the graph");
        let x: Vec<f32> = (0..4 * size * size).map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0).collect();
        let (a, b) = (Engine::forward(&mut torch, &x, 1).unwrap(), ort.forward(&x, 1).unwrap());
        let d = max_map_diff(&a[0], &b[0]);
        eprintln!("{name}: max |OnnxEngine − Predictor| {d:.2e}");
        assert!(d < 1e-4, "{name}: {d}");
    }
    // A tolerance nothing can meet: an error, and no ONNX file is left behind.
    let ckpt = dir.path().join("grconvnet.safetensors");
    let onnx = dir.path().join("strict.onnx");
    let opts = ExportOptions {
        onnx: onnx.clone(),
        torchscript: None,
        python,
        opset: 17,
        tolerance: -1.0,
        int8: None,
    };
    let e = export(&ckpt, &opts).unwrap_err().to_string();
    assert!(e.contains("differ from gtpcl's"), "{e}");
    assert!(!onnx.exists());
}

/// The published GR-ConvNet (real Cornell weights, `../shared/weights`) exported to ONNX:
/// through `gtpcl_infer`'s ONNX Runtime engine its maps equal libtorch's and the authors'
/// PyTorch maps to 1e-4 on both real Cornell frames, and the two engines' top grasps are
/// the same on those frames and on synthetic scenes.
#[test]
fn onnx_runtime_and_libtorch_give_the_same_grasps_with_the_published_weights() {
    use gtpcl_grasp::postprocess::PostprocessConfig;
    use gtpcl_infer::request::{decode_inputs, DetectOptions};
    use gtpcl_infer::Detector;
    use gtpcl_testing::{shared_data, shared_file};
    let (Some(w), Some(frames)) = (shared_file("weights"), shared_data("cornell-raw-frames/01")) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("gr.safetensors");
    let imported = gtpcl_learn::import::import_checkpoint(
        &w.join("grconvnet3-cornell-rgbd-ch16.pt"),
        &ckpt,
        &gtpcl_learn::import::ImportOptions::default(),
    )
    .unwrap();
    assert_eq!(imported.card.parameters, 479_156);
    let onnx = dir.path().join("gr.onnx");
    let python = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    let int8 = dir.path().join("gr.int8.onnx");
    let opts = ExportOptions {
        onnx: onnx.clone(),
        torchscript: None,
        python,
        opset: 17,
        tolerance: 1e-4,
        int8: Some((int8.clone(), 4)),
    };
    let q = export(&ckpt, &opts).unwrap().int8.expect("an int8 report");
    assert_eq!(q.calibration_images, 4);
    assert!(q.nodes.get("QuantizeLinear").is_some_and(|&n| n > 10), "{:?}", q.nodes);
    eprintln!("int8 mean |int8 − fp32| on the calibration views: {:?}", q.mean_abs_diff);
    let mut int8 = Detector::new(Box::new(OnnxEngine::load(&int8, &OnnxOptions::default()).unwrap()));
    let mut torch = Detector::new(Box::new(Predictor::load(&ckpt, Device::Cpu).unwrap()));
    let mut ort = Detector::new(Box::new(OnnxEngine::load(&onnx, &OnnxOptions::default()).unwrap()));
    let reference: std::collections::HashMap<String, tch::Tensor> =
        tch::Tensor::read_safetensors(w.join("grconvnet3-cornell-rgbd-ch16.reference-outputs.safetensors"))
            .unwrap()
            .into_iter()
            .collect();
    let post = PostprocessConfig::default();
    let mut images: Vec<(String, Vec<u8>, Vec<u8>)> = ["pcd0100", "pcd0101"]
        .iter()
        .map(|f| {
            let r = std::fs::read(frames.join(format!("{f}r.png"))).unwrap();
            (f.to_string(), r, std::fs::read(frames.join(format!("{f}d.tiff"))).unwrap())
        })
        .collect();
    let scenes = dir.path().join("scenes");
    let cfg = gtpcl_data::synth::SynthConfig { size: 448, ..Default::default() };
    for i in 0..3 {
        let s = gtpcl_data::synth::write_scene(&scenes, &cfg, i).unwrap();
        let name = s.dir.file_name().unwrap().to_string_lossy().to_string();
        let f = |k: &str| std::fs::read(s.dir.join(format!("0_{name}_{k}"))).unwrap();
        images.push((name.clone(), f("RGB.png"), f("perfect_depth.tiff")));
    }
    for (name, rgb, depth) in &images {
        let d = decode_inputs(gtpcl_data::Modality::Rgbd, Some(rgb), Some(depth), &DetectOptions::default())
            .unwrap();
        let (a, b) = (torch.predict(&d.sample, &post, 5).unwrap(), ort.predict(&d.sample, &post, 5).unwrap());
        let diff = max_map_diff(&a.maps, &b.maps);
        eprintln!("{name}: max |ONNX Runtime − libtorch| {diff:.2e}, {} grasps", b.grasps.len());
        assert!(diff < 1e-4, "{name}: maps differ by {diff}");
        assert!(!a.grasps.is_empty(), "{name}: no grasp to compare");
        assert_eq!(a.grasps.len(), b.grasps.len(), "{name}");
        for (g, h) in a.grasps.iter().zip(&b.grasps) {
            // The same peak pixel (its source position through the same view's inverse).
            assert!((g.x - h.x).abs() < 1e-6 && (g.y - h.y).abs() < 1e-6, "{name}: {g:?} vs {h:?}");
            assert!(
                (g.angle - h.angle).abs() < 1e-4 && (g.opening - h.opening).abs() < 1e-2,
                "{name}: {g:?} vs {h:?}"
            );
        }
        // int8 stays near fp32 on real and synthetic images (its accuracy: results/).
        let c = int8.predict(&d.sample, &post, 5).unwrap();
        let mean = c.maps.quality.iter().zip(&b.maps.quality).map(|(p, q)| (p - q).abs()).sum::<f32>()
            / c.maps.quality.len() as f32;
        eprintln!("{name}: mean |int8 − fp32| quality {mean:.3}");
        assert!(mean < 0.05, "{name}: int8 quality off by {mean} on average");
        if let Some(q) = reference.get(&format!("{name}.quality")) {
            for (map, key) in [
                (&b.maps.quality, "quality"),
                (&b.maps.cos, "cos"),
                (&b.maps.sin, "sin"),
                (&b.maps.opening, "width"),
            ] {
                let r = Vec::<f32>::try_from(&reference[&format!("{name}.{key}")].view([-1])).unwrap();
                let d = map.iter().zip(&r).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
                assert!(d < 1e-4, "{name} {key}: ONNX Runtime differs from the authors' PyTorch by {d}");
            }
            assert_eq!(q.size(), [1, 1, 224, 224]);
        }
    }
}
