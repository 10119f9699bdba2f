//! `model-export`: train MAGEC's policy, and evaluate a checkpoint on any
//! `hil-sim` scenario.
//!
//! It must compute nothing a test would need to check: training, export,
//! recording and evaluation are the library's (`train`, `export`, `rollout`);
//! `main` composes them, writes files, prints.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};
use firmware_agent::strategy::StrategyKind;
use hil_sim::cli::{ReportArgs, ScenarioArgs, report};
use indicatif::{ProgressBar, ProgressStyle};
use model_export::config::TrainConfig;
use model_export::export::{self, record};
use model_export::mappo::Learner;
use model_export::plot;
use model_export::rollout;
use model_export::rollout::LearnerPolicy;
use model_export::train::{Start, train};
use model_export::validation::{ValidationSet, geometric_mean};

#[derive(Parser)]
#[command(
    name = "model-export",
    version,
    about = "Train MAGEC's patrol policy and evaluate checkpoints."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The trained checkpoint a command reads.
#[derive(clap::Args)]
struct CheckpointArg {
    /// A checkpoint written by `model-export train`.
    #[arg(
        long = "checkpoint",
        value_name = "FILE",
        default_value = "models/magec-lean.safetensors"
    )]
    path: PathBuf,
}

#[derive(Subcommand)]
enum Command {
    /// Train with MAPPO as a TOML config says (see model_export/configs/).
    Train {
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// Output folder: config.toml, progress.csv, checkpoint.safetensors
        /// (+ .optim), best.safetensors, learning_curve.png.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Continue the run in --out exactly where its last checkpoint left
        /// it (same --config).
        #[arg(long)]
        resume: bool,
    },
    /// Write a checkpoint's actor as ONNX for the onboard runtime (f32, or
    /// int8 with activation scales calibrated on recorded observations).
    Export(ExportArgs),
    /// Record observations from simulated patrols (Cumberland headline
    /// scenario and a training lattice) for calibration and parity checks.
    Record {
        #[command(flatten)]
        checkpoint: CheckpointArg,
        /// JSON file to write.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// calibration (the int8 export's: training-distribution graphs) or held-out (Cumberland and a graph the calibration never sees).
        #[arg(long, default_value = "calibration", value_parser = parse_set)]
        set: record::Set,
        /// Observations per map.
        #[arg(long, default_value_t = 1000)]
        decisions: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Draw a run's learning curve (RUN/learning_curve.png) from its
    /// progress.csv: for a run stopped before its end, which draws it only
    /// when it finishes.
    Curve {
        /// The run's --out folder.
        #[arg(long, value_name = "DIR")]
        run: PathBuf,
    },
    /// Score a checkpoint on a training config's validation episodes, one
    /// row per episode: the best classic strategy there, its time-averaged
    /// idleness, the policy's ratio to it; then the score `train` selects
    /// by (the geometric mean) overall and per delivery rate.
    Validate {
        #[command(flatten)]
        checkpoint: CheckpointArg,
        /// The training config whose [validation] section sets the episodes.
        #[arg(
            long,
            value_name = "FILE",
            default_value = "model_export/configs/lean.toml"
        )]
        config: PathBuf,
    },
    /// Run a checkpoint's actor greedily on a scenario (the flags and
    /// defaults of `hil-sim run`).
    Eval {
        #[command(flatten)]
        checkpoint: CheckpointArg,
        /// Sample actions from the policy (seeded by --seed) instead of taking the most likely.
        #[arg(long)]
        sample: bool,
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        report: ReportArgs,
    },
}

fn main() -> ExitCode {
    model_export::alloc::keep_freed_memory();
    let cli: Cli = match hil_sim::cli::parse_args() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    let result = match cli.command {
        Command::Train {
            config,
            out,
            resume,
        } => run_train(&config, &out, resume),
        Command::Export(a) => run_export(&a),
        Command::Record {
            checkpoint,
            out,
            set,
            decisions,
            seed,
        } => run_record(&checkpoint.path, &out, set, decisions, seed),
        Command::Curve { run } => model_export::train::read_progress(&run.join("progress.csv"))
            .and_then(|rows| plot::learning_curve(&rows, &run.join("learning_curve.png"))),
        Command::Validate { checkpoint, config } => run_validate(&checkpoint.path, &config),
        Command::Eval {
            checkpoint,
            sample,
            scenario,
            report,
        } => run_eval(&checkpoint.path, !sample, &scenario, &report),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("error: {msg}");
            ExitCode::FAILURE
        }
    }
}

