//! The multi-agent training environment, over the exact event-driven world.
//!
//! Decisions are asynchronous, as on the robots: an agent is asked only when
//! it reaches a node (the world stops there, see `World::advance`), and its
//! transition stays open until its next decision. Closing it records the
//! time `dt` between the two decisions (for `γ^dt` discounting) and the
//! reward earned in between:
//!
//! - local, on reaching node `v`: `α · I_v / (mean_u I_u + ε)` with the
//!   ground-truth idleness just before the visit;
//! - terminal, at the end of the episode, to every agent still alive:
//!   `β · t / (mean_u I_u + ε)`, `t` the episode's length in seconds.
//!
//! α = 1 and β = 0.5 as in the paper. That is [`Reward::Visit`]; the
//! alternative [`Reward::Fleet`] gives every agent the objective itself,
//! the fleet's mean idleness over its transition, normalised by what the
//! fleet can reach, and [`Reward::Both`] the sum (see [`Reward`]). The
//! reference ran every agent in lock-step and stored forced "keep going"
//! actions for agents in the middle of an edge; the paper names that a
//! limitation, and here there are none.
//!
//! Partial observability is honest: an agent's belief comes from its own
//! visits, what it sees within its radius (the world folds it in at each
//! decision) and the intents its peers broadcast through the lossy bus
//! (each decision sends one `Intent`: node reached, next node, time). The
//! reference overwrote every belief with the truth after each step; not here.
//! Peers appear in the observation where the agent sees them (exact), or
//! where their last intent puts them (dead reckoning at the fleet speed).
//!
//! It owns the rewards, the open transitions and the critic's state; it must
//! not choose actions or learn (the rollout's policy chooses, `mappo` learns),
//! nor move a robot: the world does.

use firmware_agent::inform::InformationModel;
use firmware_agent::map::{MAX_DEGREE, Map};
use firmware_agent::observation::{Observation, ObservationError, ObservationLimits, Observer};
use hil_sim::faults::LossModel;
use hil_sim::world::{Brain, Start, World, WorldConfig, derive_seed};
use proto::{AgentId, Body, NodeId};
use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;

/// Avoids dividing by a zero mean idleness.
const EPS: f64 = 1e-8;

/// What a closed transition earns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Reward {
    /// The paper's: `α·I_v/Ī` on reaching `v`, `β·T/Ī` at the end. A visit
    /// is worth more where the node is idler than the map's mean, whoever
    /// else is about.
    #[default]
    Visit,
    /// The fleet's: `−∫ Ī(t)/C dt / τ` over the transition, the same for
    /// every agent, where `C = N·ℓ̄/(k·v)` is the time the `k` robots alive
    /// need to cover the map and `τ = ℓ̄/v` the time to cross a mean edge
    /// (so a transition earns about −½ whatever the map). Its sum over an
    /// episode is the time-averaged idleness the reports measure, so what
    /// one robot's visit saves the fleet, and what two robots on the same
    /// ground waste, is in every agent's return; α and β are not used.
    Fleet,
    /// The sum of the two: the per-visit terms' dense credit for what a
    /// robot reaches, and the fleet's idleness for how the robots spread.
    Both,
}

impl Reward {
    pub fn is_visit(&self) -> bool {
        *self == Reward::Visit
    }

    fn pays_visits(self) -> bool {
        matches!(self, Reward::Visit | Reward::Both)
    }

    fn pays_fleet(self) -> bool {
        matches!(self, Reward::Fleet | Reward::Both)
    }
}

