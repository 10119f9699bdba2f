//! `model-export`: train MAGEC's policy, and evaluate a checkpoint on any
//! `hil-sim` scenario.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};
use firmware_agent::strategy::StrategyKind;
use hil_sim::cli::{ReportArgs, ScenarioArgs, report};
use hil_sim::scenario::RunOutput;
use model_export::config::TrainConfig;
use model_export::env::EnvConfig;
use model_export::mappo::Learner;
use model_export::rollout::{self, Episode};
use model_export::train::{LearnerPolicy, train};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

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

#[derive(Subcommand)]
enum Command {
    /// Train with MAPPO as a TOML config says (see model_export/configs/).
    Train {
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// Output folder: progress.csv, checkpoint.safetensors.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// Run a checkpoint's actor greedily on a scenario (the flags and
    /// defaults of `hil-sim run`).
    Eval {
        #[arg(
            long,
            value_name = "FILE",
            default_value = "models/magec-lean.safetensors"
        )]
        checkpoint: PathBuf,
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        report: ReportArgs,
    },
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            print!("{e}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            let text = e.render().to_string();
            eprintln!(
                "{}",
                text.lines()
                    .find(|l| !l.trim().is_empty())
                    .unwrap_or("invalid arguments")
            );
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Train { config, out } => run_train(&config, &out),
        Command::Eval {
            checkpoint,
            scenario,
            report,
        } => run_eval(&checkpoint, &scenario, &report),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("error: {msg}");
            ExitCode::FAILURE
        }
    }
}

fn run_train(config: &std::path::Path, out: &std::path::Path) -> Result<(), String> {
    let cfg = TrainConfig::load(&config.to_string_lossy()).map_err(|e| e.to_string())?;
    let started = Instant::now();
    let total = cfg.updates;
    let (_, rows) = train(&cfg, out, |row| {
        let eval = if row.eval_avg_idleness_s.is_nan() {
            String::new()
        } else {
            format!("  eval {:.1} s", row.eval_avg_idleness_s)
        };
        eprintln!(
            "[{:>4}/{total}] {:>6.0} s  reward {:.3}  entropy {:.3}  kl {:.4}  {:.0} decisions/s{eval}",
            row.update + 1,
            started.elapsed().as_secs_f64(),
            row.mean_reward,
            row.entropy,
            row.approx_kl,
            row.decisions_per_s
        );
    })
    .map_err(|e| e.to_string())?;
    let best = rows
        .iter()
        .map(|r| r.eval_avg_idleness_s)
        .filter(|v| !v.is_nan())
        .fold(f64::NAN, f64::min);
    eprintln!(
        "trained {} updates in {:.0} s; best greedy Cumberland evaluation {best:.1} s; checkpoint in {}",
        rows.len(),
        started.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

fn run_eval(
    checkpoint: &std::path::Path,
    args: &ScenarioArgs,
    report_args: &ReportArgs,
) -> Result<(), String> {
    let started = Instant::now();
    let learner =
        Learner::load(checkpoint).map_err(|e| format!("{}: {e}", checkpoint.display()))?;
    // The scenario machinery places the robots and sets up the faults; its
    // strategy is not used (the report names `magec`).
    let scenario = args.scenario(StrategyKind::Cyclic);
    let (m, _, starts) = scenario.prepare().map_err(|e| e.to_string())?;
    let env = EnvConfig {
        agents: scenario.agents,
        speed_mps: scenario.speed_mps,
        obs_radius_m: scenario.obs_radius_m,
        comms: scenario.comms,
        episode_s: scenario.duration_s,
        attrition_s: scenario.attrition_s.clone(),
        // Only the actor acts in evaluation; the critic's state just has to fit.
        critic_max_nodes: m.node_count(),
        ..EnvConfig::default()
    };
    let episode = Episode {
        map: &m,
        env,
        seed: scenario.seed,
        world: Some((scenario.world_config(report_args.out.is_some()), starts)),
    };
    let mut policy = LearnerPolicy {
        learner: &learner,
        rng: ChaCha8Rng::seed_from_u64(scenario.seed),
    };
    let mut r = rollout::run(&[episode], &mut policy, true, false).map_err(|e| e.to_string())?;
    let out = RunOutput {
        summary: r.summaries.remove(0),
        map: m.name().to_string(),
        strategy: "magec".into(),
        seed: scenario.seed,
        wall_s: started.elapsed().as_secs_f64(),
        series: r.series.remove(0),
    };
    report(&scenario, &out, report_args)
}
