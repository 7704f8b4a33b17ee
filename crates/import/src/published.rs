//! The published baselines' parameter names mapped onto gtpcl's, with their layer
//! settings checked when the file is a whole module:
//!
//! - GR-ConvNet (Kumra et al. 2020, `skumra/robotic-grasping`,
//!   `inference/models/grconvnet*.py` `GenerativeResnet`): `conv1/bn1 … conv3/bn3`,
//!   `res1…res5.{conv1,bn1,conv2,bn2}`, `conv4/bn4`, `conv5/bn5`, `conv6`,
//!   `{pos,cos,sin,width}_output`, any base width (`channel_size`).
//! - GG-CNN (Morrison et al. 2018, `dougsm/ggcnn` `models/ggcnn.py`, also in
//!   `robotic-grasping`): `conv1…conv3`, `convt1…convt3`, the four heads. The authors'
//!   transposed convolutions are padded for 300² inputs (see [`GgCnnLayout`]).
//!
//! GG-CNN2 (dilated convolutions, `features.*`) is recognised and refused: it is not one
//! of gtpcl's networks.

use crate::torchfile::{ModuleInfo, RawTensor, TorchFile};
use crate::ImportError;
use serde::Serialize;

/// GG-CNN's two paddings of the same weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GgCnnLayout {
    /// gtpcl's, sized so that 224² comes out 224² (SPEC §4).
    Spec224,
    /// The authors': transposed convs padded (1, op 1), (2, op 1), (3, op 1), so that
    /// 300² comes out 300².
    Published,
}

/// The network a published file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "network", rename_all = "kebab-case")]
pub enum Architecture {
    /// GR-ConvNet.
    GrConvNet {
        /// Input channels.
        in_channels: usize,
        /// Base width (the authors' `channel_size`).
        channels: usize,
    },
    /// GG-CNN.
    GgCnn {
        /// Input channels.
        in_channels: usize,
        /// Padding of its transposed convolutions.
        layout: GgCnnLayout,
    },
}

/// A published checkpoint under gtpcl's names.
#[derive(Debug, Clone)]
pub struct Mapped {
    /// What it is.
    pub architecture: Architecture,
    /// The root module's class, for a whole pickled module.
    pub root_class: Option<String>,
    /// Tensors under gtpcl's names.
    pub tensors: Vec<(String, RawTensor)>,
    /// Tensors of the file that gtpcl does not keep (`num_batches_tracked`).
    pub dropped: Vec<String>,
}

fn shape_of<'a>(t: &'a [(String, RawTensor)], name: &str) -> Option<&'a [usize]> {
    t.iter().find(|(n, _)| n == name).map(|(_, r)| r.shape.as_slice())
}

fn grconvnet_name(k: &str) -> Option<String> {
    let (module, leaf) = k.rsplit_once('.')?;
    let mut parts = module.split('.');
    let first = parts.next()?;
    let second = parts.next();
    if parts.next().is_some() {
        return None;
    }
    let ours = match (first, second) {
        ("conv1", None) => "body.0.0".to_string(),
        ("bn1", None) => "body.0.1".into(),
        ("conv2", None) => "body.1.0".into(),
        ("bn2", None) => "body.1.1".into(),
        ("conv3", None) => "body.2.0".into(),
        ("bn3", None) => "body.2.1".into(),
        ("conv4", None) => "body.8.0".into(),
        ("bn4", None) => "body.8.1".into(),
        ("conv5", None) => "body.9.0".into(),
        ("bn5", None) => "body.9.1".into(),
        ("conv6", None) => "body.10".into(),
        ("pos_output", None) => "heads.0".into(),
        ("cos_output", None) => "heads.1".into(),
        ("sin_output", None) => "heads.2".into(),
        ("width_output", None) => "heads.3".into(),
        (r, Some(inner)) if r.starts_with("res") => {
            let i: usize = r[3..].parse().ok().filter(|i| (1..=5).contains(i))?;
            let sub = match inner {
                "conv1" => "c1",
                "bn1" => "b1",
                "conv2" => "c2",
                "bn2" => "b2",
                _ => return None,
            };
            format!("body.{}.{sub}", i + 2)
        }
        _ => return None,
    };
    Some(format!("{ours}.{leaf}"))
}

fn ggcnn_name(k: &str) -> Option<String> {
    let (module, leaf) = k.split_once('.')?;
    let ours = match module {
        "conv1" => "body.0",
        "conv2" => "body.2",
        "conv3" => "body.4",
        "convt1" => "body.6",
        "convt2" => "body.8",
        "convt3" => "body.10",
        "pos_output" => "heads.0",
        "cos_output" => "heads.1",
        "sin_output" => "heads.2",
        "width_output" => "heads.3",
        _ => return None,
    };
    (!leaf.contains('.')).then(|| format!("{ours}.{leaf}"))
}

