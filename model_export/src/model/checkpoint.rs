//! Checkpoint files: safetensors (burn-store) with the configuration as
//! JSON in the file's metadata (`magec.*` keys). Reading checks the header
//! itself before burn sees it (its length, sizes, dtypes, the observation
//! version), so a corrupt or foreign file is an error, never a panic or a
//! huge allocation. It knows no network: the networks save and load
//! themselves through it.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use firmware_agent::observation::OBSERVATION_VERSION;
use serde::{Deserialize, Serialize};

use super::config::{MAX_STATE_DIM, check_range};
use super::error::CheckpointError;

/// Largest safetensors header read (the JSON table of contents).
const MAX_HEADER_BYTES: u64 = 16 << 20;

pub(crate) const KIND_KEY: &str = "magec.kind";
pub(crate) const ACTOR_KEY: &str = "magec.actor";
pub(crate) const CRITIC_KEY: &str = "magec.critic";
pub(crate) const STATE_DIM_KEY: &str = "magec.state_dim";
const OBSERVATION_KEY: &str = "magec.observation_version";
pub(crate) const KIND_ACTOR: &str = "actor";
pub(crate) const KIND_CRITIC: &str = "critic";
pub(crate) const KIND_LEARNER: &str = "learner";

pub(crate) fn to_json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).expect("configurations serialise")
}

/// Writes `module` with `meta` (plus the observation version) to `path`,
/// replacing an existing file atomically (burn-store writes a sibling and
/// renames it).
pub(crate) fn save_module<M: Module + ModuleSnapshot>(
    module: &M,
    path: &Path,
    meta: Vec<(&str, String)>,
) -> Result<(), CheckpointError> {
    let mut store = SafetensorsStore::from_file(path)
        .overwrite(true)
        .metadata(OBSERVATION_KEY, OBSERVATION_VERSION.to_string());
    for (k, v) in meta {
        store = store.metadata(k, v);
    }
    module
        .save_into(&mut store)
        .map_err(|e| CheckpointError::Store {
            path: path.to_path_buf(),
            problem: e.to_string(),
        })
}

/// The bytes of the file at `path`; an error names it.
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, CheckpointError> {
    std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A checkpoint file read into memory, its header checked.
pub(crate) struct Checkpoint {
    path: PathBuf,
    bytes: Vec<u8>,
    metadata: HashMap<String, String>,
}

impl Checkpoint {
    /// Reads `path` and checks the safetensors header: its length, that it
    /// is JSON, that every tensor is F32 with its data inside the file, and
    /// that the observation version matches.
    pub(crate) fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let bytes = read_file(path)?;
        let bad = |problem: String| CheckpointError::Format {
            path: path.to_path_buf(),
            problem,
        };
        if bytes.len() < 8 {
            return Err(bad("shorter than a safetensors header".into()));
        }
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
        if n > MAX_HEADER_BYTES || 8 + n > bytes.len() as u64 {
            return Err(bad(format!("header length {n} does not fit the file")));
        }
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n as usize])
            .map_err(|e| bad(format!("header is not JSON: {e}")))?;
        let table = header
            .as_object()
            .ok_or_else(|| bad("header is not a JSON object".into()))?;
        let data_len = bytes.len() as u64 - 8 - n;
        let mut metadata = HashMap::new();
        for (name, entry) in table {
            if name == "__metadata__" {
                for (k, v) in entry
                    .as_object()
                    .ok_or_else(|| bad("metadata is not an object".into()))?
                {
                    let v = v
                        .as_str()
                        .ok_or_else(|| bad(format!("metadata {k} is not a string")))?;
                    metadata.insert(k.clone(), v.to_string());
                }
                continue;
            }
            let dtype = entry.get("dtype").and_then(|d| d.as_str());
            if dtype != Some("F32") {
                return Err(bad(format!("tensor {name} has dtype {dtype:?}, not F32")));
            }
            let offsets = entry
                .get("data_offsets")
                .and_then(|o| o.as_array())
                .filter(|o| o.len() == 2)
                .and_then(|o| Some((o[0].as_u64()?, o[1].as_u64()?)));
            match offsets {
                Some((a, b)) if a <= b && b <= data_len => {}
                _ => return Err(bad(format!("tensor {name} has bad data offsets"))),
            }
        }
        let file = Checkpoint {
            path: path.to_path_buf(),
            bytes,
            metadata,
        };
        let version = file.text(OBSERVATION_KEY)?;
        if version != OBSERVATION_VERSION.to_string() {
            return Err(file.format(format!(
                "built for observation version {version}, this code speaks {OBSERVATION_VERSION}"
            )));
        }
        Ok(file)
    }

    pub(crate) fn format(&self, problem: String) -> CheckpointError {
        CheckpointError::Format {
            path: self.path.clone(),
            problem,
        }
    }

    pub(crate) fn text(&self, key: &str) -> Result<&str, CheckpointError> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| self.format(format!("metadata {key} is missing")))
    }

    pub(crate) fn json<T: for<'de> Deserialize<'de>>(
        &self,
        key: &str,
    ) -> Result<T, CheckpointError> {
        serde_json::from_str(self.text(key)?)
            .map_err(|e| self.format(format!("metadata {key}: {e}")))
    }

    pub(crate) fn kind(&self) -> Result<&str, CheckpointError> {
        self.text(KIND_KEY)
    }

    pub(crate) fn state_dim(&self) -> Result<usize, CheckpointError> {
        let d: usize = self.json(STATE_DIM_KEY)?;
        check_range("state_dim", d, MAX_STATE_DIM)?;
        Ok(d)
    }

    /// Loads the tensors into `module` (built from this file's configuration);
    /// every parameter must be present with its shape.
    pub(crate) fn apply<M: Module + ModuleSnapshot>(
        &self,
        module: &mut M,
    ) -> Result<(), CheckpointError> {
        let mut store = SafetensorsStore::from_bytes(Some(self.bytes.clone()));
        module
            .load_from(&mut store)
            .map(|_| ())
            .map_err(|e| CheckpointError::Store {
                path: self.path.clone(),
                problem: e.to_string(),
            })
    }
}
