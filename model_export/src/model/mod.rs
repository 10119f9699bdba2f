//! MAGEC's networks in burn: the graph-network actor and the MLP critic.
//!
//! # Actor
//!
//! Input: an [`ObsBatch`] (graphs laid side by side as one disconnected
//! graph; contract in `firmware_agent::observation`). Output: one logit per
//! action slot, `[graphs, MAX_DEGREE]`.
//!
//! 1. **Message passing**, `layers` times (GraphSAGE with edge features, sum
//!    aggregation as the reference's `aggr="add"`):
//!    `h'_i = ReLU(W_r·h_i + b + Σ_{e: s→i} W_l·[h_s ‖ f_e])`.
//!    `W_l` is stored as two blocks, `W_node` (acting on `h_s`) and `W_edge`
//!    (acting on the edge features `f_e`), so the node projection runs over
//!    the `N` rows once and only an `E × H` gather and a cheap `E × 2 · 2 × H`
//!    product run per edge; the messages are added row by row onto the root
//!    term at their target rows (`select_assign` with `Add`; the exported
//!    graph gathers them by a table of each row's incoming edges and sums
//!    over its slots instead, see `export`). Mathematically this is exactly `lin_l(Σ concat) +
//!    lin_r(h)`.
//!    *Reference quirk (§7.3) not reproduced:* the reference overwrote the
//!    last two channels of the hidden state with the edge features in layers
//!    2–10; here they are concatenated, so no hidden channel is lost.
//! 2. **Jumping knowledge** ("cat"): the outputs of all layers are
//!    concatenated and projected to `hidden` by a Linear, no activation. It is
//!    row-wise, so it runs only on the rows the scorer needs (same result,
//!    `graphs × 15` rows instead of all `N`).
//! 3. **Neighbour scorer**: the rows of the action targets (`action_rows`)
//!    are gathered and an MLP gives one score per slot; padding slots are set
//!    to 0. *Reference quirk (§7.5) fixed:* the reference put a ReLU on the
//!    score, which zeroes the gradient of every negative score (a dead slot
//!    never recovers); here the score is linear.
//! 4. **Selector**: an MLP with LayerNorm over the 15 scores (as the
//!    reference's `mlp0`: `mlp_layers + 1` blocks of Linear → ReLU →
//!    LayerNorm), then the action head Linear → 15 logits, its weights
//!    initialised orthogonally with gain 0.01 (the reference's action gain),
//!    so the initial policy is close to uniform. Masked slots get
//!    [`MASKED_LOGIT`], a finite value: `exp` underflows to exactly 0 (zero
//!    probability) while softmax, log-softmax and the entropy stay finite
//!    (no `-inf · 0`).
//!
//! **No dropout.** The reference's dropout (0.5) was active during the PPO
//! update but not during the rollouts (§7.4), so the old and new
//! log-probabilities came from different networks and the ratio was noisy
//! even at the first epoch. Without it the first-epoch ratio is exactly 1.
//!
//! # Critic
//!
//! MLP on the flat global state: LayerNorm on the input (the reference's
//! `use_feature_normalization`), `layers` blocks of Linear → ReLU →
//! LayerNorm, Linear → 1 (the reference's `MLPBase` with `layer_N = 1`).
//! Its output lives in the value normaliser's space (see `mappo`).
//!
//! # Initialisation and determinism
//!
//! Weights are drawn on the host from a `ChaCha8Rng` seeded by the caller,
//! not from burn's backend RNG: the flex backend's seed is one global
//! (`Device::seed` sets a process-wide static), so two models built in
//! parallel threads (tests) would race for it. The same seed gives the same
//! weights bit for bit. Like the reference: MLP layers orthogonal with gain
//! √2 (ReLU), biases 0; the graph layers and the JK projection PyTorch's
//! default (uniform ±1/√fan_in, weights and biases). *Reference quirk (§7.12)
//! not reproduced:* its deep-copied MLP hidden layers started identical;
//! here every layer is drawn independently.
//!
//! # Checkpoints
//!
//! safetensors (burn-store), with the configuration as JSON in the file's
//! metadata (`magec.*` keys), so a file is self-describing: `Actor::load`
//! rebuilds the network from the file alone. Loading checks the header
//! itself before burn sees it (sizes, dtypes, the configuration's ranges),
//! so a corrupt or foreign file is an error, never a panic or a huge
//! allocation.
//!
//! Modules: `config` (sizes and presets), `nets` (the networks and their
//! cost), `checkpoint` (the files), `error` (their error types).

mod checkpoint;
mod config;
mod error;
mod nets;
#[cfg(test)]
mod tests;

pub(crate) use self::checkpoint::{
    ACTOR_KEY, CRITIC_KEY, Checkpoint, KIND_KEY, KIND_LEARNER, STATE_DIM_KEY, read_file,
    save_module, to_json,
};
pub use self::config::{ActorConfig, CriticConfig, DEFAULT_SEED, LAYER_NORM_EPSILON, Preset};
pub use self::error::{BatchError, CheckpointError};
pub(crate) use self::nets::Networks;
pub use self::nets::{
    Actor, ActorInput, Critic, MASKED_LOGIT, NormBlock, SageLayer, actor_forward_flops,
    critic_forward_flops, parameter_count, validate_batch,
};
