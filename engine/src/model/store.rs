//! Weights on disk: strict loading of `safetensors` files by parameter name, and checkpoints.
//!
//! A model builds its parameters on a [`tch::nn::VarStore`] under the publisher's own names
//! (`encoder.layer.0.attention.attention.query.weight`, …), so loading is a name-by-name copy:
//! [`load_strict`] refuses a file with a missing, unexpected or wrongly shaped key and names it.
//! Half and bfloat16 weights are converted to the store's kind.
//!
//! A checkpoint ([`save_checkpoint`] / [`read_checkpoint`]) is one safetensors file: the
//! parameters, and in its metadata the model config, the normalization statistics, the data
//! hash and whatever else the trainer records, as JSON strings — never pickle.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use tch::{Kind, Tensor, nn};

use super::ModelError;

/// What [`load_strict`] may accept beyond an exact match.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions<'a> {
    /// Keys of the file under these prefixes are not the model's and are skipped (e.g.
    /// `text_model.` when the vision tower is read from a full SigLIP checkpoint).
    pub ignore_prefixes: &'a [&'a str],
    /// Model parameters that may be absent from the file, each with the file key that holds
    /// the same tensor (tied weights, e.g. T5's `encoder.embed_tokens.weight` = `shared.weight`).
    pub tied: &'a [(&'a str, &'a str)],
    /// A prefix the file's keys carry and the model's do not (e.g. `vision_model.`), removed
    /// before matching.
    pub strip_prefix: Option<&'a str>,
}

fn weights_error(path: &Path, message: impl Into<String>) -> ModelError {
    ModelError::Weights {
        path: path.to_owned(),
        message: message.into(),
    }
}

fn kind_of(dtype: Dtype) -> Option<Kind> {
    Some(match dtype {
        Dtype::F32 => Kind::Float,
        Dtype::F16 => Kind::Half,
        Dtype::BF16 => Kind::BFloat16,
        Dtype::F64 => Kind::Double,
        Dtype::I64 => Kind::Int64,
        Dtype::I32 => Kind::Int,
        Dtype::U8 => Kind::Uint8,
        Dtype::I8 => Kind::Int8,
        Dtype::BOOL => Kind::Bool,
        _ => return None,
    })
}

/// Tensors by name.
pub type NamedTensors = BTreeMap<String, Tensor>;

/// Reads a safetensors file into named tensors (on the CPU), with its metadata.
pub fn read_tensors(path: &Path) -> Result<(NamedTensors, HashMap<String, String>), ModelError> {
    let bytes = std::fs::read(path).map_err(ModelError::io(path))?;
    let parsed =
        SafeTensors::deserialize(&bytes).map_err(|e| weights_error(path, format!("not a safetensors file: {e:?}")))?;
    let (_, header) = SafeTensors::read_metadata(&bytes)
        .map_err(|e| weights_error(path, format!("not a safetensors file: {e:?}")))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let mut out = BTreeMap::new();
    for (name, view) in parsed.tensors() {
        out.insert(name.clone(), to_tensor(path, &name, &view)?);
    }
    Ok((out, metadata))
}

fn to_tensor(path: &Path, name: &str, view: &TensorView<'_>) -> Result<Tensor, ModelError> {
    let kind = kind_of(view.dtype())
        .ok_or_else(|| weights_error(path, format!("{name}: unsupported dtype {:?}", view.dtype())))?;
    let shape: Vec<i64> = view.shape().iter().map(|&s| s as i64).collect();
    Ok(Tensor::f_from_data_size(view.data(), &shape, kind)?)
}

/// Copies the tensors of `path` into `vs`, by name. Every parameter of the store must be in the
/// file (or tied to a key that is), every key of the file must be a parameter (or under an
/// ignored prefix), and shapes must agree; the first mismatch is an error naming the key, the
/// shapes and the file. Floating-point weights are converted to the parameter's kind.
pub fn load_strict(vs: &mut nn::VarStore, path: &Path, options: &LoadOptions<'_>) -> Result<(), ModelError> {
    let (file, _) = read_tensors(path)?;
    load_tensors_strict(vs, path, file, options)
}

/// [`load_strict`] on tensors already read (`origin` names where they came from).
pub fn load_tensors_strict(
    vs: &mut nn::VarStore,
    origin: &Path,
    file: BTreeMap<String, Tensor>,
    options: &LoadOptions<'_>,
) -> Result<(), ModelError> {
    let mut file: BTreeMap<String, Tensor> = file
        .into_iter()
        .filter(|(k, _)| !options.ignore_prefixes.iter().any(|p| k.starts_with(p)))
        .map(|(k, v)| match options.strip_prefix.and_then(|p| k.strip_prefix(p)) {
            Some(stripped) => (stripped.to_owned(), v),
            None => (k, v),
        })
        .collect();
    let variables = vs.variables();
    let mut names: Vec<&String> = variables.keys().collect();
    names.sort();
    let mut used: Vec<String> = Vec::new();
    for name in names {
        let var = &variables[name];
        let source = match file.get(name.as_str()) {
            Some(t) => {
                used.push(name.clone());
                t
            }
            None => {
                let tied = options
                    .tied
                    .iter()
                    .find(|(model, _)| model == name)
                    .and_then(|(_, key)| file.get(*key));
                match tied {
                    Some(t) => t,
                    None => {
                        return Err(weights_error(
                            origin,
                            format!("missing key {name} (shape {:?})", var.size()),
                        ));
                    }
                }
            }
        };
        if source.size() != var.size() {
            return Err(weights_error(
                origin,
                format!(
                    "key {name} has shape {:?} in the file but the model expects {:?} (a config of another size?)",
                    source.size(),
                    var.size()
                ),
            ));
        }
        let value = source.f_to_kind(var.kind())?.f_to_device(var.device())?;
        tch::no_grad(|| var.shallow_clone().f_copy_(&value))?;
    }
    for (model, key) in options.tied {
        if variables.contains_key(*model) {
            used.push((*key).to_owned());
        }
    }
    for name in used {
        file.remove(&name);
    }
    if let Some(extra) = file.keys().next() {
        return Err(weights_error(
            origin,
            format!(
                "unexpected key {extra} ({} unexpected in all): the file is not this model's",
                file.len()
            ),
        ));
    }
    Ok(())
}

