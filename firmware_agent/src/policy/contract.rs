//! The exported actor's file contract, shared by the exporter
//! (`model_export::export`) and the runtime: tensor names, their order and
//! element types, and the metadata keys an actor file must carry.
//!
//! Shapes (symbols are dynamic in the file; the runtime binds them once):
//!
//! | input | type | shape |
//! |---|---|---|
//! | `node_features` | f32 | `[N, NODE_FEATURES]` |
//! | `incoming_edge_features` | f32 | `[N, EDGE_FEATURES]`: per row, the sum of its incoming edges' features |
//! | `incoming_sources` | i64 | `[S, N]`: slot s of row i is the source row of row i's s-th incoming edge, `N` in each unused slot |
//! | `action_rows` | i64 | `[G, MAX_DEGREE]` (rows of the action targets) |
//! | `action_mask` | bool | `[G, MAX_DEGREE]` |
//!
//! The graph gathers each layer's node states, with one zero row appended,
//! by `incoming_sources` and sums over the slots (the first axis, so the
//! sum runs over contiguous `[N, width]` blocks): with no bias on the
//! message weights, a layer's incoming sum `Σ (h_src·W_node + f·W_edge)` is
//! `(Σ h_src)·W_node + (Σ f)·W_edge`, so neither the edges nor their
//! features reach the graph, only these per-row sums. `S`, the slots, is
//! the plan's (`Capacity::slots`): the most edges any row can receive.
//!
//! Version 3 replaced version 2's `edge_features`, `edge_source` and
//! `incoming_edges` (`[N, S]` edge ids), from which the graph gathered every
//! edge's message and summed over a middle axis (tract's generic, slow
//! reduction); version 2 had replaced version 1's `edge_target`, from which
//! the graph built an `[N, E]` incidence matrix.
//!
//! Outputs: `probabilities` and `logits`, both f32 `[G, MAX_DEGREE]`; a
//! masked slot has probability exactly 0. `G` is the number of graphs laid
//! side by side (1 on a robot).
//!
//! It must not check or write anything itself: it holds the names and keys, the
//! runtime checks a file against them (`model`, `check`) and the exporter
//! writes them (`model_export::export`).

/// Input names, in the file's input order.
pub const INPUTS: [&str; 5] = [
    "node_features",
    "incoming_edge_features",
    "incoming_sources",
    "action_rows",
    "action_mask",
];
/// Index of each input in [`INPUTS`].
pub const NODE_FEATURES_INPUT: usize = 0;
pub const INCOMING_EDGE_FEATURES_INPUT: usize = 1;
pub const INCOMING_SOURCES_INPUT: usize = 2;
pub const ACTION_ROWS_INPUT: usize = 3;
pub const ACTION_MASK_INPUT: usize = 4;

/// Output names, in the file's output order.
pub const OUTPUTS: [&str; 2] = ["probabilities", "logits"];

/// Metadata keys (ONNX `metadata_props`).
pub const KEY_FORMAT: &str = "magec.format";
/// Value of [`KEY_FORMAT`] for an actor file of this contract (older
/// versions took the edges themselves; re-export them from their
/// checkpoint).
pub const FORMAT_ACTOR: &str = "magec-actor-3";
/// The observation contract's version (`observation::OBSERVATION_VERSION`).
pub const KEY_OBSERVATION_VERSION: &str = "magec.observation_version";
/// Action slots (`map::MAX_DEGREE`).
pub const KEY_MAX_DEGREE: &str = "magec.max_degree";
pub const KEY_NODE_FEATURES: &str = "magec.node_features";
pub const KEY_EDGE_FEATURES: &str = "magec.edge_features";
/// `lean`, `paper` or `custom`.
pub const KEY_PRESET: &str = "magec.preset";
/// The actor's sizes as JSON (layers, hidden, mlp_hidden, mlp_layers).
pub const KEY_ACTOR: &str = "magec.actor";
/// SHA-256 (hex) of the checkpoint file the weights came from.
pub const KEY_CHECKPOINT_SHA256: &str = "magec.checkpoint_sha256";
/// The command that trained the checkpoint.
pub const KEY_TRAINING_COMMAND: &str = "magec.training_command";
/// [`PRECISION_F32`] or [`PRECISION_INT8`].
pub const KEY_PRECISION: &str = "magec.precision";
pub const PRECISION_F32: &str = "f32";
pub const PRECISION_INT8: &str = "int8";
/// int8 only: where the activation scales came from.
pub const KEY_CALIBRATION: &str = "magec.calibration";
/// The command that wrote the file.
pub const KEY_EXPORT_COMMAND: &str = "magec.export_command";
