//! Why a batch cannot go through the actor, and why a checkpoint cannot be
//! written or read: the model's error types, shared by its modules.

use std::path::PathBuf;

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
