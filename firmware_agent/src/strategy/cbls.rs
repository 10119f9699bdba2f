//! PLACEHOLDER — being written. Not a strategy yet.
#![allow(dead_code, unused_imports)]

use proto::{AgentId, NodeId};
use rand_chacha::ChaCha8Rng;

use super::{Context, FleetPlan, Strategy};
use crate::map::Map;

pub struct ConcurrentBayesianLearning;

impl ConcurrentBayesianLearning {
    pub fn new(_map: &Map, _fleet: usize, _rng: ChaCha8Rng) -> ConcurrentBayesianLearning {
        unimplemented!("cbls is not written yet")
    }
}

impl Strategy for ConcurrentBayesianLearning {
    fn name(&self) -> &'static str {
        "cbls"
    }
    fn decide(&mut self, ctx: &Context) -> NodeId {
        ctx.node
    }
}
