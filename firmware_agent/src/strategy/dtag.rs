//! PLACEHOLDER — being written. Not a strategy yet.
#![allow(dead_code, unused_imports)]

use proto::{AgentId, NodeId};
use rand_chacha::ChaCha8Rng;

use super::{Context, FleetPlan, Strategy};
use crate::map::Map;

pub struct DtaGreedy;

impl DtaGreedy {
    pub fn new(_map: &Map, _plan: &FleetPlan, _agent: AgentId) -> DtaGreedy {
        unimplemented!("dtag is not written yet")
    }
}

impl Strategy for DtaGreedy {
    fn name(&self) -> &'static str {
        "dtag"
    }
    fn decide(&mut self, ctx: &Context) -> NodeId {
        ctx.node
    }
}
