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
//!    graph sums them with the target incidence matrix instead, see
//!    `export`). Mathematically this is exactly `lin_l(Σ concat) +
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

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::module::{Module, Param};
use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::activation::relu;
use burn::tensor::{Bool, DType, Device, IndexingUpdateOp, Int, Tensor, TensorData};
use firmware_agent::map::MAX_DEGREE;
use firmware_agent::observation::{EDGE_FEATURES, NODE_FEATURES, OBSERVATION_VERSION};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::batch::ObsBatch;

/// Logit of a masked action slot. Finite on purpose: with `-inf` the entropy
/// term `p · log p` would be `0 · -inf = NaN`. `exp(-1e9 - max)` is exactly 0
/// in f32, so a masked slot has probability 0.
pub const MASKED_LOGIT: f32 = -1e9;

/// LayerNorm's ε (burn's default, written here so the exporter uses the same).
pub const LAYER_NORM_EPSILON: f64 = 1e-5;

/// Seed used by the constructors that take none.
pub const DEFAULT_SEED: u64 = 0;

/// Upper bounds accepted from a checkpoint's configuration: generous for any
/// real model, small enough that a corrupt file cannot ask for terabytes.
const MAX_LAYERS: usize = 64;
const MAX_WIDTH: usize = 8192;
const MAX_STATE_DIM: usize = 1 << 20;
/// Largest safetensors header read (the JSON table of contents).
const MAX_HEADER_BYTES: u64 = 16 << 20;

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

fn check_range(what: &str, value: usize, max: usize) -> Result<(), CheckpointError> {
    if (1..=max).contains(&value) {
        Ok(())
    } else {
        Err(CheckpointError::Config(format!(
            "{what} = {value} is outside 1..={max}"
        )))
    }
}

/// Why a batch cannot go through the actor.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BatchError {
    #[error("the batch holds no graph")]
    Empty,
    #[error("{what} has {found} values, {expected} expected")]
    Length {
        what: &'static str,
        found: usize,
        expected: usize,
    },
    #[error("{what}[{at}] = {index} is not a row of the batch (0..{nodes})")]
    Index {
        what: &'static str,
        at: usize,
        index: i64,
        nodes: usize,
    },
    #[error("{what}[{at}] is not finite")]
    NotFinite { what: &'static str, at: usize },
}

/// Why a checkpoint cannot be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a usable checkpoint: {problem}")]
    Format { path: PathBuf, problem: String },
    #[error("bad configuration: {0}")]
    Config(String),
    #[error("{path}: {problem}")]
    Store { path: PathBuf, problem: String },
}

// ---------------------------------------------------------------------------
// Host-side initialisation.

/// Draws initial weights on the host from a seeded stream (see the module
/// documentation for why not burn's RNG).
pub(crate) struct Init {
    rng: ChaCha8Rng,
}

