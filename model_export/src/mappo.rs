//! Multi-agent PPO (MAPPO) for asynchronous decisions: advantages with
//! variable time steps, value normalisation, the clipped losses and the
//! learner that owns the networks and their optimisers.
//!
//! # Time steps
//!
//! Agents decide when they reach a node, so the time between two decisions
//! of one agent varies. Following the reference (`use_gae_amadm`, arXiv
//! 2308.06036), discounting is by elapsed time: a transition lasting `Δt`
//! seconds discounts its successor by `γ^Δt` and the GAE trace by
//! `(γλ)^Δt`. Here `γ` and `λ` are **per second**.
//!
//! The reference's `γ = 0.99` and `λ = 0.95` are per *env step* (its `Δt`
//! counted env steps). [`per_second`] converts a per-step rate given the
//! seconds an env step stands for: `γ_s = γ_step^(1/step_s)`. The defaults
//! use [`REFERENCE_STEP_S`] = 3.85 s, the team's estimate (a 5 m training
//! edge at 0.52 m/s is 9.6 s and took the reference about 2.5 steps; it
//! agrees with `config::PpoSection`). The reference's own scale (400 units =
//! 30 m, 40 units per step) would give 3 m per step, 5.77 s at 0.52 m/s, i.e.
//! `γ_s = 0.99826` instead of `0.99739`: both are approximations of a horizon
//! of a few hundred seconds.
//!
//! # Choices, and where the reference is not followed
//!
//! - **Gradient clipping** is by the global norm over all of a network's
//!   parameters, as the reference (PyTorch's `clip_grad_norm_`), actor and
//!   critic separately. It is written here because burn's
//!   `GradientClipping::Norm` clips each tensor on its own.
//! - **Value normalisation** is updated once per [`Learner::update`] with all
//!   the returns, before the epochs, so the targets stay fixed for the whole
//!   update. The reference updated it in every mini-batch step with the same
//!   returns; with β = 0.99999 that weights every batch by the same factor
//!   (the number of steps), which gives practically the same statistics.
//! - **A trajectory that ends without `done`** (cut short) is not
//!   bootstrapped from a guess: its last transition is used only as the
//!   bootstrap value `V(s_T)` of the one before it, and is not trained on.
//! - **No active masks, no forced mid-edge actions**: the environment asks
//!   an agent only at a node. A decision with a single valid slot (a dead
//!   end) has log-probability 0 and no policy gradient; it still trains the
//!   critic.
//! - The optimiser state is not saved in checkpoints: a loaded learner
//!   starts with fresh Adam moments (enough to evaluate or fine-tune; bit
//!   exact resumption would need it).

use std::path::Path;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};
use firmware_agent::map::MAX_DEGREE;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::batch::ObsBatch;
use crate::model::{
    ACTOR_KEY, Actor, ActorConfig, CRITIC_KEY, Checkpoint, CheckpointError, Critic, CriticConfig,
    KIND_KEY, KIND_LEARNER, Networks, Preset, STATE_DIM_KEY, save_module, to_json,
};

/// Seconds of patrol time one reference env step stands for (see the module
/// documentation).
pub const REFERENCE_STEP_S: f64 = 3.85;

/// A per-step rate (discount, trace decay) as a per-second rate, for steps
/// of `step_s` seconds: `rate^(1/step_s)`.
pub fn per_second(rate_per_step: f64, step_s: f64) -> f64 {
    rate_per_step.powf(1.0 / step_s)
}

/// One decision of one agent.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    /// The actor's observation (one graph).
    pub obs: ObsBatch,
    /// The critic's global state.
    pub state: Vec<f32>,
    /// Action slot taken.
    pub action: usize,
    /// Its log-probability under the policy that acted.
    pub log_prob: f32,
    /// The critic's value of `state` when acting (denormalised, as
    /// [`Learner::values`] returns it).
    pub value: f32,
    /// Everything earned from this decision to the next.
    pub reward: f32,
    /// Seconds from this decision to the agent's next one.
    pub dt: f32,
    /// The agent's episode ended with this transition: no bootstrapping.
    pub done: bool,
}

// ---------------------------------------------------------------------------
// Advantages.

/// Generalised advantage estimation with variable time steps:
///
/// `δ_t = r_t + γ^{Δt_t} · V_{t+1} · (1 − done_t) − V_t`,
/// `A_t = δ_t + (γλ)^{Δt_t} · (1 − done_t) · A_{t+1}`,
/// returns `R_t = A_t + V_t`; `V_T = last_value`. `gamma` and `lambda` are
/// per second and `dts` in seconds. Computed in f64.
///
/// # Panics
/// If the slices differ in length.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dts: &[f32],
    dones: &[bool],
    last_value: f32,
    gamma: f64,
    lambda: f64,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    assert!(
        values.len() == n && dts.len() == n && dones.len() == n,
        "gae: {} rewards, {} values, {} dts, {} dones",
        n,
        values.len(),
        dts.len(),
        dones.len()
    );
    let mut advantages = vec![0.0f32; n];
    let mut returns = vec![0.0f32; n];
    let mut next_value = last_value as f64;
    let mut next_advantage = 0.0f64;
    for t in (0..n).rev() {
        let dt = dts[t].max(0.0) as f64;
        let live = if dones[t] { 0.0 } else { 1.0 };
        let v = values[t] as f64;
        let delta = rewards[t] as f64 + gamma.powf(dt) * next_value * live - v;
        let a = delta + (gamma * lambda).powf(dt) * live * next_advantage;
        advantages[t] = a as f32;
        returns[t] = (a + v) as f32;
        next_value = v;
        next_advantage = a;
    }
    (advantages, returns)
}

// ---------------------------------------------------------------------------
// Value normalisation.

/// Running mean and variance of the value targets, debiased (the
/// reference's `ValueNorm`): the critic learns `(R − μ)/σ`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValueNorm {
    pub beta: f64,
    pub epsilon: f64,
    pub var_floor: f64,
    running_mean: f64,
    running_mean_sq: f64,
    debiasing: f64,
}

impl Default for ValueNorm {
    fn default() -> Self {
        ValueNorm::new()
    }
}