/// (kernel, stride, padding, output padding) of a conv module, from its attributes.
fn conv_settings(m: &ModuleInfo) -> Option<[i64; 4]> {
    let first = |k: &str| m.attrs.get(k)?.as_array()?.first()?.as_i64();
    Some([first("kernel_size")?, first("stride")?, first("padding")?, first("output_padding").unwrap_or(0)])
}

fn check_layers(
    file: &str,
    modules: &[ModuleInfo],
    expect: &dyn Fn(&str) -> Option<[i64; 4]>,
) -> Result<(), ImportError> {
    for m in modules {
        let Some(want) = expect(&m.path) else { continue };
        let got = conv_settings(m).ok_or_else(|| ImportError::Architecture {
            file: file.into(),
            msg: format!("module `{}` ({}) has no kernel_size/stride/padding", m.path, m.class),
        })?;
        let dilation = m.attrs.get("dilation").and_then(|d| d.as_array()?.first()?.as_i64()).unwrap_or(1);
        let groups = m.attrs.get("groups").and_then(|g| g.as_i64()).unwrap_or(1);
        if got != want || dilation != 1 || groups != 1 {
            return Err(ImportError::Architecture {
                file: file.into(),
                msg: format!(
                    "module `{}`: kernel, stride, padding, output padding {got:?} (dilation {dilation}, groups {groups}); gtpcl's layer is {want:?}",
                    m.path
                ),
            });
        }
    }
    Ok(())
}

fn grconvnet_layer(path: &str) -> Option<[i64; 4]> {
    Some(match path {
        "conv1" | "conv6" => [9, 1, 4, 0],
        "conv2" | "conv3" => [4, 2, 1, 0],
        "conv4" => [4, 2, 1, 1],
        "conv5" => [4, 2, 2, 1],
        "pos_output" | "cos_output" | "sin_output" | "width_output" => [2, 1, 0, 0],
        p if p.starts_with("res") && (p.ends_with(".conv1") || p.ends_with(".conv2")) => [3, 1, 1, 0],
        _ => return None,
    })
}

fn ggcnn_layer(layout: GgCnnLayout, path: &str) -> Option<[i64; 4]> {
    Some(match (path, layout) {
        ("conv1", _) => [9, 3, 3, 0],
        ("conv2", _) => [5, 2, 2, 0],
        ("conv3", _) => [3, 2, 1, 0],
        ("convt1", GgCnnLayout::Spec224) => [3, 2, 1, 0],
        ("convt1", GgCnnLayout::Published) => [3, 2, 1, 1],
        ("convt2", _) => [5, 2, 2, 1],
        ("convt3", GgCnnLayout::Spec224) => [9, 3, 2, 1],
        ("convt3", GgCnnLayout::Published) => [9, 3, 3, 1],
        ("pos_output" | "cos_output" | "sin_output" | "width_output", _) => [2, 1, 0, 0],
        _ => return None,
    })
}

