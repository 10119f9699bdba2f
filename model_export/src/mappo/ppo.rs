//! PPO's hyperparameters: the reference's, and the lean preset.
//!
//! It only names and checks the values; it must not read files (the training
//! configuration and checkpoints carry them) nor use them (the learner does).

use serde::{Deserialize, Serialize};

use super::{REFERENCE_STEP_S, per_second};
use crate::model::Preset;

/// PPO hyperparameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoConfig {
    /// Discount per second (`γ^Δt`).
    pub gamma_per_s: f64,
    /// GAE λ per second (`(γλ)^Δt`).
    pub lambda_per_s: f64,
    /// Passes over the batch per update.
    pub epochs: usize,
    /// Mini-batches per pass.
    pub minibatches: usize,
    /// Ratio clip ε (also the value clip).
    pub clip: f32,
    pub entropy_coef: f32,
    pub value_loss_coef: f32,
    /// Global gradient norm limit, per network.
    pub max_grad_norm: f32,
    pub huber_delta: f32,
    pub clipped_value_loss: bool,
    pub adam_eps: f32,
    pub actor_lr: f64,
    pub critic_lr: f64,
    /// Threads each gradient step's mini-batch is split over (data
    /// parallel: every part's gradients, weighted by its share, are summed
    /// before the one optimiser step). Results depend on it (float sums in
    /// another order), so it is a setting; checkpoints without it read 1.
    #[serde(default = "one")]
    pub threads: usize,
}

fn one() -> usize {
    1
}

impl PpoConfig {
    /// The reference's values (train3.py and on-policy's config.py), with γ
    /// and λ converted to per second ([`per_second`], [`REFERENCE_STEP_S`]).
    pub fn paper() -> PpoConfig {
        PpoConfig {
            gamma_per_s: per_second(0.99, REFERENCE_STEP_S),
            lambda_per_s: per_second(0.95, REFERENCE_STEP_S),
            epochs: 15,
            minibatches: 1,
            clip: 0.2,
            entropy_coef: 0.01,
            value_loss_coef: 1.0,
            max_grad_norm: 10.0,
            huber_delta: 10.0,
            clipped_value_loss: true,
            adam_eps: 1e-5,
            actor_lr: 3e-4,
            critic_lr: 5e-4,
            threads: 1,
        }
    }

    /// Fewer epochs over two mini-batches: about as many gradient steps
    /// (16 vs 15) for half the passes over the data (as `config.rs`'s
    /// defaults).
    pub fn lean() -> PpoConfig {
        PpoConfig {
            epochs: 8,
            minibatches: 2,
            ..PpoConfig::paper()
        }
    }

    pub fn preset(preset: Preset) -> PpoConfig {
        match preset {
            Preset::Lean => PpoConfig::lean(),
            Preset::Paper => PpoConfig::paper(),
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        let unit = |x: f64| x > 0.0 && x <= 1.0;
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        let checks = [
            (unit(self.gamma_per_s), "gamma_per_s must be in (0, 1]"),
            (
                self.lambda_per_s >= 0.0 && self.lambda_per_s <= 1.0,
                "lambda_per_s must be in [0, 1]",
            ),
            (
                (1..=1000).contains(&self.epochs),
                "epochs must be in 1..=1000",
            ),
            (
                (1..=1_000_000).contains(&self.minibatches),
                "minibatches must be at least 1",
            ),
            (pos(self.clip as f64), "clip must be positive"),
            (nonneg(self.entropy_coef as f64), "entropy_coef must be ≥ 0"),
            (
                nonneg(self.value_loss_coef as f64),
                "value_loss_coef must be ≥ 0",
            ),
            (
                pos(self.max_grad_norm as f64),
                "max_grad_norm must be positive",
            ),
            (pos(self.huber_delta as f64), "huber_delta must be positive"),
            (pos(self.adam_eps as f64), "adam_eps must be positive"),
            (pos(self.actor_lr), "actor_lr must be positive"),
            (pos(self.critic_lr), "critic_lr must be positive"),
            (
                (1..=64).contains(&self.threads),
                "threads must be in 1..=64",
            ),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, problem)) => Err(format!("ppo: {problem}")),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_second_rates_compound_to_the_per_step_rate() {
        let g = per_second(0.99, REFERENCE_STEP_S);
        assert!((g.powf(REFERENCE_STEP_S) - 0.99).abs() < 1e-12);
        assert!((PpoConfig::paper().gamma_per_s - 0.997392).abs() < 1e-6);
    }
}
