//! RAND: a uniformly random neighbour (patrolling_sim `Random_Agent`).

use proto::NodeId;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{Context, Strategy};

pub struct RandomWalk {
    rng: ChaCha8Rng,
}

impl RandomWalk {
    pub fn new(rng: ChaCha8Rng) -> RandomWalk {
        RandomWalk { rng }
    }
}

impl Strategy for RandomWalk {
    fn name(&self) -> &'static str {
        "random"
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        let n = ctx.map.neighbours(ctx.node);
        if n.is_empty() {
            return ctx.node;
        }
        n[self.rng.random_range(0..n.len())]
    }
}
