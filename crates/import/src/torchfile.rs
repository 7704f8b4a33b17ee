//! PyTorch checkpoint files read without PyTorch: the legacy format (`torch.save`
//! before 1.6, and `_use_new_zipfile_serialization=False`: five pickles, then every
//! storage as an 8-byte element count and its bytes), the zip format (`archive/data.pkl`
//! plus one `archive/data/<key>` entry per storage), and safetensors state dicts.
//!
//! Whole pickled modules (`torch.save(net)`) are walked through their `_modules`,
//! `_parameters` and `_buffers` into the state dict `net.state_dict()` would give, with
//! each module's class and plain attributes (kernel sizes, strides, paddings) kept for
//! the architecture checks. Only tensor and parameter rebuilds and `OrderedDict` are
//! interpreted; nothing named in the file is imported or called.

use crate::dtype::{contiguous_strides, DType, TensorData};
use crate::pickle::{self, Id, Pickle, Value};
use crate::ImportError;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::io::Read;

/// How the file was stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SourceFormat {
    /// `torch.save`'s legacy (pre-1.6) format.
    TorchLegacy,
    /// `torch.save`'s zip format.
    TorchZip,
    /// A safetensors file.
    Safetensors,
}

/// One tensor, contiguous, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RawTensor {
    /// Shape.
    pub shape: Vec<usize>,
    /// Values.
    pub data: TensorData,
}

impl RawTensor {
    /// Element count.
    pub fn numel(&self) -> usize {
        match &self.data {
            TensorData::F32(v) => v.len(),
            TensorData::I64(v) => v.len(),
        }
    }
}

/// A module of a pickled whole network: its path (`res1.conv1`), class
/// (`torch.nn.modules.conv.Conv2d`) and plain attributes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModuleInfo {
    /// Dotted path from the root ("" for the root).
    pub path: String,
    /// `module.Class`.
    pub class: String,
    /// Ints, floats, bools, strs and tuples of them (`stride: [2, 2]`).
    pub attrs: BTreeMap<String, serde_json::Value>,
}

/// What a checkpoint file holds.
#[derive(Debug, Clone)]
pub struct TorchFile {
    /// Its format.
    pub format: SourceFormat,
    /// The state dict, in file order.
    pub tensors: Vec<(String, RawTensor)>,
    /// The modules, when the file is a whole pickled network (root first).
    pub modules: Vec<ModuleInfo>,
}

/// Most elements one tensor of a checkpoint may have (2³¹; the largest GR-ConvNet has
/// a few million).
pub const MAX_ELEMENTS: usize = 1 << 31;

pub(crate) const LEGACY_MAGIC: [u8; 10] = [0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19];

/// What a file's first bytes say it is: safetensors (an 8-byte header length, then the
/// header's `{`), `torch.save`'s zip format (`PK\x03\x04`) or its legacy pickle (protocol
/// opcode `0x80` first); `None` for anything else. Safetensors is tried first: a header length
/// whose low byte is 0x80 (384, 640, …) starts a safetensors file with that byte, and neither
/// PyTorch format has a `{` at byte 8.
pub fn sniff(bytes: &[u8]) -> Option<SourceFormat> {
    if bytes.len() >= 9 && bytes[8] == b'{' {
        Some(SourceFormat::Safetensors)
    } else if bytes.starts_with(b"PK\x03\x04") {
        Some(SourceFormat::TorchZip)
    } else if bytes.first() == Some(&0x80) {
        Some(SourceFormat::TorchLegacy)
    } else {
        None
    }
}

/// Reads a checkpoint file's bytes; `name` is the file, for errors.
pub fn read(name: &str, bytes: &[u8]) -> Result<TorchFile, ImportError> {
    match sniff(bytes) {
        Some(SourceFormat::TorchZip) => read_zip(name, bytes),
        Some(SourceFormat::TorchLegacy) => read_legacy(name, bytes),
        Some(SourceFormat::Safetensors) => read_safetensors(name, bytes),
        None => Err(ImportError::Format {
            file: name.into(),
            msg: "neither a PyTorch file (zip or legacy pickle) nor safetensors".into(),
        }),
    }
}

