//! Command-line pieces shared by `hil-sim` and `model-export`: the flags
//! that define a scenario, and the report of a run (readable summary,
//! `--json` object, `--out DIR` files), so both tools speak alike.
//!
//! It owns the flags and the report's forms; it must not run anything: each
//! tool's `main` runs the `Scenario` it builds, which checks its own values
//! when it runs.

use std::path::{Path, PathBuf};

use firmware_agent::inform::{InformationModel, LossNotices};
use firmware_agent::strategy::StrategyKind;

use crate::scenario::{RunOutput, Scenario, StartMode};

/// The flags that define a scenario, shared by `hil-sim run` and
/// `model-export eval`.
#[derive(clap::Args, Clone, Debug)]
pub struct ScenarioArgs {
    /// Shipped map name (see `hil-sim maps`) or path to a .graph file.
    #[arg(long, default_value = "cumberland")]
    pub map: String,
    /// Number of robots.
    #[arg(long, default_value_t = 6)]
    pub agents: usize,
    /// Simulated duration, seconds.
    #[arg(long, default_value_t = 1800.0, allow_negative_numbers = true)]
    pub duration: f64,
    /// Robot speed, m/s.
    #[arg(long, default_value_t = 0.52, allow_negative_numbers = true)]
    pub speed: f64,
    /// Relative speed noise per edge (standard deviation as a fraction of the speed).
    #[arg(long, default_value_t = 0.0)]
    pub speed_noise: f64,
    /// Observation radius in metres, or `inf`.
    #[arg(long, default_value = "40", value_parser = parse_radius, allow_negative_numbers = true)]
    pub obs_radius: f64,
    /// Fraction of messages delivered (0–1), independently per sender–receiver pair.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    pub comms: f64,
    /// Make losses bursty (Gilbert–Elliott) with this mean burst length in messages.
    #[arg(long)]
    pub burst: Option<f64>,
    /// Attrition times in seconds (`300,1100`), or `none`. Each removes the lowest-id live robot.
    #[arg(long, default_value = "300,1100", value_parser = parse_attrition)]
    pub attrition: Attrition,
    /// Seed for every random draw of the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Start positions: initial (reference poses, else random), random, or tour (evenly along the cyclic tour).
    #[arg(long, default_value = "initial", value_parser = parse_start)]
    pub start: StartMode,
    /// Belief digests every this many seconds, or `off` (default: the
    /// strategy's own information model: digests every 10 s for magec,
    /// none for the classic strategies).
    #[arg(long, value_parser = parse_digests)]
    pub digests: Option<Digests>,
    /// How survivors learn of a lost robot: `monitor` (one notice from a
    /// monitor) or `liveliness` (each sees the robot's token vanish); both
    /// through the lossy links (default: the strategy's own: liveliness for
    /// magec, monitor for the classic strategies).
    #[arg(long, value_parser = parse_loss_notices)]
    pub loss_notices: Option<LossNotices>,
}

/// `--digests`: a period in seconds, or off.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Digests(pub Option<f64>);

fn parse_digests(s: &str) -> Result<Digests, String> {
    if s.eq_ignore_ascii_case("off") {
        return Ok(Digests(None));
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(Digests(Some(v))),
        _ => Err(format!(
            "expected a period in seconds > 0 or `off`, got {s:?}"
        )),
    }
}

fn parse_loss_notices(s: &str) -> Result<LossNotices, String> {
    LossNotices::parse(s).ok_or_else(|| format!("expected `monitor` or `liveliness`, got {s:?}"))
}

#[derive(Clone, Debug)]
pub struct Attrition(pub Vec<f64>);

/// Faults `hil-sim sil` injects besides the scenario's (`--faults`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Faults {
    /// Only the scenario's attrition and loss, and any --freeze.
    #[default]
    None,
    /// The seeded fault campaign (`hil_sim::sil::campaign`).
    Campaign,
}

pub fn parse_strategy(s: &str) -> Result<StrategyKind, String> {
    StrategyKind::parse(s).map_err(|e| e.to_string())
}

fn parse_radius(s: &str) -> Result<f64, String> {
    if s.eq_ignore_ascii_case("inf") {
        return Ok(f64::INFINITY);
    }
    match s.parse::<f64>() {
        Ok(v) if v >= 0.0 => Ok(v),
        _ => Err(format!("expected metres ≥ 0 or `inf`, got {s:?}")),
    }
}

fn parse_attrition(s: &str) -> Result<Attrition, String> {
    if s.eq_ignore_ascii_case("none") || s.is_empty() {
        return Ok(Attrition(Vec::new()));
    }
    s.split(',')
        .map(|t| match t.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
            _ => Err(format!(
                "expected times in seconds like `300,1100`, or `none`; {t:?} is not one"
            )),
        })
        .collect::<Result<_, _>>()
        .map(Attrition)
}

fn parse_start(s: &str) -> Result<StartMode, String> {
    match s {
        "initial" => Ok(StartMode::Initial),
        "random" => Ok(StartMode::Random),
        "tour" => Ok(StartMode::Tour),
        _ => Err(format!("expected initial, random or tour, got {s:?}")),
    }
}

