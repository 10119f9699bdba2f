//! MAGEC training, export and quantisation.
//!
//! Empty for now: the training environment, the actor/critic, MAPPO and the ONNX
//! exporter land here (see `DESIGN.md`). The crate exists so the workspace has its
//! final shape and the dependency direction `hil_sim ← model_export` is fixed.