/// Recognises the network of `f` and renames its tensors; `file` names it in errors.
pub fn map(file: &str, f: &TorchFile) -> Result<Mapped, ImportError> {
    let arch_err = |msg: String| ImportError::Architecture { file: file.into(), msg };
    let mut tensors = f.tensors.clone();
    if !tensors.is_empty() && tensors.iter().all(|(n, _)| n.starts_with("module.")) {
        for (n, _) in &mut tensors {
            n.drain(..7); // nn.DataParallel's prefix
        }
    }
    let has = |n: &str| tensors.iter().any(|(k, _)| k == n);
    let root_class = f.modules.first().map(|m| m.class.clone());
    let (architecture, rename): (Architecture, fn(&str) -> Option<String>) = if has("res1.conv1.weight")
        && has("conv6.weight")
        && has("pos_output.weight")
    {
        let s = shape_of(&tensors, "conv1.weight")
            .filter(|s| s.len() == 4)
            .ok_or_else(|| arch_err("conv1.weight is not a 4-d convolution weight".into()))?;
        check_layers(file, &f.modules, &grconvnet_layer)?;
        (Architecture::GrConvNet { in_channels: s[1], channels: s[0] }, grconvnet_name)
    } else if has("convt1.weight") && has("conv3.weight") && has("pos_output.weight") {
        let s = shape_of(&tensors, "conv1.weight")
            .filter(|s| s.len() == 4)
            .ok_or_else(|| arch_err("conv1.weight is not a 4-d convolution weight".into()))?;
        // A whole module says which padding it has; a bare state dict from the
        // authors' code has theirs.
        let layout = [GgCnnLayout::Published, GgCnnLayout::Spec224]
            .into_iter()
            .find(|&l| check_layers(file, &f.modules, &|p| ggcnn_layer(l, p)).is_ok())
            .ok_or_else(|| {
                check_layers(file, &f.modules, &|p| ggcnn_layer(GgCnnLayout::Published, p))
                    .expect_err("neither layout matched")
            })?;
        (Architecture::GgCnn { in_channels: s[1], layout }, ggcnn_name)
    } else if tensors.iter().any(|(k, _)| k.starts_with("features.")) && has("pos_output.weight") {
        return Err(arch_err("this is GG-CNN2 (dilated `features.*`), which is not one of gtpcl's networks; GR-ConvNet and GG-CNN are imported".into()));
    } else {
        let some: Vec<&str> = tensors.iter().take(6).map(|(k, _)| k.as_str()).collect();
        return Err(arch_err(format!(
            "not a GR-ConvNet or GG-CNN checkpoint (tensors {}{})",
            some.join(", "),
            if tensors.len() > 6 { ", …" } else { "" }
        )));
    };
    let mut out = Vec::new();
    let mut dropped = Vec::new();
    for (k, t) in tensors {
        if let crate::TensorData::F32(v) = &t.data {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(ImportError::Format {
                    file: file.into(),
                    msg: format!("`{k}` holds NaN or infinite values"),
                });
            }
        }
        if k.ends_with(".num_batches_tracked") {
            dropped.push(k);
            continue;
        }
        let ours =
            rename(&k).ok_or_else(|| arch_err(format!("`{k}` is not a parameter of {architecture:?}")))?;
        out.push((ours, t));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(Mapped { architecture, root_class, tensors: out, dropped })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::torchfile::SourceFormat;
    use crate::TensorData;

    fn t(shape: &[usize]) -> RawTensor {
        RawTensor { shape: shape.to_vec(), data: TensorData::F32(vec![0.0; shape.iter().product()]) }
    }

    #[test]
    fn grconvnet_names_map_one_to_one() {
        assert_eq!(grconvnet_name("conv1.weight").as_deref(), Some("body.0.0.weight"));
        assert_eq!(grconvnet_name("bn3.running_var").as_deref(), Some("body.2.1.running_var"));
        assert_eq!(grconvnet_name("res1.conv2.bias").as_deref(), Some("body.3.c2.bias"));
        assert_eq!(grconvnet_name("res5.bn1.weight").as_deref(), Some("body.7.b1.weight"));
        assert_eq!(grconvnet_name("conv6.weight").as_deref(), Some("body.10.weight"));
        assert_eq!(grconvnet_name("width_output.bias").as_deref(), Some("heads.3.bias"));
        for bad in ["res6.conv1.weight", "res1.conv3.weight", "dropout.weight", "conv1", "a.b.c.d"] {
            assert_eq!(grconvnet_name(bad), None, "{bad}");
        }
        assert_eq!(ggcnn_name("convt3.weight").as_deref(), Some("body.10.weight"));
        assert_eq!(ggcnn_name("conv1.x.weight"), None);
    }

    #[test]
    fn recognises_and_refuses() {
        let f = |names: &[(&str, &[usize])]| TorchFile {
            format: SourceFormat::Safetensors,
            tensors: names.iter().map(|(n, s)| (format!("module.{n}"), t(s))).collect(),
            modules: Vec::new(),
        };
        let gg = f(&[
            ("conv1.weight", &[32, 1, 9, 9]),
            ("conv3.weight", &[8, 16, 3, 3]),
            ("convt1.weight", &[8, 8, 3, 3]),
            ("pos_output.weight", &[1, 32, 2, 2]),
        ]);
        let m = map("g.pt", &gg).unwrap();
        assert_eq!(m.architecture, Architecture::GgCnn { in_channels: 1, layout: GgCnnLayout::Published });
        assert_eq!(m.tensors[0].0, "body.0.weight");
        let gg2 = f(&[("features.0.weight", &[16, 1, 11, 11]), ("pos_output.weight", &[1, 16, 1, 1])]);
        assert!(map("g2.pt", &gg2).unwrap_err().to_string().contains("GG-CNN2"));
        let other = f(&[("fc.weight", &[10, 4])]);
        let e = map("r.pt", &other).unwrap_err().to_string();
        assert!(
            e.contains("r.pt") && e.contains("not a GR-ConvNet or GG-CNN") && e.contains("fc.weight"),
            "{e}"
        );
    }
}