/// Parses the command line. `--help` and `--version` print and give
/// success; a bad command line prints one clear line (clap's first, which
/// names the flag and the problem) and gives exit code 2.
pub fn parse_args<C: clap::Parser>() -> Result<C, std::process::ExitCode> {
    match C::try_parse() {
        Ok(c) => Ok(c),
        Err(e) if !e.use_stderr() => {
            print!("{e}");
            Err(std::process::ExitCode::SUCCESS)
        }
        Err(e) => {
            let text = e.render().to_string();
            eprintln!(
                "{}",
                text.lines()
                    .find(|l| !l.trim().is_empty())
                    .unwrap_or("invalid arguments")
            );
            Err(std::process::ExitCode::from(2))
        }
    }
}

/// Where and how to report a run.
#[derive(clap::Args, Clone, Debug)]
pub struct ReportArgs {
    /// Print one JSON object instead of the readable summary.
    #[arg(long)]
    pub json: bool,
    /// Write DIR/timeseries.csv (one row per simulated second) and DIR/summary.json.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

impl ScenarioArgs {
    /// The scenario these flags describe, run by `strategy`.
    pub fn scenario(&self, strategy: StrategyKind) -> Scenario {
        Scenario {
            map: self.map.clone(),
            agents: self.agents,
            strategy,
            duration_s: self.duration,
            speed_mps: self.speed,
            speed_noise: self.speed_noise,
            obs_radius_m: self.obs_radius,
            comms: self.comms,
            burst: self.burst,
            attrition_s: self.attrition.0.clone(),
            seed: self.seed,
            start: self.start,
            model: firmware_agent::policy::DEFAULT_MODEL.to_string(),
            info: self.info(strategy),
        }
    }

    /// The information model the flags ask for: `None` when neither is
    /// given (the strategy's own), else the strategy's with the flags'
    /// changes.
    pub fn info(&self, strategy: StrategyKind) -> Option<InformationModel> {
        if self.digests.is_none() && self.loss_notices.is_none() {
            return None;
        }
        let mut m = InformationModel::for_strategy(strategy);
        if let Some(Digests(d)) = self.digests {
            m.digest_period_s = d;
        }
        if let Some(l) = self.loss_notices {
            m.loss_notices = l;
        }
        Some(m)
    }
}

/// Reports `out` as the flags ask: files under `--out`, then JSON or the
/// readable summary on stdout.
pub fn report(scenario: &Scenario, out: &RunOutput, args: &ReportArgs) -> Result<(), String> {
    let flat = summary_json(scenario, out);
    if let Some(dir) = &args.out {
        write_outputs(dir, out, &flat)
            .map_err(|e| format!("cannot write to {}: {e}", dir.display()))?;
    }
    if args.json {
        println!("{flat}");
    } else {
        print_summary(scenario, out);
    }
    Ok(())
}

/// The `--json` object: every metric at the top level, plus the scenario.
pub fn summary_json(scenario: &Scenario, out: &RunOutput) -> serde_json::Value {
    let mut v = serde_json::to_value(out).unwrap_or_default();
    if let Some(obj) = v.as_object_mut() {
        let mut sc = serde_json::to_value(scenario).unwrap_or_default();
        // The run names what actually decided (e.g. `magec` from model-export).
        sc["strategy"] = serde_json::Value::from(out.strategy.clone());
        obj.insert("scenario".into(), sc);
    }
    v
}

pub fn write_outputs(
    dir: &Path,
    out: &RunOutput,
    summary: &serde_json::Value,
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    crate::metrics::write_timeseries(&dir.join("timeseries.csv"), &out.series)?;
    std::fs::write(dir.join("summary.json"), format!("{summary:#}\n"))
}

pub fn print_summary(sc: &Scenario, out: &RunOutput) {
    let s = &out.summary;
    let i = &s.idleness;
    let radius = if sc.obs_radius_m.is_finite() {
        format!("{} m", sc.obs_radius_m)
    } else {
        "∞".into()
    };
    let attrition = if sc.attrition_s.is_empty() {
        "none".to_string()
    } else {
        sc.attrition_s
            .iter()
            .map(|t| format!("{t}"))
            .collect::<Vec<_>>()
            .join(", ")
            + " s"
    };
    // The ONNX actor that decided (`hil-sim run --strategy magec`).
    let strategy = if sc.strategy == StrategyKind::Magec {
        format!("magec ({})", sc.model)
    } else {
        out.strategy.clone()
    };
    println!(
        "{} · {} robots · {} · {} s at {} m/s · radius {} · comms {} % · attrition {} · seed {}",
        out.map,
        sc.agents,
        strategy,
        sc.duration_s,
        sc.speed_mps,
        radius,
        sc.comms * 100.0,
        attrition,
        sc.seed
    );
    println!(
        "  time-averaged idleness  {:8.1} s   (per-second samples {:.1} s)",
        i.avg_idleness_s, i.avg_idleness_sampled_s
    );
    println!("  mean visit interval     {:8.1} s", i.mean_interval_s);
    println!("  worst idleness          {:8.1} s", i.worst_idleness_s);
    println!(
        "  idleness std dev        {:8.1} s   (intervals {:.1} s)",
        i.stddev_idleness_s, i.stddev_interval_s
    );
    println!(
        "  visits                  {:8}     decisions {}",
        i.visits, s.decisions
    );
    println!(
        "  robots lost             {:8} of {}",
        s.agents_lost, s.agents
    );
    println!(
        "  messages                {:8} sent, {} delivered",
        s.messages_sent, s.messages_delivered
    );
    println!("  simulated {} s in {:.3} s", s.sim_s, out.wall_s);
}