impl Init {
    pub(crate) fn new(seed: u64) -> Init {
        Init {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    fn uniform(&mut self, n: usize, bound: f64) -> Vec<f64> {
        (0..n)
            .map(|_| self.rng.random_range(-bound..=bound))
            .collect()
    }

    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let u1: f64 = 1.0 - self.rng.random::<f64>(); // (0, 1]
        let u2: f64 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// A `d_in × d_out` (row-major) matrix with orthonormal columns (when
    /// `d_in ≥ d_out`) or rows, times `gain`: `torch.nn.init.orthogonal_`
    /// (QR of a Gaussian matrix, here by modified Gram–Schmidt, whose `R`
    /// diagonal is positive, so no sign fix is needed).
    fn orthogonal(&mut self, d_in: usize, d_out: usize, gain: f64) -> Vec<f64> {
        let (rows, cols) = (d_in.max(d_out), d_in.min(d_out));
        let mut q: Vec<Vec<f64>> = Vec::with_capacity(cols);
        while q.len() < cols {
            let mut v: Vec<f64> = (0..rows).map(|_| self.normal()).collect();
            // Modified Gram–Schmidt: orthogonal to within ~1e-13 here, far
            // below what an initialisation needs.
            for u in &q {
                let dot: f64 = u.iter().zip(&v).map(|(a, b)| a * b).sum();
                for (x, a) in v.iter_mut().zip(u) {
                    *x -= dot * a;
                }
            }
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm < 1e-6 {
                continue; // (numerically) dependent: draw again
            }
            v.iter_mut().for_each(|x| *x /= norm);
            q.push(v);
        }
        let mut w = vec![0.0; d_in * d_out];
        for (j, u) in q.iter().enumerate() {
            for (i, &x) in u.iter().enumerate() {
                if d_in >= d_out {
                    w[i * d_out + j] = gain * x; // column j
                } else {
                    w[j * d_out + i] = gain * x; // row j
                }
            }
        }
        w
    }
}

/// A float parameter from host values, in `dtype`.
fn param<const D: usize>(
    values: Vec<f64>,
    shape: [usize; D],
    dtype: DType,
    device: &Device,
) -> Param<Tensor<D>> {
    let data = match dtype {
        DType::F64 => TensorData::new(values, shape),
        _ => TensorData::new(values.into_iter().map(|x| x as f32).collect(), shape),
    };
    Param::from_tensor(Tensor::from_data(data, (device, dtype)))
}

fn linear_from(
    w: Vec<f64>,
    b: Option<Vec<f64>>,
    d_in: usize,
    d_out: usize,
    dtype: DType,
    device: &Device,
) -> Linear {
    Linear {
        weight: param(w, [d_in, d_out], dtype, device),
        bias: b.map(|b| param(b, [d_out], dtype, device)),
    }
}

/// PyTorch's default Linear initialisation: uniform ±1/√fan_in.
fn linear_default(
    init: &mut Init,
    d_in: usize,
    d_out: usize,
    fan_in: usize,
    bias: bool,
    device: &Device,
) -> Linear {
    let bound = 1.0 / (fan_in as f64).sqrt();
    let w = init.uniform(d_in * d_out, bound);
    let b = bias.then(|| init.uniform(d_out, bound));
    linear_from(w, b, d_in, d_out, DType::F32, device)
}

/// Orthogonal weights with `gain`, zero bias (the reference's MLP init).
fn linear_orthogonal(
    init: &mut Init,
    d_in: usize,
    d_out: usize,
    gain: f64,
    device: &Device,
) -> Linear {
    let w = init.orthogonal(d_in, d_out, gain);
    linear_from(w, Some(vec![0.0; d_out]), d_in, d_out, DType::F32, device)
}

// ---------------------------------------------------------------------------
// Layers.

/// One GraphSAGE layer with edge features and sum aggregation.
#[derive(Module, Debug)]
pub struct SageLayer {
    /// `W_node`: the node block of `W_l`, no bias.
    pub lin_node: Linear,
    /// `W_edge`: the edge-feature block of `W_l`, no bias.
    pub lin_edge: Linear,
    /// `W_r` and the layer's bias.
    pub lin_root: Linear,
}

impl SageLayer {
    fn new(init: &mut Init, d_in: usize, d_out: usize, device: &Device) -> SageLayer {
        // PyG: lin_l over the message (d_in + edge channels), with bias; lin_r
        // over the node, without. The bias moves to the root term here.
        let fan_l = d_in + EDGE_FEATURES;
        SageLayer {
            lin_node: linear_default(init, d_in, d_out, fan_l, false, device),
            lin_edge: linear_default(init, EDGE_FEATURES, d_out, fan_l, false, device),
            lin_root: linear_default(init, d_in, d_out, d_in, true, device),
        }
    }

    /// `h` `[N, d_in]`, `edge_features` `[E, 2]`, `source`/`target` `[E]`
    /// (rows of `h`) → `[N, d_out]`.
    pub fn forward(
        &self,
        h: Tensor<2>,
        edge_features: Tensor<2>,
        source: Tensor<1, Int>,
        target: Tensor<1, Int>,
    ) -> Tensor<2> {
        let root = self.lin_root.forward(h.clone());
        let [edges] = source.dims();
        if edges == 0 {
            return relu(root);
        }
        let messages =
            self.lin_node.forward(h).select(0, source) + self.lin_edge.forward(edge_features);
        // Rows added by their target row (`select_assign`, a 1-D index),
        // not a `scatter` with the index expanded to every element: the
        // same sum, without materialising and reading an `E × width` index
        // tensor in the forward and backward passes (a fifth of an update's
        // time in the profile).
        relu(root.select_assign(0, target, messages, IndexingUpdateOp::Add))
    }
}

/// Linear → ReLU → LayerNorm.
#[derive(Module, Debug)]
pub struct NormBlock {
    pub linear: Linear,
    pub norm: LayerNorm,
}

impl NormBlock {
    fn new(init: &mut Init, d_in: usize, d_out: usize, device: &Device) -> NormBlock {
        NormBlock {
            linear: linear_orthogonal(init, d_in, d_out, std::f64::consts::SQRT_2, device),
            norm: LayerNormConfig::new(d_out)
                .with_epsilon(LAYER_NORM_EPSILON)
                .init(device),
        }
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.norm.forward(relu(self.linear.forward(x)))
    }
}

// ---------------------------------------------------------------------------
// Actor.

/// The actor's input as tensors (what [`Actor::forward`] takes; an ONNX
/// export traces this function).
#[derive(Clone, Debug)]
pub struct ActorInput {
    /// `[nodes, NODE_FEATURES]`.
    pub node_features: Tensor<2>,
    /// `[edges, EDGE_FEATURES]`.
    pub edge_features: Tensor<2>,
    /// `[edges]`, rows of the batch.
    pub edge_source: Tensor<1, Int>,
    /// `[edges]`, rows of the batch.
    pub edge_target: Tensor<1, Int>,
    /// `[graphs · MAX_DEGREE]`, rows of the batch.
    pub action_rows: Tensor<1, Int>,
    /// `[graphs, MAX_DEGREE]`.
    pub action_mask: Tensor<2, Bool>,
}

impl ActorInput {
    /// Checks the batch (lengths, indices in range, finite features) and
    /// uploads it. Out-of-range indices are refused here because backends do
    /// not all bound-check gathers and scatters.
    pub fn from_batch(batch: &ObsBatch, device: &Device) -> Result<ActorInput, BatchError> {
        validate_batch(batch)?;
        let edges = batch.edges();
        let ints =
            |v: &[i64]| Tensor::<1, Int>::from_data(TensorData::new(v.to_vec(), [v.len()]), device);
        Ok(ActorInput {
            node_features: Tensor::from_data(
                TensorData::new(batch.node_features.clone(), [batch.nodes, NODE_FEATURES]),
                device,
            ),
            edge_features: Tensor::from_data(
                TensorData::new(batch.edge_features.clone(), [edges, EDGE_FEATURES]),
                device,
            ),
            edge_source: ints(&batch.edge_source),
            edge_target: ints(&batch.edge_target),
            action_rows: ints(&batch.action_rows),
            action_mask: Tensor::from_data(
                TensorData::new(batch.action_mask.clone(), [batch.graphs, MAX_DEGREE]),
                device,
            ),
        })
    }
}

/// Checks that `batch` is internally consistent.
pub fn validate_batch(batch: &ObsBatch) -> Result<(), BatchError> {
    if batch.graphs == 0 || batch.nodes == 0 {
        return Err(BatchError::Empty);
    }
    let length = |what, found, expected| {
        if found == expected {
            Ok(())
        } else {
            Err(BatchError::Length {
                what,
                found,
                expected,
            })
        }
    };
    let edges = batch.edge_source.len();
    length(
        "node_features",
        batch.node_features.len(),
        batch.nodes * NODE_FEATURES,
    )?;
    length("edge_target", batch.edge_target.len(), edges)?;
    length(
        "edge_features",
        batch.edge_features.len(),
        edges * EDGE_FEATURES,
    )?;
    length(
        "action_rows",
        batch.action_rows.len(),
        batch.graphs * MAX_DEGREE,
    )?;
    length(
        "action_mask",
        batch.action_mask.len(),
        batch.graphs * MAX_DEGREE,
    )?;
    for (what, v) in [
        ("edge_source", &batch.edge_source),
        ("edge_target", &batch.edge_target),
        ("action_rows", &batch.action_rows),
    ] {
        if let Some((at, &index)) = v
            .iter()
            .enumerate()
            .find(|&(_, &i)| i < 0 || i as usize >= batch.nodes)
        {
            return Err(BatchError::Index {
                what,
                at,
                index,
                nodes: batch.nodes,
            });
        }
    }
    for (what, v) in [
        ("node_features", &batch.node_features),
        ("edge_features", &batch.edge_features),
    ] {
        if let Some(at) = v.iter().position(|x| !x.is_finite()) {
            return Err(BatchError::NotFinite { what, at });
        }
    }
    Ok(())
}

/// The MAGEC actor (see the module documentation).
#[derive(Module, Debug)]
pub struct Actor {
    pub layers: Vec<SageLayer>,
    /// Jumping-knowledge projection, `layers · hidden → hidden`.
    pub jk: Linear,
    /// Scorer hidden layers (Linear → ReLU).
    pub scorer: Vec<Linear>,
    /// Scorer output, `mlp_hidden → 1`, no activation.
    pub scorer_out: Linear,
    /// Selector blocks (Linear → ReLU → LayerNorm).
    pub selector: Vec<NormBlock>,
    /// Action head, `mlp_hidden → MAX_DEGREE`.
    pub head: Linear,
    #[module(skip)]
    config: ActorConfig,
}

impl Actor {
    /// A fresh actor with [`DEFAULT_SEED`].
    ///
    /// # Panics
    /// If `config` fails [`ActorConfig::validate`] (a programming error:
    /// configurations from files are validated when read).
    pub fn new(config: &ActorConfig, device: &Device) -> Actor {
        Actor::seeded(config, DEFAULT_SEED, device)
    }

    /// A fresh actor; the same seed gives the same weights.
    pub fn seeded(config: &ActorConfig, seed: u64, device: &Device) -> Actor {
        if let Err(e) = config.validate() {
            panic!("{e}");
        }
        let mut init = Init::new(seed);
        let (h, m) = (config.hidden, config.mlp_hidden);
        let layers = (0..config.layers)
            .map(|l| SageLayer::new(&mut init, if l == 0 { NODE_FEATURES } else { h }, h, device))
            .collect();
        let jk_in = config.layers * h;
        let jk = linear_default(&mut init, jk_in, h, jk_in, true, device);
        let relu_gain = std::f64::consts::SQRT_2;
        let scorer = (0..config.mlp_layers)
            .map(|l| linear_orthogonal(&mut init, if l == 0 { h } else { m }, m, relu_gain, device))
            .collect();
        let scorer_out = linear_orthogonal(&mut init, m, 1, 1.0, device);
        let selector = (0..=config.mlp_layers)
            .map(|l| NormBlock::new(&mut init, if l == 0 { MAX_DEGREE } else { m }, m, device))
            .collect();
        let head = linear_orthogonal(&mut init, m, MAX_DEGREE, 0.01, device);
        Actor {
            layers,
            jk,
            scorer,
            scorer_out,
            selector,
            head,
            config: config.clone(),
        }
    }

    pub fn config(&self) -> &ActorConfig {
        &self.config
    }

    /// Logits `[graphs, MAX_DEGREE]`, masked slots at [`MASKED_LOGIT`].
    pub fn forward(&self, input: ActorInput) -> Tensor<2> {
        let ActorInput {
            node_features,
            edge_features,
            edge_source,
            edge_target,
            action_rows,
            action_mask,
        } = input;
        let mut h = node_features;
        let mut outputs = Vec::with_capacity(self.layers.len());
        for layer in &self.layers {
            h = layer.forward(
                h,
                edge_features.clone(),
                edge_source.clone(),
                edge_target.clone(),
            );
            outputs.push(h.clone());
        }
        // JK is row-wise: gather the action rows first, then project.
        let jk_in = Tensor::cat(outputs, 1).select(0, action_rows);
        let mut x = self.jk.forward(jk_in);
        for layer in &self.scorer {
            x = relu(layer.forward(x));
        }
        let [graphs, _] = action_mask.dims();
        let scores = self.scorer_out.forward(x).reshape([graphs, MAX_DEGREE]);
        // Padding slots score 0, as the reference's zero-filled `scores_shifted`.
        let mut x = scores * action_mask.clone().float();
        for block in &self.selector {
            x = block.forward(x);
        }
        self.head
            .forward(x)
            .mask_fill(action_mask.bool_not(), MASKED_LOGIT)
    }

    /// [`forward`](Actor::forward) on a host batch.
    pub fn try_logits(&self, batch: &ObsBatch, device: &Device) -> Result<Tensor<2>, BatchError> {
        Ok(self.forward(ActorInput::from_batch(batch, device)?))
    }

    /// Logits `[graphs, MAX_DEGREE]` of `batch`.
    ///
    /// # Panics
    /// If the batch is inconsistent (see [`validate_batch`]; batches are
    /// built by [`ObsBatch::push`], so this is a programming error). Use
    /// [`try_logits`](Actor::try_logits) to get the error instead.
    pub fn logits(&self, batch: &ObsBatch, device: &Device) -> Tensor<2> {
        match self.try_logits(batch, device) {
            Ok(t) => t,
            Err(e) => panic!("invalid observation batch: {e}"),
        }
    }

    /// Writes the actor to a safetensors file, with its configuration.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let meta = vec![
            (KIND_KEY, KIND_ACTOR.to_string()),
            (ACTOR_KEY, to_json(&self.config)),
        ];
        save_module(self, path, meta)
    }

