//! Running episodes with a policy: several environments in lock-step, so
//! that the decisions pending across them go through the network as one
//! batch. Used to collect training data and to evaluate greedily.

use std::time::Instant;

use firmware_agent::map::Map;
use hil_sim::scenario::{RunOutput, Scenario, ScenarioError};
use hil_sim::world::{Start, WorldConfig, WorldSummary};

use crate::batch::ObsBatch;
use crate::env::{Closed, EnvConfig, EnvError, PatrolEnv, Step};
use crate::mappo::Transition;

/// What decides: the actor (and, for training, the critic's value).
pub trait Policy {
    /// An action index and its log-probability per graph of `batch`.
    fn act(&mut self, batch: &ObsBatch, greedy: bool) -> Vec<(usize, f32)>;
    /// The critic's value of each state (0 if there is no critic).
    fn values(&mut self, states: &[Vec<f32>]) -> Vec<f32>;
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
    /// One trajectory per (episode, agent), in time order.
    pub trajectories: Vec<Vec<Transition>>,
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
    Ok(Rollout {
        trajectories: trajectories
            .into_iter()
            .flatten()
            .filter(|t| !t.is_empty())
            .collect(),
        summaries,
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
    let started = Instant::now();
    let (map, _, starts) = scenario.prepare()?;
    let env = EnvConfig {
        agents: scenario.agents,
        speed_mps: scenario.speed_mps,
        obs_radius_m: scenario.obs_radius_m,
        comms: scenario.comms,
        episode_s: scenario.duration_s,
        attrition_s: scenario.attrition_s.clone(),
        // Only the actor acts here; the critic's state just has to fit.
        critic_max_nodes: map.node_count(),
        ..EnvConfig::default()
    };
    let episode = Episode {
        map: &map,
        env,
        seed: scenario.seed,
        world: Some((scenario.world_config(record_series), starts)),
    };
    let mut r = run(&[episode], policy, greedy, false)?;
    Ok(RunOutput {
        summary: r.summaries.remove(0),
        map: map.name().to_string(),
        strategy: "magec".into(),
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
