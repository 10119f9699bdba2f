//! The validation set: the fixed episodes a training run is scored on to
//! choose its checkpoint. They are synthetic graphs of the run's training
//! families in turn, of sizes spread over the training range, drawn from a
//! seed stream that training never draws from ([`VALIDATION_STREAM`]), with
//! several fleet sizes and delivery rates; every shipped map is a test map
//! and never appears here.
//!
//! The score of a policy is the geometric mean, over the episodes, of its
//! time-averaged idleness divided by the best reference strategy's in the
//! same episode (same graph, starts, faults and seed): 1 is level with the
//! best classic strategy, lower is better. The references (every classic
//! strategy of [`REFERENCES`], run as `hil-sim run` runs them) are run
//! once, when the set is built.

use firmware_agent::map::Map;
use firmware_agent::strategy::StrategyKind;
use hil_sim::scenario::{Scenario, StartMode};
use hil_sim::world::{Start, WorldConfig, derive_seed};

use crate::config::TrainConfig;
use crate::env::EnvConfig;
use crate::error::TrainError;
use crate::mappo::Snapshot;
use crate::rollout::{self, Episode, LearnerPolicy};

/// The seed stream of validation graphs and episodes: above every stream
/// training uses (`train::MAX_TRAINING_EPISODES`).
pub const VALIDATION_STREAM: u64 = 1 << 40;

/// The classic strategies a policy is compared with (each with its
/// reference information model).
pub const REFERENCES: [StrategyKind; 9] = [
    StrategyKind::Cyclic,
    StrategyKind::Sebs,
    StrategyKind::Gbs,
    StrategyKind::Cbls,
    StrategyKind::Dtag,
    StrategyKind::Dtap,
    StrategyKind::Ahpa,
    StrategyKind::Hpcc,
    StrategyKind::Cr,
];

/// One validation episode, ready to run.
pub struct ValidationEpisode {
    pub map: Map,
    pub env: EnvConfig,
    pub world: WorldConfig,
    pub starts: Vec<Start>,
    /// The best reference's time-averaged idleness, seconds, and which it was.
    pub reference_s: f64,
    pub reference: StrategyKind,
}

/// A run's validation episodes (see the module documentation).
pub struct ValidationSet {
    pub episodes: Vec<ValidationEpisode>,
    /// Threads the episodes are run on (greedy: the result does not depend
    /// on it).
    pub threads: usize,
}

/// Validation graph `g`: the training families in turn, sizes spread
/// geometrically over the training range, spacing at its middle.
fn validation_graph(cfg: &TrainConfig, g: usize, seed: u64) -> Result<Map, TrainError> {
    let t = &cfg.graphs;
    let family = t.families[g % t.families.len()];
    let (lo, hi) = (t.min_nodes as f64, t.max_nodes as f64);
    let share = (g as f64 + 0.5) / cfg.validation.graphs.max(1) as f64;
    let nodes = (lo * (hi / lo).powf(share)).round() as usize;
    let spacing = 0.5 * (t.min_spacing_m + t.max_spacing_m);
    firmware_agent::map::generate(family, nodes, spacing, seed).map_err(|e| {
        TrainError::Graph(format!(
            "validation graph {g} ({} of {nodes} nodes): {e}",
            family.name()
        ))
    })
}