fn read_legacy(name: &str, bytes: &[u8]) -> Result<TorchFile, ImportError> {
    let pk = |start: usize, what: &str| {
        pickle::read(bytes, start)
            .map_err(|e| ImportError::Format { file: name.into(), msg: format!("{what}: {e}") })
    };
    let bad = |msg: String| ImportError::Format { file: name.into(), msg };
    let magic = pk(0, "magic number")?;
    if magic.get(magic.root) != &Value::BigInt(LEGACY_MAGIC.to_vec()) {
        return Err(bad("a pickle, but not a PyTorch file (no torch.save magic number)".into()));
    }
    let version = pk(magic.end, "protocol version")?;
    if version.int(version.root) != Some(1001) {
        return Err(bad(format!("torch.save protocol {} (1001 is read)", version.describe(version.root))));
    }
    let info = pk(version.end, "system info")?;
    if let Some(items) = dict_items(&info, info.root) {
        for &(k, v) in items {
            if info.str(k) == Some("little_endian") && info.int(v) == Some(0) {
                return Err(bad("written on a big-endian machine".into()));
            }
        }
    }
    let obj = pk(info.end, "the saved object")?;
    let keys = pk(obj.end, "the storage keys")?;
    let key_list = keys.seq(keys.root).ok_or_else(|| bad("the storage keys are not a list".into()))?;
    let refs = storage_refs(&obj, name)?;
    let mut storages = HashMap::new();
    let mut pos = keys.end;
    for &k in key_list {
        let key = keys.str(k).ok_or_else(|| bad("a storage key is not a str".into()))?.to_string();
        let dtype =
            refs.get(&key).ok_or_else(|| bad(format!("storage {key:?} is not used by any tensor")))?;
        let n = bytes.get(pos..pos + 8).ok_or_else(|| bad(format!("truncated at storage {key:?}")))?;
        let numel = u64::from_le_bytes(n.try_into().expect("8 bytes"));
        pos += 8;
        let len =
            numel.checked_mul(dtype.size() as u64).filter(|&l| l <= (bytes.len() - pos) as u64).ok_or_else(
                || bad(format!("storage {key:?}: {numel} elements, but the file is shorter: truncated")),
            )? as usize;
        storages.insert(key, (*dtype, &bytes[pos..pos + len]));
        pos += len;
    }
    let mut r = Rebuild { p: &obj, file: name, storages };
    let (tensors, modules) = r.state_dict(obj.root)?;
    Ok(TorchFile { format: SourceFormat::TorchLegacy, tensors, modules })
}

fn read_zip(name: &str, bytes: &[u8]) -> Result<TorchFile, ImportError> {
    let bad = |msg: String| ImportError::Format { file: name.into(), msg };
    let mut z =
        zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| bad(format!("bad zip: {e}")))?;
    let pkl = z
        .file_names()
        .find(|n| n.ends_with("data.pkl") && n.matches('/').count() == 1)
        .ok_or_else(|| bad("a zip without <archive>/data.pkl: not a torch.save file".into()))?
        .to_string();
    let prefix = pkl.trim_end_matches("data.pkl").to_string();
    let mut entry = |n: &str, limit: u64| -> Result<Vec<u8>, ImportError> {
        let f = z.by_name(n).map_err(|e| bad(format!("entry {n}: {e}")))?;
        if f.size() > limit {
            return Err(bad(format!("entry {n} is {} bytes, more than the {limit} expected", f.size())));
        }
        let mut out = Vec::with_capacity(f.size() as usize);
        f.take(limit).read_to_end(&mut out).map_err(|e| bad(format!("entry {n}: {e}")))?;
        Ok(out)
    };
    let data = entry(&pkl, bytes.len() as u64 * 4)?;
    let obj = pickle::read(&data, 0).map_err(|e| bad(format!("{pkl}: {e}")))?;
    let refs = storage_refs(&obj, name)?;
    let mut raw = HashMap::new();
    for (key, dtype) in &refs {
        raw.insert(key.clone(), (*dtype, entry(&format!("{prefix}data/{key}"), bytes.len() as u64 * 4)?));
    }
    let storages = raw.iter().map(|(k, (d, b))| (k.clone(), (*d, b.as_slice()))).collect();
    let mut r = Rebuild { p: &obj, file: name, storages };
    let (tensors, modules) = r.state_dict(obj.root)?;
    Ok(TorchFile { format: SourceFormat::TorchZip, tensors, modules })
}

