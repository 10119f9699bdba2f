//! The `hil-sim` binary's commands for watching fleets (`monitor`,
//! `snapshot`) and the flags they share; part of the binary (main.rs), not
//! of the library.
//!
//! It must hold no viewing logic: it turns flags into a `MonitorConfig` or a
//! snapshot call and prints the result; the work is the library's `view`.

use std::path::PathBuf;
use std::time::Duration;

use firmware_agent::config::AgentConfig;
use hil_sim::view::monitor::{self, MonitorConfig};
use hil_sim::view::scale::{DEFAULT_SCALE_MAX_S, IdlenessScale};
use hil_sim::view::sinks::DEFAULT_MONITOR_ADDRESS;
use hil_sim::view::{recording, snapshot};

/// The idleness colour scale's top.
#[derive(clap::Args, Clone, Copy)]
pub struct ScaleArgs {
    /// Idleness drawn full red (and above), seconds: one fixed colour scale for the whole run.
    #[arg(long, value_name = "S", default_value_t = DEFAULT_SCALE_MAX_S)]
    pub idleness_scale_s: f64,
}

impl ScaleArgs {
    pub fn scale(self) -> Result<IdlenessScale, String> {
        IdlenessScale::new(self.idleness_scale_s).ok_or_else(|| {
            format!(
                "--idleness-scale-s must be a positive number of seconds, got {}",
                self.idleness_scale_s
            )
        })
    }
}

#[derive(clap::Args)]
pub struct MonitorArgs {
    /// The configuration file of any agent of the fleet: the fleet id and size, map, fleet key, Zenoh endpoints, TLS and lease the monitor joins with (it connects to the `connect` endpoints and listens on none).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Another Zenoh endpoint to connect to (repeatable), e.g. the SIL harness's tcp/127.0.0.1:17447.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Where the Foxglove WebSocket server listens (HOST:PORT).
    #[arg(long, value_name = "HOST:PORT", default_value = DEFAULT_MONITOR_ADDRESS)]
    address: String,
    /// Scene and idleness publications per second.
    #[arg(long, default_value_t = 10.0)]
    rate_hz: f64,
    /// Stop after this many seconds (default: at SIGINT or SIGTERM).
    #[arg(long, value_name = "S")]
    duration_s: Option<f64>,
    /// Also record what is served (the same channels, raw frames included) to this MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    #[command(flatten)]
    scale: ScaleArgs,
}

pub fn monitor(a: MonitorArgs) -> Result<(), String> {
    let agent = AgentConfig::load(&a.config).map_err(|e| e.to_string())?;
    let duration = match a.duration_s {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => {
            return Err(format!(
                "--duration-s must be a positive number of seconds, got {s}"
            ));
        }
    };
    let cfg = MonitorConfig {
        agent,
        connect: a.connect,
        address: a.address,
        rate_hz: a.rate_hz,
        scale: a.scale.scale()?,
        duration,
        record: a.record,
    };
    let report = monitor::run(&cfg).map_err(|e| e.to_string())?;
    println!(
        "{}",
        serde_json::to_string(&report).map_err(|e| e.to_string())?
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct SnapshotArgs {
    /// An MCAP recording (`run.mcap` of `hil-sim sil`, or `hil-sim run --record`).
    #[arg(long, value_name = "FILE")]
    mcap: PathBuf,
    /// The moment, seconds of fleet time (default: the end of the recording).
    #[arg(long, value_name = "S")]
    at: Option<f64>,
    /// The PNG to write.
    #[arg(long, value_name = "PNG")]
    out: PathBuf,
    /// Width and height in pixels.
    #[arg(long, value_name = "WxH", default_value = "1200x900", value_parser = parse_size)]
    size: (u32, u32),
    #[command(flatten)]
    scale: ScaleArgs,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("expected WIDTHxHEIGHT like 1200x900 (each 200..=8000), got {s:?}");
    let (w, h) = s.split_once('x').ok_or_else(bad)?;
    let (w, h): (u32, u32) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    if !((200..=8000).contains(&w) && (200..=8000).contains(&h)) {
        return Err(bad());
    }
    Ok((w, h))
}

pub fn snapshot(a: SnapshotArgs) -> Result<(), String> {
    let rec = recording::read(&a.mcap).map_err(|e| e.to_string())?;
    let shown = a.mcap.display().to_string();
    let m = snapshot::moment(&shown, &rec, a.at).map_err(|e| e.to_string())?;
    snapshot::draw(&m, &a.scale.scale()?, &a.out, a.size).map_err(|e| e.to_string())?;
    eprintln!(
        "hil-sim snapshot: {} at {:.1} s ({} robots) -> {}",
        m.map.name(),
        m.idleness.time_s,
        m.robots.robots.len(),
        a.out.display()
    );
    Ok(())
}
