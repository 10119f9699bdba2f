//! A patrol scenario: which map, how many robots, which strategy, which
//! faults; and running it in the event-driven world.
//!
//! It owns the scenario's fields, their checks and the robots' start places; it
//! must not parse flags (`cli` does) nor model the world (`world` moves robots,
//! carries messages, counts visits).

use std::sync::Arc;
use std::time::Instant;

use firmware_agent::inform::InformationModel;
use firmware_agent::map::{self, LoadError, Map};
use firmware_agent::policy::{self, Capacity, PolicyError};
use firmware_agent::strategy::{self, BuildError, FleetPlan, StrategyKind};
use firmware_agent::tour::{DEFAULT_RESTARTS, FLEET_TOUR_SEED, Tour};
use proto::{AgentId, NodeId};
use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::faults::{LossModel, Victim};
use crate::metrics::Sample;
use crate::world::{Start, World, WorldConfig, WorldSummary, derive_seed};

/// How robots are placed at t = 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StartMode {
    /// The reference's initial poses where the map has them (snapped to the
    /// L1-nearest node), else seeded random nodes (distinct while there are
    /// enough).
    Initial,
    /// Seeded random distinct nodes.
    Random,
    /// Spread evenly (by distance) along the cyclic tour.
    Tour,
}

/// Everything that defines one run. Defaults: the paper's headline scenario
/// (`DESIGN.md`), with the best strategy available so far.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scenario {
    /// A shipped map's name or a path to a `.graph` file.
    pub map: String,
    pub agents: usize,
    #[serde(serialize_with = "strategy_name")]
    pub strategy: StrategyKind,
    pub duration_s: f64,
    pub speed_mps: f64,
    pub speed_noise: f64,
    /// Observation radius, metres (`f64::INFINITY` for unlimited).
    #[serde(serialize_with = "finite_or_inf")]
    pub obs_radius_m: f64,
    /// Fraction of messages delivered.
    pub comms: f64,
    /// Mean loss-burst length in messages (Gilbert–Elliott); `None` for
    /// independent (Bernoulli) loss.
    pub burst: Option<f64>,
    pub attrition_s: Vec<f64>,
    pub seed: u64,
    pub start: StartMode,
    /// MAGEC's actor: a shipped model's name or a path to an ONNX file.
    pub model: String,
    /// Digests and loss notices; `None`: the strategy's own
    /// ([`InformationModel::for_strategy`]). See [`Scenario::info`].
    pub info: Option<InformationModel>,
}

fn strategy_name<S: serde::Serializer>(k: &StrategyKind, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(k.name())
}

fn finite_or_inf<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_f64(*v)
    } else {
        s.serialize_str("inf")
    }
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            map: "cumberland".into(),
            agents: 6,
            strategy: StrategyKind::Cyclic,
            model: policy::DEFAULT_MODEL.to_string(),
            duration_s: 1800.0,
            speed_mps: 0.52,
            speed_noise: 0.0,
            obs_radius_m: 40.0,
            comms: 0.1,
            burst: None,
            attrition_s: vec![300.0, 1100.0],
            seed: 0,
            start: StartMode::Initial,
            info: None,
        }
    }
}

/// Why a scenario cannot run.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error(transparent)]
    Map(#[from] LoadError),
    #[error(transparent)]
    Model(#[from] PolicyError),
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error("--agents must be at least 1")]
    NoAgents,
    #[error("--{name} must be {rule}, got {value}")]
    BadValue {
        name: &'static str,
        rule: &'static str,
        value: f64,
    },
}

/// The result of running a scenario.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunOutput {
    #[serde(flatten)]
    pub summary: WorldSummary,
    pub map: String,
    pub strategy: String,
    /// The information model the run used ([`InformationModel::label`]).
    pub info: String,
    pub seed: u64,
    pub wall_s: f64,
    #[serde(skip)]
    pub series: Vec<Sample>,
}