fn read_safetensors(name: &str, bytes: &[u8]) -> Result<TorchFile, ImportError> {
    use safetensors::tensor::{Dtype as D, SafeTensors};
    let bad = |msg: String| ImportError::Format { file: name.into(), msg };
    let st = SafeTensors::deserialize(bytes).map_err(|e| bad(format!("not a safetensors file: {e:?}")))?;
    let mut tensors = Vec::new();
    for (n, v) in st.tensors() {
        let dtype = match v.dtype() {
            D::F16 => DType::F16,
            D::BF16 => DType::Bf16,
            D::F32 => DType::F32,
            D::F64 => DType::F64,
            D::I64 => DType::I64,
            D::I32 => DType::I32,
            D::I16 => DType::I16,
            D::I8 => DType::I8,
            D::U8 => DType::U8,
            D::BOOL => DType::Bool,
            d => return Err(bad(format!("`{n}` has dtype {d:?}, which is not read"))),
        };
        let shape = v.shape().to_vec();
        let numel: usize = shape.iter().product();
        let data = dtype
            .decode(v.data(), 0, &shape, &contiguous_strides(&shape), numel)
            .ok_or_else(|| bad(format!("`{n}`: byte length does not match its shape")))?;
        tensors.push((n, RawTensor { shape, data }));
    }
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(TorchFile { format: SourceFormat::Safetensors, tensors, modules: Vec::new() })
}

/// The entries of a dict or an `OrderedDict` call.
fn dict_items(p: &Pickle, id: Id) -> Option<&[(Id, Id)]> {
    match p.get(id) {
        Value::Dict(d) => Some(d),
        Value::Call { func, items, .. } if p.global(*func).as_deref() == Some("collections.OrderedDict") => {
            Some(items)
        }
        _ => None,
    }
}

/// Every storage the pickle refers to: key → element type.
fn storage_refs(p: &Pickle, file: &str) -> Result<HashMap<String, DType>, ImportError> {
    let mut out = HashMap::new();
    for v in &p.nodes {
        if let Value::Persistent(t) = v {
            let Some(items) = p.seq(*t) else { continue };
            if items.first().and_then(|&i| p.str(i)) != Some("storage") {
                continue;
            }
            let (ty, key) =
                match (items.get(1).and_then(|&i| p.global(i)), items.get(2).and_then(|&i| p.str(i))) {
                    (Some(t), Some(k)) => (t, k.to_string()),
                    _ => {
                        return Err(ImportError::Format {
                            file: file.into(),
                            msg: "a storage reference without type and key".into(),
                        })
                    }
                };
            let d = DType::from_storage(&ty).ok_or_else(|| ImportError::Format {
                file: file.into(),
                msg: format!("storage type {ty} is not read"),
            })?;
            out.insert(key, d);
        }
    }
    Ok(out)
}

struct Rebuild<'a> {
    p: &'a Pickle,
    file: &'a str,
    storages: HashMap<String, (DType, &'a [u8])>,
}

type StateDict = (Vec<(String, RawTensor)>, Vec<ModuleInfo>);

