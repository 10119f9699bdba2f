//! The results of an experiment on disk, keyed by scenario and seed:
//!
//! - `runs/<key>.json`: one finished run (its scenario and every metric);
//! - `timeseries/<key>.csv`: its per-second idleness;
//! - `runs.csv`: one row per run of the suite, rebuilt after every invocation.
//!
//! A run is finished when both files read back. The series is written first
//! and the run file last, through a temporary name and a rename, so a run
//! interrupted half-way is run again rather than taken as done.
//!
//! It owns the layout, the run keys and the records; it must not run a scenario
//! or decide which runs to do: the experiment's `run` asks it what is finished.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::suite::{Radius, join_times};
use crate::metrics::{Sample, write_timeseries};
use crate::scenario::{RunOutput, Scenario};

/// The share of the run, at its end, that "idleness at the end" averages
/// over: one sample at the last second is noisy (a robot arriving halves a
/// node's contribution), the paper's curves are averages of three runs.
pub const TAIL_FRACTION: f64 = 0.1;

/// One finished run: every scenario parameter and every metric. A row of
/// `runs.csv`, so it stays flat.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// `scenario_id` and seed: the run's file name.
    pub key: String,
    /// Every parameter but the seed: runs with the same id are one setting.
    pub scenario_id: String,
    pub map: String,
    pub agents: usize,
    pub strategy: String,
    /// The information model (`firmware_agent::inform`), as a label.
    pub info: String,
    pub model: String,
    pub duration_s: f64,
    pub speed_mps: f64,
    pub speed_noise: f64,
    pub obs_radius_m: Radius,
    pub comms: f64,
    pub burst: Option<f64>,
    /// Attrition times in seconds, `;`-separated; empty for none.
    pub attrition_s: String,
    pub start: String,
    pub seed: u64,
    /// Time-averaged idleness (mean over nodes, integrated exactly), s.
    pub avg_idleness_s: f64,
    pub avg_idleness_sampled_s: f64,
    /// Mean idleness over the last [`TAIL_FRACTION`] of the run, s.
    pub tail_idleness_s: f64,
    /// Mean idleness at the last instant, s.
    pub final_avg_idleness_s: f64,
    pub mean_interval_s: f64,
    pub stddev_interval_s: f64,
    pub worst_idleness_s: f64,
    pub stddev_idleness_s: f64,
    pub visits: u64,
    pub intervals: u64,
    pub decisions: u64,
    pub agents_lost: usize,
    pub messages_sent: u64,
    pub messages_delivered: u64,
    pub messages_dropped: u64,
    pub messages_ignored: u64,
    pub invalid_goals: u64,
    pub sim_s: f64,
}

/// What `runs/<key>.json` holds: the record and how long it took (kept out
/// of `runs.csv`, which depends only on the scenarios and seeds).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StoredRun {
    pub record: RunRecord,
    pub wall_s: f64,
}

/// The id of a scenario without its seed: a readable part and the first
/// 8 bytes (hex) of a SHA-256 over every parameter, so a changed duration or
/// model path never reuses old results.
pub fn scenario_id(s: &Scenario) -> String {
    let unseeded = Scenario {
        seed: 0,
        model: model_hash(s),
        info: Some(s.info()),
        ..s.clone()
    };
    let json = serde_json::to_string(&unseeded).unwrap_or_default();
    let hash = Sha256::digest(json.as_bytes());
    let map: String = Path::new(&s.map)
        .file_stem()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let radius = if s.obs_radius_m.is_finite() {
        format!("{}", s.obs_radius_m)
    } else {
        "inf".into()
    };
    let attrition = if s.attrition_s.is_empty() {
        "none".to_string()
    } else {
        join_times(&s.attrition_s, "_")
    };
    format!(
        "{}-{map}-n{}-r{radius}-c{}-a{attrition}-{}",
        s.strategy.name(),
        s.agents,
        s.comms * 100.0,
        hex::encode(&hash[..8])
    )
}

/// The actor file a run uses: only MAGEC's runs have one, so a changed
/// model does not invalidate the classic strategies' results.
fn model_of(s: &Scenario) -> String {
    if s.strategy == firmware_agent::strategy::StrategyKind::Magec {
        s.model.clone()
    } else {
        String::new()
    }
}

