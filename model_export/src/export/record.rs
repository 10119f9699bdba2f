//! Observations recorded from simulated patrols: the int8 calibration set
//! and the parity checks' inputs, in two sets that share nothing.
//!
//! - [`Set::Calibration`]: what the activation ranges are computed from —
//!   two graphs of the training distribution (an office floor of 60 nodes
//!   and a lattice of 100, 6 robots, radius 40 m, 10 % delivered), drawn
//!   from the calibration seed. No shipped map: they are all test maps.
//! - [`Set::HeldOut`]: what the int8 file's agreement with f32 is measured
//!   on — Cumberland in the headline scenario (6 robots, radius 40 m, 10 %
//!   of messages, robots lost at 300 s and 1100 s) and a random geometric
//!   graph of 150 nodes, drawn from another seed stream.
//!
//! The actor samples its actions (seeded) so the patrols visit varied
//! states.
//!
//! It only records and stores observations; it must not compute ranges or
//! agreement from them (`quantise` and `parity` do), and it runs its patrols
//! through `rollout`, as training does.

use std::path::Path;

use firmware_agent::map::{self, Family, Map};
use hil_sim::scenario::Scenario;
use hil_sim::world::{Start, WorldConfig, derive_seed};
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

/// Which observations to record (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Set {
    Calibration,
    HeldOut,
}

/// Seed streams of the recording maps, apart from every training,
/// validation and episode stream.
const CALIBRATION_STREAM: u64 = 0xCA1_0000;
const HELD_OUT_STREAM: u64 = 0x4E1D_0000;

/// The maps of `set` with their environments and, for a scenario map, its
/// world and starts.
type RecordingMap = (Map, EnvConfig, Option<(WorldConfig, Vec<Start>)>);

fn maps_of(set: Set, seed: u64) -> Result<Vec<RecordingMap>, String> {
    let headline = Scenario {
        seed,
        ..Scenario::default()
    };
    let env = EnvConfig {
        agents: headline.agents,
        speed_mps: headline.speed_mps,
        obs_radius_m: headline.obs_radius_m,
        comms: headline.comms,
        episode_s: headline.duration_s,
        ..EnvConfig::default()
    };
    let generated = |family, nodes, stream: u64| {
        map::generate(family, nodes, 10.0, derive_seed(seed, stream))
            .map(|m| (m, env.clone(), None))
            .map_err(|e| e.to_string())
    };
    Ok(match set {
        Set::Calibration => vec![
            generated(Family::Office, 60, CALIBRATION_STREAM)?,
            generated(Family::Lattice, 100, CALIBRATION_STREAM + 1)?,
        ],
        Set::HeldOut => {
            let (cumberland, _, starts) = headline.prepare().map_err(|e| e.to_string())?;
            let cumberland_env = EnvConfig {
                attrition_s: headline.attrition_s.clone(),
                ..env.clone()
            };
            vec![
                (
                    cumberland,
                    cumberland_env,
                    Some((headline.world_config(false), starts)),
                ),
                generated(Family::Random, 150, HELD_OUT_STREAM)?,
            ]
        }
    })
}

/// Records `per_map` observations on each map of `set`; the same seed
/// gives the same observations.
pub fn record(
    learner: &Learner,
    set: Set,
    per_map: usize,
    seed: u64,
) -> Result<Vec<Recording>, ExportError> {
    let failed = |e: String| ExportError::Calibration(format!("recording: {e}"));
    let mut out = Vec::new();
    for (k, (map, env, world)) in maps_of(set, seed).map_err(failed)?.into_iter().enumerate() {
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
