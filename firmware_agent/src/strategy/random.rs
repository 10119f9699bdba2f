//! RAND: a uniformly random neighbour (patrolling_sim `Random_Agent`).
//!
//! It owns nothing but its seeded generator; it must not read the belief or any
//! message, and it sends none.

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::Belief;
    use crate::map::shipped;
    use crate::strategy::test_util::decide_at;
    use rand::SeedableRng;

    #[test]
    fn picks_every_neighbour_uniformly() {
        let m = shipped("cumberland").unwrap();
        let b = Belief::new(m.node_count());
        let mut s = RandomWalk::new(ChaCha8Rng::seed_from_u64(3));
        let mut counts = [0u32; 3];
        for _ in 0..3000 {
            let next = decide_at(&mut s, &m, &b, 2, 0.0);
            counts[m.neighbours(2).iter().position(|&u| u == next).unwrap()] += 1;
        }
        assert!(
            counts.iter().all(|&c| (900..1100).contains(&c)),
            "{counts:?}"
        );
    }
}
