//! The actor as an ONNX file for the robot: the graph written op by op from
//! the trained weights (through `tract_onnx::pb` + prost, not traced), f32 or
//! int8, with the metadata the onboard runtime checks
//! (`firmware_agent::policy::contract`).
//!
//! The graph computes exactly [`Actor::forward`] followed by a softmax:
//! per message-passing layer `ReLU([h | Σh_src | Σf]·[W_r; W_node; W_edge]
//! + b)`, `Σ` the sum over each node's incoming edges (the scatter-add of
//! training, here a gather by the `incoming_sources` table and a sum over
//! its slots), `h_src` the edges' source states and `f` their features,
//! summed by the runtime (see `Writer::message_passing`); the layers'
//! outputs at the action rows, concatenated and projected (JK); the scorer
//! MLP; the masked scores through the selector's Linear → ReLU →
//! `LayerNormalization` blocks; the head; masked slots set to
//! [`MASKED_LOGIT`]; `Softmax`.
//!
//! **int8** ([`quantise`]). Every weight matrix but the first layer's is
//! stored as int8, quantised per output column, symmetric (zero point 0,
//! ±127). Of the products with both operands at least 16 × 8
//! ([`quantisable`]), the ones after the scores — the selector's inner
//! blocks and the head — also *compute* in int8: `QuantizeLinear` (uint8,
//! per-tensor scale and zero point from the activation's range on recorded
//! observations) → `MatMulInteger` (int32 accumulation) → rescale. The
//! others compute in f32 from their int8 weights
//! (`DequantizeLinear`, which tract folds at load): the selector's
//! LayerNorm over the 15 scores magnifies any rounding in the scores, and
//! with uint8 activations there the int8 actor picked the f32 actor's
//! action on only 97.3 % (Cumberland) and 96.0 % (training lattice) of
//! 1,000 recorded observations each, under the 99 % this file must reach
//! (per-observation dynamic scales: 98.8 % / 97.7 %; clipping the ranges at
//! the 99.99th percentile: 97.3 % / 95.9 %). The first layer's weights (on
//! the raw node features) and every layer's two edge-feature rows stay f32
//! in the file: a few hundred weights, the most sensitive to rounding (with
//! the first layer in int8 too, the int8 actor agreed with burn on 98.9 %
//! of the calibration lattice's observations).
//!
//! Exporting returns the file's bytes and must not write them (the `export`
//! command does); the file's tensor names and metadata keys come from
//! `policy::contract`, never spelt here.

pub mod onnx;
pub mod parity;
pub mod quantise;
pub mod record;

use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::Tensor;
use firmware_agent::map::MAX_DEGREE;
use firmware_agent::observation::{EDGE_FEATURES, NODE_FEATURES, OBSERVATION_VERSION};
use firmware_agent::policy::contract;
use tract_onnx::pb;
use tract_onnx::pb::tensor_proto::DataType;

use crate::model::{Actor, ActorConfig, LAYER_NORM_EPSILON, MASKED_LOGIT, SageLayer};
use onnx::{Attr, Dim, Graph};
pub use quantise::{ActivationRange, Calibration};

/// Why an actor could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("reading the weights: {0}")]
    Weights(String),
    #[error("calibration: {0}")]
    Calibration(String),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Policy(#[from] firmware_agent::policy::PolicyError),
}

/// What is written into the file besides the graph.
#[derive(Clone, Debug)]
pub struct Provenance {
    pub checkpoint_sha256: String,
    pub training_command: String,
    pub export_command: String,
}

/// How the graph's quantisable products are written.
#[derive(Clone, Copy)]
pub enum Mode<'a> {
    /// f32 throughout.
    F32,
    /// f32, with the input of every quantisable product as an extra output
    /// (calibration only; not an actor file).
    Probe,
    /// int8 products with these activation ranges.
    Int8(&'a Calibration),
}

