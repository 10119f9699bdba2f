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
//! - Checkpoints keep both optimisers' Adam moments and the update count
//!   ([`Learner::save`], [`Learner::resume`]), so a run stopped and resumed
//!   gives bit-identical weights to one that never stopped.
//!
//! # Modules
//!
//! - [`advantage`]: GAE with variable time steps, the value normaliser,
//!   explained variance (host arithmetic);
//! - [`loss`]: the clipped surrogate, entropy, the Huber value loss, global
//!   gradient-norm clipping (tensors);
//! - [`ppo`]: the hyperparameters;
//! - [`learner`]: the networks in training, their optimisers, checkpoints,
//!   and the frozen [`Snapshot`] everything else acts with.

pub mod advantage;
pub mod learner;
pub mod loss;
pub mod ppo;

pub use advantage::{ValueNorm, explained_variance, gae};
pub use learner::{Learner, LearnerError, Snapshot, UpdateStats, optimiser_path};
pub use ppo::PpoConfig;

use crate::batch::ObsBatch;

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
    /// [`Snapshot::values`] returns it).
    pub value: f32,
    /// Everything earned from this decision to the next.
    pub reward: f32,
    /// Seconds from this decision to the agent's next one.
    pub dt: f32,
    /// The agent's episode ended with this transition: no bootstrapping.
    pub done: bool,
}
