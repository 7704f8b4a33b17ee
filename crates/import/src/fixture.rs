//! Small PyTorch files in the real formats, written without PyTorch, for tests and fuzz
//! seeds: a state dict of float32 tensors as `torch.save` writes it in the legacy format
//! (five pickles, then the storages) and in the zip format (`archive/data.pkl` plus one
//! entry per storage).

use std::io::Write;

fn text(out: &mut Vec<u8>, s: &str) {
    out.push(b'X');
    out.extend((s.len() as u32).to_le_bytes());
    out.extend(s.as_bytes());
}

fn global(out: &mut Vec<u8>, module: &str, name: &str) {
    out.push(b'c');
    out.extend(format!("{module}\n{name}\n").as_bytes());
}

fn int(out: &mut Vec<u8>, v: usize) {
    out.push(b'J');
    out.extend((v as i32).to_le_bytes());
}

/// The pickle of an `OrderedDict` of tensors whose storages are keys "0", "1", …;
/// `legacy` adds the legacy format's sixth storage-reference field.
fn state_dict_pickle(tensors: &[(&str, &[usize], &[f32])], legacy: bool) -> Vec<u8> {
    let mut p = vec![0x80, 2];
    global(&mut p, "collections", "OrderedDict");
    p.extend(b")R(");
    for (i, (name, shape, values)) in tensors.iter().enumerate() {
        text(&mut p, name);
        global(&mut p, "torch._utils", "_rebuild_tensor_v2");
        p.extend(b"((");
        text(&mut p, "storage");
        global(&mut p, "torch", "FloatStorage");
        text(&mut p, &i.to_string());
        text(&mut p, "cpu");
        int(&mut p, values.len());
        if legacy {
            p.push(b'N');
        }
        p.extend(b"tQ");
        int(&mut p, 0);
        p.push(b'(');
        for &d in *shape {
            int(&mut p, d);
        }
        p.extend(b"t(");
        let mut stride = 1;
        let mut strides: Vec<usize> = shape
            .iter()
            .rev()
            .map(|&d| {
                let s = stride;
                stride *= d;
                s
            })
            .collect();
        strides.reverse();
        for s in strides {
            int(&mut p, s);
        }
        p.extend(b"t\x89");
        global(&mut p, "collections", "OrderedDict");
        p.extend(b")RtR");
    }
    p.extend(b"u.");
    p
}

/// A state dict in `torch.save`'s legacy format.
pub fn legacy_state_dict(tensors: &[(&str, &[usize], &[f32])]) -> Vec<u8> {
    let mut out = vec![0x80, 2, 0x8a, 10];
    out.extend(crate::torchfile::LEGACY_MAGIC);
    out.extend(b".\x80\x02M\xe9\x03.\x80\x02}.");
    out.extend(state_dict_pickle(tensors, true));
    out.extend([0x80, 2, b'(']);
    for i in 0..tensors.len() {
        text(&mut out, &i.to_string());
    }
    out.extend(b"l.");
    for (_, _, values) in tensors {
        out.extend((values.len() as u64).to_le_bytes());
        out.extend(values.iter().flat_map(|v| v.to_le_bytes()));
    }
    out
}

/// A state dict in `torch.save`'s zip format.
pub fn zip_state_dict(tensors: &[(&str, &[usize], &[f32])]) -> Vec<u8> {
    let mut z = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opts = zip::write::FileOptions::default().compression_method(zip::CompressionMethod::Stored);
    let mut put = |name: &str, bytes: &[u8]| {
        z.start_file(name, opts).expect("in memory");
        z.write_all(bytes).expect("in memory");
    };
    put("archive/data.pkl", &state_dict_pickle(tensors, false));
    put("archive/byteorder", b"little");
    for (i, (_, _, values)) in tensors.iter().enumerate() {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        put(&format!("archive/data/{i}"), &bytes);
    }
    put("archive/version", b"3\n");
    z.finish().expect("in memory").into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::torchfile::{read, SourceFormat};
    use crate::TensorData;

    #[test]
    fn both_formats_read_back() {
        let t: &[(&str, &[usize], &[f32])] =
            &[("a.weight", &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), ("b", &[1], &[-1.5])];
        for (bytes, format) in
            [(legacy_state_dict(t), SourceFormat::TorchLegacy), (zip_state_dict(t), SourceFormat::TorchZip)]
        {
            let f = read("f.pt", &bytes).unwrap();
            assert_eq!(f.format, format);
            assert_eq!(f.tensors.len(), 2);
            assert_eq!(f.tensors[0].0, "a.weight");
            assert_eq!(f.tensors[0].1.shape, vec![2, 3]);
            assert_eq!(f.tensors[0].1.data, TensorData::F32(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
            assert_eq!(f.tensors[1].1.data, TensorData::F32(vec![-1.5]));
            for cut in [3, bytes.len() / 2, bytes.len() - 1] {
                let e = read("f.pt", &bytes[..cut]).unwrap_err().to_string();
                assert!(e.starts_with("f.pt: "), "{cut}: {e}");
            }
        }
    }
}
