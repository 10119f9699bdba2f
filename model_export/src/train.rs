//! The training loop: draw training graphs, collect episodes with the current
//! policy, update with PPO, log a CSV row per update, evaluate greedily on
//! Cumberland now and then, and checkpoint.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use firmware_agent::map::{self, LatticeParams, Map, RandomGraphParams};
use hil_sim::world::derive_seed;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::batch::ObsBatch;
use crate::config::{GraphKind, TrainConfig};
use crate::env::EnvConfig;
use crate::mappo::Learner;
use crate::rollout::{self, Episode, Policy};

/// Why training stopped early.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("training graph: {0}")]
    Graph(String),
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Eval(#[from] crate::rollout::EvalError),
    #[error(transparent)]
    Learner(#[from] crate::mappo::LearnerError),
    #[error(transparent)]
    Checkpoint(#[from] crate::model::CheckpointError),
}

/// One row of the learning curve.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct UpdateRow {
    pub update: usize,
    pub mean_reward: f64,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    pub decisions_per_s: f64,
    /// Greedy evaluation on Cumberland (NaN when not evaluated this update).
    pub eval_avg_idleness_s: f64,
}

const CSV_HEADER: &str = "update,mean_reward,policy_loss,value_loss,entropy,approx_kl,clip_fraction,decisions_per_s,eval_avg_idleness_s";

/// The actor (and critic) acting in episodes, sampling with a seeded stream.
pub struct LearnerPolicy<'a> {
    pub learner: &'a Learner,
    pub rng: ChaCha8Rng,
}

impl Policy for LearnerPolicy<'_> {
    fn act(&mut self, batch: &ObsBatch, greedy: bool) -> Vec<(usize, f32)> {
        self.learner.act(batch, &mut self.rng, greedy)
    }
    fn values(&mut self, states: &[Vec<f32>]) -> Vec<f32> {
        self.learner.values(states)
    }
}

/// A uniformly random choice among the valid actions (the baseline every
/// trained policy must beat).
pub struct RandomPolicy(pub ChaCha8Rng);

impl Policy for RandomPolicy {
    fn act(&mut self, batch: &ObsBatch, _greedy: bool) -> Vec<(usize, f32)> {
        let k = firmware_agent::map::MAX_DEGREE;
        (0..batch.graphs)
            .map(|g| {
                let valid = batch.action_mask[g * k..(g + 1) * k]
                    .iter()
                    .filter(|&&m| m)
                    .count()
                    .max(1);
                (self.0.random_range(0..valid), -(valid as f32).ln())
            })
            .collect()
    }
    fn values(&mut self, states: &[Vec<f32>]) -> Vec<f32> {
        vec![0.0; states.len()]
    }
}

/// The training graph for episode number `index` of the run.
pub fn training_graph(cfg: &TrainConfig, index: usize) -> Result<Map, TrainError> {
    let g = &cfg.graphs;
    let which = index / g.new_graph_every.max(1);
    let seed = derive_seed(cfg.seed, 10_000 + which as u64);
    let lattice = || {
        map::lattice(
            &LatticeParams {
                spacing_m: g.spacing_m,
                ..LatticeParams::default()
            },
            seed,
        )
    };
    let random = || {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        map::random_graph(
            &RandomGraphParams {
                nodes: rng.random_range(g.min_nodes..=g.max_nodes),
                spacing_m: g.spacing_m,
                ..RandomGraphParams::default()
            },
            seed,
        )
    };
    let m = match g.kind {
        GraphKind::Lattice => lattice(),
        GraphKind::Random => random(),
        GraphKind::Mixed if which.is_multiple_of(2) => lattice(),
        GraphKind::Mixed => random(),
    };
    m.map_err(|e| TrainError::Graph(e.to_string()))
}

/// One training episode's team size and attrition times, drawn from the
/// configured ranges with the episode's seed.
fn episode_env(cfg: &TrainConfig, base: &EnvConfig, seed: u64) -> EnvConfig {
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 1));
    let lo = cfg.env.agents;
    let hi = cfg.env.agents_max.max(lo);
    let agents = rng.random_range(lo..=hi);
    let lost = rng.random_range(0..=cfg.env.attrition_max.min(agents - 1));
    let mut attrition_s: Vec<f64> = (0..lost)
        .map(|_| rng.random::<f64>() * base.episode_s)
        .collect();
    attrition_s.sort_by(f64::total_cmp);
    EnvConfig {
        agents,
        attrition_s,
        ..base.clone()
    }
}