/// Whether a `k × n` product is large enough to compute in int8 (the
/// selector's) or, in a message-passing layer, to store its weights in int8:
/// `k` under 16 is the first layer's, on the raw node features (see the
/// module documentation).
pub fn quantisable(k: usize, n: usize) -> bool {
    k >= 16 && n >= 8
}

/// The actor's graph in `mode`, with `metadata`. In [`Mode::Probe`] the
/// extra outputs follow the two of the contract, one per quantisable
/// product in the order [`Calibration`] lists them.
pub fn actor_graph(
    actor: &Actor,
    mode: Mode,
    metadata: &[(&str, String)],
) -> Result<pb::ModelProto, ExportError> {
    let mut w = Writer {
        g: Graph::default(),
        mode,
        probes: Vec::new(),
        quantised: Vec::new(),
    };
    let (n, g) = (Dim::Named("N"), Dim::Named("G"));
    let slots = Dim::Fixed(MAX_DEGREE);
    let names = contract::INPUTS;
    let nf =
        w.g.input(names[0], DataType::Float, &[n, Dim::Fixed(NODE_FEATURES)]);
    let tf =
        w.g.input(names[1], DataType::Float, &[n, Dim::Fixed(EDGE_FEATURES)]);
    let sources = w.g.input(names[2], DataType::Int64, &[Dim::Named("S"), n]);
    let rows = w.g.input(names[3], DataType::Int64, &[g, slots]);
    let mask = w.g.input(names[4], DataType::Bool, &[g, slots]);

    let layer_outputs = w.message_passing(actor, &nf, &tf, &sources)?;

    // Jumping knowledge at the action rows: the layers' outputs side by
    // side, then one gather of the action rows. (Gathered layer by layer
    // and then concatenated, tract splits the product over the
    // concatenation into one product per layer: three gathers, three
    // packings and three products where this is one of each.)
    let flat = w.g.i64s("shape", &[1], &[-1]);
    let flat_rows = w.g.op("Reshape", &[&rows, &flat], &[]);
    let refs: Vec<&str> = layer_outputs.iter().map(String::as_str).collect();
    let all_layers = if refs.len() == 1 {
        layer_outputs[0].clone()
    } else {
        w.g.op("Concat", &refs, &[Attr::Int("axis", 1)])
    };
    let jk_in = w.g.op(
        "Gather",
        &[&all_layers, &flat_rows],
        &[Attr::Int("axis", 0)],
    );
    let mut x = w.linear(&jk_in, &actor.jk, Stage::Scorer)?;

    // Scorer.
    for layer in &actor.scorer {
        let y = w.linear(&x, layer, Stage::Scorer)?;
        x = w.g.op("Relu", &[&y], &[]);
    }
    let score = w.linear(&x, &actor.scorer_out, Stage::Scorer)?;
    let per_graph = w.g.i64s("shape", &[2], &[-1, MAX_DEGREE as i64]);
    let scores = w.g.op("Reshape", &[&score, &per_graph], &[]);
    let mask_f =
        w.g.op("Cast", &[&mask], &[Attr::Int("to", DataType::Float as i64)]);
    let mut x = w.g.op("Mul", &[&scores, &mask_f], &[]);

    // Selector and head.
    for block in &actor.selector {
        let y = w.linear(&x, &block.linear, Stage::Selector)?;
        let y = w.g.op("Relu", &[&y], &[]);
        let d = block.norm.gamma.val().dims()[0];
        let gamma = w.g.f32s("b", &[d], &host(&block.norm.gamma)?);
        let beta = match &block.norm.beta {
            Some(b) => host(b)?,
            None => vec![0.0; d],
        };
        let beta = w.g.f32s("b", &[d], &beta);
        x = w.g.op(
            "LayerNormalization",
            &[&y, &gamma, &beta],
            &[
                Attr::Int("axis", -1),
                Attr::Float("epsilon", LAYER_NORM_EPSILON as f32),
            ],
        );
    }
    let head = w.linear(&x, &actor.head, Stage::Selector)?;
    let masked = w.g.f32s("masked_logit", &[], &[MASKED_LOGIT]);
    let logits = w.g.op("Where", &[&mask, &head, &masked], &[]);
    let probabilities = w.g.op("Softmax", &[&logits], &[Attr::Int("axis", -1)]);
    w.g.output(
        &probabilities,
        contract::OUTPUTS[0],
        DataType::Float,
        &[g, slots],
    );
    w.g.output(&logits, contract::OUTPUTS[1], DataType::Float, &[g, slots]);
    let probes = match mode {
        Mode::Probe => std::mem::take(&mut w.probes),
        Mode::F32 | Mode::Int8(_) => Vec::new(),
    };
    for (k, (p, width)) in probes.iter().enumerate() {
        w.g.output(
            p,
            &format!("probe_{k}"),
            DataType::Float,
            &[Dim::Named("R"), Dim::Fixed(*width)],
        );
    }
    Ok(w.g.into_model("magec_actor", metadata))
}