impl ValueNorm {
    /// β = 0.99999, ε = 1e-5, variance ≥ 1e-2 (the reference).
    pub fn new() -> ValueNorm {
        ValueNorm {
            beta: 0.99999,
            epsilon: 1e-5,
            var_floor: 1e-2,
            running_mean: 0.0,
            running_mean_sq: 0.0,
            debiasing: 0.0,
        }
    }

    /// Folds in a batch of targets (one weight for the batch, as the
    /// reference with `per_element_update = False`). Non-finite values are
    /// skipped.
    pub fn update(&mut self, xs: &[f32]) {
        let finite: Vec<f64> = xs
            .iter()
            .filter(|x| x.is_finite())
            .map(|&x| x as f64)
            .collect();
        if finite.is_empty() {
            return;
        }
        let n = finite.len() as f64;
        let mean = finite.iter().sum::<f64>() / n;
        let mean_sq = finite.iter().map(|x| x * x).sum::<f64>() / n;
        let w = self.beta;
        self.running_mean = self.running_mean * w + mean * (1.0 - w);
        self.running_mean_sq = self.running_mean_sq * w + mean_sq * (1.0 - w);
        self.debiasing = self.debiasing * w + (1.0 - w);
    }

    /// Debiased mean and variance. Before any update: mean 0, variance at
    /// the floor (as the reference).
    pub fn mean_var(&self) -> (f64, f64) {
        let d = self.debiasing.max(self.epsilon);
        let mean = self.running_mean / d;
        let var = (self.running_mean_sq / d - mean * mean).max(self.var_floor);
        (mean, var)
    }

    pub fn normalize(&self, x: f32) -> f32 {
        let (m, v) = self.mean_var();
        ((x as f64 - m) / v.sqrt()) as f32
    }

    pub fn denormalize(&self, x: f32) -> f32 {
        let (m, v) = self.mean_var();
        (x as f64 * v.sqrt() + m) as f32
    }

    fn is_sane(&self) -> bool {
        [
            self.beta,
            self.epsilon,
            self.var_floor,
            self.running_mean,
            self.running_mean_sq,
            self.debiasing,
        ]
        .iter()
        .all(|x| x.is_finite())
            && (0.0..1.0).contains(&self.beta)
            && self.epsilon > 0.0
            && self.var_floor > 0.0
    }
}

// ---------------------------------------------------------------------------
// Losses (tensor functions, tested on hand-computed values).

/// Log-probability of `actions` `[B]` under `log_p` `[B, K]` (log-softmax).
pub fn action_log_probs(log_p: Tensor<2>, actions: Tensor<1, Int>) -> Tensor<1> {
    let [b] = actions.dims();
    log_p.gather(1, actions.unsqueeze_dim::<2>(1)).reshape([b])
}

/// Entropy of each row of `log_p` `[B, K]` → `[B]`. Masked slots (log-prob
/// ≈ −1e9, probability exactly 0) contribute `0 · (−1e9) = 0`.
pub fn entropy(log_p: Tensor<2>) -> Tensor<1> {
    let [b, _] = log_p.dims();
    (log_p.clone().exp() * log_p).sum_dim(1).reshape([b]).neg()
}

/// PPO's clipped surrogate, as a loss (to minimise):
/// `−mean(min(ρ·A, clip(ρ, 1−ε, 1+ε)·A))`, `ρ = exp(new − old)`.
pub fn clipped_surrogate(
    new_log_probs: Tensor<1>,
    old_log_probs: Tensor<1>,
    advantages: Tensor<1>,
    clip: f32,
) -> Tensor<1> {
    let ratio = (new_log_probs - old_log_probs).exp();
    let surr1 = ratio.clone() * advantages.clone();
    let surr2 = ratio.clamp(1.0 - clip, 1.0 + clip) * advantages;
    surr1.min_pair(surr2).mean().neg()
}

/// The actor's loss: surrogate − `entropy_coef` · mean entropy.
pub fn actor_loss(surrogate: Tensor<1>, mean_entropy: Tensor<1>, entropy_coef: f32) -> Tensor<1> {
    surrogate - mean_entropy.mul_scalar(entropy_coef)
}

/// Huber loss of each error: `e²/2` for `|e| ≤ δ`, `δ(|e| − δ/2)` beyond
/// (written with `min` so it is one smooth expression).
pub fn huber(error: Tensor<1>, delta: f32) -> Tensor<1> {
    let a = error.abs();
    let quad = a.clone().clamp_max(delta);
    let lin = a - quad.clone();
    quad.square().mul_scalar(0.5) + lin.mul_scalar(delta)
}

/// The critic's loss (the reference's `cal_value_loss`): Huber on the
/// normalised target, and with `clipped` the larger of that and the loss of
/// the prediction clipped to within `clip` of the old one.
pub fn value_loss(
    values: Tensor<1>,
    old_values: Tensor<1>,
    targets: Tensor<1>,
    clip: f32,
    huber_delta: f32,
    clipped: bool,
) -> Tensor<1> {
    let original = huber(targets.clone() - values.clone(), huber_delta);
    if !clipped {
        return original.mean();
    }
    let v_clipped = old_values.clone() + (values - old_values).clamp(-clip, clip);
    let clipped = huber(targets - v_clipped, huber_delta);
    original.max_pair(clipped).mean()
}

// ---------------------------------------------------------------------------
// Configuration.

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
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, problem)) => Err(format!("ppo: {problem}")),
            None => Ok(()),
        }
    }
}

/// Why a learner cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    #[error("unknown preset {0:?} (lean or paper)")]
    Preset(String),
    #[error("{0}")]
    Config(String),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

/// What one update did (means over its mini-batch steps).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Clipped surrogate loss (without the entropy term).
    pub policy_loss: f32,
    /// Value loss (before its coefficient), in normalised units.
    pub value_loss: f32,
    pub entropy: f32,
    /// `mean((ρ − 1) − ln ρ)`, measured before each step.
    pub approx_kl: f32,
    /// Fraction of samples with `|ρ − 1| > clip`.
    pub clip_fraction: f32,
    /// Samples trained on.
    pub samples: usize,
    /// Gradient steps taken.
    pub steps: usize,
}

