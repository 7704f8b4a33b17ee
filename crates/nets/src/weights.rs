//! Moving weights in and out of a `VarStore` by name, strictly: every variable must be
//! found with its exact shape, and no unknown tensor may be left over, so a checkpoint of
//! another network or version is an error, never a silently half-loaded model.

use crate::NetError;
use std::collections::HashMap;
use std::path::Path;
use tch::{nn, Tensor};

/// Loads safetensors `path` into `vs`. Tensors named `__…__` (the reference's fixed
/// input and outputs) are ignored; any other name must be a variable of `vs`.
pub fn load_strict(vs: &mut nn::VarStore, path: &Path) -> Result<(), NetError> {
    let err = |msg: String| NetError::Weights { path: path.to_path_buf(), msg };
    let tensors = Tensor::read_safetensors(path).map_err(|e| err(e.to_string()))?;
    let map: HashMap<String, Tensor> = tensors.into_iter().filter(|(k, _)| !k.starts_with("__")).collect();
    load_map(vs, map, path)
}

/// Loads named tensors into `vs`, strictly (every variable present with its shape, no
/// tensor left over); `source` names where they came from in errors.
pub fn load_map(
    vs: &mut nn::VarStore,
    mut map: HashMap<String, Tensor>,
    source: &Path,
) -> Result<(), NetError> {
    load_matching(vs, &map, source, &|_| true)?;
    let vars = vs.variables();
    map.retain(|k, _| !vars.contains_key(k));
    if let Some(extra) = map.keys().min() {
        let msg = format!("`{extra}` (and {} more) is not a variable of this network", map.len() - 1);
        return Err(NetError::Weights { path: source.to_path_buf(), msg });
    }
    Ok(())
}

/// Loads the variables of `vs` for which `keep(name)` holds from `map` (each must be
/// present with its shape); other tensors of `map` are ignored. Returns how many were
/// loaded. Used to start an encoder from PCL or another run's weights.
pub fn load_matching(
    vs: &mut nn::VarStore,
    map: &HashMap<String, Tensor>,
    source: &Path,
    keep: &dyn Fn(&str) -> bool,
) -> Result<usize, NetError> {
    let err = |msg: String| NetError::Weights { path: source.to_path_buf(), msg };
    let vars = vs.variables();
    let mut names: Vec<&String> = vars.keys().filter(|n| keep(n)).collect();
    names.sort();
    for name in &names {
        let var = &vars[*name];
        let t = map.get(*name).ok_or_else(|| err(format!("no tensor `{name}`")))?;
        if t.size() != var.size() {
            return Err(err(format!(
                "`{name}` has shape {:?}, the network expects {:?}",
                t.size(),
                var.size()
            )));
        }
        tch::no_grad(|| var.shallow_clone().copy_(&t.to_kind(var.kind()).to_device(var.device())));
    }
    Ok(names.len())
}