/// Where a product sits: before the scores (message passing, JK, scorer),
/// or after them (selector and head). See the module documentation for why
/// only the second runs in int8.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Stage {
    Scorer,
    Selector,
}

/// Writes the graph; remembers what to calibrate.
struct Writer<'a> {
    g: Graph,
    mode: Mode<'a>,
    /// The input (and its width) of each quantisable product so far: the
    /// probe outputs in probe mode, the index of the next range in int8.
    probes: Vec<(String, usize)>,
    /// int8 mode: f32 tensor → its quantised form, so a tensor feeding two
    /// products is quantised once.
    quantised: Vec<(String, String, String)>,
}

impl Writer<'_> {
    /// The message-passing layers' outputs, `[N, hidden]` each.
    ///
    /// A layer is linear before its ReLU, and its message weights have no
    /// bias, so the sum of its incoming messages `Σ(h_src·W_node +
    /// f·W_edge)` is `(Σh_src)·W_node + (Σf)·W_edge`: the graph sums the
    /// source states (the layer's input with one zero row appended,
    /// gathered by `incoming_sources`, `[S, N]`, and summed over the slots:
    /// `S` contiguous `[N, width]` blocks added, tract's fast reduction)
    /// and multiplies `[h | Σh_src | Σf]` by the stacked weight once; `Σf`
    /// is the runtime's `incoming_edge_features`. Format 2 gathered every
    /// edge's message `h_src·W_node` by the edge sources, then those by
    /// edge ids into `[N, S, width]`, and summed over that middle axis,
    /// which tract does element by element: its four reductions took a
    /// quarter of a decision. Format 1 multiplied an `[N, E]` incidence
    /// matrix with the messages.
    fn message_passing(
        &mut self,
        actor: &Actor,
        nf: &str,
        tf: &str,
        sources: &str,
    ) -> Result<Vec<String>, ExportError> {
        let slot_axis = self.g.i64s("c", &[1], &[0]);
        // One zero row per input width.
        let mut zeros: Vec<(usize, String)> = Vec::new();
        let mut h = nf.to_string();
        let mut outputs = Vec::with_capacity(actor.layers.len());
        for layer in &actor.layers {
            let [width, _] = layer.lin_node.weight.val().dims();
            let zero = match zeros.iter().find(|z| z.0 == width) {
                Some((_, name)) => name.clone(),
                None => {
                    let name = self.g.f32s("z", &[1, width], &vec![0.0; width]);
                    zeros.push((width, name.clone()));
                    name
                }
            };
            let padded = self.g.op("Concat", &[&h, &zero], &[Attr::Int("axis", 0)]);
            let per_slot = self
                .g
                .op("Gather", &[&padded, sources], &[Attr::Int("axis", 0)]);
            let summed_in = self.g.op(
                "ReduceSum",
                &[&per_slot, &slot_axis],
                &[Attr::Int("keepdims", 0)],
            );
            let x = self
                .g
                .op("Concat", &[&h, &summed_in, tf], &[Attr::Int("axis", 1)]);
            let y = self.layer_product(&x, layer)?;
            h = self.g.op("Relu", &[&y], &[]);
            outputs.push(h.clone());
        }
        Ok(outputs)
    }

    /// `[h | Σh_src | Σf]·[W_r; W_node; W_edge] + b`: the root's and the
    /// node weights as stored for an f32 product
    /// ([`stored_weight`](Writer::stored_weight)), the edge rows in f32
    /// (two rows on raw features, the most sensitive to rounding; see the
    /// module documentation).
    fn layer_product(&mut self, x: &str, layer: &SageLayer) -> Result<String, ExportError> {
        let [k, n] = layer.lin_root.weight.val().dims();
        let root = host(&layer.lin_root.weight)?;
        let node = host(&layer.lin_node.weight)?;
        let edge = host(&layer.lin_edge.weight)?;
        let weight = match self.mode {
            Mode::Int8(_) if quantisable(k, n) => {
                let r = self.stored_weight(&root, k, n);
                let m = self.stored_weight(&node, k, n);
                let e = self.g.f32s("w", &[EDGE_FEATURES, n], &edge);
                self.g.op("Concat", &[&r, &m, &e], &[Attr::Int("axis", 0)])
            }
            _ => {
                let all: Vec<f32> = root.iter().chain(&node).chain(&edge).copied().collect();
                self.g.f32s("weight", &[2 * k + EDGE_FEATURES, n], &all)
            }
        };
        let product = self.g.op("MatMul", &[x, &weight], &[]);
        self.plus_bias(product, &layer.lin_root)
    }

    /// `product + b`, `b` the bias of `lin` (f32), if it has one.
    fn plus_bias(&mut self, product: String, lin: &Linear) -> Result<String, ExportError> {
        Ok(match lin.bias.as_ref().map(host).transpose()? {
            Some(b) => {
                let b = self.g.f32s("b", &[b.len()], &b);
                self.g.op("Add", &[&product, &b], &[])
            }
            None => product,
        })
    }

    /// `x · W (+ b)`: computed in int8 when writing int8, the product is
    /// large enough and it belongs to the selector's stage; otherwise in f32
    /// on the weight as stored ([`stored_weight`](Writer::stored_weight)).
    fn linear(&mut self, x: &str, lin: &Linear, stage: Stage) -> Result<String, ExportError> {
        let [k, n] = lin.weight.val().dims();
        let weight = host(&lin.weight)?;
        let int8 = stage == Stage::Selector && quantisable(k, n);
        let product = match self.mode {
            Mode::Int8(calibration) if int8 => {
                let index = self.probes.len();
                self.probes.push((x.to_string(), k));
                let range = calibration.ranges.get(index).ok_or_else(|| {
                    ExportError::Calibration(format!(
                        "no range for product {index}: the calibration has {} (another actor's?)",
                        calibration.ranges.len()
                    ))
                })?;
                self.int8_product(x, range, &weight, k, n)?
            }
            _ => {
                if int8 && matches!(self.mode, Mode::Probe) {
                    self.probes.push((x.to_string(), k));
                }
                let w = self.stored_weight(&weight, k, n);
                self.g.op("MatMul", &[x, &w], &[])
            }
        };
        self.plus_bias(product, lin)
    }

    /// A weight for an f32 product: int8 in the file when writing int8
    /// (per column, `DequantizeLinear`, which tract folds back to f32 at load).
    fn stored_weight(&mut self, weight: &[f32], k: usize, n: usize) -> String {
        match self.mode {
            Mode::Int8(_) => {
                let q = quantise::per_column(weight, k, n);
                let wq = self.g.i8s("weight_q", &[k, n], &q.values);
                let s = self.g.f32s("w_scale", &[n], &q.scales);
                self.g
                    .op("DequantizeLinear", &[&wq, &s], &[Attr::Int("axis", 1)])
            }
            Mode::F32 | Mode::Probe => self.g.f32s("weight", &[k, n], weight),
        }
    }

    fn int8_product(
        &mut self,
        x: &str,
        range: &ActivationRange,
        weight: &[f32],
        k: usize,
        n: usize,
    ) -> Result<String, ExportError> {
        let (scale, zero) = range.uint8_params();
        let (xq, zp) = match self.quantised.iter().find(|(name, _, _)| name == x) {
            Some((_, xq, zp)) => (xq.clone(), zp.clone()),
            None => {
                let s = self.g.f32s("x_scale", &[], &[scale]);
                let zp = self.g.u8s("x_zero", &[], &[zero]);
                let xq = self.g.op("QuantizeLinear", &[x, &s, &zp], &[]);
                self.quantised.push((x.to_string(), xq.clone(), zp.clone()));
                (xq, zp)
            }
        };
        let q = quantise::per_column(weight, k, n);
        let wq = self.g.i8s("weight_q", &[k, n], &q.values);
        let acc = self.g.op("MatMulInteger", &[&xq, &wq, &zp], &[]);
        let acc_f = self
            .g
            .op("Cast", &[&acc], &[Attr::Int("to", DataType::Float as i64)]);
        let rescale: Vec<f32> = q.scales.iter().map(|s| s * scale).collect();
        // `[1, n]`, the rank of the product (`[rows, n]`): tract multiplies
        // row by row with its vector kernel only where the ranks match; as
        // a `[n]` vector the rescale took 3 times as long on one row and 10
        // times on 15 (`int8_products` bench).
        let rescale = self.g.f32s("rescale", &[1, n], &rescale);
        Ok(self.g.op("Mul", &[&acc_f, &rescale], &[]))
    }
}

