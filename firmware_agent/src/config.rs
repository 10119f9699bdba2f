//! The agent's configuration: a JSON file, flags on top, checked field by
//! field before anything starts.
//!
//! ```json
//! {
//!   "fleet": 1, "agent": 0, "fleet_size": 6,
//!   "fleet_key": "<64 hex digits: openssl rand -hex 32>", "boot_file": "/var/lib/magec/boot",
//!   "map": "cumberland", "strategy": "magec", "model": "magec-lean-int8",
//!   "origins": [3, 17, 25, 30, 8, 12],
//!   "link": { "listen": ["tcp/127.0.0.1:7448"], "connect": ["tcp/127.0.0.1:7447"], "lease_ms": 1000 },
//!   "obs_radius_m": 40.0, "telemetry_hz": 1.0,
//!   "robot": { "interface": "magec" }
//! }
//! ```
//!
//! `robot` picks the robot interface ([`crate::robot`]): `magec` (this
//! project's keys, the default) or `ros2` with its settings
//! (docs/ros2.md).
//!
//! Every field but `fleet`, `agent`, `fleet_size`, `fleet_key`, `map` and
//! `strategy` has a default ([`AgentConfig`] documents each). Unknown fields are refused, so a
//! misspelt option is an error rather than silently ignored.
//!
//! It owns the fields, their defaults and checks, and building the agent's
//! parts; it must not parse flags (the binary lays them on top, `main.rs`) nor
//! open the link or the robot (the binary does, after `setup`).

use std::path::Path;
use std::sync::Arc;

use proto::{AgentId, FleetId, FleetKey, MAX_FLEET, NodeId};
use serde::{Deserialize, Serialize};

use crate::agent::{AgentSetup, ClockSource};
use crate::link::LinkSettings;
use crate::loss::{LossModel, LossWindow, ReceiveLoss};
use crate::map::{self, Map};
use crate::policy::{self, Capacity};
use crate::robot::RobotSettings;
use crate::strategy::{self, FleetPlan, StrategyKind};

/// Everything one agent needs to know.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// The fleet (the `<fleet>` of the key expressions `magec/<fleet>/...`).
    pub fleet: FleetId,
    /// This robot's id, `0..fleet_size`.
    pub agent: AgentId,
    /// Robots in the fleet at the start (at most 32).
    pub fleet_size: usize,
    /// The fleet's shared secret for authenticating messages, as 32 to 128
    /// hex digits (`openssl rand -hex 32`). Never logged.
    pub fleet_key: FleetKeyHex,
    /// Where the agent keeps its boot count, so that after a restart its
    /// peers accept its messages (numbered from 1 again) and refuse replays
    /// of its earlier ones. `null`: the boot count is the system clock's
    /// UNIX seconds at start, which needs a clock that does not step back
    /// across a restart and restarts at least a second apart. On boot 1 (no
    /// file yet) the agent takes its start as the patrol's start (every node
    /// just visited); on a later one it may be joining a patrol in progress
    /// and takes the nodes' last visits from its peers' digests.
    #[serde(default)]
    pub boot_file: Option<String>,
    /// A shipped map's name or a path to a patrolling_sim `.graph` file.
    pub map: String,
    /// `magec` or a classic strategy (`cyclic`, `sebs`, ...).
    pub strategy: String,
    /// MAGEC's actor: a shipped model's name or a path to an ONNX file.
    #[serde(default = "default_model")]
    pub model: String,
    /// Start node of every robot of the fleet, by id (the deployment plan;
    /// `dtag`, `dtap` and `ahpa` need it). Empty: unknown.
    #[serde(default)]
    pub origins: Vec<NodeId>,
    /// Zenoh endpoints and the liveliness lease.
    #[serde(default)]
    pub link: LinkSettings,
    /// Sensed nodes and robots farther than this are ignored, metres;
    /// `null` for unlimited.
    #[serde(default)]
    pub obs_radius_m: Option<f64>,
    /// Telemetry documents per second of fleet time.
    #[serde(default = "one")]
    pub telemetry_hz: f64,
    /// State messages per second of fleet time.
    #[serde(default = "one")]
    pub state_hz: f64,
    /// Seconds of fleet time between belief digests; 0: none (the classic
    /// strategies' reference information model, for comparisons with the
    /// fast world's `--digests off`).
    #[serde(default = "digest_period")]
    pub digest_period_s: f64,
    /// The fleet's nominal speed, m/s (MAGEC dead-reckons unseen peers).
    #[serde(default = "speed")]
    pub speed_mps: f64,
    /// The robot has reached a node when its pose is this close, metres.
    #[serde(default = "tolerance")]
    pub goal_tolerance_m: f32,
    /// `auto` (the simulator's clock once heard, else the system clock),
    /// `system` or `sim`.
    #[serde(default)]
    pub clock: ClockSource,
    /// Seed of the strategy's tie-breaking.
    #[serde(default)]
    pub seed: u64,
    /// Receive-side message loss, for tests and the SIL harness only.
    #[serde(default)]
    pub fault_injection: Option<FaultInjection>,
    /// The robot interface: `{"interface": "magec"}` (the default) or
    /// `{"interface": "ros2", ...}` (docs/ros2.md).
    #[serde(default, skip_serializing_if = "is_magec")]
    pub robot: RobotSettings,
}