    /// Reads an actor written by [`Actor::save`], or the actor of a learner
    /// checkpoint (`mappo::Learner::save`).
    pub fn load(path: &Path, device: &Device) -> Result<Actor, CheckpointError> {
        let file = Checkpoint::read(path)?;
        let config: ActorConfig = file.json(ACTOR_KEY)?;
        config.validate()?;
        match file.kind()? {
            KIND_ACTOR => {
                let mut actor = Actor::new(&config, device);
                file.apply(&mut actor)?;
                Ok(actor)
            }
            KIND_LEARNER => {
                let critic: CriticConfig = file.json(CRITIC_KEY)?;
                critic.validate()?;
                let mut nets = Networks {
                    actor: Actor::new(&config, device),
                    critic: Critic::new(&critic, file.state_dim()?, device),
                };
                file.apply(&mut nets)?;
                Ok(nets.actor)
            }
            other => Err(file.format(format!("holds a {other:?}, not an actor"))),
        }
    }
}

// ---------------------------------------------------------------------------
// Critic.

/// The centralised critic (see the module documentation).
#[derive(Module, Debug)]
pub struct Critic {
    pub input_norm: LayerNorm,
    pub blocks: Vec<NormBlock>,
    pub out: Linear,
    #[module(skip)]
    config: CriticConfig,
    #[module(skip)]
    input_dim: usize,
}