/// A watcher of a run: every how many simulated seconds, and what it does
/// with the world then ([`Scenario::run_watched`]).
pub type Watch<'w> = (f64, &'w mut dyn FnMut(&World<'_>));

impl Scenario {
    fn check(&self) -> Result<(), ScenarioError> {
        let bad = |name, rule, value| Err(ScenarioError::BadValue { name, rule, value });
        if self.agents == 0 {
            return Err(ScenarioError::NoAgents);
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return bad("duration", "a positive number of seconds", self.duration_s);
        }
        if !(self.speed_mps.is_finite() && self.speed_mps > 0.0) {
            return bad("speed", "a positive number of m/s", self.speed_mps);
        }
        if !(self.speed_noise.is_finite() && self.speed_noise >= 0.0) {
            return bad("speed-noise", "a fraction ≥ 0", self.speed_noise);
        }
        if self.obs_radius_m.is_nan() || self.obs_radius_m < 0.0 {
            return bad("obs-radius", "≥ 0 metres or inf", self.obs_radius_m);
        }
        if !(0.0..=1.0).contains(&self.comms) {
            return bad("comms", "a fraction between 0 and 1", self.comms);
        }
        if let Some(b) = self.burst
            && !(b.is_finite() && b >= 1.0)
        {
            return bad("burst", "a mean burst length ≥ 1 message", b);
        }
        if let Some(&t) = self
            .attrition_s
            .iter()
            .find(|t| !(t.is_finite() && **t >= 0.0))
        {
            return bad("attrition", "times ≥ 0 seconds", t);
        }
        Ok(())
    }

    /// Loads the map and places the robots.
    pub fn prepare(&self) -> Result<(Map, FleetPlan, Vec<Start>), ScenarioError> {
        self.prepare_on(map::load(&self.map)?)
    }

    /// Places the robots on `map`, a map held in memory (a generated one):
    /// `self.map` only names it.
    pub fn prepare_on(&self, map: Map) -> Result<(Map, FleetPlan, Vec<Start>), ScenarioError> {
        self.check()?;
        let tour = Tour::solve(&map, DEFAULT_RESTARTS, FLEET_TOUR_SEED);
        let starts = self.starts(&map, &tour)?;
        let origins = starts
            .iter()
            .map(|s| match *s {
                Start::AtNode(u) => u,
                Start::OnEdge { to, .. } => to,
            })
            .collect();
        let mut plan = FleetPlan {
            tour: Arc::new(tour),
            origins,
            speed_mps: self.speed_mps,
            policy: None,
        };
        if self.strategy == StrategyKind::Magec {
            let capacity = Capacity::for_map(&map, self.agents);
            plan = plan.with_policy(Arc::new(policy::load(&self.model, capacity)?));
        }
        Ok((map, plan, starts))
    }

    fn starts(&self, map: &Map, tour: &Tour) -> Result<Vec<Start>, ScenarioError> {
        let n = self.agents;
        match self.start {
            StartMode::Initial => {
                if let Some(poses) = map::initial_poses(map.name(), n) {
                    return Ok(poses
                        .into_iter()
                        .map(|p| Start::AtNode(map.nearest_node_l1(p)))
                        .collect());
                }
                Ok(self.random_starts(map))
            }
            StartMode::Random => Ok(self.random_starts(map)),
            StartMode::Tour => {
                let walk = tour.walk();
                if walk.len() < 2 {
                    return Ok(vec![Start::AtNode(walk[0]); n]);
                }
                Ok((0..n)
                    .map(|k| {
                        let d = tour.length_m() * k as f64 / n as f64;
                        let i = tour.segment_at(d);
                        Start::OnEdge {
                            from: walk[i],
                            to: walk[(i + 1) % walk.len()],
                            travelled_m: (d - tour.offset_m(i)) as f32,
                        }
                    })
                    .collect())
            }
        }
    }

    /// Seeded random start nodes, distinct while the map has enough; with
    /// more robots than nodes, the extra robots share nodes (a new random
    /// permutation for each round).
    fn random_starts(&self, map: &Map) -> Vec<Start> {
        let nodes = map.node_count();
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(self.seed, 200));
        let mut starts = Vec::with_capacity(self.agents);
        while starts.len() < self.agents {
            let take = (self.agents - starts.len()).min(nodes);
            starts.extend(
                sample(&mut rng, nodes, take)
                    .into_iter()
                    .map(|u| Start::AtNode(u as NodeId)),
            );
        }
        starts
    }

    /// How messages get lost: Bernoulli at `comms`, or bursty with `burst`.
    pub fn loss_model(&self) -> LossModel {
        match self.burst {
            Some(b) => LossModel::bursty(self.comms, b),
            None => LossModel::Bernoulli {
                delivery: self.comms,
            },
        }
    }

    /// The information model the run uses: the one set, else the
    /// strategy's own.
    pub fn info(&self) -> InformationModel {
        self.info
            .unwrap_or_else(|| InformationModel::for_strategy(self.strategy))
    }

    /// The world configuration of this scenario.
    pub fn world_config(&self, record_series: bool) -> WorldConfig {
        WorldConfig {
            speed_mps: self.speed_mps,
            speed_noise: self.speed_noise,
            obs_radius_m: self.obs_radius_m,
            loss: self.loss_model(),
            attrition_s: self.attrition_s.clone(),
            victim: Victim::LowestId,
            seed: self.seed,
            record_series,
            // MAGEC was trained with its perception folded into its belief.
            fuse_perception: self.strategy == StrategyKind::Magec,
            info: self.info(),
        }
    }

    /// Runs the scenario. With `record_series` the output holds one sample
    /// per simulated second.
    pub fn run(&self, record_series: bool) -> Result<RunOutput, ScenarioError> {
        self.run_on(map::load(&self.map)?, record_series)
    }

    /// Runs the scenario on `map`, a map held in memory (`self.map` only
    /// names it).
    pub fn run_on(&self, map: Map, record_series: bool) -> Result<RunOutput, ScenarioError> {
        self.run_watched(map, record_series, None)
    }

    /// Runs the scenario on `map`, showing the world to `watch.1` at the
    /// start and every `watch.0` seconds of simulated time (and at the end).
    pub fn run_watched(
        &self,
        map: Map,
        record_series: bool,
        watch: Option<Watch<'_>>,
    ) -> Result<RunOutput, ScenarioError> {
        let started = Instant::now();
        let (map, plan, starts) = self.prepare_on(map)?;
        let robots = starts
            .into_iter()
            .enumerate()
            .map(|(i, s)| {
                let brain = strategy::build(
                    self.strategy,
                    &map,
                    &plan,
                    i as AgentId,
                    derive_seed(self.seed, i as u64),
                )?;
                Ok((s, brain))
            })
            .collect::<Result<Vec<_>, ScenarioError>>()?;
        let mut world = World::new(&map, self.world_config(record_series), robots);
        let summary = match watch {
            None => world.run(self.duration_s),
            Some((every_s, f)) => {
                // Steps of `every_s` (a whole number of them up to the end).
                // (less a hair, so that 60 s / 0.1 s is 600 steps, not 601).
                let steps = (self.duration_s / every_s - 1e-9).ceil().max(1.0) as u64;
                f(&world);
                for k in 1..=steps {
                    world.run_until((k as f64 * every_s).min(self.duration_s));
                    f(&world);
                }
                world.summary()
            }
        };
        Ok(RunOutput {
            summary,
            map: map.name().to_string(),
            strategy: self.strategy.name().to_string(),
            info: self.info().label(),
            seed: self.seed,
            wall_s: started.elapsed().as_secs_f64(),
            series: world.take_series(),
        })
    }
}