// ---------------------------------------------------------------------------
// Learner.

/// Actor, critic, their optimisers and the value normaliser.
///
/// Training runs on the flex CPU backend with autodiff; acting and values
/// run on copies without autodiff (no graph is recorded), refreshed after
/// each update.
pub struct Learner {
    /// Trained (autodiff device).
    train_actor: Actor,
    train_critic: Critic,
    /// Copies for acting and values (no autodiff).
    actor: Actor,
    critic: Critic,
    actor_optim: ModuleOptimizer,
    critic_optim: ModuleOptimizer,
    value_norm: ValueNorm,
    ppo: PpoConfig,
    state_dim: usize,
    seed: u64,
    rng: ChaCha8Rng,
    device: Device,
    eval_device: Device,
}

/// Seed offsets, so the networks and the shuffling draw distinct streams.
const ACTOR_STREAM: u64 = 0x6163_746f_7200_0001;
const CRITIC_STREAM: u64 = 0x6372_6974_6963_0002;
const SHUFFLE_STREAM: u64 = 0x7368_7566_666c_0003;
const PPO_KEY: &str = "magec.ppo";
const VALUE_NORM_KEY: &str = "magec.value_norm";
const SEED_KEY: &str = "magec.seed";

impl Learner {
    /// A learner with `preset`'s networks and PPO settings.
    ///
    /// # Panics
    /// If `state_dim` is 0 or absurdly large.
    pub fn new(preset: Preset, state_dim: usize, seed: u64) -> Learner {
        match Learner::with_configs(
            ActorConfig::preset(preset),
            CriticConfig::preset(preset),
            PpoConfig::preset(preset),
            state_dim,
            seed,
        ) {
            Ok(l) => l,
            Err(e) => panic!("{e}"),
        }
    }