/// What identifies MAGEC's actor in a run's id: the SHA-256 of the file's
/// bytes (a retrained model under the same name never reuses old runs);
/// the name when the file cannot be read (the run then fails anyway).
fn model_hash(s: &Scenario) -> String {
    if s.strategy != firmware_agent::strategy::StrategyKind::Magec {
        return String::new();
    }
    actor_digest(&s.model)
}

/// `sha256:…` of the actor file a MAGEC run named `model` reads (a shipped
/// name: the bytes built into this binary), or the name itself when the
/// file cannot be read.
pub(crate) fn actor_digest(model: &str) -> String {
    match firmware_agent::policy::model_bytes(model) {
        Ok(bytes) => format!("sha256:{}", hex::encode(Sha256::digest(&bytes))),
        Err(_) => model.to_string(),
    }
}

/// The key of one run: its scenario id and seed.
pub fn run_key(s: &Scenario) -> String {
    format!("{}-s{}", scenario_id(s), s.seed)
}

impl RunRecord {
    /// The record of `out`, the run of `scenario`.
    pub fn new(scenario: &Scenario, out: &RunOutput) -> RunRecord {
        let s = &out.summary;
        let i = &s.idleness;
        RunRecord {
            key: run_key(scenario),
            scenario_id: scenario_id(scenario),
            map: scenario.map.clone(),
            agents: scenario.agents,
            strategy: scenario.strategy.name().to_string(),
            info: scenario.info().label(),
            model: model_of(scenario),
            duration_s: scenario.duration_s,
            speed_mps: scenario.speed_mps,
            speed_noise: scenario.speed_noise,
            obs_radius_m: Radius(scenario.obs_radius_m),
            comms: scenario.comms,
            burst: scenario.burst,
            attrition_s: join_times(&scenario.attrition_s, ";"),
            start: serde_json::to_value(scenario.start)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
            seed: scenario.seed,
            avg_idleness_s: i.avg_idleness_s,
            avg_idleness_sampled_s: i.avg_idleness_sampled_s,
            tail_idleness_s: tail_idleness(&out.series, scenario.duration_s)
                .unwrap_or(i.final_avg_idleness_s),
            final_avg_idleness_s: i.final_avg_idleness_s,
            mean_interval_s: i.mean_interval_s,
            stddev_interval_s: i.stddev_interval_s,
            worst_idleness_s: i.worst_idleness_s,
            stddev_idleness_s: i.stddev_idleness_s,
            visits: i.visits,
            intervals: i.intervals,
            decisions: s.decisions,
            agents_lost: s.agents_lost,
            messages_sent: s.messages_sent,
            messages_delivered: s.messages_delivered,
            messages_dropped: s.messages_dropped,
            messages_ignored: s.messages_ignored,
            invalid_goals: s.invalid_goals,
            sim_s: s.sim_s,
        }
    }
}

/// Mean of the per-second idleness over the last [`TAIL_FRACTION`] of a run
/// of `duration_s`; `None` when no sample falls there.
pub fn tail_idleness(series: &[Sample], duration_s: f64) -> Option<f64> {
    let from = duration_s * (1.0 - TAIL_FRACTION);
    let tail: Vec<f64> = series
        .iter()
        .filter(|s| s.t_s > from)
        .map(|s| s.avg_idleness_s)
        .collect();
    (!tail.is_empty()).then(|| tail.iter().sum::<f64>() / tail.len() as f64)
}

/// The result directory of an experiment.
#[derive(Clone, Debug)]
pub struct Store {
    dir: PathBuf,
}

