//! HCR, Heuristic Conscientious Reactive (patrolling_sim
//! `heuristic_conscientious_reactive`): among the neighbours, trade idleness
//! against edge length,
//! `score(u) = (Cmax − c(v,u))/Cmax + I(u)/Imax` (the second term 0 when Imax = 0),
//! with Cmax and Imax taken over the neighbours; random tie. Edge lengths are
//! the Euclidean metres of the map, not the file's pixel costs (same ratios
//! up to the file's rounding).
//!
//! Like CR it uses only the robot's own belief: it must not read or send
//! messages, and it owns nothing but its tie-breaking generator.

use proto::NodeId;
use rand_chacha::ChaCha8Rng;

use super::{Context, Strategy, argmax_random_tie, heuristic_score};

pub struct HeuristicConscientiousReactive {
    rng: ChaCha8Rng,
}

impl HeuristicConscientiousReactive {
    pub fn new(rng: ChaCha8Rng) -> HeuristicConscientiousReactive {
        HeuristicConscientiousReactive { rng }
    }
}

impl Strategy for HeuristicConscientiousReactive {
    fn name(&self) -> &'static str {
        "hcr"
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        let neighbours = ctx.map.neighbours(ctx.node);
        let lengths = ctx.map.neighbour_lengths(ctx.node);
        let c_max = lengths.iter().copied().fold(0.0f32, f32::max) as f64;
        let i_max = neighbours
            .iter()
            .map(|&u| ctx.belief.idleness(u, ctx.now))
            .fold(0.0, f64::max);
        let scores = neighbours.iter().zip(lengths).map(|(&u, &c)| {
            (
                u,
                heuristic_score(c as f64, c_max, ctx.belief.idleness(u, ctx.now), i_max),
            )
        });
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
    fn equal_idleness_prefers_the_short_edge() {
        let m = shipped("cumberland").unwrap();
        let b = Belief::new(m.node_count());
        let mut s = HeuristicConscientiousReactive::new(ChaCha8Rng::seed_from_u64(0));
        let lengths = m.neighbour_lengths(2);
        let shortest = m.neighbours(2)[lengths
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .unwrap()
            .0];
        assert_eq!(decide_at(&mut s, &m, &b, 2, 10.0), shortest);
    }
}
