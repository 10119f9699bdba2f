//! Figures over seeds: the statistics of a metric for one setting and
//! strategy, and the spread of its idleness over time.
//!
//! It computes in memory only: it must not read files (`store` does) nor format
//! anything (`report` does).

use std::collections::HashMap;

use firmware_agent::strategy::StrategyKind;
use serde::Serialize;

use super::store::{RunRecord, run_key};
use super::suite::Setting;
use crate::metrics::Sample;

/// A metric over seeds. `sd` is the sample standard deviation (n − 1; 0 for
/// one seed).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Stats {
    pub n: usize,
    pub mean: f64,
    pub sd: f64,
    pub min: f64,
    pub max: f64,
}

impl Stats {
    /// `None` without values.
    pub fn of(values: &[f64]) -> Option<Stats> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Some(Stats {
            n,
            mean,
            sd,
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

/// The idleness at one second over seeds: mean and the spread (min–max).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandPoint {
    pub t_s: f64,
    pub mean: f64,
    pub min: f64,
    pub max: f64,
}

/// Every finished run of an experiment, with its series, by key.
#[derive(Default)]
pub struct Results {
    runs: HashMap<String, (RunRecord, Vec<Sample>)>,
}

/// The runs of one setting with one strategy, one per finished seed.
pub struct Cell<'a> {
    pub strategy: StrategyKind,
    pub runs: Vec<&'a (RunRecord, Vec<Sample>)>,
}

impl Results {
    pub fn insert(&mut self, record: RunRecord, series: Vec<Sample>) {
        self.runs.insert(record.key.clone(), (record, series));
    }

    pub fn records(&self) -> impl Iterator<Item = &RunRecord> {
        self.runs.values().map(|r| &r.0)
    }

    /// The finished runs of `setting` with `strategy` over `seeds`.
    pub fn cell(&self, setting: &Setting, strategy: StrategyKind, seeds: &[u64]) -> Cell<'_> {
        Cell {
            strategy,
            runs: seeds
                .iter()
                .filter_map(|&seed| self.runs.get(&run_key(&setting.scenario(strategy, seed))))
                .collect(),
        }
    }
}

impl Cell<'_> {
    /// A metric over the seeds.
    pub fn stats(&self, metric: impl Fn(&RunRecord) -> f64) -> Option<Stats> {
        Stats::of(&self.runs.iter().map(|r| metric(&r.0)).collect::<Vec<_>>())
    }

    /// The mean idleness per second over the seeds with its min–max spread,
    /// as long as the shortest series.
    pub fn band(&self) -> Vec<BandPoint> {
        let len = self.runs.iter().map(|r| r.1.len()).min().unwrap_or(0);
        (0..len)
            .map(|i| {
                let v: Vec<f64> = self.runs.iter().map(|r| r.1[i].avg_idleness_s).collect();
                let s = Stats::of(&v).unwrap_or(Stats {
                    n: 0,
                    mean: f64::NAN,
                    sd: 0.0,
                    min: f64::NAN,
                    max: f64::NAN,
                });
                BandPoint {
                    t_s: self.runs[0].1[i].t_s,
                    mean: s.mean,
                    min: s.min,
                    max: s.max,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_over_seeds() {
        let s = Stats::of(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!((s.n, s.mean, s.sd, s.min, s.max), (3, 2.0, 1.0, 1.0, 3.0));
        assert_eq!(Stats::of(&[5.0]).unwrap().sd, 0.0);
        assert!(Stats::of(&[]).is_none());
    }
}
