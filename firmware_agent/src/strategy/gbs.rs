//! GBS, Greedy Bayesian Strategy, and SEBS, State Exchange Bayesian Strategy
//! (patrolling_sim `GBS_Agent`, `SEBS_Agent`; `patrolling_sim.md` §4.7–4.8).
//!
//! For each neighbour `u` of the current node `v`, the gain is
//! `g(u) = I(u) / max(c(v,u), edge_min)` (seconds per pixel) and the posterior
//! `P(u) = G1^(1 − g/G2)` for `g < G2`, else 1; the robot goes to the argmax
//! (random tie). Both broadcast every node they reach, so the idleness belief
//! is shared; SEBS also announces its next node, and scales the posterior of
//! a neighbour that `count` other robots intend to visit by
//! `2^(N − count) / (2^N − 1)` (N the team size).
//!
//! Parameters: G1 = 0.1 throughout. SEBS uses G2 = 100 s/px and
//! edge_min = 1 px, as the current reference does (its per-map table is
//! compiled out). GBS keeps the original implementation's per-map table
//! ([`GbsParams::for_gbs`]: G2 by team size and edge_min for grid, example
//! and cumberland), as patrolling_sim's `GBS_Agent` applies it; without it,
//! edge_min = 1 px lets the shortest edges dominate the gain and robots that
//! share one idleness table herd along them (on Cumberland with 6 robots it
//! then patrols worse than a random walk). Because the reference defines G2
//! and edge_min in pixels of the map file, edge lengths are converted to
//! pixels with the map's resolution once, at construction.
//!
//! On an attrition notice SEBS forgets the lost robot's last intention; the
//! reference keeps it forever, which only penalises a node nobody is heading
//! for. This is the one deliberate departure.
//!
//! It owns SEBS's intentions and the message it queues per decision; it must
//! not fold peers' visits into the belief (the owner has, before `on_message`)
//! nor send (the owner drains `poll_outbox`).

use proto::{AgentId, Body, NodeId};
use rand_chacha::ChaCha8Rng;

use super::{Context, MessageContext, Strategy, argmax_random_tie};
use crate::map::Map;

/// The Bayesian strategies' parameters, in the reference's units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GbsParams {
    pub g1: f64,
    /// Gain at which the posterior saturates, seconds per pixel.
    pub g2_s_per_px: f64,
    /// Shortest edge length used in the gain, pixels.
    pub edge_min_px: f64,
}

impl GbsParams {
    /// GBS's parameters for `map` with `team` robots: the original
    /// implementation's table (`patrolling_sim.md` §4.7), else the defaults.
    pub fn for_gbs(map: &str, team: usize) -> GbsParams {
        let (g2_by_team, edge_min_px): (&[f64; 6], f64) = match map {
            "grid" => (&[20.54, 17.70, 11.15, 10.71, 10.29, 9.13], 1.0),
            "example" => (&[220.0, 180.5, 159.3, 137.15, 126.1, 126.1], 20.0),
            "cumberland" => (&[152.0, 100.4, 80.74, 77.0, 63.5, 63.5], 50.0),
            _ => return GbsParams::default(),
        };
        let slot = [1, 2, 4, 6, 8, 12].iter().position(|&n| n == team);
        GbsParams {
            g2_s_per_px: slot.map_or(100.0, |i| g2_by_team[i]),
            edge_min_px,
            ..GbsParams::default()
        }
    }
}

impl Default for GbsParams {
    fn default() -> Self {
        GbsParams {
            g1: 0.1,
            g2_s_per_px: 100.0,
            edge_min_px: 1.0,
        }
    }
}

/// SEBS's view of its peers' intentions.
struct Intentions {
    team: usize,
    /// Last announced next node of each robot (`None` before any announcement).
    next: Vec<Option<NodeId>>,
}

/// GBS, or SEBS when it tracks intentions.
pub struct Gbs {
    rng: ChaCha8Rng,
    params: GbsParams,
    /// Metres → pixels.
    px_per_m: f64,
    sebs: Option<Intentions>,
    outbox: Option<Body>,
}

impl Gbs {
    pub fn greedy(map: &Map, params: GbsParams, rng: ChaCha8Rng) -> Gbs {
        Gbs {
            rng,
            params,
            px_per_m: 1.0 / map.resolution_m_per_px() as f64,
            sebs: None,
            outbox: None,
        }
    }

    pub fn state_exchange(map: &Map, params: GbsParams, team: usize, rng: ChaCha8Rng) -> Gbs {
        Gbs {
            sebs: Some(Intentions {
                team,
                next: vec![None; team],
            }),
            ..Gbs::greedy(map, params, rng)
        }
    }

    /// The GBS posterior of going from `v` to neighbour `u` over an edge of
    /// `length_m` with believed idleness `idleness_s`.
    fn posterior(&self, idleness_s: f64, length_m: f32) -> f64 {
        let w = (length_m as f64 * self.px_per_m).max(self.params.edge_min_px);
        let g = idleness_s / w;
        if g < self.params.g2_s_per_px {
            self.params.g1.powf(1.0 - g / self.params.g2_s_per_px)
        } else {
            1.0
        }
    }
}

