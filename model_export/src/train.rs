//! The training loop: draw training graphs, collect episodes with the current
//! policy, update with PPO, log a CSV row per update, score the policy on
//! the validation set now and then, and checkpoint so that a run stopped at
//! any point resumes exactly.
//!
//! # Files of a run (`out/`)
//!
//! - `config.toml`: the configuration the run was started with; a resumed
//!   run must be given the same one;
//! - `progress.csv`: one row per update ([`UpdateRow`]);
//! - `checkpoint.safetensors` + `checkpoint.optim`: the latest checkpoint,
//!   every `checkpoint_every` updates and at the end ([`Learner::save`]);
//! - `best.safetensors`: the checkpoint with the best validation score so
//!   far (selection by validation alone: no test map is ever evaluated
//!   during training).
//!
//! # Resuming
//!
//! Everything random in an update is drawn from streams derived from the
//! seed and the update's number (the training graphs and episodes from the
//! episode's number, the policy's sampling and the mini-batch shuffle from
//! the update's), and the checkpoint keeps the networks, both optimisers'
//! moments, the value normaliser and the update count. A run resumed from
//! its checkpoint after update `k` therefore gives the same weights, bit for
//! bit, as one that never stopped (`tests/training.rs`); the rows of
//! `progress.csv` written after the checkpoint are dropped and written again.

use std::io::Write;
use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use firmware_agent::map::{self, Map};
use hil_sim::world::derive_seed;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::TrainConfig;
use crate::env::{EnvConfig, STATE_DIM};
use crate::error::TrainError;
use crate::mappo::Learner;
use crate::rollout::{self, Episode, LearnerPolicy, Policy};
use crate::validation::ValidationSet;

/// One row of the learning curve.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct UpdateRow {
    pub update: usize,
    pub mean_reward: f64,
    pub policy_loss: f64,
    pub value_loss: f64,
    /// Of the returns by the values predicted while acting (before the update).
    pub explained_variance: f64,
    pub actor_grad_norm: f64,
    pub critic_grad_norm: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    /// Decisions collected per second of this update's wall-clock (rollout
    /// and PPO update together).
    pub decisions_per_s: f64,
    /// The validation score ([`ValidationSet::score`]; NaN when not scored
    /// this update).
    pub validation: f64,
}

const CSV_HEADER: &str = "update,mean_reward,policy_loss,value_loss,explained_variance,actor_grad_norm,critic_grad_norm,entropy,approx_kl,clip_fraction,decisions_per_s,validation";

impl UpdateRow {
    fn csv(&self) -> String {
        format!(
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.1},{:.5}",
            self.update,
            self.mean_reward,
            self.policy_loss,
            self.value_loss,
            self.explained_variance,
            self.actor_grad_norm,
            self.critic_grad_norm,
            self.entropy,
            self.approx_kl,
            self.clip_fraction,
            self.decisions_per_s,
            self.validation
        )
    }
}

/// Seed streams of a run (with [`derive_seed`] on the run's seed): training
/// graph `k` is drawn from stream `GRAPH_STREAM + k` and training episode
/// `k` from `EPISODE_STREAM + k`, so both stay below
/// [`crate::validation::VALIDATION_STREAM`] for any run of fewer than
/// [`MAX_TRAINING_EPISODES`] episodes: validation never shares a seed with
/// training.
const GRAPH_STREAM: u64 = 10_000;
const EPISODE_STREAM: u64 = 1 << 32;
const POLICY_STREAM: u64 = 20_000;
/// The most episodes a run may collect (see the seed streams).
pub const MAX_TRAINING_EPISODES: u64 = 1 << 31;

/// The training graph for episode number `index` of the run.
pub fn training_graph(cfg: &TrainConfig, index: usize) -> Result<Map, TrainError> {
    let which = index / cfg.graphs.new_graph_every.max(1);
    training_graph_with_seed(
        cfg,
        which,
        derive_seed(cfg.seed, GRAPH_STREAM + which as u64),
    )
}

