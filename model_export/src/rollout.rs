//! Running episodes with a policy: several environments in lock-step, so
//! that the decisions pending across them go through the network as one
//! batch. Used to collect training data and to evaluate greedily.
//!
//! It collects and must not learn: it runs a frozen `Snapshot` or any `Policy`,
//! and the trajectories go to `Learner::update` (`train` calls it).

use std::time::Instant;

use firmware_agent::inform::InformationModel;
use firmware_agent::map::Map;
use firmware_agent::strategy::StrategyKind;
use hil_sim::scenario::{RunOutput, Scenario, ScenarioError};
use hil_sim::world::{Start, WorldConfig, WorldSummary};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::batch::ObsBatch;
use crate::env::{Closed, EnvConfig, EnvError, PatrolEnv, Step};
use crate::mappo::{Learner, Snapshot, Transition};

/// What decides: the actor (and, for training, the critic's value).
pub trait Policy {
    /// An action index and its log-probability per graph of `batch`.
    fn act(&mut self, batch: &ObsBatch, greedy: bool) -> Vec<(usize, f32)>;
    /// The critic's value of each state (0 if there is no critic).
    fn values(&mut self, states: &[Vec<f32>]) -> Vec<f32>;
}

/// A frozen policy acting in episodes, sampling with a seeded stream.
pub struct LearnerPolicy {
    pub snapshot: Snapshot,
    pub rng: ChaCha8Rng,
}