/// One episode's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvConfig {
    pub agents: usize,
    pub speed_mps: f64,
    pub obs_radius_m: f64,
    /// Fraction of messages delivered.
    pub comms: f64,
    /// Losses in bursts of this mean length (Gilbert–Elliott), `None` for
    /// independent losses.
    pub burst: Option<f64>,
    pub episode_s: f64,
    pub attrition_s: Vec<f64>,
    pub reward: Reward,
    pub alpha: f64,
    pub beta: f64,
    /// Digests and loss notices (`firmware_agent::inform`): the onboard
    /// agent's by default, so the policy trains on what it will get.
    pub info: InformationModel,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            agents: 4,
            speed_mps: 0.52,
            obs_radius_m: 40.0,
            comms: 0.1,
            burst: None,
            episode_s: 1800.0,
            attrition_s: Vec::new(),
            reward: Reward::Visit,
            alpha: 1.0,
            beta: 0.5,
            info: InformationModel::ONBOARD,
        }
    }
}

/// Width of [`PatrolEnv::global_state`], whatever the map.
pub const STATE_DIM: usize = 20;

/// How one agent's open transition ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Closed {
    pub agent: usize,
    pub reward: f64,
    /// Seconds from the decision to the next one (or to the episode's end).
    pub dt: f64,
    /// The episode (or the agent) ended here: no bootstrapping.
    pub done: bool,
}

/// What the environment needs next.
#[derive(Debug, PartialEq)]
pub enum Step {
    /// Agent `agent` stands at a node and needs an action; its observation
    /// and the critic's state are in [`PatrolEnv::observation`] and
    /// [`PatrolEnv::global_state`]. `closed` lists the transitions that ended
    /// since the last step (this agent's previous one among them).
    Decide { agent: usize, closed: Vec<Closed> },
    /// The episode is over; every open transition is closed.
    Done { closed: Vec<Closed> },
}

/// Why an episode cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("{0}")]
    Observation(#[from] ObservationError),
    #[error("at least one agent is needed")]
    NoAgents,
}

#[derive(Clone, Copy, Debug)]
struct Open {
    t: f64,
    /// `∫ Ī dt` from the episode's start to the decision, s².
    area: f64,
}

/// A running episode.
pub struct PatrolEnv<'m> {
    cfg: EnvConfig,
    world: World<'m>,
    open: Vec<Option<Open>>,
    observer: Observer,
    state: Vec<f32>,
    finished: bool,
}

impl<'m> PatrolEnv<'m> {
    /// Starts a training episode on `map`: agents on distinct random nodes
    /// (seeded), faults as configured.
    pub fn new(map: &'m Map, cfg: EnvConfig, seed: u64) -> Result<PatrolEnv<'m>, EnvError> {
        if cfg.agents == 0 {
            return Err(EnvError::NoAgents);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 300));
        let starts: Vec<Start> = if cfg.agents <= map.node_count() {
            sample(&mut rng, map.node_count(), cfg.agents)
                .into_iter()
                .map(|u| Start::AtNode(u as NodeId))
                .collect()
        } else {
            (0..cfg.agents)
                .map(|i| Start::AtNode((i % map.node_count()) as NodeId))
                .collect()
        };
        let world_cfg = WorldConfig {
            speed_mps: cfg.speed_mps,
            obs_radius_m: cfg.obs_radius_m,
            loss: match cfg.burst {
                Some(b) => LossModel::bursty(cfg.comms, b),
                None => LossModel::Bernoulli {
                    delivery: cfg.comms,
                },
            },
            attrition_s: cfg.attrition_s.clone(),
            seed,
            info: cfg.info,
            ..WorldConfig::default()
        };
        PatrolEnv::with_world(map, cfg, world_cfg, starts)
    }