/// Graph number `which` of the configured families, drawn with `seed`
/// (family, node count and spacing as `GraphConfig` says).
pub fn training_graph_with_seed(
    cfg: &TrainConfig,
    which: usize,
    seed: u64,
) -> Result<Map, TrainError> {
    let g = &cfg.graphs;
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, which as u64));
    let family = g.families[rng.random_range(0..g.families.len())];
    let (lo, hi) = (g.min_nodes as f64, g.max_nodes as f64);
    let nodes = (lo * (hi / lo).powf(rng.random::<f64>())).round() as usize;
    let nodes = nodes.clamp(g.min_nodes, g.max_nodes);
    let spacing_m = rng.random_range(g.min_spacing_m..=g.max_spacing_m);
    map::generate(family, nodes, spacing_m, seed).map_err(|e| {
        TrainError::Graph(format!(
            "{} of {nodes} nodes (seed {seed}): {e}",
            family.name()
        ))
    })
}

/// The seed of training episode number `index`.
pub fn episode_seed(cfg: &TrainConfig, index: usize) -> u64 {
    derive_seed(cfg.seed, EPISODE_STREAM + index as u64)
}

/// One training episode's team size, attrition times, delivery, losses and
/// radius, drawn from the configured ranges with the episode's seed.
fn episode_env(cfg: &TrainConfig, base: &EnvConfig, map: &Map, seed: u64) -> EnvConfig {
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 1));
    let e = &cfg.env;
    let lo = e.agents;
    let hi = e.agents_max.max(lo);
    let agents = rng.random_range(lo..=hi);
    let lost = rng.random_range(0..=e.attrition_max.min(agents - 1));
    let comms = match e.comms_min {
        Some(c) if c < e.comms => rng.random_range(c..=e.comms),
        _ => e.comms,
    };
    let burst =
        (rng.random::<f64>() < e.burst_chance).then(|| rng.random_range(e.burst_min..=e.burst_max));
    // Drawn only when configured, so that other runs keep their streams.
    let full = e.comms_full_chance > 0.0 && rng.random::<f64>() < e.comms_full_chance;
    let (comms, burst) = if full {
        (e.comms, None)
    } else {
        (comms, burst)
    };
    let obs_radius_m = match e.obs_radius_min_m {
        Some(r) if r < e.obs_radius_m => rng.random_range(r..=e.obs_radius_m),
        _ => e.obs_radius_m,
    };
    let mean_edge = map.total_edge_length() as f64 / map.edge_count().max(1) as f64;
    let cover_s = map.node_count() as f64 * mean_edge / (agents as f64 * e.speed_mps);
    let episode_s = (e.episode_cover_factor * cover_s)
        .max(base.episode_s)
        .min(e.episode_max_s);
    // Attrition at uniformly random times of the episode.
    let mut attrition_s: Vec<f64> = (0..lost).map(|_| rng.random::<f64>() * episode_s).collect();
    attrition_s.sort_by(f64::total_cmp);
    EnvConfig {
        agents,
        attrition_s,
        comms,
        burst,
        obs_radius_m,
        episode_s,
        ..base.clone()
    }
}

/// The evaluation of the learning curve (model card): Cumberland, 6 robots, 0.52 m/s, 1800 s,
/// radius 40 m, 10 % comms, no attrition, greedy, seed 0. A test map: never
/// used by training or by the choice of a checkpoint.
pub fn evaluate_on_cumberland(policy: &mut dyn Policy) -> Result<f64, TrainError> {
    let scenario = hil_sim::scenario::Scenario {
        attrition_s: vec![],
        ..hil_sim::scenario::Scenario::default()
    };
    let out = rollout::run_scenario(&scenario, policy, true, false)?;
    Ok(out.summary.idleness.avg_idleness_s)
}

/// How a run starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// Fresh networks; `out/` must not hold a run already.
    Fresh,
    /// From `out/checkpoint.safetensors`, exactly where it stopped.
    Resume,
}