/// A parameter's values on the host, row-major.
fn host<const D: usize>(p: &Param<Tensor<D>>) -> Result<Vec<f32>, ExportError> {
    p.val()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| ExportError::Weights(format!("{e:?}")))
}

/// The `magec.*` metadata of an actor file.
pub fn metadata(
    config: &ActorConfig,
    precision: &str,
    calibration: Option<&Calibration>,
    provenance: &Provenance,
) -> Vec<(&'static str, String)> {
    let preset = [crate::model::Preset::Lean, crate::model::Preset::Paper]
        .into_iter()
        .find(|p| ActorConfig::preset(*p) == *config)
        .map(|p| match p {
            crate::model::Preset::Lean => "lean",
            crate::model::Preset::Paper => "paper",
        })
        .unwrap_or("custom");
    let mut m = vec![
        (contract::KEY_FORMAT, contract::FORMAT_ACTOR.to_string()),
        (
            contract::KEY_OBSERVATION_VERSION,
            OBSERVATION_VERSION.to_string(),
        ),
        (contract::KEY_MAX_DEGREE, MAX_DEGREE.to_string()),
        (contract::KEY_NODE_FEATURES, NODE_FEATURES.to_string()),
        (contract::KEY_EDGE_FEATURES, EDGE_FEATURES.to_string()),
        (contract::KEY_PRESET, preset.to_string()),
        (
            contract::KEY_ACTOR,
            serde_json::to_string(config).unwrap_or_default(),
        ),
        (
            contract::KEY_CHECKPOINT_SHA256,
            provenance.checkpoint_sha256.clone(),
        ),
        (
            contract::KEY_TRAINING_COMMAND,
            provenance.training_command.clone(),
        ),
        (
            contract::KEY_EXPORT_COMMAND,
            provenance.export_command.clone(),
        ),
        (contract::KEY_PRECISION, precision.to_string()),
    ];
    if let Some(c) = calibration {
        m.push((contract::KEY_CALIBRATION, c.description.clone()));
    }
    m
}