impl Store {
    /// Opens (creating) `dir` with its `runs/` and `timeseries/`.
    pub fn open(dir: &Path) -> std::io::Result<Store> {
        std::fs::create_dir_all(dir.join("runs"))?;
        std::fs::create_dir_all(dir.join("timeseries"))?;
        Ok(Store {
            dir: dir.to_path_buf(),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn run_path(&self, key: &str) -> PathBuf {
        self.dir.join("runs").join(format!("{key}.json"))
    }

    pub fn series_path(&self, key: &str) -> PathBuf {
        self.dir.join("timeseries").join(format!("{key}.csv"))
    }

    /// The finished run `key` with its series, if both read back.
    pub fn load(&self, key: &str) -> Option<(StoredRun, Vec<Sample>)> {
        let text = std::fs::read_to_string(self.run_path(key)).ok()?;
        let run: StoredRun = serde_json::from_str(&text).ok()?;
        let series = read_series(&self.series_path(key)).ok()?;
        (run.record.key == key).then_some((run, series))
    }

    /// Saves a finished run: the series, then the run file (atomically).
    pub fn save(&self, run: &StoredRun, series: &[Sample]) -> std::io::Result<()> {
        let key = &run.record.key;
        write_timeseries(&self.series_path(key), series)?;
        let path = self.run_path(key);
        let tmp = path.with_extension("json.tmp");
        let json = serde_json::to_string_pretty(run).map_err(std::io::Error::other)?;
        std::fs::write(&tmp, json + "\n")?;
        std::fs::rename(&tmp, &path)
    }

    /// Writes `runs.csv`: the given records, sorted by key.
    pub fn write_runs_csv(&self, records: &[&RunRecord]) -> Result<PathBuf, csv::Error> {
        let mut sorted = records.to_vec();
        sorted.sort_by(|a, b| a.key.cmp(&b.key));
        let path = self.dir.join("runs.csv");
        let mut w = csv::Writer::from_path(&path)?;
        for r in sorted {
            w.serialize(r)?;
        }
        w.flush()?;
        Ok(path)
    }
}

/// Reads a per-second series written by [`write_timeseries`].
pub fn read_series(path: &Path) -> Result<Vec<Sample>, csv::Error> {
    csv::Reader::from_path(path)?.deserialize().collect()
}

/// Reads `runs.csv` back.
pub fn read_runs_csv(path: &Path) -> Result<Vec<RunRecord>, csv::Error> {
    csv::Reader::from_path(path)?.deserialize().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_agent::strategy::StrategyKind;

    fn scenario() -> Scenario {
        Scenario {
            strategy: StrategyKind::Sebs,
            duration_s: 120.0,
            ..Scenario::default()
        }
    }

    #[test]
    fn keys_name_the_scenario_and_change_with_any_parameter() {
        let s = scenario();
        let key = run_key(&s);
        assert!(
            key.starts_with("sebs-cumberland-n6-r40-c10-a300_1100-"),
            "{key}"
        );
        assert!(key.ends_with("-s0"), "{key}");
        let other_seed = Scenario {
            seed: 3,
            ..s.clone()
        };
        assert_eq!(scenario_id(&s), scenario_id(&other_seed));
        let longer = Scenario {
            duration_s: 121.0,
            ..s.clone()
        };
        assert_ne!(scenario_id(&s), scenario_id(&longer));
        let inf = Scenario {
            obs_radius_m: f64::INFINITY,
            ..s
        };
        assert!(scenario_id(&inf).contains("-rinf-"));
    }

    #[test]
    fn a_run_round_trips_through_the_store_and_runs_csv() {
        let dir = std::env::temp_dir().join(format!("magec-store-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let store = Store::open(&dir).unwrap();
        let s = Scenario {
            obs_radius_m: f64::INFINITY,
            ..scenario()
        };
        let out = s.run(true).unwrap();
        let run = StoredRun {
            record: RunRecord::new(&s, &out),
            wall_s: out.wall_s,
        };
        assert!(store.load(&run.record.key).is_none());
        store.save(&run, &out.series).unwrap();
        let (back, series) = store.load(&run.record.key).unwrap();
        assert_eq!(back.record, run.record);
        assert_eq!(series.len(), out.series.len());
        let csv = store.write_runs_csv(&[&run.record]).unwrap();
        assert_eq!(read_runs_csv(&csv).unwrap(), vec![run.record.clone()]);
        // A torn run file is not a finished run.
        std::fs::write(
            dir.join("runs").join(format!("{}.json", run.record.key)),
            "{",
        )
        .unwrap();
        assert!(store.load(&run.record.key).is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_tail_averages_the_last_tenth() {
        let series: Vec<Sample> = (1..=100)
            .map(|t| Sample {
                t_s: t as f64,
                avg_idleness_s: t as f64,
                max_idleness_s: 0.0,
                stddev_idleness_s: 0.0,
                agents_alive: 1,
            })
            .collect();
        // Seconds 91..=100.
        assert_eq!(tail_idleness(&series, 100.0), Some(95.5));
        assert_eq!(tail_idleness(&[], 100.0), None);
    }
}
