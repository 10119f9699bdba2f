//! A learner's checkpoint: the networks, their configurations, the PPO
//! settings, the value normaliser and the update count in one safetensors
//! file, and both optimisers' state beside it. Writing and reading only;
//! what the fields mean is the learner's.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::Bytes;

use super::{Learner, LearnerError, PPO_KEY, SEED_KEY, UPDATES_KEY, VALUE_NORM_KEY};
use crate::mappo::advantage::ValueNorm;
use crate::mappo::ppo::PpoConfig;
use crate::model::{
    ACTOR_KEY, CRITIC_KEY, Checkpoint, CheckpointError, KIND_KEY, KIND_LEARNER, Networks,
    STATE_DIM_KEY, read_file, save_module, to_json,
};

impl Learner {
    /// Writes actor, critic, their configurations, the PPO settings, the
    /// value normaliser and the update count to one safetensors file, and
    /// both optimisers' state beside it ([`optimiser_path`]): what
    /// [`Learner::resume`] needs to continue exactly.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let nets = Networks {
            actor: self.actor.valid(),
            critic: self.critic.valid(),
        };
        let meta = vec![
            (KIND_KEY, KIND_LEARNER.to_string()),
            (ACTOR_KEY, to_json(self.actor.config())),
            (CRITIC_KEY, to_json(self.critic.config())),
            (STATE_DIM_KEY, self.state_dim.to_string()),
            (PPO_KEY, to_json(&self.ppo)),
            (VALUE_NORM_KEY, to_json(&self.value_norm)),
            (SEED_KEY, self.seed.to_string()),
            (UPDATES_KEY, self.updates.to_string()),
        ];
        save_module(&nets, path, meta)?;
        let store = |what: &str, optim: &ModuleOptimizer| {
            optim.into_bytes().map_err(|e| CheckpointError::Store {
                path: optimiser_path(path),
                problem: format!("{what} optimiser: {e}"),
            })
        };
        let state = OptimiserState {
            actor: store("actor", &self.actor_optim)?.to_vec(),
            critic: store("critic", &self.critic_optim)?.to_vec(),
        };
        state.write(&optimiser_path(path))
    }

    /// Reads a learner written by [`Learner::save`] to evaluate or export it,
    /// or to fine-tune it from fresh optimiser state; the optimiser file is
    /// not needed.
    pub fn load(path: &Path) -> Result<Learner, LearnerError> {
        let file = Checkpoint::read(path)?;
        if file.kind()? != KIND_LEARNER {
            return Err(file.format("not a learner checkpoint".into()).into());
        }
        let ppo: PpoConfig = file.json(PPO_KEY)?;
        let value_norm: ValueNorm = file.json(VALUE_NORM_KEY)?;
        if !value_norm.is_sane() {
            return Err(file
                .format("the value normaliser is not finite".into())
                .into());
        }
        let mut learner = Learner::with_configs(
            file.json(ACTOR_KEY)?,
            file.json(CRITIC_KEY)?,
            ppo,
            file.state_dim()?,
            file.json(SEED_KEY)?,
        )?;
        // Older checkpoints carry no count.
        learner.updates = file.json::<u64>(UPDATES_KEY).unwrap_or(0);
        let mut nets = Networks {
            actor: learner.actor,
            critic: learner.critic,
        };
        // safetensors holds no parameter ids: the numbered ones stay.
        file.apply(&mut nets)?;
        learner.actor = nets.actor;
        learner.critic = nets.critic;
        learner.value_norm = value_norm;
        Ok(learner)
    }

    /// Reads a learner and its optimisers' state, to continue training
    /// exactly where [`Learner::save`] left it.
    pub fn resume(path: &Path) -> Result<Learner, LearnerError> {
        let mut learner = Learner::load(path)?;
        let state = OptimiserState::read(&optimiser_path(path))?;
        let bad = |what: &str, e: String| CheckpointError::Format {
            path: optimiser_path(path),
            problem: format!("{what} optimiser: {e}"),
        };
        learner.actor_optim = learner
            .actor_optim
            .from_bytes(Bytes::from_bytes_vec(state.actor))
            .map_err(|e| bad("actor", e.to_string()))?;
        learner.critic_optim = learner
            .critic_optim
            .from_bytes(Bytes::from_bytes_vec(state.critic))
            .map_err(|e| bad("critic", e.to_string()))?;
        Ok(learner)
    }
}

/// Where [`Learner::save`] puts the optimisers' state for `checkpoint`:
/// beside it, with the extension `optim`.
pub fn optimiser_path(checkpoint: &Path) -> PathBuf {
    checkpoint.with_extension("optim")
}

/// Both optimisers' burnpack records in one file: `MAGECOPT`, a format
/// version (u32), then each record as a u64 length and its bytes (little
/// endian).
struct OptimiserState {
    actor: Vec<u8>,
    critic: Vec<u8>,
}

const OPTIMISER_MAGIC: &[u8; 8] = b"MAGECOPT";
const OPTIMISER_FORMAT: u32 = 1;

impl OptimiserState {
    fn write(&self, path: &Path) -> Result<(), CheckpointError> {
        let mut bytes = Vec::with_capacity(28 + self.actor.len() + self.critic.len());
        bytes.extend_from_slice(OPTIMISER_MAGIC);
        bytes.extend_from_slice(&OPTIMISER_FORMAT.to_le_bytes());
        for record in [&self.actor, &self.critic] {
            bytes.extend_from_slice(&(record.len() as u64).to_le_bytes());
            bytes.extend_from_slice(record);
        }
        std::fs::write(path, bytes).map_err(|source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    fn read(path: &Path) -> Result<OptimiserState, CheckpointError> {
        let bytes = read_file(path)?;
        let bad = |problem: String| CheckpointError::Format {
            path: path.to_path_buf(),
            problem,
        };
        if bytes.len() < 12 || &bytes[..8] != OPTIMISER_MAGIC {
            return Err(bad(
                "not an optimiser state file (no MAGECOPT header)".into()
            ));
        }
        let format = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if format != OPTIMISER_FORMAT {
            return Err(bad(format!(
                "optimiser state format {format}, this code reads {OPTIMISER_FORMAT}"
            )));
        }
        let mut at = 12usize;
        let mut record = |what: &str| -> Result<Vec<u8>, CheckpointError> {
            let len = bytes
                .get(at..at + 8)
                .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
                .ok_or_else(|| bad(format!("truncated before the {what} record's length")))?;
            let end = usize::try_from(len)
                .ok()
                .and_then(|l| at.checked_add(8)?.checked_add(l))
                .filter(|&e| e <= bytes.len())
                .ok_or_else(|| {
                    bad(format!(
                        "the {what} record ({len} bytes at offset {}) runs past the end",
                        at + 8
                    ))
                })?;
            let out = bytes[at + 8..end].to_vec();
            at = end;
            Ok(out)
        };
        let actor = record("actor")?;
        let critic = record("critic")?;
        if at != bytes.len() {
            return Err(bad(format!("{} bytes after the records", bytes.len() - at)));
        }
        Ok(OptimiserState { actor, critic })
    }
}