impl Critic {
    /// A fresh critic with [`DEFAULT_SEED`] over states of `input_dim` values.
    ///
    /// # Panics
    /// If `config` fails [`CriticConfig::validate`] or `input_dim` is 0.
    pub fn new(config: &CriticConfig, input_dim: usize, device: &Device) -> Critic {
        Critic::seeded(config, input_dim, DEFAULT_SEED, device)
    }

    /// A fresh critic; the same seed gives the same weights.
    pub fn seeded(config: &CriticConfig, input_dim: usize, seed: u64, device: &Device) -> Critic {
        if let Err(e) = config
            .validate()
            .and_then(|_| check_range("critic input_dim", input_dim, MAX_STATE_DIM))
        {
            panic!("{e}");
        }
        let mut init = Init::new(seed);
        let h = config.hidden;
        let blocks = (0..config.layers)
            .map(|l| NormBlock::new(&mut init, if l == 0 { input_dim } else { h }, h, device))
            .collect();
        Critic {
            input_norm: LayerNormConfig::new(input_dim).init(device),
            blocks,
            out: linear_orthogonal(&mut init, h, 1, 1.0, device),
            config: config.clone(),
            input_dim,
        }
    }

    pub fn config(&self) -> &CriticConfig {
        &self.config
    }

    pub fn input_dim(&self) -> usize {
        self.input_dim
    }

    /// `states` `[batch, input_dim]` → values `[batch]` (in the value
    /// normaliser's space).
    pub fn values(&self, states: Tensor<2>) -> Tensor<1> {
        let mut x = self.input_norm.forward(states);
        for block in &self.blocks {
            x = block.forward(x);
        }
        let [batch, _] = x.dims();
        self.out.forward(x).reshape([batch])
    }

