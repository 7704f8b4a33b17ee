//! The ONNX Runtime engine: a graph written by `gtpcl export --onnx` (input `input`
//! `(1, C, S, S)`, outputs `quality`, `cos`, `sin`, `width`, the model card in the metadata
//! under [`CARD_KEY`]) run through ONNX Runtime's C API. The library is loaded at run time
//! (the `ort` crate's `load-dynamic`): nothing of ONNX Runtime is linked or downloaded when
//! gtpcl is built, and a binary that uses only this engine needs no libtorch.

use crate::card::{ModelCard, CARD_KEY};
use crate::engine::Engine;
use crate::error::{InferError, Result};
use gtpcl_grasp::postprocess::GraspMaps;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::TensorRef;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The environment variable that names the ONNX Runtime library (`libonnxruntime.so…`).
pub const LIBRARY_ENV: &str = "GTPCL_ONNXRUNTIME";

/// How ONNX Runtime optimises the graph when a session opens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum GraphOptimisation {
    /// None: the graph as exported.
    Off,
    /// Constant folding and redundant nodes removed.
    Basic,
    /// Also node fusions (convolution + activation, attention, layer norm, GELU).
    Extended,
    /// Everything, layout changes included (ONNX Runtime's default).
    #[default]
    All,
}

/// Settings of an ONNX Runtime session.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OnnxOptions {
    /// Intra-op threads (0: ONNX Runtime's choice, one per core).
    pub threads: usize,
    /// Graph optimisation.
    pub optimisation: GraphOptimisation,
}

static LOADED: OnceLock<std::result::Result<(PathBuf, ort::environment::Environment), String>> =
    OnceLock::new();

/// Where the ONNX Runtime library is looked for, in order: `$GTPCL_ONNXRUNTIME`, `$ORT_DYLIB_PATH`,
/// beside the executable (and in `lib/` there or one folder up: a packed artefact), then the
/// project's `.venv` (PyPI's `onnxruntime` wheel, `scripts/setup.sh`) in the working folder or
/// above the executable.
pub fn library_candidates() -> Vec<PathBuf> {
    let mut out = Vec::new();
    for var in [LIBRARY_ENV, "ORT_DYLIB_PATH"] {
        if let Some(v) = std::env::var_os(var).filter(|v| !v.is_empty()) {
            out.push(PathBuf::from(v));
        }
    }
    let mut folders = Vec::new();
    // The executable's path: /proc/self/exe, else argv[0] (a chroot without /proc).
    let exe = std::env::current_exe().ok().or_else(|| {
        let a = PathBuf::from(std::env::args_os().next()?);
        a.parent().filter(|p| !p.as_os_str().is_empty())?;
        Some(a)
    });
    if let Some(exe_dir) = exe.and_then(|e| e.parent().map(Path::to_path_buf)) {
        folders.push(exe_dir.clone());
        folders.push(exe_dir.join("lib"));
        if let Some(up) = exe_dir.parent() {
            folders.push(up.join("lib"));
        }
        for a in exe_dir.ancestors() {
            folders.extend(venv_capi(a));
        }
    }
    if let Ok(cwd) = std::env::current_dir() {
        folders.extend(venv_capi(&cwd));
    }
    for f in folders {
        out.extend(dylibs_in(&f));
    }
    out
}

/// `onnxruntime/capi` of a `.venv` under `root` (any Python version).
fn venv_capi(root: &Path) -> Vec<PathBuf> {
    let lib = root.join(".venv").join("lib");
    let Ok(rd) = std::fs::read_dir(&lib) else { return Vec::new() };
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path().join("site-packages").join("onnxruntime").join("capi"))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    v
}

/// `libonnxruntime.so` and its versioned names in `dir` (not the providers' libraries).
fn dylibs_in(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                n == "libonnxruntime.so" || n.starts_with("libonnxruntime.so.") || n == "libonnxruntime.dylib"
            })
        })
        .collect();
    v.sort();
    v
}

/// Loads ONNX Runtime once per process (the first of [`library_candidates`] that exists)
/// and gives the library's path; later calls give the same answer.
pub fn load_library() -> Result<PathBuf> {
    let r = LOADED.get_or_init(|| {
        let tried = library_candidates();
        let Some(path) = tried.iter().find(|p| p.is_file()).cloned() else {
            return Err(format!(
                "no libonnxruntime.so found: set {LIBRARY_ENV} to the library (PyPI's onnxruntime \
                 wheel ships it in onnxruntime/capi; scripts/setup.sh installs it into .venv), or put it \
                 beside the executable{}",
                if tried.is_empty() { String::new() } else { format!(" (tried {})", show(&tried)) }
            ));
        };
        let env = ort::init_from(&path)
            .map_err(|e| format!("{}: {e}", path.display()))?
            .with_name("gtpcl")
            .build()
            .map_err(|e| format!("{}: {e}", path.display()))?;
        Ok((path, env))
    });
    r.as_ref().map(|(p, _)| p.clone()).map_err(|e| InferError::Library(e.clone()))
}