/// Trains as `cfg` says, writing the run's files into `out` (see the module
/// documentation). `on_update` sees every row; returning
/// `ControlFlow::Break` stops the run after that update (as an interrupt
/// would, without writing a checkpoint).
pub fn train(
    cfg: &TrainConfig,
    out: &Path,
    start: Start,
    mut on_update: impl FnMut(&UpdateRow) -> ControlFlow<()>,
) -> Result<(Learner, Vec<UpdateRow>), TrainError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| TrainError::Io { path, source }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let resume_error = |problem: String| TrainError::Resume {
        dir: out.to_path_buf(),
        problem,
    };
    let config_path = out.join("config.toml");
    let csv_path = out.join("progress.csv");
    let checkpoint = out.join("checkpoint.safetensors");
    let config_text = toml::to_string(cfg).map_err(|e| resume_error(e.to_string()))?;
    let (mut learner, mut rows) = match start {
        Start::Fresh => {
            if checkpoint.exists() {
                return Err(TrainError::Resume {
                    dir: out.to_path_buf(),
                    problem: "it holds a run already: resume it, or train into another folder"
                        .into(),
                });
            }
            std::fs::write(&config_path, &config_text).map_err(io(&config_path))?;
            (Learner::from_config(cfg, STATE_DIM)?, Vec::new())
        }
        Start::Resume => {
            let saved = std::fs::read_to_string(&config_path).map_err(io(&config_path))?;
            if saved != config_text {
                return Err(resume_error(format!(
                    "{} differs from this run's configuration",
                    config_path.display()
                )));
            }
            let learner = Learner::resume(&checkpoint)?;
            let rows = read_rows(&csv_path, learner.updates() as usize).map_err(resume_error)?;
            (learner, rows)
        }
    };
    let mut csv = std::fs::File::create(&csv_path).map_err(io(&csv_path))?;
    writeln!(csv, "{CSV_HEADER}").map_err(io(&csv_path))?;
    for row in &rows {
        writeln!(csv, "{}", row.csv()).map_err(io(&csv_path))?;
    }
    let validation = ValidationSet::new(cfg)?;
    let mut best = rows
        .iter()
        .map(|r| r.validation)
        .filter(|v| v.is_finite())
        .fold(f64::INFINITY, f64::min);
    let first_update = learner.updates() as usize;
    if (cfg.updates * cfg.episodes_per_update) as u64 > MAX_TRAINING_EPISODES {
        return Err(TrainError::Graph(format!(
            "{} episodes: at most {MAX_TRAINING_EPISODES} per run",
            cfg.updates * cfg.episodes_per_update
        )));
    }
    for update in first_update..cfg.updates {
        let started = Instant::now();
        let data = collect(cfg, &learner, update)?;
        let rewards: Vec<f64> = data
            .trajectories
            .iter()
            .flatten()
            .map(|t| t.reward as f64)
            .collect();
        let stats = learner.update(&data.trajectories);
        let decisions_per_s = data.decisions as f64 / started.elapsed().as_secs_f64().max(1e-9);
        let last = update + 1 == cfg.updates;
        let score = if cfg.eval_every > 0 && ((update + 1) % cfg.eval_every == 0 || last) {
            validation.score(&learner.snapshot())?
        } else {
            f64::NAN
        };
        if score < best {
            best = score;
            learner.save(&out.join("best.safetensors"))?;
        }
        let row = UpdateRow {
            update,
            mean_reward: rewards.iter().sum::<f64>() / rewards.len().max(1) as f64,
            policy_loss: stats.policy_loss as f64,
            value_loss: stats.value_loss as f64,
            explained_variance: stats.explained_variance as f64,
            actor_grad_norm: stats.actor_grad_norm as f64,
            critic_grad_norm: stats.critic_grad_norm as f64,
            entropy: stats.entropy as f64,
            approx_kl: stats.approx_kl as f64,
            clip_fraction: stats.clip_fraction as f64,
            decisions_per_s,
            validation: score,
        };
        writeln!(csv, "{}", row.csv()).map_err(io(&csv_path))?;
        if last || (cfg.checkpoint_every > 0 && (update + 1) % cfg.checkpoint_every == 0) {
            learner.save(&checkpoint)?;
        }
        let flow = on_update(&row);
        rows.push(row);
        if flow.is_break() {
            break;
        }
    }
    Ok((learner, rows))
}