/// The f32 actor file's bytes.
pub fn export_f32(actor: &Actor, provenance: &Provenance) -> Result<Vec<u8>, ExportError> {
    let meta = metadata(actor.config(), contract::PRECISION_F32, None, provenance);
    Ok(onnx::encode(&actor_graph(actor, Mode::F32, &meta)?))
}

/// The int8 actor file's bytes, with activation ranges from `calibration`.
pub fn export_int8(
    actor: &Actor,
    calibration: &Calibration,
    provenance: &Provenance,
) -> Result<Vec<u8>, ExportError> {
    let meta = metadata(
        actor.config(),
        contract::PRECISION_INT8,
        Some(calibration),
        provenance,
    );
    Ok(onnx::encode(&actor_graph(
        actor,
        Mode::Int8(calibration),
        &meta,
    )?))
}

/// SHA-256 of `bytes`, lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[cfg(test)]
mod tests {
    use tract_onnx::pb::tensor_proto::DataType;
    use tract_onnx::prelude::*;

    use super::onnx::{Dim, Graph as OnnxGraph};
    use super::{ActivationRange, Calibration, Mode, Writer};

    /// An int8 product's activations outside the calibrated range saturate
    /// at 0 and 255 and never wrap: one product written by the exporter,
    /// `[1, k] · [k, k]` with a unit weight per input, run by tract, against
    /// the saturating quantisation done by hand. (tract's `QuantizeLinear`
    /// rounds to an `i32` before it clamps, so an activation over 2³¹
    /// quantisation steps would overflow; the observation's features are
    /// within [−1, 1] and the weights finite, so activations stay many orders
    /// of magnitude below that.)
    #[test]
    fn activations_outside_the_calibrated_range_saturate() {
        let x = [-1e4, -3.0, -0.6, -0.2, 0.0, 0.37, 1.0, 2.9, 7.5, 1e4];
        let k = x.len();
        let range = ActivationRange { lo: -0.5, hi: 2.0 };
        let calibration = Calibration {
            ranges: vec![range],
            description: "test".into(),
        };
        let mut w = Writer {
            g: OnnxGraph::default(),
            mode: Mode::Int8(&calibration),
            probes: Vec::new(),
            quantised: Vec::new(),
        };
        let input =
            w.g.input("x", DataType::Float, &[Dim::Fixed(1), Dim::Fixed(k)]);
        // Column j of the weight picks input j: y_j is x_j quantised and
        // back (the weight's scale is 1/127, exact after the rescale).
        let mut weight = vec![0.0f32; k * k];
        for j in 0..k {
            weight[j * k + j] = 1.0;
        }
        let y = w.int8_product(&input, &range, &weight, k, k).unwrap();
        w.g.output(&y, "y", DataType::Float, &[Dim::Fixed(1), Dim::Fixed(k)]);
        let plan = tract_onnx::onnx()
            .model_for_proto_model(&w.g.into_model("saturation", &[]))
            .unwrap()
            .into_optimized()
            .unwrap()
            .into_runnable()
            .unwrap();
        let input = tract_ndarray::Array2::from_shape_vec((1, k), x.to_vec())
            .unwrap()
            .into_tensor();
        let out = plan.run(tvec![input.into_tvalue()]).unwrap();
        let got = out[0].try_as_plain_ram().unwrap();
        let got = got.as_slice::<f32>().unwrap();
        let (scale, zero) = range.uint8_params();
        for (j, (&xj, &yj)) in x.iter().zip(got).enumerate() {
            let q = ((xj / scale).round() + f32::from(zero)).clamp(0.0, 255.0);
            let want = (q - f32::from(zero)) * scale;
            assert!(
                (yj - want).abs() <= 1e-5 * want.abs().max(1.0),
                "input {j} ({xj}): got {yj}, saturating quantisation gives {want}"
            );
        }
        // The two ends of the range are reached, so the test saw saturation.
        assert!(
            got.iter()
                .any(|&v| (v - (0.0 - f32::from(zero)) * scale).abs() < 1e-6)
        );
        assert!(
            got.iter()
                .any(|&v| (v - (255.0 - f32::from(zero)) * scale).abs() < 1e-5)
        );
    }
}
