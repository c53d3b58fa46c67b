//! Weights files: safetensors with the model config (JSON) and training state in the metadata, tensor names
//! equal to 360BEV's state-dict keys. Reads and writes whole files; no training logic.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};

use super::{HumanoidPano, ModelConfig};
use crate::error::{Error, Result};

/// Metadata key of the JSON [`ModelConfig`].
pub const CONFIG_KEY: &str = "hpano.config";
/// Metadata key of the loss's per-class weights (comma-separated, or `none`), written by `hpano train`.
pub const CLASS_WEIGHTS_KEY: &str = "hpano.class_weights";
/// Largest weights file we read (the MiT-B2 model is ~100 MB).
pub const MAX_WEIGHTS_BYTES: u64 = 2 << 30;

fn model_err(what: &'static str) -> impl Fn(candle_core::Error) -> Error {
    move |e| Error::Model { what, message: e.to_string() }
}

/// A loaded weights file.
#[derive(Debug)]
pub struct Weights {
    pub config: ModelConfig,
    pub tensors: HashMap<String, Tensor>,
    /// All metadata entries (the config included).
    pub metadata: HashMap<String, String>,
}

impl Weights {
    /// Reads `path`; errors on a file that is not safetensors or carries no valid config.
    pub fn load(path: &Path) -> Result<Self> {
        let err = |message: String| Error::Model { what: "weights file", message };
        let len = std::fs::metadata(path).map_err(|e| err(format!("{}: {e}", path.display())))?.len();
        if len > MAX_WEIGHTS_BYTES {
            return Err(err(format!("{}: {len} bytes is above the {MAX_WEIGHTS_BYTES} cap", path.display())));
        }
        let bytes = std::fs::read(path).map_err(|e| err(format!("{}: {e}", path.display())))?;
        Self::from_bytes(&bytes)
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let err = |message: String| Error::Model { what: "weights file", message };
        let (_, meta) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| err(e.to_string()))?;
        let metadata = meta.metadata().clone().unwrap_or_default();
        let json = metadata.get(CONFIG_KEY).ok_or_else(|| err(format!("no `{CONFIG_KEY}` metadata")))?;
        let config: ModelConfig = serde_json::from_str(json).map_err(|e| err(format!("config: {e}")))?;
        config.validate().map_err(model_err("config"))?;
        let tensors =
            candle_core::safetensors::load_buffer(bytes, &Device::Cpu).map_err(model_err("weights file"))?;
        Ok(Self { config, tensors, metadata })
    }

    /// The class weights of the loss these weights were trained with (`hpano.class_weights`), if any.
    pub fn class_weights(&self) -> Result<Option<Vec<f32>>> {
        let Some(note) = self.metadata.get(CLASS_WEIGHTS_KEY).filter(|n| n.as_str() != "none") else {
            return Ok(None);
        };
        let weights: Vec<f32> =
            note.split(',').map(|w| w.trim().parse::<f32>()).collect::<std::result::Result<_, _>>().map_err(
                |e| Error::Model { what: "weights file", message: format!("`{CLASS_WEIGHTS_KEY}`: {e}") },
            )?;
        if weights.len() != self.config.n_classes || weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(Error::Model {
                what: "weights file",
                message: format!(
                    "`{CLASS_WEIGHTS_KEY}` holds {} values for {} classes, or a non-positive one",
                    weights.len(),
                    self.config.n_classes
                ),
            });
        }
        Ok(Some(weights))
    }

    /// Builds the model from these tensors (every key the config needs must be present).
    pub fn model(&self) -> Result<HumanoidPano> {
        let vb = VarBuilder::from_tensors(self.tensors.clone(), DType::F32, &Device::Cpu);
        HumanoidPano::new(&self.config, vb).map_err(model_err("weights do not fit the config"))
    }
}

/// Writes `tensors` with `config` (and `extra` metadata) to `path`, atomically (temp file + rename).
pub fn save_tensors<'a>(
    path: &Path,
    config: &ModelConfig,
    tensors: impl IntoIterator<Item = (String, &'a Tensor)>,
    extra: &[(&str, String)],
) -> Result<()> {
    let err = |message: String| Error::Model { what: "saving weights", message };
    let mut metadata = HashMap::new();
    metadata.insert(CONFIG_KEY.to_string(), serde_json::to_string(config).map_err(|e| err(e.to_string()))?);
    metadata.insert("format".to_string(), "pt".to_string());
    for (k, v) in extra {
        metadata.insert((*k).to_string(), v.clone());
    }
    let mut owned: Vec<(String, Tensor)> = Vec::new();
    for (name, t) in tensors {
        owned.push((
            name,
            t.to_dtype(DType::F32).and_then(|t| t.contiguous()).map_err(model_err("saving weights"))?,
        ));
    }
    owned.sort_by(|a, b| a.0.cmp(&b.0));
    let tmp = path.with_extension("safetensors.tmp");
    safetensors::serialize_to_file(owned.iter().map(|(k, t)| (k.as_str(), t)), Some(metadata), &tmp)
        .map_err(|e| err(format!("{}: {e}", tmp.display())))?;
    std::fs::rename(&tmp, path).map_err(|e| err(format!("{}: {e}", path.display())))
}

/// Writes every variable of `varmap` (parameters and batch-norm running statistics).
pub fn save_varmap(
    path: &Path,
    config: &ModelConfig,
    varmap: &VarMap,
    extra: &[(&str, String)],
) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| Error::Model { what: "saving weights", message: "poisoned".into() })?;
    let tensors: Vec<(String, Tensor)> =
        data.iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
    drop(data);
    save_tensors(path, config, tensors.iter().map(|(k, t)| (k.clone(), t)), extra)
}

/// Copies the tensors of `weights` into the variables of `varmap` with the same names (resume). Every
/// variable must be present with the same shape.
pub fn load_into_varmap(varmap: &VarMap, weights: &Weights) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| Error::Model { what: "loading weights", message: "poisoned".into() })?;
    for (name, var) in data.iter() {
        let t = weights.tensors.get(name).ok_or_else(|| Error::Model {
            what: "loading weights",
            message: format!("`{name}` missing from the checkpoint"),
        })?;
        if t.shape() != var.shape() {
            return Err(Error::Model {
                what: "loading weights",
                message: format!("`{name}`: checkpoint {:?}, model {:?}", t.shape(), var.shape()),
            });
        }
        var.set(t).map_err(model_err("loading weights"))?;
    }
    Ok(())
}