    /// A learner from explicit configurations, all checked.
    pub fn with_configs(
        actor: ActorConfig,
        critic: CriticConfig,
        ppo: PpoConfig,
        state_dim: usize,
        seed: u64,
    ) -> Result<Learner, LearnerError> {
        actor.validate()?;
        critic.validate()?;
        ppo.validate().map_err(LearnerError::Config)?;
        if state_dim == 0 || state_dim > 1 << 20 {
            return Err(LearnerError::Config(format!(
                "state_dim {state_dim} is outside 1..=1048576"
            )));
        }
        let device = Device::flex().autodiff();
        let train_actor = Actor::seeded(&actor, seed ^ ACTOR_STREAM, &device);
        let train_critic = Critic::seeded(&critic, state_dim, seed ^ CRITIC_STREAM, &device);
        let adam = AdamConfig::new().with_epsilon(ppo.adam_eps);
        Ok(Learner {
            actor: train_actor.valid(),
            critic: train_critic.valid(),
            train_actor,
            train_critic,
            actor_optim: adam.init(),
            critic_optim: adam.init(),
            value_norm: ValueNorm::new(),
            ppo,
            state_dim,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed ^ SHUFFLE_STREAM),
            device,
            eval_device: Device::flex(),
        })
    }

    /// A learner for a training configuration (`config.rs`).
    pub fn from_config(
        cfg: &crate::config::TrainConfig,
        state_dim: usize,
    ) -> Result<Learner, LearnerError> {
        let preset =
            Preset::parse(&cfg.preset).ok_or_else(|| LearnerError::Preset(cfg.preset.clone()))?;
        let p = &cfg.ppo;
        let ppo = PpoConfig {
            gamma_per_s: p.gamma_per_s,
            lambda_per_s: p.lambda_per_s,
            epochs: p.epochs,
            minibatches: p.minibatches,
            clip: p.clip as f32,
            entropy_coef: p.entropy_coef as f32,
            value_loss_coef: p.value_coef as f32,
            max_grad_norm: p.max_grad_norm as f32,
            huber_delta: p.huber_delta as f32,
            actor_lr: p.actor_lr,
            critic_lr: p.critic_lr,
            ..PpoConfig::preset(preset)
        };
        Learner::with_configs(
            ActorConfig::preset(preset),
            CriticConfig::preset(preset),
            ppo,
            state_dim,
            cfg.seed,
        )
    }

    pub fn ppo(&self) -> &PpoConfig {
        &self.ppo
    }

    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// The actor without autodiff (for export or evaluation).
    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    /// The critic without autodiff.
    pub fn critic(&self) -> &Critic {
        &self.critic
    }

    pub fn value_norm(&self) -> &ValueNorm {
        &self.value_norm
    }

    /// An action slot and its log-probability for every graph of `batch`:
    /// sampled from the masked categorical with `rng`, or the most probable
    /// valid slot with `greedy`. A graph without any valid slot (which the
    /// environment never produces) gets slot 0.
    ///
    /// # Panics
    /// If the batch is inconsistent ([`crate::model::validate_batch`]).
    pub fn act(&self, batch: &ObsBatch, rng: &mut impl Rng, greedy: bool) -> Vec<(usize, f32)> {
        if batch.graphs == 0 {
            return Vec::new();
        }
        let logits = self.actor.logits(batch, &self.eval_device);
        let log_p = log_softmax(logits, 1)
            .try_into_vec_as::<f32>()
            .expect("flex reads back");
        (0..batch.graphs)
            .map(|g| {
                let row = &log_p[g * MAX_DEGREE..(g + 1) * MAX_DEGREE];
                let mask = &batch.action_mask[g * MAX_DEGREE..(g + 1) * MAX_DEGREE];
                let a = choose(row, mask, rng, greedy);
                (a, row[a])
            })
            .collect()
    }

    /// The critic's (denormalised) value of each state.
    ///
    /// # Panics
    /// If a state is not `state_dim` long.
    pub fn values(&self, states: &[Vec<f32>]) -> Vec<f32> {
        if states.is_empty() {
            return Vec::new();
        }
        let raw = self
            .critic
            .values(states_tensor(states, self.state_dim, &self.eval_device))
            .try_into_vec_as::<f32>()
            .expect("flex reads back");
        raw.into_iter()
            .map(|v| self.value_norm.denormalize(v))
            .collect()
    }

    /// One PPO update on `trajectories` (each one agent's transitions in
    /// time order). Empty input changes nothing.
    pub fn update(&mut self, trajectories: &[Vec<Transition>]) -> UpdateStats {
        // Advantages and returns, per trajectory.
        let mut samples: Vec<(&Transition, f32, f32)> = Vec::new();
        for traj in trajectories {
            let Some(last) = traj.last() else { continue };
            let (train, bootstrap) = if last.done {
                (&traj[..], 0.0)
            } else {
                (&traj[..traj.len() - 1], last.value)
            };
            let col = |f: fn(&Transition) -> f32| train.iter().map(f).collect::<Vec<f32>>();
            let dones: Vec<bool> = train.iter().map(|t| t.done).collect();
            let (adv, ret) = gae(
                &col(|t| t.reward),
                &col(|t| t.value),
                &col(|t| t.dt),
                &dones,
                bootstrap,
                self.ppo.gamma_per_s,
                self.ppo.lambda_per_s,
            );
            samples.extend(train.iter().zip(adv).zip(ret).map(|((t, a), r)| (t, a, r)));
        }
        let n = samples.len();
        if n == 0 {
            return UpdateStats::default();
        }
        // Old predictions in the normaliser's space as it was when acting;
        // then the targets in its updated space.
        let old_values: Vec<f32> = samples
            .iter()
            .map(|s| self.value_norm.normalize(s.0.value))
            .collect();
        let returns: Vec<f32> = samples.iter().map(|s| s.2).collect();
        self.value_norm.update(&returns);
        let targets: Vec<f32> = returns
            .iter()
            .map(|&r| self.value_norm.normalize(r))
            .collect();
        let advantages = normalise_advantages(&samples.iter().map(|s| s.1).collect::<Vec<_>>());

        let chunks = self.ppo.minibatches.clamp(1, n);
        let mut order: Vec<usize> = (0..n).collect();
        let mut sums = [0.0f64; 5];
        let mut steps = 0;
        for _ in 0..self.ppo.epochs {
            order.shuffle(&mut self.rng);
            for c in 0..chunks {
                let idx = &order[c * n / chunks..(c + 1) * n / chunks];
                let step = self.step(idx, &samples, &old_values, &targets, &advantages);
                for (s, x) in sums.iter_mut().zip(step) {
                    *s += x;
                }
                steps += 1;
            }
        }
        self.actor = self.train_actor.valid();
        self.critic = self.train_critic.valid();
        let mean = |i: usize| (sums[i] / steps as f64) as f32;
        UpdateStats {
            policy_loss: mean(0),
            value_loss: mean(1),
            entropy: mean(2),
            approx_kl: mean(3),
            clip_fraction: mean(4),
            samples: n,
            steps,
        }
    }

    /// One gradient step on the samples `idx`; returns policy loss, value
    /// loss, entropy, approximate KL and clip fraction.
    fn step(
        &mut self,
        idx: &[usize],
        samples: &[(&Transition, f32, f32)],
        old_values: &[f32],
        targets: &[f32],
        advantages: &[f32],
    ) -> [f64; 5] {
        let dev = &self.device;
        let b = idx.len();
        let mut batch = ObsBatch::new();
        let mut states = Vec::with_capacity(b);
        for &i in idx {
            batch.extend(&samples[i].0.obs);
            states.push(samples[i].0.state.clone());
        }
        let pick = |v: &[f32]| -> Vec<f32> { idx.iter().map(|&i| v[i]).collect() };
        let t1 = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [b]), dev);
        let old_lp_host: Vec<f32> = idx.iter().map(|&i| samples[i].0.log_prob).collect();
        let actions: Vec<i64> = idx
            .iter()
            .map(|&i| samples[i].0.action.min(MAX_DEGREE - 1) as i64)
            .collect();

        let log_p = log_softmax(self.train_actor.logits(&batch, dev), 1);
        let new_lp = action_log_probs(
            log_p.clone(),
            Tensor::<1, Int>::from_data(TensorData::new(actions, [b]), dev),
        );
        let ent = entropy(log_p).mean();
        let surrogate = clipped_surrogate(
            new_lp.clone(),
            t1(old_lp_host.clone()),
            t1(pick(advantages)),
            self.ppo.clip,
        );
        let values = self
            .critic
            .values(states_tensor(&states, self.state_dim, dev));
        let vloss = value_loss(
            values,
            t1(pick(old_values)),
            t1(pick(targets)),
            self.ppo.clip,
            self.ppo.huber_delta,
            self.ppo.clipped_value_loss,
        );
        let scalar = |t: &Tensor<1>| t.clone().into_scalar::<f32>() as f64;
        let (p, v, e) = (scalar(&surrogate), scalar(&vloss), scalar(&ent));
        let new_lp_host = new_lp.try_into_vec_as::<f32>().expect("flex reads back");
        let (mut kl, mut clipped) = (0.0f64, 0usize);
        for (new, old) in new_lp_host.iter().zip(&old_lp_host) {
            let d = (*new - *old) as f64;
            let ratio = d.exp();
            kl += ratio - 1.0 - d;
            if (ratio - 1.0).abs() > self.ppo.clip as f64 {
                clipped += 1;
            }
        }

        let total = actor_loss(surrogate, ent, self.ppo.entropy_coef)
            + vloss.mul_scalar(self.ppo.value_loss_coef);
        let mut grads = total.backward();
        let mut actor_grads = GradientsParams::from_module(&mut grads, &self.train_actor);
        let mut critic_grads = GradientsParams::from_module(&mut grads, &self.train_critic);
        clip_global_norm(&self.train_actor, &mut actor_grads, self.ppo.max_grad_norm);
        clip_global_norm(
            &self.train_critic,
            &mut critic_grads,
            self.ppo.max_grad_norm,
        );
        self.train_actor =
            self.actor_optim
                .step(self.ppo.actor_lr, self.train_actor.clone(), actor_grads);
        self.train_critic =
            self.critic_optim
                .step(self.ppo.critic_lr, self.train_critic.clone(), critic_grads);
        [p, v, e, kl / b as f64, clipped as f64 / b as f64]
    }

    /// Writes actor, critic, their configurations, the PPO settings and the
    /// value normaliser to one safetensors file. The optimiser state is not
    /// saved.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let nets = Networks {
            actor: self.actor.clone(),
            critic: self.critic.clone(),
        };
        let meta = vec![
            (KIND_KEY, KIND_LEARNER.to_string()),
            (ACTOR_KEY, to_json(self.train_actor.config())),
            (CRITIC_KEY, to_json(self.train_critic.config())),
            (STATE_DIM_KEY, self.state_dim.to_string()),
            (PPO_KEY, to_json(&self.ppo)),
            (VALUE_NORM_KEY, to_json(&self.value_norm)),
            (SEED_KEY, self.seed.to_string()),
        ];
        save_module(&nets, path, meta)
    }

    /// Reads a learner written by [`Learner::save`] (fresh optimiser state).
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
        let mut nets = Networks {
            actor: learner.train_actor,
            critic: learner.train_critic,
        };
        file.apply(&mut nets)?;
        learner.train_actor = nets.actor;
        learner.train_critic = nets.critic;
        learner.actor = learner.train_actor.valid();
        learner.critic = learner.train_critic.valid();
        learner.value_norm = value_norm;
        Ok(learner)
    }
}