fn run_train(config: &Path, out: &Path, resume: bool) -> Result<(), String> {
    let cfg = TrainConfig::load(&config.to_string_lossy()).map_err(|e| e.to_string())?;
    let started = Instant::now();
    let bar = ProgressBar::new(cfg.updates as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} updates  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = if resume { Start::Resume } else { Start::Fresh };
    let (_, rows) = train(&cfg, out, start, |row| {
        bar.set_position(row.update as u64 + 1);
        bar.set_message(format!(
            "reward {:.3} value loss {:.3} ev {:.2} kl {:.4} {:.0} decisions/s",
            row.mean_reward,
            row.value_loss,
            row.explained_variance,
            row.approx_kl,
            row.decisions_per_s
        ));
        if row.validation.is_finite() {
            let line = format!(
                "update {:>4}: validation {:.3} (idleness / best classic)",
                row.update + 1,
                row.validation
            );
            // A hidden bar (stderr is no terminal, e.g. a log) prints nothing.
            if bar.is_hidden() {
                eprintln!("{line}")
            } else {
                bar.println(line)
            }
        }
        std::ops::ControlFlow::Continue(())
    })
    .map_err(|e| e.to_string())?;
    bar.finish();
    let curve = out.join("learning_curve.png");
    if let Err(e) = plot::learning_curve(&rows, &curve) {
        eprintln!("warning: no learning curve: {e}");
    }
    let best = rows
        .iter()
        .filter(|r| r.validation.is_finite())
        .min_by(|a, b| a.validation.total_cmp(&b.validation));
    eprintln!(
        "trained {} updates in {:.0} s; results in {}",
        rows.len(),
        started.elapsed().as_secs_f64(),
        out.display()
    );
    if let Some(b) = best {
        eprintln!(
            "best validation {:.3} after update {} (best.safetensors)",
            b.validation,
            b.update + 1
        );
    }
    Ok(())
}

fn run_validate(checkpoint: &Path, config: &Path) -> Result<(), String> {
    let cfg = TrainConfig::load(&config.to_string_lossy()).map_err(|e| e.to_string())?;
    let learner = Learner::load(checkpoint).map_err(|e| e.to_string())?;
    let set = ValidationSet::new(&cfg).map_err(|e| e.to_string())?;
    let ratios = set.ratios(&learner.snapshot()).map_err(|e| e.to_string())?;
    println!(
        "| graph | nodes | robots | delivered | best classic | its time-averaged (s) | ratio |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (e, r) in set.episodes.iter().zip(&ratios) {
        println!(
            "| {} | {} | {} | {:.0}% | {} | {:.1} | {r:.3} |",
            e.map.name(),
            e.map.node_count(),
            e.env.agents,
            e.env.comms * 100.0,
            e.reference.name(),
            e.reference_s,
        );
    }
    println!();
    println!(
        "score (geometric mean of the ratios): {:.4}",
        geometric_mean(&ratios)
    );
    let mut rates: Vec<f64> = set.episodes.iter().map(|e| e.env.comms).collect();
    rates.sort_by(f64::total_cmp);
    rates.dedup();
    for rate in rates {
        let part: Vec<f64> = set
            .episodes
            .iter()
            .zip(&ratios)
            .filter(|(e, _)| e.env.comms == rate)
            .map(|(_, r)| *r)
            .collect();
        println!(
            "  {:.0}% delivered: {:.4} over {} episodes, {} at or below 1.02",
            rate * 100.0,
            geometric_mean(&part),
            part.len(),
            part.iter().filter(|&&r| r <= 1.02).count(),
        );
    }
    Ok(())
}

fn run_eval(
    checkpoint: &Path,
    greedy: bool,
    args: &ScenarioArgs,
    report_args: &ReportArgs,
) -> Result<(), String> {
    let learner = Learner::load(checkpoint).map_err(|e| e.to_string())?;
    let scenario = args.scenario(StrategyKind::Magec);
    let mut policy = LearnerPolicy::new(&learner, scenario.seed);
    let out = rollout::run_scenario(&scenario, &mut policy, greedy, report_args.out.is_some())
        .map_err(|e| e.to_string())?;
    report(&scenario, &out, report_args)
}