/// The evaluation the learning curve tracks: Cumberland, 6 robots, 0.52 m/s,
/// 1800 s, radius 40 m, 10 % comms, no attrition, greedy, seed 0.
pub fn evaluate_on_cumberland(policy: &mut dyn Policy) -> Result<f64, TrainError> {
    let scenario = hil_sim::scenario::Scenario {
        attrition_s: vec![],
        ..hil_sim::scenario::Scenario::default()
    };
    let out = rollout::run_scenario(&scenario, policy, true, false)?;
    Ok(out.summary.idleness.avg_idleness_s)
}

/// Trains as `cfg` says, writing `out/progress.csv` and
/// `out/checkpoint.safetensors`; with `resume`, starts from that checkpoint's
/// networks and value normaliser (fresh optimiser moments; episodes continue
/// the seeded sequence from the checkpoint's update count, if the config is
/// the same). `on_update` sees every row (progress display).
pub fn train(
    cfg: &TrainConfig,
    out: &Path,
    resume: Option<&Path>,
    mut on_update: impl FnMut(&UpdateRow),
) -> Result<(Learner, Vec<UpdateRow>), TrainError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| TrainError::Io { path, source }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let env = cfg.env.env_config();
    let mut learner = match resume {
        Some(path) => Learner::load(path)?,
        None => Learner::from_config(cfg, env.state_dim())?,
    };
    let csv_path = out.join("progress.csv");
    let mut csv = std::fs::File::create(&csv_path).map_err(io(&csv_path))?;
    writeln!(csv, "{CSV_HEADER}").map_err(io(&csv_path))?;
    let mut rows = Vec::with_capacity(cfg.updates);
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(cfg.seed, 20_000));
    for update in 0..cfg.updates {
        let started = Instant::now();
        let first = update * cfg.episodes_per_update;
        let maps: Vec<Map> = (first..first + cfg.episodes_per_update)
            .map(|i| training_graph(cfg, i))
            .collect::<Result<_, _>>()?;
        let episodes: Vec<Episode> = maps
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let seed = derive_seed(cfg.seed, 30_000 + (first + i) as u64);
                Episode {
                    map: m,
                    env: episode_env(cfg, &env, seed),
                    seed,
                    world: None,
                }
            })
            .collect();
        let mut policy = LearnerPolicy {
            learner: &learner,
            rng: ChaCha8Rng::seed_from_u64(rng.random()),
        };
        let data = rollout::run(&episodes, &mut policy, false, true)?;
        let rewards: Vec<f64> = data
            .trajectories
            .iter()
            .flatten()
            .map(|t| t.reward as f64)
            .collect();
        let stats = learner.update(&data.trajectories);
        let decisions_per_s = data.decisions as f64 / started.elapsed().as_secs_f64().max(1e-9);
        let evaluate =
            cfg.eval_every > 0 && ((update + 1) % cfg.eval_every == 0 || update + 1 == cfg.updates);
        let eval = if evaluate {
            let mut greedy = LearnerPolicy {
                learner: &learner,
                rng: ChaCha8Rng::seed_from_u64(0),
            };
            let avg = evaluate_on_cumberland(&mut greedy)?;
            let path = out.join("checkpoint.safetensors");
            learner.save(&path)?;
            avg
        } else {
            f64::NAN
        };
        let row = UpdateRow {
            update,
            mean_reward: rewards.iter().sum::<f64>() / rewards.len().max(1) as f64,
            policy_loss: stats.policy_loss as f64,
            value_loss: stats.value_loss as f64,
            entropy: stats.entropy as f64,
            approx_kl: stats.approx_kl as f64,
            clip_fraction: stats.clip_fraction as f64,
            decisions_per_s,
            eval_avg_idleness_s: eval,
        };
        writeln!(
            csv,
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.1},{:.3}",
            row.update,
            row.mean_reward,
            row.policy_loss,
            row.value_loss,
            row.entropy,
            row.approx_kl,
            row.clip_fraction,
            row.decisions_per_s,
            row.eval_avg_idleness_s
        )
        .map_err(io(&csv_path))?;
        on_update(&row);
        rows.push(row);
    }
    let path = out.join("checkpoint.safetensors");
    learner.save(&path)?;
    Ok((learner, rows))
}