fn is_magec(r: &RobotSettings) -> bool {
    *r == RobotSettings::Magec {}
}

/// What [`AgentConfig::redacted`] puts in place of the key.
pub const REDACTED: &str = "<redacted>";

/// The fleet key as the configuration holds it: hex text. `Debug` never
/// shows it, so a logged configuration does not leak it.
#[derive(Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct FleetKeyHex(pub String);

impl FleetKeyHex {
    /// The key, ready to use.
    pub fn key(&self) -> Result<FleetKey, proto::KeyError> {
        FleetKey::from_hex(&self.0)
    }
}

impl std::fmt::Debug for FleetKeyHex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FleetKeyHex(<secret>)")
    }
}

/// Peer messages dropped on purpose at reception: `loss` all the time, and
/// on top of it the scheduled `windows` (fleet time, by each message's send
/// time: `[{"from_s": 120, "until_s": 160, "delivery": 0}]` loses every
/// peer message sent in those 40 s; see [`crate::loss`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultInjection {
    pub loss: LossModel,
    pub seed: u64,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub windows: Vec<LossWindow>,
}

fn default_model() -> String {
    policy::DEFAULT_MODEL.to_string()
}
fn one() -> f64 {
    1.0
}
fn digest_period() -> f64 {
    10.0
}
fn speed() -> f64 {
    strategy::NOMINAL_SPEED_MPS
}
fn tolerance() -> f32 {
    0.5
}

