//! CR, Conscientious Reactive (patrolling_sim `Conscientious_Reactive_Agent`):
//! go to the neighbour this robot believes has been idle longest; random tie.
//! Uses only the robot's own belief.
//!
//! It must not read or send messages, nor record the visit itself: the owner
//! has folded it into the belief before `decide`.

use proto::NodeId;
use rand_chacha::ChaCha8Rng;

use super::{Context, Strategy, argmax_random_tie};

pub struct ConscientiousReactive {
    rng: ChaCha8Rng,
}

impl ConscientiousReactive {
    pub fn new(rng: ChaCha8Rng) -> ConscientiousReactive {
        ConscientiousReactive { rng }
    }
}

impl Strategy for ConscientiousReactive {
    fn name(&self) -> &'static str {
        "cr"
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        let scores = ctx
            .map
            .neighbours(ctx.node)
            .iter()
            .map(|&u| (u, ctx.belief.idleness(u, ctx.now)));
        argmax_random_tie(&mut self.rng, scores).unwrap_or(ctx.node)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::Belief;
    use crate::map::shipped;
    use crate::strategy::test_util::decide_at;
    use rand::SeedableRng;

    #[test]
    fn picks_the_idlest_neighbour() {
        let m = shipped("cumberland").unwrap();
        // Node 2's neighbours are 0, 1, 4.
        let mut b = Belief::new(m.node_count());
        b.record_visit(0, 50.0);
        b.record_visit(1, 10.0);
        b.record_visit(4, 30.0);
        let mut s = ConscientiousReactive::new(ChaCha8Rng::seed_from_u64(0));
        assert_eq!(decide_at(&mut s, &m, &b, 2, 60.0), 1);
    }
}