/// The episodes of update `update`, collected with the learner's current
/// policy (sampling; the critic's values recorded): the rollout half of a
/// training update.
pub fn collect(
    cfg: &TrainConfig,
    learner: &Learner,
    update: usize,
) -> Result<rollout::Rollout, TrainError> {
    let env = cfg.env.env_config();
    let first = update * cfg.episodes_per_update;
    let maps: Vec<Map> = (first..first + cfg.episodes_per_update)
        .map(|i| training_graph(cfg, i))
        .collect::<Result<_, _>>()?;
    let episodes: Vec<Episode> = maps
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let seed = episode_seed(cfg, first + i);
            Episode {
                map: m,
                env: episode_env(cfg, &env, m, seed),
                seed,
                world: None,
            }
        })
        .collect();
    let snapshot = learner.snapshot();
    let seed = derive_seed(cfg.seed, POLICY_STREAM + update as u64);
    Ok(rollout::run_parallel(
        &episodes,
        cfg.rollout_threads,
        |worker| LearnerPolicy {
            snapshot: snapshot.clone(),
            rng: ChaCha8Rng::seed_from_u64(derive_seed(seed, worker as u64)),
        },
        false,
        true,
    )?)
}

/// Every row of a run's `progress.csv` (for a learning curve of a run
/// that was stopped before its end).
pub fn read_progress(path: &Path) -> Result<Vec<UpdateRow>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    read_rows(path, text.lines().count().saturating_sub(1))
}

/// The first `count` rows of a run's `progress.csv` (the updates its
/// checkpoint holds).
fn read_rows(path: &Path, count: usize) -> Result<Vec<UpdateRow>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines();
    if lines.next() != Some(CSV_HEADER) {
        return Err(format!(
            "{}: not this version's progress file",
            path.display()
        ));
    }
    let rows: Vec<UpdateRow> = lines
        .take(count)
        .enumerate()
        .map(|(k, line)| {
            parse_row(line).ok_or_else(|| format!("{}: bad row {}", path.display(), k + 2))
        })
        .collect::<Result<_, _>>()?;
    if rows.len() != count {
        return Err(format!(
            "{} has {} rows, the checkpoint {count} updates",
            path.display(),
            rows.len()
        ));
    }
    Ok(rows)
}

fn parse_row(line: &str) -> Option<UpdateRow> {
    let v: Vec<&str> = line.split(',').collect();
    if v.len() != 12 {
        return None;
    }
    let f = |i: usize| v[i].parse::<f64>().ok();
    Some(UpdateRow {
        update: v[0].parse().ok()?,
        mean_reward: f(1)?,
        policy_loss: f(2)?,
        value_loss: f(3)?,
        explained_variance: f(4)?,
        actor_grad_norm: f(5)?,
        critic_grad_norm: f(6)?,
        entropy: f(7)?,
        approx_kl: f(8)?,
        clip_fraction: f(9)?,
        decisions_per_s: f(10)?,
        validation: f(11)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `comms_full_chance` gives that share of episodes exactly `comms`
    /// with independent losses; without it, a uniform draw never does.
    #[test]
    fn a_share_of_episodes_has_complete_delivery() {
        let dir = env!("CARGO_MANIFEST_DIR");
        let mut cfg = TrainConfig::load(&format!("{dir}/configs/lean.toml")).unwrap();
        let map = map::generate(map::Family::Lattice, 20, 10.0, 3).unwrap();
        let base = cfg.env.env_config();
        let full = |cfg: &TrainConfig| {
            (0..400)
                .map(|seed| episode_env(cfg, &base, &map, seed))
                .filter(|e| e.comms == 1.0 && e.burst.is_none())
                .count()
        };
        assert_eq!(full(&cfg), 0);
        cfg.env.comms_full_chance = 0.3;
        let n = full(&cfg);
        assert!((90..=150).contains(&n), "{n} of 400 episodes");
    }
}
