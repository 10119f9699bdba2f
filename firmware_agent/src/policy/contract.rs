//! The exported actor's file contract, shared by the exporter
//! (`model_export::export`) and the runtime: tensor names, their order and
//! element types, and the metadata keys an actor file must carry.
//!
//! Shapes (symbols are dynamic in the file; the runtime binds them once):
//!
//! | input | type | shape |
//! |---|---|---|
//! | `node_features` | f32 | `[N, NODE_FEATURES]` |
//! | `edge_features` | f32 | `[E, EDGE_FEATURES]` |
//! | `edge_source` | i64 | `[E]` (rows of `node_features`) |
//! | `incoming_edges` | i64 | `[N, S]`: row i's incoming edges, then `E` in each unused slot |
//! | `action_rows` | i64 | `[G, MAX_DEGREE]` (rows of the action targets) |
//! | `action_mask` | bool | `[G, MAX_DEGREE]` |
//!
//! `incoming_edges` lists, for every row, the edges that end there (indices
//! into the edge inputs, in edge order), padded with `E`, one past the last
//! edge: the graph gathers each layer's messages by it from the edges'
//! messages with one zero row appended, and sums over the slots. `S`, the
//! slots per row, is the plan's (`Capacity::slots`): the most edges any
//! row can receive. It replaced version 1's `edge_target`, from which the
//! graph built an `[N, E]` incidence matrix and multiplied it with every
//! layer's messages: work that grew with nodes × edges.
//!
//! Outputs: `probabilities` and `logits`, both f32 `[G, MAX_DEGREE]`; a
//! masked slot has probability exactly 0. `G` is the number of graphs laid
//! side by side (1 on a robot).
//!
//! It must not check or write anything itself: it holds the names and keys, the
//! runtime checks a file against them (`model`, `check`) and the exporter
//! writes them (`model_export::export`).

/// Input names, in the file's input order.
pub const INPUTS: [&str; 6] = [
    "node_features",
    "edge_features",
    "edge_source",
    "incoming_edges",
    "action_rows",
    "action_mask",
];
/// Index of each input in [`INPUTS`].
pub const NODE_FEATURES_INPUT: usize = 0;
pub const EDGE_FEATURES_INPUT: usize = 1;
pub const EDGE_SOURCE_INPUT: usize = 2;
pub const INCOMING_EDGES_INPUT: usize = 3;
pub const ACTION_ROWS_INPUT: usize = 4;
pub const ACTION_MASK_INPUT: usize = 5;

/// Output names, in the file's output order.
pub const OUTPUTS: [&str; 2] = ["probabilities", "logits"];

/// Metadata keys (ONNX `metadata_props`).
pub const KEY_FORMAT: &str = "magec.format";
/// Value of [`KEY_FORMAT`] for an actor file of this contract (version 1
/// files took `edge_target`; re-export them from their checkpoint).
pub const FORMAT_ACTOR: &str = "magec-actor-2";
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