    /// Writes the critic to a safetensors file, with its configuration.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let meta = vec![
            (KIND_KEY, KIND_CRITIC.to_string()),
            (CRITIC_KEY, to_json(&self.config)),
            (STATE_DIM_KEY, self.input_dim.to_string()),
        ];
        save_module(self, path, meta)
    }

    /// Reads a critic written by [`Critic::save`].
    pub fn load(path: &Path, device: &Device) -> Result<Critic, CheckpointError> {
        let file = Checkpoint::read(path)?;
        if file.kind()? != KIND_CRITIC {
            return Err(file.format("not a critic checkpoint".into()));
        }
        let config: CriticConfig = file.json(CRITIC_KEY)?;
        config.validate()?;
        let mut critic = Critic::new(&config, file.state_dim()?, device);
        file.apply(&mut critic)?;
        Ok(critic)
    }
}

/// Actor and critic in one module, for one checkpoint file (the learner's).
#[derive(Module, Debug)]
pub(crate) struct Networks {
    pub actor: Actor,
    pub critic: Critic,
}

// ---------------------------------------------------------------------------
// Checkpoint files.

pub(crate) const KIND_KEY: &str = "magec.kind";
pub(crate) const ACTOR_KEY: &str = "magec.actor";
pub(crate) const CRITIC_KEY: &str = "magec.critic";
pub(crate) const STATE_DIM_KEY: &str = "magec.state_dim";
const OBSERVATION_KEY: &str = "magec.observation_version";
const KIND_ACTOR: &str = "actor";
const KIND_CRITIC: &str = "critic";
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
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        })?;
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

// ---------------------------------------------------------------------------

/// Number of scalar parameters of a module.
pub fn parameter_count<M: Module>(module: &M) -> usize {
    module.num_params()
}

/// Floating-point operations of the matrix products of one actor forward
/// pass over a batch of `graphs` graphs with `nodes` rows and `edges`
/// directed edges in all (2 per multiply-add; element-wise work, gathers
/// and the scatter of messages not counted): what the benchmarks divide by
/// time to get a FLOP rate.
pub fn actor_forward_flops(config: &ActorConfig, nodes: usize, edges: usize, graphs: usize) -> f64 {
    let (h, m, k) = (config.hidden, config.mlp_hidden, MAX_DEGREE);
    let mut macs = 0usize;
    for l in 0..config.layers {
        let d_in = if l == 0 { NODE_FEATURES } else { h };
        // Root and node projections over every row, edge projection per edge.
        macs += 2 * nodes * d_in * h + edges * EDGE_FEATURES * h;
    }
    let rows = graphs * k;
    macs += rows * config.layers * h * h;
    for l in 0..config.mlp_layers {
        macs += rows * if l == 0 { h } else { m } * m;
    }
    macs += rows * m;
    for l in 0..=config.mlp_layers {
        macs += graphs * if l == 0 { k } else { m } * m;
    }
    macs += graphs * m * k;
    2.0 * macs as f64
}