/// Writes `tensors` (converted to contiguous CPU float32, integers kept) with `metadata` to
/// `path` atomically (a temporary file renamed into place).
pub fn write_tensors(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: &BTreeMap<String, String>,
) -> Result<(), ModelError> {
    let mut buffers: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let t = t.f_to_device(tch::Device::Cpu)?;
        let (t, dtype) = match t.kind() {
            Kind::Int64 => (t, Dtype::I64),
            Kind::Int => (t, Dtype::I32),
            Kind::Uint8 => (t, Dtype::U8),
            Kind::Bool => (t, Dtype::BOOL),
            _ => (t.f_to_kind(Kind::Float)?, Dtype::F32),
        };
        let t = t.f_contiguous()?;
        let numel = t.numel();
        let size = match dtype {
            Dtype::I64 => 8,
            Dtype::F32 | Dtype::I32 => 4,
            _ => 1,
        };
        let mut bytes = vec![0u8; numel * size];
        t.f_copy_data_u8(&mut bytes, numel)?;
        let shape = t.size().iter().map(|&s| s as usize).collect();
        buffers.push((name.clone(), dtype, shape, bytes));
    }
    let mut views = Vec::with_capacity(buffers.len());
    for (name, dtype, shape, bytes) in &buffers {
        let view =
            TensorView::new(*dtype, shape.clone(), bytes).map_err(|e| weights_error(path, format!("{name}: {e:?}")))?;
        views.push((name.clone(), view));
    }
    let info: HashMap<String, String> = metadata.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    let bytes =
        safetensors::tensor::serialize(views, &Some(info)).map_err(|e| weights_error(path, format!("{e:?}")))?;
    crate::outputs::write_atomic(path, &bytes).map_err(|e| weights_error(path, e.to_string()))
}

/// Saves every variable of `vs` (its names as keys) with `metadata`.
pub fn save_checkpoint(path: &Path, vs: &nn::VarStore, metadata: &BTreeMap<String, String>) -> Result<(), ModelError> {
    let mut tensors: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    write_tensors(path, &tensors, metadata)
}

/// Reads a checkpoint's metadata without its tensors.
pub fn read_metadata(path: &Path) -> Result<HashMap<String, String>, ModelError> {
    let bytes = std::fs::read(path).map_err(ModelError::io(path))?;
    let (_, header) = SafeTensors::read_metadata(&bytes)
        .map_err(|e| weights_error(path, format!("not a safetensors checkpoint: {e:?}")))?;
    Ok(header.metadata().clone().unwrap_or_default())
}

/// A metadata entry parsed from JSON; the error names the file and the key.
pub fn metadata_json<T: serde::de::DeserializeOwned>(
    path: &Path,
    metadata: &HashMap<String, String>,
    key: &str,
) -> Result<T, ModelError> {
    let text = metadata.get(key).ok_or_else(|| {
        weights_error(
            path,
            format!("no '{key}' in the checkpoint's metadata (not a p2pt checkpoint?)"),
        )
    })?;
    serde_json::from_str(text).map_err(|e| weights_error(path, format!("metadata '{key}': {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn store(width: i64) -> nn::VarStore {
        let vs = nn::VarStore::new(Device::Cpu);
        let root = vs.root();
        let _ = nn::linear(&root / "a", 3, width, Default::default());
        let _ = root.var("b", &[2], nn::Init::Const(0.5));
        vs
    }

    #[test]
    fn round_trip_and_strict_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        let vs = store(4);
        let meta = BTreeMap::from([("config".to_owned(), "{\"x\":1}".to_owned())]);
        save_checkpoint(&path, &vs, &meta).unwrap();
        assert_eq!(read_metadata(&path).unwrap()["config"], "{\"x\":1}");

        let mut other = store(4);
        tch::no_grad(|| {
            for (_, v) in other.variables() {
                let _ = v.shallow_clone().fill_(9.0);
            }
        });
        load_strict(&mut other, &path, &LoadOptions::default()).unwrap();
        for (name, v) in vs.variables() {
            let w = &other.variables()[&name];
            assert!(v.allclose(w, 0.0, 0.0, false), "{name}");
        }

        let mut wider = store(5);
        let err = load_strict(&mut wider, &path, &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("key a.bias") && err.contains("[4]") && err.contains("[5]"),
            "{err}"
        );

        let mut extra = store(4);
        let _ = extra.root().var("c", &[1], nn::Init::Const(0.0));
        let err = load_strict(&mut extra, &path, &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing key c"), "{err}");

        let mut fewer = nn::VarStore::new(Device::Cpu);
        let _ = nn::linear(fewer.root() / "a", 3, 4, Default::default());
        let err = load_strict(&mut fewer, &path, &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("unexpected key b"), "{err}");
        let ignore = LoadOptions {
            ignore_prefixes: &["b"],
            ..Default::default()
        };
        load_strict(&mut fewer, &path, &ignore).unwrap();

        std::fs::write(&path, b"not a tensor file").unwrap();
        let err = load_strict(&mut other, &path, &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("w.safetensors") && err.contains("not a safetensors"),
            "{err}"
        );
    }
}