impl Strategy for Gbs {
    fn name(&self) -> &'static str {
        if self.sebs.is_some() { "sebs" } else { "gbs" }
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        let map = ctx.map;
        let neighbours = map.neighbours(ctx.node);
        let lengths = map.neighbour_lengths(ctx.node);
        let scores = neighbours.iter().zip(lengths).map(|(&u, &c)| {
            let mut p = self.posterior(ctx.belief.idleness(u, ctx.now), c);
            if let Some(s) = &self.sebs {
                let count = s
                    .next
                    .iter()
                    .enumerate()
                    .filter(|&(i, n)| i != ctx.agent as usize && *n == Some(u))
                    .count() as i32;
                if count > 0 {
                    let n = s.team as i32;
                    p *= 2f64.powi(n - count) / (2f64.powi(n) - 1.0);
                }
            }
            (u, p)
        });
        // Collect before borrowing the generator mutably.
        let mut buf = [(0 as NodeId, 0.0); crate::map::MAX_DEGREE];
        let mut k = 0;
        for item in scores {
            buf[k] = item;
            k += 1;
        }
        let next = argmax_random_tie(&mut self.rng, buf[..k].iter().copied()).unwrap_or(ctx.node);
        self.outbox = Some(match self.sebs {
            Some(_) => Body::Intent {
                node: ctx.node,
                next,
                time_s: ctx.now,
            },
            None => Body::Visit {
                node: ctx.node,
                time_s: ctx.now,
            },
        });
        next
    }

    fn on_message(&mut self, ctx: &MessageContext, from: AgentId, body: &Body) -> bool {
        let nodes = ctx.map.node_count();
        match (body, &mut self.sebs) {
            (Body::Visit { node, .. }, _) => (*node as usize) < nodes,
            (Body::Intent { node, next, .. }, Some(s)) => {
                if (*node as usize) >= nodes || (*next as usize) >= nodes {
                    return false;
                }
                match s.next.get_mut(from as usize) {
                    Some(slot) => {
                        *slot = Some(*next);
                        true
                    }
                    None => false,
                }
            }
            (Body::Intent { node, .. }, None) => (*node as usize) < nodes,
            (Body::AttritionNotice { lost }, Some(s)) => match s.next.get_mut(*lost as usize) {
                Some(slot) => {
                    *slot = None;
                    true
                }
                None => false,
            },
            _ => true,
        }
    }

    fn poll_outbox(&mut self) -> Option<Body> {
        self.outbox.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::Belief;
    use crate::strategy::test_util::decide_at;
    use nalgebra::Point2;
    use rand::SeedableRng;

    /// Centre 0 with neighbour 1 at 1 m and neighbour 2 at 2 m, 1 m per pixel.
    fn star() -> Map {
        let pos = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(0.0, 2.0),
        ];
        Map::new("star", pos, &[vec![1, 2], vec![0], vec![0]])
            .unwrap()
            .with_resolution(1.0)
    }

    fn belief() -> Belief {
        // At t = 100: I(1) = 50 s, I(2) = 80 s.
        let mut b = Belief::new(3);
        b.record_visit(1, 50.0);
        b.record_visit(2, 20.0);
        b
    }

    #[test]
    fn gbs_follows_the_posterior_worked_by_hand() {
        let m = star();
        let mut s = Gbs::greedy(&m, GbsParams::default(), ChaCha8Rng::seed_from_u64(0));
        // g(1) = 50/1 = 50 → P = 0.1^(1 − 0.5) = 0.316; g(2) = 80/2 = 40 → P = 0.1^0.6 = 0.251.
        assert!((s.posterior(50.0, 1.0) - 0.1f64.powf(0.5)).abs() < 1e-12);
        assert!((s.posterior(80.0, 2.0) - 0.1f64.powf(0.6)).abs() < 1e-12);
        assert_eq!(s.posterior(500.0, 1.0), 1.0, "saturates at G2");
        assert_eq!(decide_at(&mut s, &m, &belief(), 0, 100.0), 1);
        assert_eq!(
            s.poll_outbox(),
            Some(Body::Visit {
                node: 0,
                time_s: 100.0
            })
        );
    }

    #[test]
    fn gbs_uses_the_original_table() {
        let p = GbsParams::for_gbs("cumberland", 6);
        assert_eq!((p.g2_s_per_px, p.edge_min_px), (77.0, 50.0));
        let p = GbsParams::for_gbs("cumberland", 5);
        assert_eq!(
            (p.g2_s_per_px, p.edge_min_px),
            (100.0, 50.0),
            "other team sizes keep G2 = 100"
        );
        assert_eq!(GbsParams::for_gbs("ctcv", 6), GbsParams::default());
    }

    #[test]
    fn sebs_avoids_a_node_a_peer_intends_to_visit() {
        let m = star();
        let b = belief();
        let mut s = Gbs::state_exchange(&m, GbsParams::default(), 2, ChaCha8Rng::seed_from_u64(0));
        let ctx = MessageContext {
            map: &m,
            now: 90.0,
            agent: 0,
            belief: &b,
        };
        assert!(s.on_message(
            &ctx,
            1,
            &Body::Intent {
                node: 0,
                next: 1,
                time_s: 90.0
            }
        ));
        // P(1) = 0.316 × 2^(2−1)/(2^2 − 1) = 0.211 < P(2) = 0.251.
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 2);
        assert_eq!(
            s.poll_outbox(),
            Some(Body::Intent {
                node: 0,
                next: 2,
                time_s: 100.0
            })
        );
        // The peer is lost: its intention no longer counts.
        assert!(s.on_message(&ctx, proto::MONITOR_ID, &Body::AttritionNotice { lost: 1 }));
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 1);
        // Messages about unknown nodes or agents are refused.
        assert!(!s.on_message(
            &ctx,
            1,
            &Body::Intent {
                node: 0,
                next: 9,
                time_s: 1.0
            }
        ));
        assert!(!s.on_message(
            &ctx,
            7,
            &Body::Intent {
                node: 0,
                next: 1,
                time_s: 1.0
            }
        ));
    }
}
