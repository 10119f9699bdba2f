//! Experiment suites (`hil-sim experiment`): many scenarios × strategies ×
//! seeds in the fast world, spread over the cores, with the results written
//! as a table (`runs.csv`), per-second series, a summary, plots and a
//! markdown report.
//!
//! - [`suite`]: the TOML suite files and their expansion into settings;
//! - [`store`]: results on disk, keyed by scenario and seed, so a re-run
//!   skips what is done;
//! - [`aggregate`]: figures over seeds;
//! - [`plots`]: the charts (PNG and SVG);
//! - [`report`]: `report.md` and `summary.json`.
//!
//! Every run is independent and seeded, so the results do not depend on the
//! number of threads or the order the runs finish in.

pub mod aggregate;
pub mod plots;
pub mod report;
pub mod store;
pub mod suite;

use std::collections::BTreeMap;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;

use crate::bounds::BoundsCache;
use crate::metrics::Sample;
use crate::scenario::Scenario;
use aggregate::Results;
use store::{RunRecord, Store, StoredRun, run_key};
pub use suite::Suite;

/// How to run a suite.
#[derive(Clone, Debug)]
pub struct Options {
    /// Runs at once (threads).
    pub jobs: usize,
    /// Draw a progress bar on the terminal.
    pub progress: bool,
    /// The command line, quoted in the report.
    pub command: String,
}

/// A run that did not finish, and why.
#[derive(Clone, Debug, Serialize)]
pub struct Failure {
    pub key: String,
    pub error: String,
}

/// What an invocation did.
#[derive(Clone, Debug, Serialize)]
pub struct Outcome {
    /// Distinct runs in the suite (a scenario in two groups counts once).
    pub runs: usize,
    /// Found finished in the output directory and not run again.
    pub skipped: usize,
    /// Run by this invocation (failures included).
    pub executed: usize,
    pub failures: Vec<Failure>,
    /// Plots that could not be drawn.
    pub plot_errors: Vec<String>,
    pub wall_s: f64,
    pub jobs: usize,
    pub report: PathBuf,
    pub runs_csv: PathBuf,
}

/// Why an experiment could not write its results.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("cannot write to {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source}")]
    Csv {
        path: String,
        #[source]
        source: csv::Error,
    },
    #[error("cannot start {0} worker threads: {1}")]
    Threads(usize, String),
}

/// Runs every unfinished run of `suite` into `out`, then writes the table,
/// summary, plots and report from every finished run.
pub fn run(suite: &Suite, out: &Path, opts: &Options) -> Result<Outcome, ExperimentError> {
    let started = Instant::now();
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |source| ExperimentError::Io { path, source }
    };
    let store = Store::open(out).map_err(io(out))?;

    let mut planned: BTreeMap<String, Scenario> = BTreeMap::new();
    for g in &suite.groups {
        for setting in &g.settings {
            for &k in &g.strategies {
                for &seed in &suite.seeds {
                    let s = setting.scenario(k, seed);
                    planned.entry(run_key(&s)).or_insert(s);
                }
            }
        }
    }

    let mut results = Results::default();
    let mut todo = Vec::new();
    for (key, scenario) in &planned {
        match store.load(key) {
            Some((run, series)) => results.insert(run.record, series),
            None => todo.push((key.clone(), scenario.clone())),
        }
    }
    let skipped = planned.len() - todo.len();

    let bar = if opts.progress {
        ProgressBar::new(todo.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs · {elapsed} · ETA {eta} · {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let jobs = opts.jobs.max(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| ExperimentError::Threads(jobs, e.to_string()))?;
    let finished: Vec<Result<(RunRecord, Vec<Sample>), Failure>> = pool.install(|| {
        todo.par_iter()
            .map(|(key, scenario)| {
                let result = execute(&store, key, scenario);
                bar.inc(1);
                if let Err(f) = &result {
                    bar.println(format!("run failed: {}: {}", f.key, f.error));
                }
                bar.set_message(key.clone());
                result
            })
            .collect()
    });
    bar.finish_and_clear();

    let mut failures = Vec::new();
    for r in finished {
        match r {
            Ok((record, series)) => results.insert(record, series),
            Err(f) => failures.push(f),
        }
    }

    let records: Vec<&RunRecord> = results
        .records()
        .filter(|r| planned.contains_key(&r.key))
        .collect();
    let runs_csv = store
        .write_runs_csv(&records)
        .map_err(|source| ExperimentError::Csv {
            path: out.join("runs.csv").display().to_string(),
            source,
        })?;

    let plot_dir = out.join("plots");
    std::fs::create_dir_all(&plot_dir).map_err(io(&plot_dir))?;
    // One cache for the plots, the summary and the report: each map's tour is solved once.
    let mut bounds = BoundsCache::default();
    let drawn = plots::draw_all(suite, &results, &plot_dir, &mut bounds);

    let mut outcome = Outcome {
        runs: planned.len(),
        skipped,
        executed: todo.len(),
        failures,
        plot_errors: drawn.errors,
        wall_s: 0.0,
        jobs,
        report: out.join("report.md"),
        runs_csv,
    };
    outcome.wall_s = started.elapsed().as_secs_f64();
    let summary = report::summary_json(suite, &results, &outcome, opts, &mut bounds);
    let summary_path = out.join("summary.json");
    std::fs::write(&summary_path, format!("{summary:#}\n")).map_err(io(&summary_path))?;
    let md = report::markdown(suite, &results, &outcome, &drawn.plots, opts, &mut bounds);
    std::fs::write(&outcome.report, md).map_err(io(&outcome.report))?;
    Ok(outcome)
}

/// Runs one scenario and saves it. A panic in a run is caught and reported
/// as that run's failure, so the rest go on.
fn execute(
    store: &Store,
    key: &str,
    scenario: &Scenario,
) -> Result<(RunRecord, Vec<Sample>), Failure> {
    let fail = |error: String| Failure {
        key: key.to_string(),
        error,
    };
    let out = std::panic::catch_unwind(AssertUnwindSafe(|| scenario.run(true)))
        .map_err(|p| {
            let msg = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            fail(format!("the run panicked: {msg}"))
        })?
        .map_err(|e| fail(e.to_string()))?;
    let run = StoredRun {
        record: RunRecord::new(scenario, &out),
        wall_s: out.wall_s,
    };
    store
        .save(&run, &out.series)
        .map_err(|e| fail(format!("cannot save it in {}: {e}", store.dir().display())))?;
    Ok((run.record, out.series))
}