impl LearnerPolicy {
    /// `learner`'s networks as they are now; `seed` drives the sampling.
    pub fn new(learner: &Learner, seed: u64) -> LearnerPolicy {
        LearnerPolicy {
            snapshot: learner.snapshot(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Policy for LearnerPolicy {
    fn act(&mut self, batch: &ObsBatch, greedy: bool) -> Vec<(usize, f32)> {
        self.snapshot.act(batch, &mut self.rng, greedy)
    }
    fn values(&mut self, states: &[Vec<f32>]) -> Vec<f32> {
        self.snapshot.values(states)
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

/// One episode to run.
pub struct Episode<'m> {
    pub map: &'m Map,
    pub env: EnvConfig,
    pub seed: u64,
    /// Explicit starts and world (evaluation); `None` for a training episode.
    pub world: Option<(WorldConfig, Vec<Start>)>,
}

/// What the episodes produced.
pub struct Rollout {
    /// One trajectory per (episode, agent), in time order, episode by
    /// episode (agents without a decision have none).
    pub trajectories: Vec<Vec<Transition>>,
    /// The episode (index into the episodes run) of each trajectory.
    pub trajectory_episode: Vec<usize>,
    pub summaries: Vec<WorldSummary>,
    /// Per-second idleness series of each episode (if its world recorded).
    pub series: Vec<Vec<hil_sim::metrics::Sample>>,
    pub decisions: u64,
}

/// Runs `episodes` to the end with `policy`. With `keep` the transitions are
/// kept for training.
pub fn run(
    episodes: &[Episode],
    policy: &mut dyn Policy,
    greedy: bool,
    keep: bool,
) -> Result<Rollout, EnvError> {
    let mut envs = Vec::with_capacity(episodes.len());
    for e in episodes {
        envs.push(match &e.world {
            None => PatrolEnv::new(e.map, e.env.clone(), e.seed)?,
            Some((w, starts)) => {
                PatrolEnv::with_world(e.map, e.env.clone(), w.clone(), starts.clone())?
            }
        });
    }
    let agents: Vec<usize> = episodes.iter().map(|e| e.env.agents).collect();
    let mut pending: Vec<Vec<Option<Transition>>> = agents
        .iter()
        .map(|&a| (0..a).map(|_| None).collect())
        .collect();
    let mut trajectories: Vec<Vec<Vec<Transition>>> =
        agents.iter().map(|&a| vec![Vec::new(); a]).collect();
    let mut done = vec![false; envs.len()];
    let mut decisions = 0;
    loop {
        let mut batch = ObsBatch::new();
        let mut states = Vec::new();
        let mut who = Vec::new();
        let mut singles = Vec::new();
        for (e, env) in envs.iter_mut().enumerate() {
            if done[e] {
                continue;
            }
            let (closed, agent) = match env.step()? {
                Step::Decide { agent, closed } => (closed, Some(agent)),
                Step::Done { closed } => (closed, None),
            };
            close(&mut pending[e], &mut trajectories[e], &closed);
            match agent {
                Some(a) => {
                    let mut single = ObsBatch::new();
                    single.push(env.observation());
                    batch.extend(&single);
                    states.push(env.global_state().to_vec());
                    who.push((e, a));
                    singles.push(single);
                }
                None => done[e] = true,
            }
        }
        if who.is_empty() {
            break;
        }
        let actions = policy.act(&batch, greedy);
        let values = if keep {
            policy.values(&states)
        } else {
            vec![0.0; who.len()]
        };
        for (k, ((e, a), single)) in who.into_iter().zip(singles).enumerate() {
            let (action, log_prob) = actions[k];
            decisions += 1;
            if keep {
                pending[e][a] = Some(Transition {
                    obs: single,
                    state: std::mem::take(&mut states[k]),
                    action,
                    log_prob,
                    value: values[k],
                    reward: 0.0,
                    dt: 0.0,
                    done: false,
                });
            }
            envs[e].act(a, action);
        }
    }
    let summaries = envs.iter().map(|e| e.world().summary()).collect();
    let series = envs
        .iter_mut()
        .map(|e| e.world_mut().take_series())
        .collect();
    let (trajectory_episode, trajectories) = trajectories
        .into_iter()
        .enumerate()
        .flat_map(|(e, agents)| agents.into_iter().map(move |t| (e, t)))
        .filter(|(_, t)| !t.is_empty())
        .unzip();
    Ok(Rollout {
        trajectories,
        trajectory_episode,
        summaries,
        series,
        decisions,
    })
}

/// [`run`] on `workers` threads: episode `i` goes to worker `i % workers`,
/// which runs its episodes in lock-step with its own policy,
/// `policy_for(worker)`. The result is in episode order, as [`run`] gives
/// it, and the same for the same episodes, policies and number of workers
/// (each worker's episodes and sampling stream are fixed by them).
pub fn run_parallel<P: Policy + Send>(
    episodes: &[Episode],
    workers: usize,
    policy_for: impl Fn(usize) -> P + Sync,
    greedy: bool,
    keep: bool,
) -> Result<Rollout, EnvError> {
    let workers = workers.clamp(1, episodes.len().max(1));
    if workers == 1 {
        return run(episodes, &mut policy_for(0), greedy, keep);
    }
    let results: Vec<Result<(Vec<usize>, Rollout), EnvError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                let policy_for = &policy_for;
                scope.spawn(move || {
                    let mine: Vec<usize> = (w..episodes.len()).step_by(workers).collect();
                    let subset: Vec<Episode> = mine
                        .iter()
                        .map(|&i| {
                            let e = &episodes[i];
                            Episode {
                                map: e.map,
                                env: e.env.clone(),
                                seed: e.seed,
                                world: e.world.clone(),
                            }
                        })
                        .collect();
                    run(&subset, &mut policy_for(w), greedy, keep).map(|r| (mine, r))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    let n = episodes.len();
    let mut summaries: Vec<Option<WorldSummary>> = vec![None; n];
    let mut series: Vec<Vec<hil_sim::metrics::Sample>> = vec![Vec::new(); n];
    let mut tagged: Vec<(usize, Vec<Transition>)> = Vec::new();
    let mut decisions = 0;
    for r in results {
        let (mine, r) = r?;
        decisions += r.decisions;
        for (k, (summary, s)) in r.summaries.into_iter().zip(r.series).enumerate() {
            summaries[mine[k]] = Some(summary);
            series[mine[k]] = s;
        }
        tagged.extend(
            r.trajectory_episode
                .into_iter()
                .map(|k| mine[k])
                .zip(r.trajectories),
        );
    }
    // Episode by episode; within one, the worker's agent order.
    tagged.sort_by_key(|(e, _)| *e);
    let (trajectory_episode, trajectories) = tagged.into_iter().unzip();
    Ok(Rollout {
        trajectories,
        trajectory_episode,
        summaries: summaries
            .into_iter()
            .map(|s| s.expect("every episode ran on a worker"))
            .collect(),
        series,
        decisions,
    })
}

/// Why a scenario could not be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error(transparent)]
    Env(#[from] EnvError),
}

/// Runs `policy` on a `hil-sim` scenario — its map, start positions and
/// faults (the scenario's strategy is not used) — and reports it like
/// `hil-sim run`, under the name `magec`. This is how a trained policy is
/// evaluated.
pub fn run_scenario(
    scenario: &Scenario,
    policy: &mut dyn Policy,
    greedy: bool,
    record_series: bool,
) -> Result<RunOutput, EvalError> {
    let map = firmware_agent::map::load(&scenario.map).map_err(ScenarioError::from)?;
    run_scenario_on(scenario, map, policy, greedy, record_series)
}

/// [`run_scenario`] on `map`, a map held in memory (`scenario.map` only
/// names it).
pub fn run_scenario_on(
    scenario: &Scenario,
    map: Map,
    policy: &mut dyn Policy,
    greedy: bool,
    record_series: bool,
) -> Result<RunOutput, EvalError> {
    let started = Instant::now();
    // Placing the robots needs no strategy (and must not load an ONNX
    // actor: the policy here is the caller's).
    let placing = Scenario {
        strategy: StrategyKind::Cyclic,
        ..scenario.clone()
    };
    let (map, _, starts) = placing.prepare_on(map)?;
    let env = EnvConfig {
        agents: scenario.agents,
        speed_mps: scenario.speed_mps,
        obs_radius_m: scenario.obs_radius_m,
        comms: scenario.comms,
        episode_s: scenario.duration_s,
        attrition_s: scenario.attrition_s.clone(),
        ..EnvConfig::default()
    };
    // The learned policy's information model unless the scenario sets one.
    let world = WorldConfig {
        info: scenario.info.unwrap_or(InformationModel::ONBOARD),
        ..scenario.world_config(record_series)
    };
    let info = world.info.label();
    let episode = Episode {
        map: &map,
        env,
        seed: scenario.seed,
        world: Some((world, starts)),
    };
    let mut r = run(&[episode], policy, greedy, false)?;
    Ok(RunOutput {
        summary: r.summaries.remove(0),
        map: map.name().to_string(),
        strategy: "magec".into(),
        info,
        seed: scenario.seed,
        wall_s: started.elapsed().as_secs_f64(),
        series: r.series.remove(0),
    })
}

fn close(pending: &mut [Option<Transition>], out: &mut [Vec<Transition>], closed: &[Closed]) {
    for c in closed {
        if let Some(mut t) = pending[c.agent].take() {
            t.reward += c.reward as f32;
            t.dt = c.dt as f32;
            t.done = c.done;
            out[c.agent].push(t);
        }
    }
}
