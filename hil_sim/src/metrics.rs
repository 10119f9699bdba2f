//! Idleness metrics, both flavours, from the ground-truth visit times.
//!
//! - **Time-averaged idleness** (what the MAGEC paper plots): the mean over
//!   nodes of `I_v(t) = t − last_visit_v`, averaged over the run. Every node
//!   counts as visited at t = 0 (as the reference's analysis does). Between
//!   events the mean grows with slope 1, so it is integrated *exactly*: the
//!   tracker keeps `S = Σ_v I_v` and `Q = Σ_v I_v²` and advances them in
//!   closed form, O(1) per event. It also samples every whole second, as the
//!   paper does; the two agree to a fraction of a percent.
//! - **Mean visit interval** (what patrolling_sim's monitor calls average
//!   idleness): the mean of all intervals between consecutive visits to the
//!   same node, pooled over nodes, the first visit of each node not counted.
//!
//! Worst idleness is the largest idleness any node ever reached, open gaps
//! (a node not visited again before the end, or never visited) included, so a
//! starved node cannot hide. The standard deviation is the population
//! standard deviation over nodes of `I_v(t)`, sampled every second and
//! averaged over the run (the paper's shaded band); the interval standard
//! deviation is reported too.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// Distance within which a robot's true position counts as a visit,
/// metres: the agents' arrival tolerance plus five standard deviations of
/// the default pose noise, so every arrival an agent detects is a visit.
/// The SIL harness's rule, and the fleet view's (`crate::view::state`).
pub const VISIT_RADIUS_M: f32 = 0.6;

/// One row of the per-second time series.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub t_s: f64,
    pub avg_idleness_s: f64,
    pub max_idleness_s: f64,
    pub stddev_idleness_s: f64,
    pub agents_alive: usize,
}

/// Writes the per-second series as CSV, one row per simulated second.
pub fn write_timeseries(path: &Path, series: &[Sample]) -> std::io::Result<()> {
    use std::io::Write;
    let mut csv = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        csv,
        "t_s,avg_idleness_s,max_idleness_s,stddev_idleness_s,agents_alive"
    )?;
    for s in series {
        writeln!(
            csv,
            "{},{:.6},{:.6},{:.6},{}",
            s.t_s, s.avg_idleness_s, s.max_idleness_s, s.stddev_idleness_s, s.agents_alive
        )?;
    }
    csv.flush()
}

/// The summary of a run's idleness.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct IdlenessSummary {
    /// Time-averaged idleness, integrated exactly.
    pub avg_idleness_s: f64,
    /// Time-averaged idleness from the per-second samples.
    pub avg_idleness_sampled_s: f64,
    /// Mean of the pooled visit intervals.
    pub mean_interval_s: f64,
    /// Population standard deviation of the pooled visit intervals.
    pub stddev_interval_s: f64,
    /// Largest idleness reached by any node.
    pub worst_idleness_s: f64,
    /// Standard deviation over nodes of the idleness, averaged over samples.
    pub stddev_idleness_s: f64,
    /// Idleness averaged over nodes at the end of the run.
    pub final_avg_idleness_s: f64,
    /// Node visits (arrivals), the first of each node included.
    pub visits: u64,
    /// Intervals counted in `mean_interval_s`.
    pub intervals: u64,
}

/// Tracks idleness exactly between events and samples it every second.
#[derive(Clone, Debug)]
pub struct IdlenessTracker {
    n: f64,
    last_visit: Vec<f64>,
    seen: Vec<bool>,
    /// Node with the oldest last visit (the current worst).
    oldest: usize,
    t: f64,
    sum: f64,
    sum_sq: f64,
    integral: f64,
    visits: u64,
    intervals: u64,
    interval_sum: f64,
    interval_sum_sq: f64,
    worst: f64,
    next_sample: f64,
    samples: u64,
    sampled_avg_sum: f64,
    sampled_std_sum: f64,
    series: Option<Vec<Sample>>,
}

/// Visits between exact recomputations of `S` and `Q`, to bound the drift of
/// the incremental updates.
const RESYNC_EVERY: u64 = 4096;

impl IdlenessTracker {
    /// A tracker over `nodes` nodes, all visited at t = 0. With
    /// `record_series` it keeps one [`Sample`] per second.
    pub fn new(nodes: usize, record_series: bool) -> IdlenessTracker {
        IdlenessTracker {
            n: nodes as f64,
            last_visit: vec![0.0; nodes],
            seen: vec![false; nodes],
            oldest: 0,
            t: 0.0,
            sum: 0.0,
            sum_sq: 0.0,
            integral: 0.0,
            visits: 0,
            intervals: 0,
            interval_sum: 0.0,
            interval_sum_sq: 0.0,
            worst: 0.0,
            next_sample: 0.0,
            samples: 0,
            sampled_avg_sum: 0.0,
            sampled_std_sum: 0.0,
            series: record_series.then(Vec::new),
        }
    }