/// The process's ONNX Runtime environment (loading the library first).
fn environment() -> Result<&'static ort::environment::Environment> {
    load_library()?;
    match LOADED.get() {
        Some(Ok((_, env))) => Ok(env),
        Some(Err(e)) => Err(InferError::Library(e.clone())),
        None => unreachable!("load_library sets it"),
    }
}

fn show(paths: &[PathBuf]) -> String {
    paths.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
}

/// A gtpcl graph in an ONNX Runtime session.
pub struct OnnxEngine {
    session: Session,
    card: ModelCard,
}

impl std::fmt::Debug for OnnxEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxEngine").field("network", &self.card.network_name()).finish()
    }
}

const OUTPUTS: [&str; 4] = ["quality", "cos", "sin", "width"];

impl OnnxEngine {
    /// Opens `path` (loading the library first, [`load_library`]) and checks that it is a
    /// gtpcl graph: the model card in its metadata, one input `(1, C, S, S)` and the four
    /// maps as outputs, with C and S as the card says.
    pub fn load(path: &Path, opts: &OnnxOptions) -> Result<Self> {
        let env = environment()?;
        let bad = |m: String| InferError::model(path, m);
        if !path.is_file() {
            return Err(bad("no such file".into()));
        }
        let ort_err = |e: ort::Error| bad(format!("ONNX Runtime cannot open it: {e}"));
        let level = match opts.optimisation {
            GraphOptimisation::Off => GraphOptimizationLevel::Disable,
            GraphOptimisation::Basic => GraphOptimizationLevel::Level1,
            GraphOptimisation::Extended => GraphOptimizationLevel::Level2,
            GraphOptimisation::All => GraphOptimizationLevel::All,
        };
        let mut builder = Session::builder(env).map_err(ort_err)?;
        builder = builder.with_optimization_level(level).map_err(|e| ort_err(e.into()))?;
        if opts.threads > 0 {
            builder = builder.with_intra_threads(opts.threads).map_err(|e| ort_err(e.into()))?;
        }
        let session = builder.commit_from_file(path).map_err(ort_err)?;
        let card_json = session.metadata().map_err(ort_err)?.custom(CARD_KEY).ok_or_else(|| {
            bad(format!(
                "no `{CARD_KEY}` in its metadata: not a graph written by `gtpcl export --onnx` \
                 (export the checkpoint with it)"
            ))
        })?;
        let card: ModelCard = serde_json::from_str(&card_json)
            .map_err(|e| bad(format!("`{CARD_KEY}` in its metadata: {e}")))?;
        let inputs: Vec<String> = session.inputs().iter().map(|i| i.name().to_string()).collect();
        let outputs: Vec<String> = session.outputs().iter().map(|o| o.name().to_string()).collect();
        if inputs != ["input"] || outputs != OUTPUTS {
            return Err(bad(format!(
                "inputs {inputs:?} and outputs {outputs:?}: a gtpcl graph has the input \"input\" and \
                 the outputs {OUTPUTS:?}"
            )));
        }
        Ok(OnnxEngine { session, card })
    }
}

impl Engine for OnnxEngine {
    fn name(&self) -> &'static str {
        "onnxruntime"
    }

    fn card(&self) -> &ModelCard {
        &self.card
    }

    fn forward(&mut self, input: &[f32], batch: usize) -> Result<Vec<GraspMaps>> {
        let (c, s) = crate::engine::input_shape("onnxruntime", &self.card, input, batch)?;
        let per = c * s * s;
        let fail = |m: String| InferError::Engine { engine: "onnxruntime", msg: m };
        // The exported graph has a batch of one: the batch runs image by image.
        let mut out = Vec::with_capacity(batch);
        for x in input.chunks_exact(per) {
            let t = TensorRef::from_array_view(([1usize, c, s, s], x)).map_err(|e| fail(e.to_string()))?;
            let got = self.session.run(ort::inputs!["input" => t]).map_err(|e| fail(e.to_string()))?;
            let mut maps = Vec::with_capacity(4);
            for name in OUTPUTS {
                let (shape, v) =
                    got[name].try_extract_tensor::<f32>().map_err(|e| fail(format!("{name}: {e}")))?;
                if v.len() != s * s {
                    return Err(fail(format!("{name} has shape {shape:?}, not (1, 1, {s}, {s})")));
                }
                maps.push(v.to_vec());
            }
            let [q, cs, sn, w]: [Vec<f32>; 4] = maps.try_into().expect("four maps");
            out.push(GraspMaps::new(s, s, q, cs, sn, w).map_err(|e| fail(e.to_string()))?);
        }
        Ok(out)
    }
}
