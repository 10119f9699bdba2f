//! Shared by the policy tests and the allocation test: a seeded random
//! walk of a fleet that gives varied, realistic observations.

#![allow(dead_code)]

use firmware_agent::NodeId;
use firmware_agent::belief::Belief;
use firmware_agent::map::Map;
use firmware_agent::observation::{KnownAgent, Observation};
use firmware_agent::perception::Location;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The ego and five peers, as in the reference's Cumberland runs.
pub const AGENTS: usize = 6;

/// A seeded random walk of the fleet on `map`: every step each agent
/// reaches the node it was heading for and picks a random neighbour next.
/// The ego (agent 0) records its own visits; the even peers' visits reach it
/// too (as radio reports), the odd ones' do not, so idleness varies.
pub struct World {
    pub map: Map,
    pub belief: Belief,
    pub at: [NodeId; AGENTS],
    pub heading: [NodeId; AGENTS],
    pub now: f64,
    pub steps: usize,
    pub rng: ChaCha8Rng,
    pub observable: Vec<bool>,
    pub peers: Vec<KnownAgent>,
}

impl World {
    pub fn new(map: Map, seed: u64) -> World {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = map.node_count();
        let at: [NodeId; AGENTS] = std::array::from_fn(|_| rng.random_range(0..n) as NodeId);
        let heading = at.map(|u| random_neighbour(&map, u, &mut rng));
        let mut world = World {
            belief: Belief::new(n),
            observable: vec![false; n],
            peers: Vec::with_capacity(AGENTS),
            map,
            at,
            heading,
            now: 0.0,
            steps: 0,
            rng,
        };
        world.refresh();
        world
    }

    pub fn step(&mut self) {
        self.now += self.rng.random_range(1.0..20.0);
        self.steps += 1;
        for k in 0..AGENTS {
            self.at[k] = self.heading[k];
            self.heading[k] = random_neighbour(&self.map, self.at[k], &mut self.rng);
            if k % 2 == 0 {
                self.belief.record_visit(self.at[k], self.now);
            }
        }
        self.refresh();
    }

    /// What the ego sees: nodes at or next to any agent; peers alternate
    /// between standing at a node and being halfway along an edge.
    fn refresh(&mut self) {
        self.observable.fill(false);
        for &u in &self.at {
            self.observable[u as usize] = true;
            for &v in self.map.neighbours(u) {
                self.observable[v as usize] = true;
            }
        }
        self.peers.clear();
        for k in 1..AGENTS {
            let (from, to) = (self.at[k], self.heading[k]);
            let location = if (k + self.steps).is_multiple_of(2) {
                Location::AtNode(from)
            } else {
                let position =
                    (self.map.position(from).coords + self.map.position(to).coords) / 2.0;
                Location::OnEdge {
                    from,
                    to,
                    position: position.into(),
                }
            };
            self.peers.push(KnownAgent {
                id: k as u16,
                location,
            });
        }
    }

    pub fn build(&self, obs: &mut Observation) {
        obs.build(
            &self.map,
            &self.belief,
            self.now,
            self.at[0],
            &self.observable,
            &self.peers,
        )
        .expect("observation builds");
    }
}

fn random_neighbour(map: &Map, u: NodeId, rng: &mut ChaCha8Rng) -> NodeId {
    let ns = map.neighbours(u);
    ns[rng.random_range(0..ns.len())]
}