/// Floating-point operations of the matrix products of one critic forward
/// pass over `states` states of `input_dim` values (as
/// [`actor_forward_flops`]).
pub fn critic_forward_flops(config: &CriticConfig, input_dim: usize, states: usize) -> f64 {
    let h = config.hidden;
    let macs = states * (input_dim * h + (config.layers - 1) * h * h + h);
    2.0 * macs as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::activation::softmax;
    use firmware_agent::belief::Belief;
    use firmware_agent::map::shipped;
    use firmware_agent::observation::{Observation, ObservationLimits};

    fn device() -> Device {
        Device::flex()
    }

    /// Cumberland observations at a few nodes and times.
    fn cumberland_batch(graphs: usize) -> ObsBatch {
        let m = shipped("cumberland").unwrap();
        let n = m.node_count();
        let mut b = Belief::new(n);
        for u in 0..n {
            b.record_visit(u as u16, (u * 7 % 13) as f64);
        }
        let mut o = Observation::new(ObservationLimits::default());
        let mut batch = ObsBatch::new();
        let observable: Vec<bool> = (0..n).map(|u| u % 3 != 0).collect();
        for g in 0..graphs {
            o.build(
                &m,
                &b,
                20.0 + g as f64,
                (g * 11 % n) as u16,
                &observable,
                &[],
            )
            .unwrap();
            batch.push(&o);
        }
        batch
    }

    fn host(t: Tensor<2>) -> Vec<f32> {
        t.try_into_vec_as::<f32>().unwrap()
    }

    #[test]
    fn shapes_and_masking() {
        let dev = device();
        let actor = Actor::seeded(&ActorConfig::lean(), 3, &dev);
        let batch = cumberland_batch(4);
        let logits = actor.logits(&batch, &dev);
        assert_eq!(logits.dims(), [4, MAX_DEGREE]);
        let p = host(softmax(logits, 1));
        for g in 0..4 {
            let row = &p[g * MAX_DEGREE..(g + 1) * MAX_DEGREE];
            let mask = &batch.action_mask[g * MAX_DEGREE..(g + 1) * MAX_DEGREE];
            assert!(mask.iter().any(|&m| m) && mask.iter().any(|&m| !m));
            let total: f32 = row.iter().sum();
            assert!((total - 1.0).abs() < 1e-5, "{total}");
            for (&pi, &m) in row.iter().zip(mask) {
                assert!(pi.is_finite());
                if m {
                    assert!(pi > 1e-3, "a valid slot has probability {pi}");
                } else {
                    assert!(pi < 1e-30, "a masked slot has probability {pi}");
                }
            }
        }
        let critic = Critic::seeded(&CriticConfig::lean(), 10, 1, &dev);
        let v = critic.values(Tensor::ones([3, 10], &dev));
        assert_eq!(v.dims(), [3]);
    }

    #[test]
    fn the_lean_preset_is_small_and_the_paper_preset_matches_the_reference() {
        let dev = device();
        let lean = Actor::new(&ActorConfig::lean(), &dev);
        assert_eq!(parameter_count(&lean), 25_168);
        let paper = Actor::new(&ActorConfig::paper(), &dev);
        // GNN (with the edge block concatenated, not overwriting channels):
        // 2 944 (10 node features) + 9 × 33 152 + JK 163 968; scorer 66 048 + 2 × 262 656 + 513;
        // selector 8 192 + 1 024 + 3 × (262 656 + 1 024); head 7 695.
        let gnn = 2_944 + 9 * 33_152 + 163_968;
        let scorer = 66_048 + 2 * 262_656 + 513;
        let selector = 8_192 + 1_024 + 3 * (262_656 + 1_024) + 7_695;
        assert_eq!(parameter_count(&paper), gnn + scorer + selector);
    }

    #[test]
    fn same_seed_same_weights_other_seed_other_weights() {
        let dev = device();
        let batch = cumberland_batch(2);
        let a = host(Actor::seeded(&ActorConfig::lean(), 9, &dev).logits(&batch, &dev));
        let b = host(Actor::seeded(&ActorConfig::lean(), 9, &dev).logits(&batch, &dev));
        let c = host(Actor::seeded(&ActorConfig::lean(), 10, &dev).logits(&batch, &dev));
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn orthogonal_init_is_orthogonal() {
        let mut init = Init::new(1);
        for (d_in, d_out) in [(6, 4), (4, 6), (5, 5), (64, 48)] {
            let w = init.orthogonal(d_in, d_out, 2.0);
            // Gram matrix over the shorter side = gain² · I.
            let (k, n) = (d_in.min(d_out), d_in.max(d_out));
            for a in 0..k {
                for b in 0..k {
                    let dot: f64 = (0..n)
                        .map(|i| {
                            if d_in >= d_out {
                                w[i * d_out + a] * w[i * d_out + b]
                            } else {
                                w[a * d_out + i] * w[b * d_out + i]
                            }
                        })
                        .sum();
                    let want = if a == b { 4.0 } else { 0.0 };
                    assert!(
                        (dot - want).abs() < 1e-9,
                        "{d_in}×{d_out} [{a},{b}] = {dot}"
                    );
                }
            }
        }
    }

    /// Renumbering the rows of the batch (map and agent nodes) and shuffling
    /// the edge order must not change the logits: sum aggregation is
    /// permutation invariant and the slots follow the action order.
    #[test]
    fn renumbering_nodes_keeps_the_probabilities() {
        let dev = device();
        let actor = Actor::seeded(&ActorConfig::lean(), 5, &dev);
        let batch = cumberland_batch(3);
        let n = batch.nodes;
        let perm: Vec<usize> = (0..n).map(|i| (i * 37 + 11) % n).collect(); // 37 ⟂ n
        {
            let mut seen = vec![false; n];
            perm.iter().for_each(|&p| seen[p] = true);
            assert!(seen.iter().all(|&s| s), "not a permutation of {n}");
        }
        let mut shuffled = batch.clone();
        for (old, &new) in perm.iter().enumerate() {
            shuffled.node_features[new * NODE_FEATURES..(new + 1) * NODE_FEATURES].copy_from_slice(
                &batch.node_features[old * NODE_FEATURES..(old + 1) * NODE_FEATURES],
            );
        }
        let e = batch.edges();
        let order: Vec<usize> = (0..e).rev().collect();
        for (k, &old) in order.iter().enumerate() {
            shuffled.edge_source[k] = perm[batch.edge_source[old] as usize] as i64;
            shuffled.edge_target[k] = perm[batch.edge_target[old] as usize] as i64;
            shuffled.edge_features[k * EDGE_FEATURES..(k + 1) * EDGE_FEATURES].copy_from_slice(
                &batch.edge_features[old * EDGE_FEATURES..(old + 1) * EDGE_FEATURES],
            );
        }
        for r in shuffled.action_rows.iter_mut() {
            *r = perm[*r as usize] as i64;
        }
        let a = host(softmax(actor.logits(&batch, &dev), 1));
        let b = host(softmax(actor.logits(&shuffled, &dev), 1));
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }

    #[test]
    fn bad_batches_are_refused() {
        let dev = device();
        let actor = Actor::new(&ActorConfig::lean(), &dev);
        let good = cumberland_batch(1);
        assert_eq!(
            actor.try_logits(&ObsBatch::new(), &dev).unwrap_err(),
            BatchError::Empty
        );
        let mut b = good.clone();
        b.edge_target[3] = good.nodes as i64;
        assert!(matches!(
            actor.try_logits(&b, &dev),
            Err(BatchError::Index {
                what: "edge_target",
                at: 3,
                ..
            })
        ));
        let mut b = good.clone();
        b.node_features[2] = f32::NAN;
        assert!(matches!(
            actor.try_logits(&b, &dev),
            Err(BatchError::NotFinite { .. })
        ));
        let mut b = good;
        b.action_mask.pop();
        assert!(matches!(
            actor.try_logits(&b, &dev),
            Err(BatchError::Length { .. })
        ));
    }

    /// A host (f64) reference of one layer: the semantics, written out.
    fn layer_reference(
        h: &[f64],
        d_in: usize,
        ef: &[f64],
        src: &[i64],
        dst: &[i64],
        w: &LayerWeights,
        d_out: usize,
    ) -> Vec<f64> {
        let n = h.len() / d_in;
        let mut out = vec![0.0; n * d_out];
        for i in 0..n {
            for o in 0..d_out {
                let mut s = w.bias[o];
                for k in 0..d_in {
                    s += h[i * d_in + k] * w.root[k * d_out + o];
                }
                out[i * d_out + o] = s;
            }
        }
        for e in 0..src.len() {
            let (s, t) = (src[e] as usize, dst[e] as usize);
            for o in 0..d_out {
                let mut m = 0.0;
                for k in 0..d_in {
                    m += h[s * d_in + k] * w.node[k * d_out + o];
                }
                for k in 0..EDGE_FEATURES {
                    m += ef[e * EDGE_FEATURES + k] * w.edge[k * d_out + o];
                }
                out[t * d_out + o] += m;
            }
        }
        out.iter().map(|&x| x.max(0.0)).collect()
    }

    #[derive(Clone)]
    struct LayerWeights {
        node: Vec<f64>,
        edge: Vec<f64>,
        root: Vec<f64>,
        bias: Vec<f64>,
    }

    fn layer_f64(w: &LayerWeights, d_in: usize, d_out: usize, dev: &Device) -> SageLayer {
        let l = |v: &Vec<f64>, b: Option<&Vec<f64>>, i| {
            linear_from(v.clone(), b.cloned(), i, d_out, DType::F64, dev)
        };
        SageLayer {
            lin_node: l(&w.node, None, d_in),
            lin_edge: l(&w.edge, None, EDGE_FEATURES),
            lin_root: l(&w.root, Some(&w.bias), d_in),
        }
    }

    /// Autodiff gradients of one message-passing layer against central
    /// differences, in f64, on a 3-node graph where node 2 receives two
    /// messages (a scatter that assigned instead of adding, or that
    /// aggregated at the source, fails both the forward and the gradients).
    #[test]
    fn one_layer_matches_the_reference_and_finite_differences() {
        let dev = Device::flex().autodiff();
        assert!(dev.supports_dtype(DType::F64));
        let (d_in, d_out) = (3, 4);
        let mut init = Init::new(42);
        let w = LayerWeights {
            node: init.uniform(d_in * d_out, 1.0),
            edge: init.uniform(EDGE_FEATURES * d_out, 1.0),
            root: init.uniform(d_in * d_out, 1.0),
            bias: init.uniform(d_out, 0.5),
        };
        let h = vec![0.3, -0.7, 1.1, 0.9, 0.2, -0.4, -0.5, 0.8, 0.6];
        let src = vec![0i64, 1, 1, 2, 0];
        let dst = vec![1i64, 0, 2, 1, 2];
        let ef = vec![0.5, 0.0, 0.5, 0.0, 1.0, 1.0, 1.0, 0.0, 0.25, -1.0];
        let coef = init.uniform(3 * d_out, 1.0);
        let f64t2 = |v: &Vec<f64>, s: [usize; 2]| {
            Tensor::<2>::from_data(TensorData::new(v.clone(), s), (&dev, DType::F64))
        };
        let ints =
            |v: &Vec<i64>| Tensor::<1, Int>::from_data(TensorData::new(v.clone(), [v.len()]), &dev);
        let loss_of = |layer: &SageLayer| {
            let out = layer.forward(
                f64t2(&h, [3, d_in]),
                f64t2(&ef, [5, EDGE_FEATURES]),
                ints(&src),
                ints(&dst),
            );
            (out.clone() * f64t2(&coef, [3, d_out])).sum()
        };
        // Forward against the host reference.
        let layer = layer_f64(&w, d_in, d_out, &dev);
        let out = layer
            .forward(
                f64t2(&h, [3, d_in]),
                f64t2(&ef, [5, EDGE_FEATURES]),
                ints(&src),
                ints(&dst),
            )
            .try_into_vec_as::<f64>()
            .unwrap();
        let want = layer_reference(&h, d_in, &ef, &src, &dst, &w, d_out);
        assert!(
            want.iter().filter(|&&x| x > 0.0).count() >= 4,
            "too many dead units: {want:?}"
        );
        for (a, b) in out.iter().zip(&want) {
            assert!((a - b).abs() < 1e-12, "{out:?} vs {want:?}");
        }
        // Gradients.
        let grads = loss_of(&layer).backward();
        let g = |p: &Param<Tensor<2>>| {
            p.val()
                .grad(&grads)
                .unwrap()
                .try_into_vec_as::<f64>()
                .unwrap()
        };
        let auto = [
            g(&layer.lin_node.weight),
            g(&layer.lin_edge.weight),
            g(&layer.lin_root.weight),
            layer
                .lin_root
                .bias
                .as_ref()
                .unwrap()
                .val()
                .grad(&grads)
                .unwrap()
                .try_into_vec_as::<f64>()
                .unwrap(),
        ];
        let eps = 1e-6;
        let f = |w: &LayerWeights| loss_of(&layer_f64(w, d_in, d_out, &dev)).into_scalar::<f64>();
        let mut checked = 0;
        for (which, grad) in auto.iter().enumerate() {
            for idx in [0, grad.len() / 2, grad.len() - 1] {
                let bump = |delta: f64| {
                    let mut v = w.clone();
                    let slot = match which {
                        0 => &mut v.node,
                        1 => &mut v.edge,
                        2 => &mut v.root,
                        _ => &mut v.bias,
                    };
                    slot[idx] += delta;
                    v
                };
                let numeric = (f(&bump(eps)) - f(&bump(-eps))) / (2.0 * eps);
                assert!(
                    (numeric - grad[idx]).abs() < 1e-6 * (1.0 + numeric.abs()),
                    "param {which}[{idx}]: autodiff {} vs numeric {numeric}",
                    grad[idx]
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 12);
    }

    #[test]
    fn save_then_load_gives_the_same_logits_and_values() {
        let dev = device();
        let dir = std::env::temp_dir().join(format!("magec-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let batch = cumberland_batch(3);
        let actor = Actor::seeded(&ActorConfig::lean(), 77, &dev);
        let path = dir.join("actor.safetensors");
        actor.save(&path).unwrap();
        actor.save(&path).unwrap(); // overwriting is fine
        let loaded = Actor::load(&path, &dev).unwrap();
        assert_eq!(loaded.config(), &ActorConfig::lean());
        assert_eq!(
            host(actor.logits(&batch, &dev)),
            host(loaded.logits(&batch, &dev))
        );

        let critic = Critic::seeded(&CriticConfig::lean(), 12, 4, &dev);
        let cpath = dir.join("critic.safetensors");
        critic.save(&cpath).unwrap();
        let back = Critic::load(&cpath, &dev).unwrap();
        let s = Tensor::<2>::from_data(
            TensorData::new((0..24).map(|i| i as f32 * 0.1).collect::<Vec<_>>(), [2, 12]),
            &dev,
        );
        assert_eq!(
            critic.values(s.clone()).try_into_vec_as::<f32>().unwrap(),
            back.values(s).try_into_vec_as::<f32>().unwrap()
        );
        // A critic file is not an actor, and vice versa.
        assert!(Actor::load(&cpath, &dev).is_err());
        assert!(Critic::load(&path, &dev).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn corrupt_checkpoints_are_errors() {
        let dev = device();
        let dir = std::env::temp_dir().join(format!("magec-corrupt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("actor.safetensors");
        Actor::new(&ActorConfig::lean(), &dev).save(&path).unwrap();
        let good = std::fs::read(&path).unwrap();
        let bad = dir.join("bad.safetensors");
        let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
        let mut cases: Vec<Vec<u8>> = vec![
            Vec::new(),
            b"hello".to_vec(),
            good[..good.len() / 2].to_vec(), // truncated data
            good[..8 + n / 2].to_vec(),      // truncated header
            u64::MAX.to_le_bytes().to_vec(), // absurd header length
        ];
        let mut flipped = good.clone();
        flipped[8 + n / 3] ^= 0x55; // header no longer JSON (or no longer valid)
        cases.push(flipped);
        // A configuration asking for absurd sizes.
        let text = String::from_utf8_lossy(&good[8..8 + n]).into_owned();
        let huge = text.replace("\\\"hidden\\\":32", "\\\"hidden\\\":99999999");
        assert_ne!(huge, text, "the config is in the metadata");
        let mut h = (huge.len() as u64).to_le_bytes().to_vec();
        h.extend_from_slice(huge.as_bytes());
        h.extend_from_slice(&good[8 + n..]);
        cases.push(h);
        // The wrong shapes: a wider actor's tensors under the lean config.
        let wide = ActorConfig {
            hidden: 48,
            ..ActorConfig::lean()
        };
        let paper = dir.join("wide.safetensors");
        Actor::new(&wide, &dev).save(&paper).unwrap();
        let p = std::fs::read(&paper).unwrap();
        let pn = u64::from_le_bytes(p[..8].try_into().unwrap()) as usize;
        let ptext = String::from_utf8_lossy(&p[8..8 + pn]).into_owned();
        let lean_json = to_json(&ActorConfig::lean()).replace('"', "\\\"");
        let paper_json = to_json(&wide).replace('"', "\\\"");
        let swapped = ptext.replace(&paper_json, &lean_json);
        assert_ne!(swapped, ptext);
        // Same length header keeps the offsets right only if padded.
        let mut swapped = swapped.into_bytes();
        swapped.resize(pn, b' ');
        let mut s = (pn as u64).to_le_bytes().to_vec();
        s.extend_from_slice(&swapped);
        s.extend_from_slice(&p[8 + pn..]);
        cases.push(s);
        for (i, bytes) in cases.iter().enumerate() {
            std::fs::write(&bad, bytes).unwrap();
            let r = Actor::load(&bad, &dev);
            assert!(r.is_err(), "case {i} loaded");
        }
        assert!(matches!(
            Actor::load(&dir.join("missing"), &dev),
            Err(CheckpointError::Io { .. })
        ));
        std::fs::remove_dir_all(&dir).ok();
    }
}
