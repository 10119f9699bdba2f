//! MAGEC training, export and quantisation.
//!
//! - [`alloc`]: allocator settings for training (freed tensors kept);
//! - [`batch`]: observations gathered into one batch of graphs for the actor;
//! - [`config`]: the training configuration (TOML);
//! - [`export`]: the actor as ONNX (f32 and int8) for the onboard runtime;
//! - [`env`]: the multi-agent training environment over the event-driven world;
//! - [`error`]: why training or validation stopped early;
//! - [`model`]: the actor (graph network) and the critic;
//! - [`mappo`]: advantages with variable time steps, and the PPO update;
//! - [`plot`]: the learning curve as a PNG;
//! - [`rollout`]: running episodes with a policy (the learner's, or a
//!   uniformly random one), several in lock-step;
//! - [`train`]: the training loop (learning curve, validation, resumable
//!   checkpoints);
//! - [`validation`]: the fixed synthetic episodes checkpoints are chosen by.

pub mod alloc;
pub mod batch;
pub mod config;
pub mod env;
pub mod error;
pub mod export;
pub mod mappo;
pub mod model;
pub mod plot;
pub mod rollout;
pub mod train;
pub mod validation;