/// What is wrong with a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("config {path}: {source}")]
    Json {
        path: String,
        #[source]
        source: serde_json::Error,
    },
    #[error("config field `{field}`: {problem}")]
    Field {
        field: &'static str,
        problem: String,
    },
    #[error("boot count file {path}: {source}")]
    Boot {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

fn field(field: &'static str, problem: impl Into<String>) -> ConfigError {
    ConfigError::Field {
        field,
        problem: problem.into(),
    }
}

impl AgentConfig {
    /// Reads a JSON configuration file (not yet checked: see [`check`](Self::check)).
    pub fn load(path: &Path) -> Result<AgentConfig, ConfigError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: shown.clone(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|source| ConfigError::Json {
            path: shown,
            source,
        })
    }

    /// Checks every field that needs no file: ranges, finiteness, the
    /// strategy's name.
    pub fn check(&self) -> Result<StrategyKind, ConfigError> {
        if self.fleet_size == 0 || self.fleet_size > MAX_FLEET {
            return Err(field(
                "fleet_size",
                format!("{} is outside 1..={MAX_FLEET}", self.fleet_size),
            ));
        }
        if usize::from(self.agent) >= self.fleet_size {
            return Err(field(
                "agent",
                format!("{} is not below fleet_size {}", self.agent, self.fleet_size),
            ));
        }
        self.fleet_key
            .key()
            .map_err(|e| field("fleet_key", e.to_string()))?;
        let kind =
            StrategyKind::parse(&self.strategy).map_err(|e| field("strategy", e.to_string()))?;
        if !self.origins.is_empty() && self.origins.len() != self.fleet_size {
            return Err(field(
                "origins",
                format!(
                    "{} start nodes for a fleet of {} (give one per robot, or none)",
                    self.origins.len(),
                    self.fleet_size
                ),
            ));
        }
        if self.origins.is_empty()
            && matches!(
                kind,
                StrategyKind::Dtag | StrategyKind::Dtap | StrategyKind::Ahpa
            )
        {
            return Err(field(
                "origins",
                format!("{} needs every robot's start node", kind.name()),
            ));
        }
        for (name, v) in [
            ("telemetry_hz", self.telemetry_hz),
            ("state_hz", self.state_hz),
            ("speed_mps", self.speed_mps),
            ("goal_tolerance_m", f64::from(self.goal_tolerance_m)),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(field(name, format!("{v} must be positive and finite")));
            }
        }
        let d = self.digest_period_s;
        if !(d.is_finite() && d >= 0.0) {
            return Err(field(
                "digest_period_s",
                format!("{d} must be finite seconds, at least 0 (0: no digests)"),
            ));
        }
        if let Some(r) = self.obs_radius_m
            && !(r.is_finite() && r >= 0.0)
        {
            return Err(field(
                "obs_radius_m",
                format!("{r} must be a distance in metres (null for unlimited)"),
            ));
        }
        if self.link.lease_ms == 0 {
            return Err(field("link.lease_ms", "must be at least 1 ms"));
        }
        if let Some(f) = &self.fault_injection {
            f.loss
                .validate()
                .map_err(|e| field("fault_injection.loss", e.to_string()))?;
            crate::loss::validate_windows(&f.windows)
                .map_err(|e| field("fault_injection.windows", e))?;
        }
        self.robot.check().map_err(|(f, p)| field(f, p))?;
        Ok(kind)
    }

    /// Checks the configuration, loads the map (and the model for MAGEC),
    /// counts this boot (see [`boot_file`](Self::boot_file)) and builds the
    /// agent's parts.
    pub fn setup(&self) -> Result<AgentSetup, ConfigError> {
        let boot = match &self.boot_file {
            Some(path) => {
                crate::boot::next(Path::new(path)).map_err(|source| ConfigError::Boot {
                    path: path.clone(),
                    source,
                })?
            }
            None => crate::boot::from_clock(),
        };
        self.setup_with_boot(boot)
    }

    /// [`setup`](Self::setup) with a given boot count, touching no boot file
    /// (replays and tests; 0 or 1: a first start).
    pub fn setup_with_boot(&self, boot: u32) -> Result<AgentSetup, ConfigError> {
        let kind = self.check()?;
        let key = self
            .fleet_key
            .key()
            .map_err(|e| field("fleet_key", e.to_string()))?;
        let map = map::load(&self.map).map_err(|e| field("map", e.to_string()))?;
        if let Some(&bad) = self
            .origins
            .iter()
            .find(|&&o| usize::from(o) >= map.node_count())
        {
            return Err(field(
                "origins",
                format!(
                    "node {bad} is not on {} ({} nodes)",
                    map.name(),
                    map.node_count()
                ),
            ));
        }
        let origins = if self.origins.is_empty() {
            vec![0; self.fleet_size]
        } else {
            self.origins.clone()
        };
        let mut plan = FleetPlan::new(&map, origins).with_speed(self.speed_mps);
        if kind == StrategyKind::Magec {
            let capacity = Capacity::for_map(&map, self.fleet_size);
            let model =
                policy::load(&self.model, capacity).map_err(|e| field("model", e.to_string()))?;
            plan = plan.with_policy(Arc::new(model));
        }
        let strategy = strategy::build(kind, &map, &plan, self.agent, self.seed)
            .map_err(|e| field("strategy", e.to_string()))?;
        Ok(AgentSetup {
            fleet: self.fleet,
            id: self.agent,
            fleet_size: self.fleet_size,
            map: Arc::new(map),
            strategy,
            fuse_perception: kind == StrategyKind::Magec,
            obs_radius_m: self.obs_radius_m.unwrap_or(f64::INFINITY),
            goal_tolerance_m: self.goal_tolerance_m,
            state_period_s: 1.0 / self.state_hz,
            digest_period_s: (self.digest_period_s > 0.0).then_some(self.digest_period_s),
            telemetry_period_s: 1.0 / self.telemetry_hz,
            clock: self.clock,
            loss: self.fault_injection.as_ref().map(|f| {
                ReceiveLoss::new(f.loss.clone(), f.seed, self.agent, self.fleet_size)
                    .with_windows(f.windows.clone())
            }),
            key,
            boot,
            robot: self.robot.mode(),
        })
    }

    /// This configuration with the fleet key replaced by a placeholder, to
    /// print or record (a run log) without leaking the key.
    pub fn redacted(&self) -> AgentConfig {
        AgentConfig {
            fleet_key: FleetKeyHex(REDACTED.to_owned()),
            ..self.clone()
        }
    }

    /// The map this configuration names, loaded.
    pub fn load_map(&self) -> Result<Map, ConfigError> {
        map::load(&self.map).map_err(|e| field("map", e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn minimal() -> &'static str {
        r#"{"fleet": 1, "agent": 2, "fleet_size": 6, "map": "cumberland", "strategy": "cyclic",
            "fleet_key": "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f"}"#
    }

    fn parse(text: &str) -> Result<AgentConfig, serde_json::Error> {
        serde_json::from_str(text)
    }

    #[test]
    fn defaults_fill_the_rest() {
        let c = parse(minimal()).unwrap();
        assert_eq!(c.model, policy::DEFAULT_MODEL);
        assert_eq!(
            (c.telemetry_hz, c.state_hz, c.digest_period_s),
            (1.0, 1.0, 10.0)
        );
        assert_eq!(c.link, LinkSettings::default());
        assert_eq!(c.clock, ClockSource::Auto);
        assert_eq!(c.check().unwrap(), StrategyKind::Cyclic);
        let setup = c.setup().unwrap();
        assert_eq!(setup.map.name(), "cumberland");
        assert!(setup.obs_radius_m.is_infinite());
        assert_eq!(setup.digest_period_s, Some(10.0));
        // 0: no digests.
        let off = parse(&minimal().replace('}', r#", "digest_period_s": 0}"#)).unwrap();
        assert_eq!(off.setup().unwrap().digest_period_s, None);
    }

    #[test]
    fn unknown_fields_and_bad_json_name_the_place() {
        let e = parse(r#"{"fleet": 1, "agnet": 2}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("agnet"), "{e}");
        let e = parse("{\"fleet\": 1,\n \"agent\": -1}").unwrap_err();
        assert_eq!(e.line(), 2);
    }

    #[test]
    fn bad_values_name_the_field() {
        let cases = [
            ("fleet_size", "0", "fleet_size"),
            ("agent", "9", "agent"),
            ("strategy", r#""magic""#, "strategy"),
            ("telemetry_hz", "0", "telemetry_hz"),
            ("digest_period_s", "-1", "digest_period_s"),
            ("obs_radius_m", "-1", "obs_radius_m"),
            ("origins", "[1, 2]", "origins"),
            ("fleet_key", r#""0011""#, "fleet_key"),
            (
                "fleet_key",
                r#""not hex at all, not hex at all, not hex at all, not hex at all!""#,
                "fleet_key",
            ),
            (
                "fault_injection",
                r#"{"loss": {"model": "bernoulli", "delivery": 2.0}, "seed": 1}"#,
                "fault_injection.loss",
            ),
        ];
        for (key, value, name) in cases {
            let mut doc: serde_json::Value = serde_json::from_str(minimal()).unwrap();
            doc[key] = serde_json::from_str(value).unwrap();
            let c: AgentConfig = serde_json::from_value(doc).unwrap();
            match c.check() {
                Err(ConfigError::Field { field, .. }) => assert_eq!(field, name, "{key}"),
                other => panic!("{key}: {other:?}"),
            }
        }
        let c = parse(&minimal().replace("cumberland", "atlantis")).unwrap();
        match c.setup() {
            Err(ConfigError::Field { field, problem }) => {
                assert_eq!(field, "map");
                assert!(problem.contains("atlantis"), "{problem}");
            }
            other => panic!("{:?}", other.err()),
        }
    }

    #[test]
    fn the_key_is_never_shown() {
        let c = parse(minimal()).unwrap();
        let shown = format!("{c:?}");
        assert!(!shown.contains("0a0b0c"), "{shown}");
        assert!(shown.contains("<secret>"), "{shown}");
        let mut bad = c.clone();
        bad.fleet_key = FleetKeyHex("ab".repeat(8));
        let e = bad.check().unwrap_err().to_string();
        assert!(!e.contains("abab"), "{e}");
        assert!(e.contains("fleet_key"), "{e}");
    }

    #[test]
    fn the_boot_count_goes_up_at_every_setup() {
        let dir = std::env::temp_dir().join(format!("magec-boot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("boot");
        let _ = std::fs::remove_file(&path);
        let mut c = parse(minimal()).unwrap();
        c.boot_file = Some(path.display().to_string());
        assert_eq!(c.setup().unwrap().boot, 1);
        assert_eq!(c.setup().unwrap().boot, 2);
        std::fs::write(&path, "garbage").unwrap();
        match c.setup() {
            Err(ConfigError::Boot { path: p, .. }) => assert!(p.ends_with("boot")),
            other => panic!("{:?}", other.err()),
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn strategies_that_plan_need_origins() {
        let c = parse(&minimal().replace("cyclic", "ahpa")).unwrap();
        assert!(matches!(
            c.check(),
            Err(ConfigError::Field {
                field: "origins",
                ..
            })
        ));
    }
}
