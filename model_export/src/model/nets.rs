//! The networks themselves (see the module documentation of
//! [`crate::model`]): host-side initialisation, the GraphSAGE layer, the
//! actor and the critic, their forward passes and what those cost. They
//! save and load through [`super::checkpoint`]; nothing here reads a file
//! directly.

use std::path::Path;

use burn::module::{Module, Param};
use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Bool, DType, Device, IndexingUpdateOp, Int, Tensor, TensorData};
use firmware_agent::map::MAX_DEGREE;
use firmware_agent::observation::{EDGE_FEATURES, NODE_FEATURES};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::checkpoint::{
    ACTOR_KEY, CRITIC_KEY, Checkpoint, KIND_ACTOR, KIND_CRITIC, KIND_KEY, KIND_LEARNER,
    STATE_DIM_KEY, save_module, to_json,
};
use super::config::{
    ActorConfig, CriticConfig, DEFAULT_SEED, LAYER_NORM_EPSILON, MAX_STATE_DIM, check_range,
};
use super::error::{BatchError, CheckpointError};
use crate::batch::ObsBatch;

/// Logit of a masked action slot. Finite on purpose: with `-inf` the entropy
/// term `p · log p` would be `0 · -inf = NaN`. `exp(-1e9 - max)` is exactly 0
/// in f32, so a masked slot has probability 0.
pub const MASKED_LOGIT: f32 = -1e9;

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

    pub(super) fn uniform(&mut self, n: usize, bound: f64) -> Vec<f64> {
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
    pub(super) fn orthogonal(&mut self, d_in: usize, d_out: usize, gain: f64) -> Vec<f64> {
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
pub(super) fn param<const D: usize>(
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

pub(super) fn linear_from(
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
pub(super) fn linear_default(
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
pub(super) fn linear_orthogonal(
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
