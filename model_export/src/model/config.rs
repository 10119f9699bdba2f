//! The networks' sizes ([`ActorConfig`], [`CriticConfig`], the presets)
//! and the ranges a checkpoint's configuration must lie in. Plain values:
//! it builds no network and reads no file.

use serde::{Deserialize, Serialize};

use super::error::CheckpointError;

/// LayerNorm's ε (burn's default, written here so the exporter uses the same).
pub const LAYER_NORM_EPSILON: f64 = 1e-5;

/// Seed used by the constructors that take none.
pub const DEFAULT_SEED: u64 = 0;

/// Upper bounds accepted from a checkpoint's configuration: generous for any
/// real model, small enough that a corrupt file cannot ask for terabytes.
pub(super) const MAX_LAYERS: usize = 64;
pub(super) const MAX_WIDTH: usize = 8192;
pub(super) const MAX_STATE_DIM: usize = 1 << 20;

/// Size preset of the networks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Small enough to train in minutes on two CPU cores and to run onboard.
    Lean,
    /// The reference's sizes (train3.py): 10 layers × 128, MLPs of 512.
    Paper,
}

impl Preset {
    /// `"lean"` or `"paper"`.
    pub fn parse(name: &str) -> Option<Preset> {
        match name {
            "lean" => Some(Preset::Lean),
            "paper" => Some(Preset::Paper),
            _ => None,
        }
    }
}

/// Shape of the actor.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActorConfig {
    /// Message-passing layers.
    pub layers: usize,
    /// Width of the node embeddings (every layer, and the JK output).
    pub hidden: usize,
    /// Width of the scorer's and the selector's hidden layers.
    pub mlp_hidden: usize,
    /// Hidden layers of the scorer (the selector has one more block, as the
    /// reference's `mlp0`, whose "output" layer is itself a ReLU+LN block).
    pub mlp_layers: usize,
}

impl ActorConfig {
    /// The reference: 10 layers, hidden 128, MLPs 512 with 3 hidden layers.
    pub fn paper() -> ActorConfig {
        ActorConfig {
            layers: 10,
            hidden: 128,
            mlp_hidden: 512,
            mlp_layers: 3,
        }
    }

    /// 3 layers × 32, MLPs 64 with 2 hidden layers (about 25 k parameters).
    pub fn lean() -> ActorConfig {
        ActorConfig {
            layers: 3,
            hidden: 32,
            mlp_hidden: 64,
            mlp_layers: 2,
        }
    }

    pub fn preset(preset: Preset) -> ActorConfig {
        match preset {
            Preset::Lean => ActorConfig::lean(),
            Preset::Paper => ActorConfig::paper(),
        }
    }

    /// Every size at least 1 and within sane bounds.
    pub fn validate(&self) -> Result<(), CheckpointError> {
        check_range("actor.layers", self.layers, MAX_LAYERS)?;
        check_range("actor.hidden", self.hidden, MAX_WIDTH)?;
        check_range("actor.mlp_hidden", self.mlp_hidden, MAX_WIDTH)?;
        check_range("actor.mlp_layers", self.mlp_layers, MAX_LAYERS)
    }
}

/// Shape of the critic.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CriticConfig {
    /// Width of the hidden layers.
    pub hidden: usize,
    /// Hidden blocks (Linear → ReLU → LayerNorm); the reference has 2.
    pub layers: usize,
}

impl CriticConfig {
    /// The reference: two hidden layers of 512.
    pub fn paper() -> CriticConfig {
        CriticConfig {
            hidden: 512,
            layers: 2,
        }
    }

    /// Two hidden layers of 64.
    pub fn lean() -> CriticConfig {
        CriticConfig {
            hidden: 64,
            layers: 2,
        }
    }

    pub fn preset(preset: Preset) -> CriticConfig {
        match preset {
            Preset::Lean => CriticConfig::lean(),
            Preset::Paper => CriticConfig::paper(),
        }
    }

    pub fn validate(&self) -> Result<(), CheckpointError> {
        check_range("critic.hidden", self.hidden, MAX_WIDTH)?;
        check_range("critic.layers", self.layers, MAX_LAYERS)
    }
}

pub(super) fn check_range(what: &str, value: usize, max: usize) -> Result<(), CheckpointError> {
    if (1..=max).contains(&value) {
        Ok(())
    } else {
        Err(CheckpointError::Config(format!(
            "{what} = {value} is outside 1..={max}"
        )))
    }
}