impl Rebuild<'_> {
    fn err(&self, msg: String) -> ImportError {
        ImportError::Format { file: self.file.into(), msg }
    }

    /// The root object as a state dict: a module, a dict of tensors, or a dict holding
    /// one under a usual key (`state_dict`, `model_state_dict`, `model`, `net`).
    fn state_dict(&mut self, root: Id) -> Result<StateDict, ImportError> {
        let p = self.p;
        if self.module_state(root).is_some() {
            let mut out = (Vec::new(), Vec::new());
            self.walk(root, "", &mut out, 0)?;
            return Ok(out);
        }
        let Some(items) = dict_items(p, root) else {
            return Err(
                self.err(format!("expected a PyTorch module or a state dict, found {}", p.describe(root)))
            );
        };
        if items.iter().all(|&(_, v)| self.is_tensor(v)) && !items.is_empty() {
            let mut t = Vec::new();
            for &(k, v) in items {
                let name =
                    p.str(k).ok_or_else(|| self.err(format!("a state-dict key is {}", p.describe(k))))?;
                t.push((name.to_string(), self.tensor(v, name)?));
            }
            return Ok((t, Vec::new()));
        }
        for key in ["state_dict", "model_state_dict", "model", "net", "network"] {
            if let Some(&(_, v)) = items.iter().find(|&&(k, _)| p.str(k) == Some(key)) {
                return self.state_dict(v);
            }
        }
        let keys: Vec<String> = items.iter().take(8).map(|&(k, _)| p.describe(k)).collect();
        Err(self.err(format!("a dict without tensors or a state dict (keys {})", keys.join(", "))))
    }

    /// A module's `__dict__` (the state its `BUILD` set), if `id` is a module.
    fn module_state(&self, id: Id) -> Option<&[(Id, Id)]> {
        let Value::Call { state: Some(s), .. } = self.p.get(id) else { return None };
        let items = dict_items(self.p, *s)?;
        items.iter().any(|&(k, _)| self.p.str(k) == Some("_modules")).then_some(items)
    }

    fn class_name(&self, id: Id) -> String {
        let p = self.p;
        let Value::Call { func, args, .. } = p.get(id) else { return p.describe(id) };
        let mut f = *func;
        if p.global(f).as_deref() == Some("copyreg._reconstructor") {
            if let Some(&c) = p.seq(*args).and_then(|a| a.first()) {
                f = c;
            }
        }
        if let Value::Persistent(t) = p.get(f) {
            // The legacy format saves a module class as ('module', class, file, source).
            if let Some(&c) = p.seq(*t).and_then(|s| s.get(1)) {
                f = c;
            }
        }
        p.global(f).unwrap_or_else(|| p.describe(f))
    }

    fn walk(&mut self, id: Id, prefix: &str, out: &mut StateDict, depth: usize) -> Result<(), ImportError> {
        if depth > 64 {
            return Err(self.err("modules nested more than 64 deep".into()));
        }
        let p = self.p;
        let state = self.module_state(id).expect("checked by the caller").to_vec();
        let mut attrs = BTreeMap::new();
        let mut subs = Vec::new();
        for &(k, v) in &state {
            let Some(key) = p.str(k) else { continue };
            match key {
                "_parameters" | "_buffers" => {
                    let Some(items) = dict_items(p, v) else { continue };
                    for &(n, t) in items {
                        if matches!(p.get(t), Value::None) {
                            continue;
                        }
                        let n = p.str(n).ok_or_else(|| {
                            self.err(format!("module {prefix:?}: a tensor name is {}", p.describe(n)))
                        })?;
                        let name = format!("{prefix}{n}");
                        let t = self.tensor(t, &name)?;
                        out.0.push((name, t));
                    }
                }
                "_modules" => subs = dict_items(p, v).map(|i| i.to_vec()).unwrap_or_default(),
                _ => {
                    if let Some(j) = self.plain(v, 0) {
                        attrs.insert(key.to_string(), j);
                    }
                }
            }
        }
        out.1.push(ModuleInfo {
            path: prefix.trim_end_matches('.').to_string(),
            class: self.class_name(id),
            attrs,
        });
        for (k, m) in subs {
            if matches!(p.get(m), Value::None) {
                continue;
            }
            let n = p.str(k).ok_or_else(|| self.err(format!("a submodule name is {}", p.describe(k))))?;
            if self.module_state(m).is_none() {
                return Err(self.err(format!("submodule {prefix}{n} is {}, not a module", p.describe(m))));
            }
            self.walk(m, &format!("{prefix}{n}."), out, depth + 1)?;
        }
        Ok(())
    }

    /// An attribute as JSON when it is plain data.
    fn plain(&self, id: Id, depth: usize) -> Option<serde_json::Value> {
        use serde_json::Value as J;
        Some(match self.p.get(id) {
            Value::None => J::Null,
            Value::Bool(b) => J::Bool(*b),
            Value::Int(i) => J::from(*i),
            Value::Float(f) => J::from(*f),
            Value::Str(s) => J::String(s.clone()),
            Value::Tuple(v) | Value::List(v) if depth < 4 && v.len() <= 16 => {
                J::Array(v.iter().map(|&x| self.plain(x, depth + 1)).collect::<Option<_>>()?)
            }
            _ => return None,
        })
    }

    fn is_tensor(&self, id: Id) -> bool {
        match self.p.get(id) {
            Value::Call { func, .. } => matches!(
                self.p.global(*func).as_deref(),
                Some(
                    "torch._utils._rebuild_tensor_v2"
                        | "torch._utils._rebuild_tensor"
                        | "torch._utils._rebuild_parameter"
                        | "torch._utils._rebuild_parameter_with_state"
                )
            ),
            _ => false,
        }
    }

    fn tensor(&mut self, id: Id, name: &str) -> Result<RawTensor, ImportError> {
        let p = self.p;
        let Value::Call { func, args, .. } = p.get(id) else {
            return Err(self.err(format!("`{name}` is {}, not a tensor", p.describe(id))));
        };
        let f = p.global(*func).unwrap_or_else(|| p.describe(*func));
        let a = p
            .seq(*args)
            .ok_or_else(|| self.err(format!("`{name}`: the arguments of {f} are not a tuple")))?;
        match f.as_str() {
            "torch._utils._rebuild_parameter" | "torch._utils._rebuild_parameter_with_state" => {
                let &inner = a.first().ok_or_else(|| self.err(format!("`{name}`: {f} without data")))?;
                self.tensor(inner, name)
            }
            "torch._utils._rebuild_tensor_v2" | "torch._utils._rebuild_tensor" => {
                let bad = || {
                    self.err(format!(
                        "`{name}`: {f} with arguments that are not (storage, offset, size, stride)"
                    ))
                };
                if a.len() < 4 {
                    return Err(bad());
                }
                let Value::Persistent(s) = p.get(a[0]) else { return Err(bad()) };
                let s = p.seq(*s).ok_or_else(bad)?;
                let key = s.get(2).and_then(|&k| p.str(k)).ok_or_else(bad)?;
                // Legacy views: ('storage', type, root_key, location, size, (view_key, offset, size)).
                let view_offset = s
                    .get(5)
                    .and_then(|&v| p.seq(v))
                    .and_then(|v| v.get(1))
                    .and_then(|&o| p.int(o))
                    .unwrap_or(0);
                let offset = p.int(a[1]).ok_or_else(bad)?;
                let dims = |i: usize| -> Option<Vec<usize>> {
                    p.seq(a[i])?.iter().map(|&d| p.int(d).and_then(|d| usize::try_from(d).ok())).collect()
                };
                let (shape, strides) = (dims(2).ok_or_else(bad)?, dims(3).ok_or_else(bad)?);
                if shape.len() != strides.len() || shape.len() > 8 {
                    return Err(bad());
                }
                let numel = shape
                    .iter()
                    .try_fold(1usize, |a, &d| a.checked_mul(d))
                    .filter(|&n| n < MAX_ELEMENTS)
                    .ok_or_else(|| {
                        self.err(format!("`{name}` has shape {shape:?}: more than {MAX_ELEMENTS} elements"))
                    })?;
                let &(dtype, bytes) = self
                    .storages
                    .get(key)
                    .ok_or_else(|| self.err(format!("`{name}`: storage {key:?} is missing from the file")))?;
                let start = usize::try_from(offset + view_offset).map_err(|_| bad())?;
                let data = dtype.decode(bytes, start, &shape, &strides, numel).ok_or_else(|| {
                    self.err(format!(
                        "`{name}` reaches past the end of storage {key:?}: the file is truncated or damaged"
                    ))
                })?;
                Ok(RawTensor { shape, data })
            }
            _ => Err(self.err(format!(
                "`{name}` is made by {f}, which gtpcl does not run (only tensor rebuilds are read)"
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foreign_bytes_are_refused_by_name() {
        for b in [&b"hello"[..], b"", b"\x80\x02cposix\nsystem\n(Vls\ntR."] {
            let e = read("x.pt", b).unwrap_err().to_string();
            assert!(e.contains("x.pt"), "{e}");
        }
        let e = read("x.pt", b"\x80\x02cposix\nsystem\n(Vls\ntR.").unwrap_err().to_string();
        assert!(e.contains("not a PyTorch file"), "{e}");
    }

    #[test]
    fn the_first_bytes_tell_the_formats_apart() {
        let t: &[(&str, &[usize], &[f32])] = &[("w", &[2], &[1.0, 2.0])];
        assert_eq!(sniff(&crate::fixture::zip_state_dict(t)), Some(SourceFormat::TorchZip));
        assert_eq!(sniff(&crate::fixture::legacy_state_dict(t)), Some(SourceFormat::TorchLegacy));
        assert_eq!(sniff(b"PK\x03\x04\x14\x00\x00\x00"), Some(SourceFormat::TorchZip));
        assert_eq!(sniff(&[0x80, 2, 0x8a, 10]), Some(SourceFormat::TorchLegacy));
        assert_eq!(sniff(b"hello"), None);
        assert_eq!(sniff(b""), None);
        // A safetensors file whose header is 384 bytes long starts with 0x80, as a pickle does.
        let tensor = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![1], &[0, 0, 128, 63])
            .expect("4 bytes for one f32");
        let bytes = (0..64)
            .map(|n| {
                let meta = std::collections::HashMap::from([("pad".to_string(), "x".repeat(n))]);
                safetensors::serialize([("w", &tensor)], &Some(meta)).expect("serialises")
            })
            .find(|b| b[0] == 0x80)
            .expect("some padding gives a header length of 0x80 mod 256");
        assert_eq!(sniff(&bytes), Some(SourceFormat::Safetensors));
        let f = read("w.safetensors", &bytes).unwrap();
        assert_eq!((f.format, f.tensors.len()), (SourceFormat::Safetensors, 1));
    }
}