    /// Advances time to `t` (≥ the current time), sampling each whole second
    /// on the way. `agents_alive` is recorded in the samples.
    pub fn advance(&mut self, t: f64, agents_alive: usize) {
        while self.next_sample <= t {
            let s = self.next_sample;
            let dt = s - self.t;
            let sum = self.sum + self.n * dt;
            let sum_sq = self.sum_sq + 2.0 * self.sum * dt + self.n * dt * dt;
            let mean = sum / self.n;
            let std = (sum_sq / self.n - mean * mean).max(0.0).sqrt();
            self.samples += 1;
            self.sampled_avg_sum += mean;
            self.sampled_std_sum += std;
            if let Some(series) = &mut self.series {
                series.push(Sample {
                    t_s: s,
                    avg_idleness_s: mean,
                    max_idleness_s: s - self.last_visit[self.oldest],
                    stddev_idleness_s: std,
                    agents_alive,
                });
            }
            self.next_sample += 1.0;
        }
        let dt = t - self.t;
        if dt > 0.0 {
            self.integral += self.sum * dt + 0.5 * self.n * dt * dt;
            self.sum_sq += 2.0 * self.sum * dt + self.n * dt * dt;
            self.sum += self.n * dt;
            self.t = t;
        }
    }

    /// Records a visit of `node` at the current time (call [`advance`] first).
    ///
    /// [`advance`]: IdlenessTracker::advance
    pub fn visit(&mut self, node: usize) {
        let idle = self.t - self.last_visit[node];
        self.visits += 1;
        self.worst = self.worst.max(idle);
        if self.seen[node] {
            self.intervals += 1;
            self.interval_sum += idle;
            self.interval_sum_sq += idle * idle;
        }
        self.seen[node] = true;
        self.sum -= idle;
        self.sum_sq -= idle * idle;
        self.last_visit[node] = self.t;
        if node == self.oldest {
            self.oldest = argmin(&self.last_visit);
        }
        if self.visits.is_multiple_of(RESYNC_EVERY) {
            self.sum = self.last_visit.iter().map(|lv| self.t - lv).sum();
            self.sum_sq = self.last_visit.iter().map(|lv| (self.t - lv).powi(2)).sum();
        }
    }

    /// Idleness of `node` now.
    pub fn idleness(&self, node: usize) -> f64 {
        self.t - self.last_visit[node]
    }

    /// The integral of the mean idleness from t = 0 to now, s² (its time
    /// average is the time-averaged idleness).
    pub fn mean_idleness_integral(&self) -> f64 {
        self.integral / self.n
    }

    /// Mean idleness over all nodes now.
    pub fn mean_idleness(&self) -> f64 {
        self.sum / self.n
    }

    /// Ground-truth last-visit time of `node`.
    pub fn last_visit(&self, node: usize) -> f64 {
        self.last_visit[node]
    }

    /// The per-second series, if recorded.
    pub fn series(&self) -> &[Sample] {
        self.series.as_deref().unwrap_or(&[])
    }

    /// Takes the recorded series out of the tracker.
    pub fn take_series(&mut self) -> Vec<Sample> {
        self.series.take().unwrap_or_default()
    }

    /// The summary over `[0, now]`.
    pub fn summary(&self) -> IdlenessSummary {
        let open_worst = self.t - self.last_visit[self.oldest];
        let intervals = self.intervals.max(1) as f64;
        let mean_interval = self.interval_sum / intervals;
        IdlenessSummary {
            avg_idleness_s: if self.t > 0.0 {
                self.integral / (self.t * self.n)
            } else {
                0.0
            },
            avg_idleness_sampled_s: self.sampled_avg_sum / self.samples.max(1) as f64,
            mean_interval_s: mean_interval,
            stddev_interval_s: (self.interval_sum_sq / intervals - mean_interval * mean_interval)
                .max(0.0)
                .sqrt(),
            worst_idleness_s: self.worst.max(open_worst),
            stddev_idleness_s: self.sampled_std_sum / self.samples.max(1) as f64,
            final_avg_idleness_s: self.sum / self.n,
            visits: self.visits,
            intervals: self.intervals,
        }
    }
}

fn argmin(values: &[f64]) -> usize {
    let mut best = 0;
    for (i, v) in values.iter().enumerate() {
        if *v < values[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_nodes_by_hand() {
        // Node 0 visited at 2 and 6, node 1 at 4; run to 8 s.
        let mut m = IdlenessTracker::new(2, true);
        for (t, v) in [(2.0, 0), (4.0, 1), (6.0, 0)] {
            m.advance(t, 1);
            m.visit(v);
        }
        m.advance(8.0, 1);
        let s = m.summary();
        // ∫ I_0 = 2²/2 + 4²/2 + 2²/2 = 12; ∫ I_1 = 4²/2 + 4²/2 = 16.
        assert!((s.avg_idleness_s - 28.0 / 16.0).abs() < 1e-12);
        assert_eq!(s.intervals, 1);
        assert!((s.mean_interval_s - 4.0).abs() < 1e-12);
        assert!((s.worst_idleness_s - 4.0).abs() < 1e-12);
        assert!((s.final_avg_idleness_s - 3.0).abs() < 1e-12);
        assert_eq!(s.visits, 3);
        let series = m.series();
        assert_eq!(series.len(), 9);
        // At t = 5: I_0 = 3, I_1 = 1.
        assert_eq!(series[5].avg_idleness_s, 2.0);
        assert_eq!(series[5].max_idleness_s, 3.0);
        assert_eq!(series[5].stddev_idleness_s, 1.0);
    }

    #[test]
    fn never_visited_nodes_set_the_worst() {
        let mut m = IdlenessTracker::new(3, false);
        m.advance(10.0, 1);
        m.visit(0);
        m.advance(100.0, 1);
        let s = m.summary();
        assert_eq!(s.worst_idleness_s, 100.0);
        assert_eq!(s.intervals, 0);
    }
}