impl ValidationSet {
    /// `cfg.validation.graphs` graphs, each with every fleet size of
    /// `cfg.validation.agents` and delivery of `cfg.validation.comms`; the
    /// run's radius and speed, no attrition, `cfg.validation.duration_s`
    /// long.
    pub fn new(cfg: &TrainConfig) -> Result<ValidationSet, TrainError> {
        let v = &cfg.validation;
        let mut episodes = Vec::new();
        for g in 0..v.graphs {
            let seed = derive_seed(cfg.seed, VALIDATION_STREAM + g as u64);
            let map = validation_graph(cfg, g, seed)?;
            let comms = if v.comms.is_empty() {
                vec![cfg.env.comms]
            } else {
                v.comms.clone()
            };
            for (&agents, &comms) in v
                .agents
                .iter()
                .flat_map(|a| comms.iter().map(move |c| (a, c)))
            {
                let scenario = Scenario {
                    map: map.name().to_string(),
                    agents,
                    duration_s: v.duration_s,
                    speed_mps: cfg.env.speed_mps,
                    obs_radius_m: v.obs_radius_m,
                    comms,
                    attrition_s: Vec::new(),
                    seed: derive_seed(seed, agents as u64 * 1000 + (comms * 100.0) as u64),
                    start: StartMode::Random,
                    ..Scenario::default()
                };
                let mut best = (f64::INFINITY, StrategyKind::Cyclic);
                for kind in REFERENCES {
                    let s = Scenario {
                        strategy: kind,
                        ..scenario.clone()
                    };
                    let out = s
                        .run_on(map.clone(), false)
                        .map_err(|e| TrainError::Graph(format!("validation {kind:?}: {e}")))?;
                    if out.summary.idleness.avg_idleness_s < best.0 {
                        best = (out.summary.idleness.avg_idleness_s, kind);
                    }
                }
                let (map, _, starts) = scenario
                    .prepare_on(map.clone())
                    .map_err(|e| TrainError::Graph(format!("validation: {e}")))?;
                let env = EnvConfig {
                    agents,
                    speed_mps: scenario.speed_mps,
                    obs_radius_m: scenario.obs_radius_m,
                    comms: scenario.comms,
                    episode_s: scenario.duration_s,
                    attrition_s: Vec::new(),
                    ..cfg.env.env_config()
                };
                episodes.push(ValidationEpisode {
                    // The learned policy's agents fold what they see into their belief.
                    world: WorldConfig {
                        fuse_perception: true,
                        info: env.info,
                        ..scenario.world_config(false)
                    },
                    env,
                    starts,
                    map,
                    reference_s: best.0,
                    reference: best.1,
                });
            }
        }
        Ok(ValidationSet {
            episodes,
            threads: cfg.rollout_threads,
        })
    }

    /// The policy's ratio to the best reference in each episode, greedy,
    /// every episode in one lock-step rollout.
    pub fn ratios(&self, snapshot: &Snapshot) -> Result<Vec<f64>, TrainError> {
        let episodes: Vec<Episode> = self
            .episodes
            .iter()
            .map(|e| Episode {
                map: &e.map,
                env: e.env.clone(),
                seed: e.world.seed,
                world: Some((e.world.clone(), e.starts.clone())),
            })
            .collect();
        let out = rollout::run_parallel(
            &episodes,
            self.threads,
            |_| LearnerPolicy {
                snapshot: snapshot.clone(),
                rng: rand::SeedableRng::seed_from_u64(0),
            },
            true,
            false,
        )?;
        Ok(out
            .summaries
            .iter()
            .zip(&self.episodes)
            .map(|(s, e)| s.idleness.avg_idleness_s / e.reference_s)
            .collect())
    }

    /// The geometric mean of [`ratios`](ValidationSet::ratios) (see the
    /// module documentation); NaN for an empty set.
    pub fn score(&self, snapshot: &Snapshot) -> Result<f64, TrainError> {
        Ok(geometric_mean(&self.ratios(snapshot)?))
    }
}

/// The geometric mean of `ratios` (the score of a set of episodes); NaN for
/// none.
pub fn geometric_mean(ratios: &[f64]) -> f64 {
    if ratios.is_empty() {
        return f64::NAN;
    }
    (ratios.iter().map(|x| x.ln()).sum::<f64>() / ratios.len() as f64).exp()
}

#[cfg(test)]
mod tests {
    use super::geometric_mean;

    /// Twice as good on one episode and half as good on another scores
    /// level: the score weighs a ratio and its inverse alike (an arithmetic
    /// mean would give 1.25).
    #[test]
    fn the_score_is_the_geometric_mean() {
        assert!((geometric_mean(&[0.5, 2.0]) - 1.0).abs() < 1e-12);
        assert!((geometric_mean(&[0.9; 5]) - 0.9).abs() < 1e-12);
        assert!(geometric_mean(&[]).is_nan());
    }
}