#[derive(clap::Args)]
struct ExportArgs {
    #[command(flatten)]
    checkpoint: CheckpointArg,
    /// The ONNX file to write.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// int8 weights, and int8 compute (MatMulInteger) after the scores; see `model_export::export`.
    #[arg(long)]
    int8: bool,
    /// Observations to calibrate on (`model-export record`); by default
    /// they are recorded now with --calibration-seed.
    #[arg(long, value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// Seed of the calibration patrols recorded when --calibration is not given.
    #[arg(long, default_value_t = 0)]
    calibration_seed: u64,
    /// Observations per map recorded for calibration.
    #[arg(long, default_value_t = 1000)]
    calibration_decisions: usize,
    /// int8: the activation ranges to quantise with (a `.ranges.json` file
    /// an earlier export wrote) instead of calibrating now. Without it the
    /// ranges are calibrated and written beside --out (NAME.ranges.json).
    #[arg(long, value_name = "FILE")]
    ranges: Option<PathBuf>,
    /// The command that trained the checkpoint (written into the file's metadata).
    #[arg(long, default_value = "not recorded")]
    training_command: String,
}

fn run_export(a: &ExportArgs) -> Result<(), String> {
    let learner = Learner::load(&a.checkpoint.path).map_err(|e| e.to_string())?;
    let bytes = std::fs::read(&a.checkpoint.path)
        .map_err(|e| format!("{}: {e}", a.checkpoint.path.display()))?;
    let provenance = export::Provenance {
        checkpoint_sha256: export::sha256_hex(&bytes),
        training_command: a.training_command.clone(),
        export_command: std::env::args().collect::<Vec<_>>().join(" "),
    };
    let recordings = match &a.calibration {
        Some(path) => record::load(path).map_err(|e| e.to_string())?,
        None if a.int8 => record::record(
            &learner,
            record::Set::Calibration,
            a.calibration_decisions,
            a.calibration_seed,
        )
        .map_err(|e| e.to_string())?,
        None => Vec::new(),
    };
    let snapshot = learner.snapshot();
    let actor = snapshot.actor();
    let onnx = if a.int8 {
        let calibration = match &a.ranges {
            Some(path) => export::Calibration::load(path).map_err(|e| e.to_string())?,
            None => {
                let source = match &a.calibration {
                    Some(path) => format!("file {}", path.display()),
                    None => format!(
                        "model-export record --set calibration --decisions {} --seed {}",
                        a.calibration_decisions, a.calibration_seed
                    ),
                };
                let observations = record::all_observations(&recordings);
                let description = format!(
                    "{} observations ({}); activation min/max",
                    observations.len(),
                    source
                );
                let c = export::quantise::calibrate(actor, &observations, description)
                    .map_err(|e| e.to_string())?;
                let path = export::quantise::ranges_path(&a.out);
                c.save(&path).map_err(|e| e.to_string())?;
                eprintln!("wrote {} (the activation ranges)", path.display());
                c
            }
        };
        export::export_int8(actor, &calibration, &provenance).map_err(|e| e.to_string())?
    } else {
        export::export_f32(actor, &provenance).map_err(|e| e.to_string())?
    };
    std::fs::write(&a.out, &onnx).map_err(|e| format!("{}: {e}", a.out.display()))?;
    eprintln!("wrote {} ({} bytes)", a.out.display(), onnx.len());
    if !recordings.is_empty() {
        let report = export::parity::check(actor, &onnx, &recordings).map_err(|e| e.to_string())?;
        eprintln!("on the calibration observations, {report}");
    }
    // Agreement on observations that played no part in the export.
    let held_out = record::record(
        &learner,
        record::Set::HeldOut,
        a.calibration_decisions,
        a.calibration_seed,
    )
    .map_err(|e| e.to_string())?;
    let report = export::parity::check(actor, &onnx, &held_out).map_err(|e| e.to_string())?;
    eprintln!("on held-out observations, {report}");
    Ok(())
}

fn parse_set(s: &str) -> Result<record::Set, String> {
    match s {
        "calibration" => Ok(record::Set::Calibration),
        "held-out" => Ok(record::Set::HeldOut),
        _ => Err(format!("expected calibration or held-out, got {s:?}")),
    }
}

fn run_record(
    checkpoint: &Path,
    out: &Path,
    set: record::Set,
    decisions: usize,
    seed: u64,
) -> Result<(), String> {
    let learner = Learner::load(checkpoint).map_err(|e| e.to_string())?;
    let recordings = record::record(&learner, set, decisions, seed).map_err(|e| e.to_string())?;
    record::save(&recordings, out).map_err(|e| e.to_string())?;
    for r in &recordings {
        eprintln!("{}: {} observations", r.map.name(), r.observations.len());
    }
    eprintln!("wrote {}", out.display());
    Ok(())
}