/// Samples (or, `greedy`, takes the arg-max) among the valid slots of one
/// row of log-probabilities. Ties go to the lowest slot.
fn choose(log_p: &[f32], mask: &[bool], rng: &mut impl Rng, greedy: bool) -> usize {
    let valid = || (0..log_p.len()).filter(|&a| mask[a]);
    let Some(first) = valid().next() else {
        return 0;
    };
    if greedy {
        return valid().fold(
            first,
            |best, a| if log_p[a] > log_p[best] { a } else { best },
        );
    }
    let total: f64 = valid().map(|a| (log_p[a] as f64).exp()).sum();
    let mut u = rng.random::<f64>() * total;
    let mut last = first;
    for a in valid() {
        let p = (log_p[a] as f64).exp();
        if u < p {
            return a;
        }
        u -= p;
        last = a;
    }
    last
}

/// `(A − mean) / (std + 1e-5)` (population std, as the reference's
/// `nanstd`).
fn normalise_advantages(a: &[f32]) -> Vec<f32> {
    let n = a.len() as f64;
    let mean = a.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = a.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
    let std = var.sqrt();
    a.iter()
        .map(|&x| ((x as f64 - mean) / (std + 1e-5)) as f32)
        .collect()
}

fn states_tensor(states: &[Vec<f32>], dim: usize, device: &Device) -> Tensor<2> {
    let mut flat = Vec::with_capacity(states.len() * dim);
    for (i, s) in states.iter().enumerate() {
        assert_eq!(s.len(), dim, "state {i} has {} values, not {dim}", s.len());
        flat.extend_from_slice(s);
    }
    Tensor::from_data(TensorData::new(flat, [states.len(), dim]), device)
}

