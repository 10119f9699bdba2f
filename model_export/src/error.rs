//! Why training, or the validation it scores checkpoints with, stopped
//! early: one error type for both, so that neither depends on the other.

use std::path::PathBuf;

/// Why training stopped early.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("training graph: {0}")]
    Graph(String),
    #[error("{dir}: {problem}")]
    Resume { dir: PathBuf, problem: String },
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Eval(#[from] crate::rollout::EvalError),
    #[error(transparent)]
    Learner(#[from] crate::mappo::LearnerError),
    #[error(transparent)]
    Checkpoint(#[from] crate::model::CheckpointError),
}
