//! Observations recorded from simulated patrols: the int8 calibration set
//! and the parity checks' inputs. Two maps, so that both the deployment
//! map and the training distribution are covered: Cumberland in the
//! headline scenario (6 robots, radius 40 m, 10 % of messages, robots lost
//! at 300 s and 1100 s), and a training lattice with 6 robots. The actor
//! samples its actions (seeded) so the patrols visit varied states.

use std::path::Path;

use firmware_agent::map::{self, LatticeParams, Map};
use hil_sim::scenario::Scenario;
use hil_sim::world::derive_seed;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::ExportError;
use crate::batch::ObsBatch;
use crate::env::EnvConfig;
use crate::mappo::{Learner, Snapshot};
use crate::rollout::{self, Episode, Policy};

/// Observations made on one map.
#[derive(Clone, Debug)]
pub struct Recording {
    pub map: Map,
    /// Robots in the fleet (the observations' largest number of agent nodes).
    pub agents: usize,
    /// Single-graph batches, in decision order.
    pub observations: Vec<ObsBatch>,
}

/// On-disk form: the map as `.graph` text, so a file stands alone.
#[derive(Serialize, Deserialize)]
struct RecordingFile {
    map_name: String,
    map_graph: String,
    agents: usize,
    observations: Vec<ObsBatch>,
}

/// The actor alone, sampling; no critic values (nothing is trained, and
/// the recording maps' global states need not fit the critic).
struct ActorPolicy {
    snapshot: Snapshot,
    rng: ChaCha8Rng,
}

impl Policy for ActorPolicy {
    fn act(&mut self, batch: &ObsBatch, greedy: bool) -> Vec<(usize, f32)> {
        self.snapshot.act(batch, &mut self.rng, greedy)
    }
    fn values(&mut self, states: &[Vec<f32>]) -> Vec<f32> {
        vec![0.0; states.len()]
    }
}

/// Records `per_map` observations on each map (see the module
/// documentation); the same seed gives the same observations.
pub fn record(learner: &Learner, per_map: usize, seed: u64) -> Result<Vec<Recording>, ExportError> {
    let failed = |e: String| ExportError::Calibration(format!("recording: {e}"));
    let headline = Scenario {
        seed,
        ..Scenario::default()
    };
    let (cumberland, _, starts) = headline.prepare().map_err(|e| failed(e.to_string()))?;
    let cumberland_env = EnvConfig {
        agents: headline.agents,
        speed_mps: headline.speed_mps,
        obs_radius_m: headline.obs_radius_m,
        comms: headline.comms,
        episode_s: headline.duration_s,
        attrition_s: headline.attrition_s.clone(),
        ..EnvConfig::default()
    };
    let lattice = map::lattice(&LatticeParams::default(), derive_seed(seed, 77))
        .map_err(|e| failed(e.to_string()))?;
    let lattice_env = EnvConfig {
        agents: headline.agents,
        ..EnvConfig::default()
    };
    let mut out = Vec::new();
    for (k, (map, env, world)) in [
        (
            cumberland,
            cumberland_env,
            Some((headline.world_config(false), starts)),
        ),
        (lattice, lattice_env, None),
    ]
    .into_iter()
    .enumerate()
    {
        let mut policy = ActorPolicy {
            snapshot: learner.snapshot(),
            rng: ChaCha8Rng::seed_from_u64(derive_seed(seed, 80 + k as u64)),
        };
        let mut observations = Vec::with_capacity(per_map);
        let mut episode = 0;
        while observations.len() < per_map {
            let e = Episode {
                map: &map,
                env: env.clone(),
                seed: derive_seed(seed, 1000 * k as u64 + episode),
                world: world.clone(),
            };
            let r =
                rollout::run(&[e], &mut policy, false, true).map_err(|e| failed(e.to_string()))?;
            if r.decisions == 0 {
                return Err(failed(format!(
                    "no decision in an episode on {}",
                    map.name()
                )));
            }
            observations.extend(r.trajectories.into_iter().flatten().map(|t| t.obs));
            episode += 1;
        }
        observations.truncate(per_map);
        out.push(Recording {
            agents: env.agents,
            map,
            observations,
        });
    }
    Ok(out)
}

/// Writes recordings as JSON.
pub fn save(recordings: &[Recording], path: &Path) -> Result<(), ExportError> {
    let files: Vec<RecordingFile> = recordings
        .iter()
        .map(|r| RecordingFile {
            map_name: r.map.name().to_string(),
            map_graph: map::to_graph_format(&r.map),
            agents: r.agents,
            observations: r.observations.clone(),
        })
        .collect();
    let json = serde_json::to_vec(&files).map_err(|e| ExportError::Calibration(e.to_string()))?;
    std::fs::write(path, json).map_err(|source| ExportError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Reads recordings written by [`save`]; every observation is checked.
pub fn load(path: &Path) -> Result<Vec<Recording>, ExportError> {
    let origin = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ExportError::Io {
        path: origin.clone(),
        source,
    })?;
    let bad = |what: String| ExportError::Calibration(format!("{origin}: {what}"));
    let files: Vec<RecordingFile> =
        serde_json::from_slice(&bytes).map_err(|e| bad(format!("not a recording: {e}")))?;
    files
        .into_iter()
        .map(|f| {
            let map = map::parse_graph(&f.map_name, f.map_graph.as_bytes())
                .map_err(|e| bad(e.to_string()))?;
            for (k, o) in f.observations.iter().enumerate() {
                crate::model::validate_batch(o)
                    .map_err(|e| bad(format!("{}: observation {k}: {e}", f.map_name)))?;
            }
            Ok(Recording {
                map,
                agents: f.agents,
                observations: f.observations,
            })
        })
        .collect()
}

/// Every observation of `recordings`, in order.
pub fn all_observations(recordings: &[Recording]) -> Vec<ObsBatch> {
    recordings
        .iter()
        .flat_map(|r| r.observations.iter().cloned())
        .collect()
}