/// Scales every gradient of `module` so that their global L2 norm is at
/// most `max_norm` (PyTorch's `clip_grad_norm_`).
fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f32) {
    struct SquaredNorm<'a> {
        grads: &'a GradientsParams,
        total: f64,
    }
    impl ModuleVisitor for SquaredNorm<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.get::<D>(param.id) {
                self.total += g.square().sum().into_scalar::<f32>() as f64;
            }
        }
    }
    struct Scale<'a> {
        grads: &'a mut GradientsParams,
        factor: f32,
        seen: Vec<ParamId>,
    }
    impl ModuleVisitor for Scale<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if self.seen.contains(&param.id) {
                return;
            }
            if let Some(g) = self.grads.remove::<D>(param.id) {
                self.grads.register(param.id, g.mul_scalar(self.factor));
                self.seen.push(param.id);
            }
        }
    }
    let mut norm = SquaredNorm { grads, total: 0.0 };
    module.visit(&mut norm);
    let total = norm.total.sqrt();
    let factor = max_norm as f64 / (total + 1e-6);
    if factor < 1.0 {
        module.visit(&mut Scale {
            grads,
            factor: factor as f32,
            seen: Vec::new(),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_agent::belief::Belief;
    use firmware_agent::map::shipped;
    use firmware_agent::observation::{Observation, ObservationLimits};

    fn close(a: f32, b: f64, tol: f64) -> bool {
        (a as f64 - b).abs() < tol
    }

    #[test]
    fn gae_by_hand() {
        // γ = 0.9, λ = 0.5 (γλ = 0.45); r = [1, 0, 2], V = [0.5, 1.0, 0.2],
        // Δt = [1, 2, 1].
        let (r, v, dt) = ([1.0, 0.0, 2.0], [0.5, 1.0, 0.2], [1.0, 2.0, 1.0]);
        // Episode ends at t = 2 (last value ignored):
        // δ2 = 2 − 0.2 = 1.8                       A2 = 1.8
        // δ1 = 0 + 0.9²·0.2 − 1 = −0.838           A1 = −0.838 + 0.45²·1.8 = −0.4735
        // δ0 = 1 + 0.9·1.0 − 0.5 = 1.4             A0 = 1.4 + 0.45·(−0.4735) = 1.186925
        // R = A + V = [1.686925, 0.5265, 2.0]
        let (a, ret) = gae(&r, &v, &dt, &[false, false, true], 10.0, 0.9, 0.5);
        for (x, y) in a.iter().zip([1.186925, -0.4735, 1.8]) {
            assert!(close(*x, y, 1e-6), "{a:?}");
        }
        for (x, y) in ret.iter().zip([1.686925, 0.5265, 2.0]) {
            assert!(close(*x, y, 1e-6), "{ret:?}");
        }
        // Cut short, bootstrapped from V_T = 10:
        // δ2 = 2 + 0.9·10 − 0.2 = 10.8             A2 = 10.8
        // A1 = −0.838 + 0.2025·10.8 = 1.349;       A0 = 1.4 + 0.45·1.349 = 2.00705
        let (a, _) = gae(&r, &v, &dt, &[false; 3], 10.0, 0.9, 0.5);
        for (x, y) in a.iter().zip([2.00705, 1.349, 10.8]) {
            assert!(close(*x, y, 1e-5), "{a:?}");
        }
        // An episode boundary after t = 1 stops both the value and the trace:
        // A2 = 10.8;  A1 = δ1 = 0 − 1 = −1;  A0 = 1.4 + 0.45·(−1) = 0.95
        let (a, _) = gae(&r, &v, &dt, &[false, true, false], 10.0, 0.9, 0.5);
        for (x, y) in a.iter().zip([0.95, -1.0, 10.8]) {
            assert!(close(*x, y, 1e-5), "{a:?}");
        }
        let (a, r) = gae(&[], &[], &[], &[], 1.0, 0.9, 0.5);
        assert!(a.is_empty() && r.is_empty());
    }

    #[test]
    fn per_second_rates_compound_to_the_per_step_rate() {
        let g = per_second(0.99, REFERENCE_STEP_S);
        assert!((g.powf(REFERENCE_STEP_S) - 0.99).abs() < 1e-12);
        assert!((PpoConfig::paper().gamma_per_s - 0.997392).abs() < 1e-6);
    }

    #[test]
    fn value_norm_by_hand() {
        let mut vn = ValueNorm::new();
        // Before any update: mean 0, variance at the floor 0.01 (σ = 0.1).
        assert!(close(vn.denormalize(1.0), 0.1, 1e-7));
        // One batch [1, 2, 3]: the debiased mean is 2, the mean square 14/3,
        // the variance 14/3 − 4 = 2/3.
        vn.update(&[1.0, 2.0, 3.0]);
        let (m, v) = vn.mean_var();
        assert!(
            (m - 2.0).abs() < 1e-9 && (v - 2.0 / 3.0).abs() < 1e-9,
            "{m} {v}"
        );
        assert!(close(vn.normalize(2.0), 0.0, 1e-6));
        assert!(close(vn.normalize(3.0), 1.5f64.sqrt(), 1e-6));
        for x in [-4.0f32, 0.5, 7.0] {
            assert!(close(vn.denormalize(vn.normalize(x)), x as f64, 1e-5));
        }
        // A second batch [5, 5]: weights (1 − β)β and (1 − β), debiased by
        // their sum, so the mean is ≈ (2β + 5)/(1 + β) → 3.5 (β ≈ 1).
        vn.update(&[5.0, 5.0, f32::NAN]);
        let (m, _) = vn.mean_var();
        assert!((m - 3.5).abs() < 1e-4, "{m}");
        // A constant target: the variance is floored.
        let mut c = ValueNorm::new();
        c.update(&[4.0; 8]);
        assert!((c.mean_var().1 - 1e-2).abs() < 1e-9);
    }

    fn dev() -> Device {
        Device::flex()
    }

    fn t1(v: &[f32]) -> Tensor<1> {
        Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), &dev())
    }

    fn scalar(t: Tensor<1>) -> f64 {
        t.into_scalar::<f32>() as f64
    }

    #[test]
    fn clipped_surrogate_and_entropy_by_hand() {
        // ρ = [0.55/0.5, 0.3/0.5, 0.5/0.25] = [1.1, 0.6, 2.0], A = [1, −1, 2],
        // ε = 0.2:
        //   min(1.1·1, 1.1·1)       = 1.1
        //   min(0.6·−1, 0.8·−1)     = −0.8   (clipped)
        //   min(2.0·2, 1.2·2)       = 2.4    (clipped)
        // loss = −(1.1 − 0.8 + 2.4)/3 = −0.9
        let old = t1(&[0.5f32.ln(), 0.5f32.ln(), 0.25f32.ln()]);
        let new = t1(&[0.55f32.ln(), 0.3f32.ln(), 0.5f32.ln()]);
        let adv = t1(&[1.0, -1.0, 2.0]);
        let s = scalar(clipped_surrogate(new, old, adv, 0.2));
        assert!((s + 0.9).abs() < 1e-6, "{s}");
        // Entropy of [0.5, 0.25, 0.25] with 12 masked slots: 1.5·ln 2.
        let mut logits = vec![super::super::model::MASKED_LOGIT; MAX_DEGREE];
        logits[..3].copy_from_slice(&[0.5f32.ln(), 0.25f32.ln(), 0.25f32.ln()]);
        let lp = log_softmax(
            Tensor::<2>::from_data(TensorData::new(logits, [1, MAX_DEGREE]), &dev()),
            1,
        );
        let h = entropy(lp.clone()).mean();
        let want = 1.5 * 2f64.ln();
        assert!((scalar(h.clone()) - want).abs() < 1e-6);
        // Actor loss = −0.9 − 0.01 · 1.5 ln 2.
        let total = scalar(actor_loss(t1(&[-0.9]), h, 0.01));
        assert!((total - (-0.9 - 0.01 * want)).abs() < 1e-6, "{total}");
        // The log-prob of the chosen slot, and of a masked one (finite).
        let picked = action_log_probs(lp, Tensor::<1, Int>::from_data([1i64], &dev()));
        assert!((scalar(picked) - 0.25f64.ln()).abs() < 1e-6);
    }

    #[test]
    fn clipped_huber_value_loss_by_hand() {
        // δ = 1, clip 0.2; V_old = [0, 1, 0], V = [0.5, 1.1, −0.1], R = [2, 1, 0].
        //   s1: clipped V = 0.2; errors 1.5 (orig), 1.8 (clipped);
        //       Huber 1.5 → 1·(1.5 − 0.5) = 1.0, 1.8 → 1.3; max 1.3
        //   s2: clipped V = 1.1 (within); error −0.1 → 0.005
        //   s3: clipped V = −0.1 (within); error 0.1 → 0.005
        // clipped loss = (1.3 + 0.005 + 0.005)/3 = 0.436667
        // plain loss   = (1.0 + 0.005 + 0.005)/3 = 0.336667
        let (v, old, r) = (
            t1(&[0.5, 1.1, -0.1]),
            t1(&[0.0, 1.0, 0.0]),
            t1(&[2.0, 1.0, 0.0]),
        );
        let c = scalar(value_loss(
            v.clone(),
            old.clone(),
            r.clone(),
            0.2,
            1.0,
            true,
        ));
        assert!((c - 1.31 / 3.0).abs() < 1e-6, "{c}");
        let p = scalar(value_loss(v, old, r, 0.2, 1.0, false));
        assert!((p - 1.01 / 3.0).abs() < 1e-6, "{p}");
        // Huber: quadratic inside, linear outside, continuous at δ.
        let h = huber(t1(&[0.0, 0.5, -1.0, 3.0]), 1.0)
            .try_into_vec_as::<f32>()
            .unwrap();
        assert_eq!(h, vec![0.0, 0.125, 0.5, 2.5]);
    }

    #[test]
    fn global_norm_clipping() {
        let dev = Device::flex().autodiff();
        let critic = Critic::seeded(&CriticConfig::lean(), 8, 3, &dev);
        let x = Tensor::<2>::ones([4, 8], &dev);
        let loss = critic.values(x).sum().mul_scalar(1000.0);
        let mut grads = loss.backward();
        let mut g = GradientsParams::from_module(&mut grads, &critic);
        let norm = |g: &GradientsParams| {
            let mut n = 0.0;
            struct V<'a>(&'a GradientsParams, &'a mut f64);
            impl ModuleVisitor for V<'_> {
                fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                    if let Some(t) = self.0.get::<D>(p.id) {
                        *self.1 += t.square().sum().into_scalar::<f32>() as f64;
                    }
                }
            }
            critic.visit(&mut V(g, &mut n));
            n.sqrt()
        };
        assert!(norm(&g) > 20.0);
        clip_global_norm(&critic, &mut g, 10.0);
        assert!((norm(&g) - 10.0).abs() < 1e-3, "{}", norm(&g));
        clip_global_norm(&critic, &mut g, 100.0); // under the limit: unchanged
        assert!((norm(&g) - 10.0).abs() < 1e-3);
    }

    /// A few Cumberland decisions, as an environment would record them.
    fn transitions(state_dim: usize, count: usize, seed: u64) -> Vec<Vec<Transition>> {
        let m = shipped("cumberland").unwrap();
        let n = m.node_count();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut belief = Belief::new(n);
        for u in 0..n {
            belief.record_visit(u as u16, rng.random_range(0.0..50.0));
        }
        let mut o = Observation::new(ObservationLimits::default());
        let observable = vec![true; n];
        let mut trajs = vec![Vec::new(), Vec::new()];
        // Cumberland has many dead ends; decide where there is a choice.
        let junctions: Vec<u16> = (0..n as u16)
            .filter(|&u| m.neighbours(u).len() >= 3)
            .collect();
        for k in 0..count {
            let node = junctions[rng.random_range(0..junctions.len())];
            o.build(&m, &belief, 60.0 + k as f64, node, &observable, &[])
                .unwrap();
            let mut obs = ObsBatch::new();
            obs.push(&o);
            let valid = o.action_count();
            trajs[k % 2].push(Transition {
                obs,
                state: (0..state_dim)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect(),
                action: rng.random_range(0..valid),
                log_prob: -(valid as f32).ln(),
                value: rng.random_range(-0.5..0.5),
                reward: rng.random_range(0.0..2.0),
                dt: rng.random_range(5.0..20.0),
                done: false,
            });
        }
        // The first agent's episode ends; the second is cut short.
        trajs[0].last_mut().unwrap().done = true;
        trajs
    }

    fn smoke(preset: Preset, ppo: PpoConfig) {
        let state_dim = 24;
        let mut learner = Learner::with_configs(
            ActorConfig::preset(preset),
            CriticConfig::preset(preset),
            ppo,
            state_dim,
            7,
        )
        .unwrap();
        let data = transitions(state_dim, 6, 1);
        let probe = &data[0][0];
        let states = vec![probe.state.clone()];
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let before_act = learner.act(&probe.obs, &mut rng, true);
        let before_logits = learner
            .actor()
            .logits(&probe.obs, &Device::flex())
            .try_into_vec_as::<f32>()
            .unwrap();
        let before_v = learner.values(&states);
        let stats = learner.update(&data);
        assert_eq!(
            stats.samples, 5,
            "one cut-short transition is only a bootstrap"
        );
        assert!(stats.steps >= 1);
        for x in [
            stats.policy_loss,
            stats.value_loss,
            stats.entropy,
            stats.approx_kl,
            stats.clip_fraction,
        ] {
            assert!(x.is_finite(), "{stats:?}");
        }
        assert!(stats.entropy > 0.0);
        let after_logits = learner
            .actor()
            .logits(&probe.obs, &Device::flex())
            .try_into_vec_as::<f32>()
            .unwrap();
        assert_ne!(before_logits, after_logits, "the actor did not move");
        assert_ne!(before_v, learner.values(&states), "the critic did not move");
        assert_eq!(
            learner.act(&probe.obs, &mut rng, true).len(),
            before_act.len()
        );
    }

    #[test]
    fn one_update_moves_the_lean_networks() {
        smoke(Preset::Lean, PpoConfig::lean());
    }

    #[test]
    fn one_update_moves_the_paper_networks() {
        smoke(
            Preset::Paper,
            PpoConfig {
                epochs: 1,
                ..PpoConfig::paper()
            },
        );
    }

    #[test]
    fn sampling_respects_the_mask_and_is_reproducible() {
        let learner = Learner::new(Preset::Lean, 4, 3);
        let data = transitions(4, 4, 2);
        let mut batch = ObsBatch::new();
        for t in data.iter().flatten() {
            batch.extend(&t.obs);
        }
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..50)
                .flat_map(|_| learner.act(&batch, &mut rng, false))
                .collect::<Vec<_>>()
        };
        let a = draw(5);
        assert_eq!(a, draw(5));
        assert_ne!(a, draw(6));
        let mut counts = vec![[0usize; MAX_DEGREE]; batch.graphs];
        for (k, &(action, lp)) in a.iter().enumerate() {
            let g = k % batch.graphs;
            assert!(
                batch.action_mask[g * MAX_DEGREE + action],
                "masked slot {action} drawn"
            );
            assert!(lp.is_finite() && lp <= 0.0);
            counts[g][action] += 1;
        }
        // The initial policy is near uniform: every valid slot shows up.
        for (g, c) in counts.iter().enumerate() {
            for (a, &n) in c.iter().enumerate() {
                if batch.action_mask[g * MAX_DEGREE + a] {
                    assert!(n > 0, "graph {g} slot {a} never drawn");
                }
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let greedy = learner.act(&batch, &mut rng, true);
        let lp = log_softmax(learner.actor().logits(&batch, &Device::flex()), 1)
            .try_into_vec_as::<f32>()
            .unwrap();
        for (g, &(a, p)) in greedy.iter().enumerate() {
            let row = &lp[g * MAX_DEGREE..(g + 1) * MAX_DEGREE];
            assert_eq!(p, row[a]);
            assert!(row.iter().all(|&x| x <= p));
        }
        assert!(learner.act(&ObsBatch::new(), &mut rng, false).is_empty());
    }

    /// The whole loop on a contextual bandit: at a junction of Cumberland,
    /// slot 1 pays 1 and the others 0. A few updates must make it the
    /// likely choice (a sign error anywhere in the losses, the advantages or
    /// the optimiser step would push it the other way).
    #[test]
    fn learns_a_bandit() {
        let mut learner = Learner::with_configs(
            ActorConfig::lean(),
            CriticConfig::lean(),
            PpoConfig {
                actor_lr: 1e-3,
                ..PpoConfig::lean()
            },
            4,
            5,
        )
        .unwrap();
        let obs = transitions(4, 1, 9)[0][0].obs.clone();
        let valid = obs.action_mask.iter().filter(|&&m| m).count();
        assert!(valid >= 3);
        let state = vec![0.5f32; 4];
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let p_target = |l: &Learner| {
            let lp = log_softmax(l.actor().logits(&obs, &Device::flex()), 1)
                .try_into_vec_as::<f32>()
                .unwrap();
            lp[1].exp()
        };
        let start = p_target(&learner);
        assert!(start < 0.5, "{start}");
        for _ in 0..15 {
            let value = learner.values(std::slice::from_ref(&state))[0];
            let trajectories: Vec<Vec<Transition>> = (0..32)
                .map(|_| {
                    let (action, log_prob) = learner.act(&obs, &mut rng, false)[0];
                    vec![Transition {
                        obs: obs.clone(),
                        state: state.clone(),
                        action,
                        log_prob,
                        value,
                        reward: if action == 1 { 1.0 } else { 0.0 },
                        dt: 10.0,
                        done: true,
                    }]
                })
                .collect();
            learner.update(&trajectories);
        }
        let end = p_target(&learner);
        assert!(end > 0.9, "p(slot 1) went from {start} to {end}");
        // The critic learned the mean reward, ≈ p(slot 1) by now.
        let v = learner.values(std::slice::from_ref(&state))[0];
        assert!(v > 0.5 && v < 1.2, "value {v}");
    }

    #[test]
    fn choose_edge_cases() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let lp = [-1.0f32, -0.5, -2.0];
        assert_eq!(choose(&lp, &[false; 3], &mut rng, false), 0);
        assert_eq!(choose(&lp, &[true, false, true], &mut rng, true), 0);
        assert_eq!(choose(&lp, &[true; 3], &mut rng, true), 1);
        for _ in 0..20 {
            assert_eq!(choose(&lp, &[false, false, true], &mut rng, false), 2);
        }
    }

    #[test]
    fn learner_save_load_round_trip() {
        let dir = std::env::temp_dir().join(format!("magec-learner-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut learner = Learner::new(Preset::Lean, 10, 11);
        let data = transitions(10, 4, 3);
        learner.update(&data);
        let path = dir.join("checkpoint.safetensors");
        learner.save(&path).unwrap();
        let mut back = Learner::load(&path).unwrap();
        assert_eq!(back.value_norm(), learner.value_norm());
        assert_eq!(back.ppo(), learner.ppo());
        let probe = &data[0][0];
        let logits = |l: &Learner| {
            l.actor()
                .logits(&probe.obs, &Device::flex())
                .try_into_vec_as::<f32>()
                .unwrap()
        };
        assert_eq!(logits(&learner), logits(&back));
        let states = vec![probe.state.clone()];
        assert_eq!(learner.values(&states), back.values(&states));
        // The actor alone can be read from the learner's checkpoint.
        let actor = Actor::load(&path, &Device::flex()).unwrap();
        assert_eq!(
            actor
                .logits(&probe.obs, &Device::flex())
                .try_into_vec_as::<f32>()
                .unwrap(),
            logits(&learner)
        );
        // A loaded learner still trains.
        let before = logits(&back);
        back.update(&data);
        assert_ne!(before, logits(&back));
        // Not a learner file.
        let apath = dir.join("actor.safetensors");
        actor.save(&apath).unwrap();
        assert!(Learner::load(&apath).is_err());
        std::fs::write(&apath, b"garbage").unwrap();
        assert!(Learner::load(&apath).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn bad_configurations_are_refused() {
        let bad = PpoConfig {
            gamma_per_s: 1.5,
            ..PpoConfig::lean()
        };
        assert!(
            Learner::with_configs(ActorConfig::lean(), CriticConfig::lean(), bad, 4, 0).is_err()
        );
        let bad = PpoConfig {
            epochs: 0,
            ..PpoConfig::lean()
        };
        assert!(bad.validate().is_err());
        assert!(
            Learner::with_configs(
                ActorConfig::lean(),
                CriticConfig::lean(),
                PpoConfig::lean(),
                0,
                0
            )
            .is_err()
        );
        let zero = ActorConfig {
            layers: 0,
            ..ActorConfig::lean()
        };
        assert!(
            Learner::with_configs(zero, CriticConfig::lean(), PpoConfig::lean(), 4, 0).is_err()
        );
        // Nothing to learn from: nothing changes.
        let mut l = Learner::new(Preset::Lean, 4, 0);
        assert_eq!(l.update(&[]), UpdateStats::default());
        assert_eq!(l.update(&[Vec::new()]), UpdateStats::default());
    }
}