    /// An episode with given start positions and world (faults, recording):
    /// how a trained policy is evaluated on a `hil-sim` scenario. The world
    /// always folds perception into the agents' beliefs.
    pub fn with_world(
        map: &'m Map,
        cfg: EnvConfig,
        world_cfg: WorldConfig,
        starts: Vec<Start>,
    ) -> Result<PatrolEnv<'m>, EnvError> {
        if starts.is_empty() || starts.len() != cfg.agents {
            return Err(EnvError::NoAgents);
        }
        let limits = ObservationLimits {
            max_map_nodes: map.node_count(),
            max_agents: cfg.agents,
        };
        let world_cfg = WorldConfig {
            fuse_perception: true,
            ..world_cfg
        };
        let robots = starts.into_iter().map(|s| (s, Brain::External)).collect();
        let world = World::new(map, world_cfg, robots);
        Ok(PatrolEnv {
            open: vec![None; cfg.agents],
            observer: Observer::new(limits, cfg.speed_mps),
            state: vec![0.0; STATE_DIM],
            world,
            cfg,
            finished: false,
        })
    }

    /// The world underneath, mutably (to take its time series at the end).
    pub fn world_mut(&mut self) -> &mut World<'m> {
        &mut self.world
    }

    /// The world underneath (metrics, positions).
    pub fn world(&self) -> &World<'m> {
        &self.world
    }

    /// Runs to the next decision (or the end) and closes the transitions
    /// that ended on the way.
    pub fn step(&mut self) -> Result<Step, EnvError> {
        let mut closed = Vec::new();
        if self.finished {
            return Ok(Step::Done { closed });
        }
        let next = self.world.advance(self.cfg.episode_s);
        // Agents lost since the last step end their transition, unrewarded.
        for a in 0..self.cfg.agents {
            if !self.world.is_alive(a)
                && let Some(o) = self.open[a].take()
            {
                closed.push(Closed {
                    agent: a,
                    reward: 0.0,
                    dt: self.world.now() - o.t,
                    done: true,
                });
            }
        }
        let Some(agent) = next else {
            self.finished = true;
            let t = self.world.now();
            let mean = self.world.truth().mean_idleness();
            for a in 0..self.cfg.agents {
                if let Some(o) = self.open[a].take() {
                    let mut reward = self.fleet_reward(o);
                    if self.cfg.reward.pays_visits() {
                        reward += self.cfg.beta * t / (mean + EPS);
                    }
                    closed.push(Closed {
                        agent: a,
                        reward,
                        dt: t - o.t,
                        done: true,
                    });
                }
            }
            return Ok(Step::Done { closed });
        };
        if let Some(o) = self.open[agent].take() {
            let mut reward = self.fleet_reward(o);
            if self.cfg.reward.pays_visits() {
                let arrival = self.world.arrival(agent);
                reward += self.cfg.alpha * arrival.idleness_s / (arrival.mean_idleness_s + EPS);
            }
            closed.push(Closed {
                agent,
                reward,
                dt: self.world.now() - o.t,
                done: false,
            });
        }
        self.build_observation(agent)?;
        self.build_state(agent);
        Ok(Step::Decide { agent, closed })
    }

    /// Takes action `action` (an index into the agent's neighbours; an
    /// invalid index keeps it where it is for a moment) for the agent
    /// [`step`](PatrolEnv::step) asked about.
    pub fn act(&mut self, agent: usize, action: usize) {
        let here = self.world.node_of(agent);
        let next = self
            .world
            .map()
            .neighbours(here)
            .get(action)
            .copied()
            .unwrap_or(here);
        let t = self.world.now();
        let area = self.world.truth().mean_idleness_integral();
        self.open[agent] = Some(Open { t, area });
        let intent = Body::Intent {
            node: here,
            next,
            time_s: t,
        };
        self.world.resolve(agent, next, [intent]);
    }

    /// The observation of the agent being asked.
    pub fn observation(&self) -> &Observation {
        self.observer.observation()
    }

    /// The critic's view of the world as the deciding agent's return sees
    /// it (ground truth, centralised training only; [`STATE_DIM`] values
    /// whatever the map's size, so one critic serves maps of any size).
    ///
    /// The return of a decision is the rewards of the agent's later visits
    /// (`α·I_v/Ī`) and, discounted by the time left, the terminal `β·T/Ī`.
    /// So the state says how much time is left (as fractions and as
    /// `exp(−τ/τ₀)` for three horizons, which a linear layer combines into
    /// `γ^τ`), how idle the map is against the time the fleet needs to cover
    /// it (`S = N·ℓ̄/(k·v)`: nodes, mean edge length, robots alive, speed) and
    /// against the episode's length (the terminal reward itself), how the
    /// idleness is spread, how the fleet stands (robots alive, size of the
    /// map and the fleet), and what the deciding agent faces (the
    /// idleness of its node's neighbours, its distance to the nearest other
    /// robot): rewards are per agent, so the value is too (MAPPO's
    /// agent-specific global state).
    pub fn global_state(&self) -> &[f32] {
        &self.state
    }

    fn build_state(&mut self, agent: usize) {
        let world = &self.world;
        let map = world.map();
        let n = map.node_count();
        let truth = world.truth();
        let (t, total) = (world.now(), self.cfg.episode_s);
        let left = (total - t).max(0.0);
        let alive: Vec<usize> = (0..world.robots()).filter(|&a| world.is_alive(a)).collect();
        let k = alive.len().max(1) as f64;
        let mean_edge = map.total_edge_length() as f64 / map.edge_count().max(1) as f64;
        let cover_s = (n as f64 * mean_edge / (k * self.cfg.speed_mps)).max(EPS);
        let idle: Vec<f64> = (0..n).map(|u| truth.idleness(u)).collect();
        let mean = (idle.iter().sum::<f64>() / n as f64).max(EPS);
        let max = idle.iter().copied().fold(0.0, f64::max);
        let std = (idle.iter().map(|i| (i - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        let here = world.node_of(agent);
        let around: Vec<f64> = map
            .neighbours(here)
            .iter()
            .map(|&v| truth.idleness(v as usize) / mean)
            .collect();
        let around_max = around.iter().copied().fold(0.0, f64::max);
        let around_mean = around.iter().sum::<f64>() / around.len().max(1) as f64;
        let me = world.position(agent);
        let nearest = alive
            .iter()
            .filter(|&&a| a != agent)
            .map(|&a| (world.position(a) - me).norm() as f64)
            .fold(f64::INFINITY, f64::min);
        let nearest = if nearest.is_finite() {
            (nearest / mean_edge).min(20.0) / 20.0
        } else {
            1.0
        };
        let values = [
            t / total,
            left / total,
            (-left / 100.0).exp(),
            (-left / 400.0).exp(),
            (-left / 1600.0).exp(),
            (mean / cover_s).min(10.0) / 10.0,
            (max / cover_s).min(20.0) / 20.0,
            (std / cover_s).min(10.0) / 10.0,
            (max / mean).min(20.0) / 20.0,
            (self.cfg.beta * total / mean).min(200.0) / 200.0,
            (self.cfg.beta * t / mean).min(200.0) / 200.0,
            (total / cover_s).min(200.0) / 200.0,
            k / world.robots().max(1) as f64,
            k / 8.0,
            n as f64 / 200.0,
            (mean_edge / self.cfg.speed_mps / 60.0).min(5.0) / 5.0,
            (around_max).min(10.0) / 10.0,
            (around_mean).min(10.0) / 10.0,
            map.degree(here) as f64 / MAX_DEGREE as f64,
            nearest,
        ];
        debug_assert_eq!(values.len(), STATE_DIM);
        for (s, v) in self.state.iter_mut().zip(values) {
            *s = v as f32;
        }
    }

    /// The fleet's term of the transition opened at `o`, closing now (0
    /// unless the reward pays it).
    fn fleet_reward(&self, o: Open) -> f64 {
        if !self.cfg.reward.pays_fleet() {
            return 0.0;
        }
        let world = &self.world;
        let map = world.map();
        let alive = (0..world.robots()).filter(|&a| world.is_alive(a)).count();
        let edge_s =
            map.total_edge_length() as f64 / map.edge_count().max(1) as f64 / self.cfg.speed_mps;
        let cover_s = map.node_count() as f64 * edge_s / alive.max(1) as f64;
        let area = world.truth().mean_idleness_integral() - o.area;
        -area / (cover_s * edge_s).max(EPS)
    }

    fn build_observation(&mut self, agent: usize) -> Result<(), EnvError> {
        let node = self.world.node_of(agent);
        let obs = self.observer.observe(
            self.world.map(),
            self.world.belief(agent),
            self.world.now(),
            agent as AgentId,
            node,
            &self.world.perception(agent),
        )?;
        debug_assert!(obs.action_count() <= MAX_DEGREE);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_agent::perception::Perception;
    use nalgebra::Point2;

    /// A square 0-1-2-3 of 10 m sides.
    fn square() -> Map {
        let pos = vec![
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 0.0),
            Point2::new(10.0, 10.0),
            Point2::new(0.0, 10.0),
        ];
        Map::new(
            "square",
            pos,
            &[vec![1, 3], vec![0, 2], vec![1, 3], vec![2, 0]],
        )
        .unwrap()
    }

    fn cfg(agents: usize) -> EnvConfig {
        EnvConfig {
            agents,
            speed_mps: 1.0,
            obs_radius_m: f64::INFINITY,
            comms: 1.0,
            episode_s: 35.0,
            ..EnvConfig::default()
        }
    }

    #[test]
    fn rewards_dt_and_masks_on_a_four_node_graph() {
        let m = square();
        let mut env = PatrolEnv::new(&m, cfg(1), 3).unwrap();
        let Step::Decide { agent: 0, closed } = env.step().unwrap() else {
            panic!()
        };
        assert!(closed.is_empty());
        let start = env.world().node_of(0);
        // Two neighbours on a square: two valid actions.
        assert_eq!(env.observation().action_count(), 2);
        assert_eq!(&env.observation().action_mask[..3], &[true, true, false]);
        env.act(0, 0);
        let first = m.neighbours(start)[0];
        // 10 m at 1 m/s: the next decision is at t = 10, at `first`.
        let Step::Decide { agent: 0, closed } = env.step().unwrap() else {
            panic!()
        };
        assert_eq!(env.world().node_of(0), first);
        assert_eq!(closed.len(), 1);
        let c = closed[0];
        assert_eq!((c.agent, c.dt, c.done), (0, 10.0, false));
        // At t = 10: the start was visited at 0 (idle 10), the others never
        // (idle 10): I_first = 10, mean = 10 → reward α·10/10 = 1.
        assert!((c.reward - 1.0).abs() < 1e-6, "{}", c.reward);
        env.act(0, 0);
        let Step::Decide { closed, .. } = env.step().unwrap() else {
            panic!()
        };
        // Every edge takes 10 s.
        assert_eq!(closed[0].dt, 10.0);
        env.act(0, 1);
        let Step::Decide { .. } = env.step().unwrap() else {
            panic!()
        };
        env.act(0, 1);
        // The episode ends at 35 s, 5 s after the last decision: the terminal
        // reward β·35/mean closes the open transition.
        let Step::Done { closed } = env.step().unwrap() else {
            panic!()
        };
        assert_eq!(closed.len(), 1);
        let mean = env.world().truth().mean_idleness();
        assert_eq!((closed[0].dt, closed[0].done), (5.0, true));
        assert!((closed[0].reward - 0.5 * 35.0 / mean).abs() < 1e-9);
        assert!(matches!(env.step().unwrap(), Step::Done { .. }));
    }

    /// The fleet reward's sum over an episode is the fleet's `−∫Ī dt`,
    /// scaled: on the square (N = 4, 10 m edges, 1 m/s, one robot) by
    /// `C·τ = 40 s · 10 s`, for the two robots on every transition of both.
    #[test]
    fn the_fleet_reward_adds_up_to_the_measured_idleness() {
        let m = square();
        for agents in [1, 2] {
            let fleet = EnvConfig {
                reward: Reward::Fleet,
                ..cfg(agents)
            };
            let mut env = PatrolEnv::new(&m, fleet, 3).unwrap();
            let mut sums = vec![0.0; agents];
            let mut n = 0;
            let closed = loop {
                match env.step().unwrap() {
                    Step::Decide { agent, closed } => {
                        closed.iter().for_each(|c| sums[c.agent] += c.reward);
                        env.act(agent, n % 2);
                        n += 1;
                    }
                    Step::Done { closed } => break closed,
                }
            };
            closed.iter().for_each(|c| sums[c.agent] += c.reward);
            assert!(closed.iter().all(|c| c.done));
            let area = env.world().truth().mean_idleness_integral();
            let scale = 4.0 * 10.0 / agents as f64 * 10.0;
            for (a, sum) in sums.iter().enumerate() {
                // Every decision starts at t = 0, so each agent's transitions
                // tile the whole episode.
                assert!(
                    (sum + area / scale).abs() < 1e-9,
                    "{agents} robots, agent {a}: {sum} against {}",
                    -area / scale
                );
            }
            assert!(area > 0.0);
        }
    }

    /// `both` pays, transition by transition, the sum of what `visit` and
    /// `fleet` pay (the episodes are the same: actions do not depend on
    /// rewards).
    #[test]
    fn both_rewards_are_the_sum_of_the_two() {
        let m = square();
        let run = |reward| {
            let mut env = PatrolEnv::new(&m, EnvConfig { reward, ..cfg(2) }, 5).unwrap();
            let mut paid = Vec::new();
            let mut n = 0;
            loop {
                match env.step().unwrap() {
                    Step::Decide { agent, closed } => {
                        paid.extend(closed.iter().map(|c| c.reward));
                        env.act(agent, n % 2);
                        n += 1;
                    }
                    Step::Done { closed } => {
                        paid.extend(closed.iter().map(|c| c.reward));
                        return paid;
                    }
                }
            }
        };
        let (visit, fleet, both) = (run(Reward::Visit), run(Reward::Fleet), run(Reward::Both));
        assert_eq!(visit.len(), both.len());
        for ((v, f), b) in visit.iter().zip(&fleet).zip(&both) {
            assert!((v + f - b).abs() < 1e-12, "{v} + {f} against {b}");
            assert!(*v >= 0.0 && *f <= 0.0);
        }
        assert!(visit.iter().sum::<f64>() > 0.0 && fleet.iter().sum::<f64>() < 0.0);
    }

    #[test]
    fn decisions_are_asynchronous_and_peers_are_known_by_intent() {
        let m = square();
        let mut env = PatrolEnv::new(&m, cfg(2), 1).unwrap();
        let mut decisions = 0;
        loop {
            match env.step().unwrap() {
                Step::Decide { agent, .. } => {
                    decisions += 1;
                    // Both robots see each other (radius ∞): 4 map rows + 2 agents.
                    assert_eq!(env.observation().nodes, 6, "decision {decisions}");
                    assert_eq!(env.global_state().len(), STATE_DIM);
                    assert!(env.global_state().iter().all(|x| x.is_finite()));
                    env.act(agent, decisions % 2);
                }
                Step::Done { closed } => {
                    assert_eq!(closed.len(), 2, "both open transitions close");
                    break;
                }
            }
        }
        // Two robots, 35 s, 10 s edges: 4 decisions each.
        assert_eq!(decisions, 8);
    }

    #[test]
    fn same_seed_same_episode() {
        let m = firmware_agent::map::shipped("cumberland").unwrap();
        let run = |seed| {
            let mut env = PatrolEnv::new(
                &m,
                EnvConfig {
                    episode_s: 600.0,
                    ..EnvConfig::default()
                },
                seed,
            )
            .unwrap();
            let mut log = Vec::new();
            while let Step::Decide { agent, closed } = env.step().unwrap() {
                log.extend(
                    closed
                        .iter()
                        .map(|c| (c.agent, c.reward.to_bits(), c.dt.to_bits())),
                );
                env.act(agent, log.len() % env.observation().action_count().max(1));
            }
            log
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    /// Runs `env` to the end, calling `check` at every decision.
    fn each_decision(env: &mut PatrolEnv, mut check: impl FnMut(&PatrolEnv, usize)) {
        let mut k = 0usize;
        while let Step::Decide { agent, .. } = env.step().unwrap() {
            check(env, agent);
            k += 1;
            let valid = env.observation().action_count().max(1);
            env.act(agent, k % valid);
        }
    }

    fn cumberland_env(radius: f64, comms: f64) -> (Map, EnvConfig) {
        let m = firmware_agent::map::shipped("cumberland").unwrap();
        let cfg = EnvConfig {
            agents: 4,
            obs_radius_m: radius,
            comms,
            episode_s: 900.0,
            ..EnvConfig::default()
        };
        (m, cfg)
    }

    /// Honesty of the observation: with a finite radius and lossy links an
    /// agent's belief falls behind the truth (it is not overwritten with
    /// it, as the reference did); with an unlimited radius it is the truth
    /// at every decision.
    #[test]
    fn a_finite_radius_and_lossy_links_leave_the_belief_behind_the_truth() {
        let (m, cfg) = cumberland_env(15.0, 0.1);
        let mut env = PatrolEnv::new(&m, cfg, 1).unwrap();
        let (mut behind, mut ahead) = (0usize, 0usize);
        each_decision(&mut env, |env, agent| {
            let truth = env.world().truth();
            let belief = env.world().belief(agent);
            for u in 0..m.node_count() {
                let (b, t) = (belief.last_visit(u as NodeId), truth.last_visit(u));
                if b < t {
                    behind += 1;
                }
                // The world marks a robot's start node visited a moment
                // late in its own belief (the reference's `START_MARK_S`).
                if b > t + firmware_agent::belief::START_MARK_S {
                    ahead += 1;
                }
            }
        });
        assert!(behind > 0, "the belief always knew the truth");
        assert_eq!(ahead, 0, "a belief ahead of the truth");
        let (m, cfg) = cumberland_env(f64::INFINITY, 0.1);
        let mut env = PatrolEnv::new(&m, cfg, 1).unwrap();
        each_decision(&mut env, |env, agent| {
            let truth = env.world().truth();
            let belief = env.world().belief(agent);
            for u in 0..m.node_count() {
                let (b, t) = (belief.last_visit(u as NodeId), truth.last_visit(u));
                assert!(
                    b == t || (t == 0.0 && b == firmware_agent::belief::START_MARK_S),
                    "node {u}: belief {b}, truth {t}"
                );
            }
        });
    }

    /// Peers out of sight are placed only from reports that were delivered:
    /// with no message delivered the observation holds exactly the peers
    /// within the radius; with every one delivered it holds more.
    #[test]
    fn peers_out_of_sight_come_only_from_delivered_intents() {
        let rows_and_visible = |comms: f64| {
            let (m, cfg) = cumberland_env(10.0, comms);
            let n = m.node_count();
            let mut env = PatrolEnv::new(&m, cfg, 2).unwrap();
            let mut pairs = Vec::new();
            each_decision(&mut env, |env, agent| {
                let mut visible = 0;
                env.world()
                    .perception(agent)
                    .visible_peers(&mut |_, _| visible += 1);
                pairs.push((env.observation().nodes - n - 1, visible));
            });
            pairs
        };
        let silent = rows_and_visible(0.0);
        assert!(
            silent.iter().all(|&(placed, seen)| placed == seen),
            "{silent:?}"
        );
        assert!(silent.iter().any(|&(_, seen)| seen == 0));
        let heard = rows_and_visible(1.0);
        assert!(
            heard.iter().any(|&(placed, seen)| placed > seen),
            "no peer placed from its intents"
        );
        assert!(heard.iter().all(|&(placed, _)| placed <= 3));
    }
}
