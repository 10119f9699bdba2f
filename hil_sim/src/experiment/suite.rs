//! Experiment suites: TOML files (`hil_sim/suites/*.toml`, compiled in) that
//! name groups of scenarios, each a cross product of strategies × maps ×
//! fleet sizes × conditions (observation radius with message delivery) ×
//! attrition schedules, run for every seed.
//!
//! A suite is checked as a whole when it is read — unknown fields, strategy
//! names, radii, fractions — so a typo stops it before any run, with the
//! file and the field in the message. Maps and models are loaded by each run,
//! so a run whose map or model cannot be loaded fails alone and is reported.
//!
//! It must not run anything or keep results: the experiment's `run` runs the
//! settings it expands, and `store` keeps what they give.

use std::path::Path;

use firmware_agent::strategy::StrategyKind;
use serde::Deserialize;

use crate::scenario::{Scenario, StartMode};

/// The suites shipped with the binary, by name.
pub const SHIPPED_SUITES: &[(&str, &str)] = &[
    ("paper", include_str!("../../suites/paper.toml")),
    (
        "generalisation",
        include_str!("../../suites/generalisation.toml"),
    ),
];

/// Why a suite cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    #[error("unknown suite {0:?}: shipped suites are {names}; or give a path to a .toml file", names = SHIPPED_SUITES.iter().map(|s| s.0).collect::<Vec<_>>().join(", "))]
    Unknown(String),
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {source}")]
    Toml {
        file: String,
        #[source]
        source: Box<toml::de::Error>,
    },
    #[error("{file}: {field}: {problem}")]
    Invalid {
        file: String,
        field: String,
        problem: String,
    },
}

/// What to draw for a group.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlotKind {
    /// One chart per setting: idleness over time per strategy, spread band,
    /// attrition marked, bounds drawn.
    Timeseries,
    /// Idleness at the end per strategy and setting, as grouped bars.
    Bars,
    /// Idleness against the message delivery rate.
    Sweep,
    /// Idleness against the fleet size, one panel per map.
    Scaling,
}

/// A suite, read and checked.
#[derive(Clone, Debug)]
pub struct Suite {
    pub name: String,
    pub description: String,
    /// Markdown copied into the report (how this reproduction differs).
    pub notes: String,
    pub seeds: Vec<u64>,
    pub groups: Vec<Group>,
    pub references: Vec<Reference>,
    /// The quick variant was applied.
    pub quick: bool,
}

/// A group of settings, each run with every strategy and seed.
#[derive(Clone, Debug)]
pub struct Group {
    pub name: String,
    pub description: String,
    pub strategies: Vec<StrategyKind>,
    pub settings: Vec<Setting>,
    pub plots: Vec<PlotKind>,
}

/// Everything that defines a scenario except the strategy and the seed.
#[derive(Clone, Debug, PartialEq)]
pub struct Setting {
    pub map: String,
    pub agents: usize,
    pub obs_radius_m: f64,
    pub comms: f64,
    pub burst: Option<f64>,
    pub attrition_s: Vec<f64>,
    pub duration_s: f64,
    pub speed_mps: f64,
    pub speed_noise: f64,
    pub start: StartMode,
    pub model: String,
}

impl Setting {
    /// The scenario of this setting with `strategy` and `seed`.
    pub fn scenario(&self, strategy: StrategyKind, seed: u64) -> Scenario {
        Scenario {
            map: self.map.clone(),
            agents: self.agents,
            strategy,
            duration_s: self.duration_s,
            speed_mps: self.speed_mps,
            speed_noise: self.speed_noise,
            obs_radius_m: self.obs_radius_m,
            comms: self.comms,
            burst: self.burst,
            attrition_s: self.attrition_s.clone(),
            seed,
            start: self.start,
            model: self.model.clone(),
            // Each strategy's own (`InformationModel::for_strategy`);
            // reports state it per run.
            info: None,
        }
    }

    /// Robots lost during the run: attrition times before its end, at most
    /// the whole fleet.
    pub fn robots_lost(&self) -> usize {
        self.attrition_s
            .iter()
            .filter(|&&t| t < self.duration_s)
            .count()
            .min(self.agents)
    }

    /// Robots still patrolling at the end.
    pub fn robots_at_end(&self) -> usize {
        self.agents - self.robots_lost()
    }

    /// The radius as a table shows it: metres, or ∞.
    pub fn radius_text(&self) -> String {
        if self.obs_radius_m.is_finite() {
            format!("{}", self.obs_radius_m)
        } else {
            "∞".into()
        }
    }

    /// The attrition times as a table shows them, or "none".
    pub fn attrition_text(&self) -> String {
        if self.attrition_s.is_empty() {
            "none".into()
        } else {
            join_times(&self.attrition_s, ", ")
        }
    }

    /// The radius with its unit: "40 m", or "∞".
    pub fn radius_label(&self) -> String {
        let r = self.radius_text();
        if self.obs_radius_m.is_finite() {
            r + " m"
        } else {
            r
        }
    }

    /// "no attrition", or when robots are lost.
    pub fn losses_label(&self) -> String {
        if self.attrition_s.is_empty() {
            "no attrition".to_string()
        } else {
            format!("robots lost at {} s", self.attrition_text())
        }
    }

    /// One line naming the setting, for chart titles.
    pub fn label(&self) -> String {
        let burst = self
            .burst
            .map(|b| format!(" (bursts of {b})"))
            .unwrap_or_default();
        format!(
            "{} · {} robots · radius {} · {} % delivered{burst} · {}",
            self.map,
            self.agents,
            self.radius_label(),
            self.comms * 100.0,
            self.losses_label()
        )
    }
}

/// A figure read from the paper, shown beside this reproduction's.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reference {
    /// The group whose setting it compares with.
    pub group: String,
    pub strategy: String,
    pub obs_radius_m: Radius,
    pub comms: f64,
    /// Whether the setting has attrition.
    pub attrition: bool,
    /// Which of this reproduction's figures compares: `tail` (the end of the
    /// run) or `avg` (time-averaged).
    pub metric: ReferenceMetric,
    /// The paper's figure as text (e.g. "≈115 s at t = 1800 s").
    pub paper: String,
    /// Where it was read.
    pub source: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReferenceMetric {
    Tail,
    Avg,
}

/// An observation radius in a suite file: metres, or the string `"inf"`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(try_from = "RadiusText")]
pub struct Radius(pub f64);

impl serde::Serialize for Radius {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.0.is_finite() {
            s.serialize_f64(self.0)
        } else {
            s.serialize_str("inf")
        }
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RadiusText {
    Metres(f64),
    Word(String),
}

impl TryFrom<RadiusText> for Radius {
    type Error = String;
    fn try_from(r: RadiusText) -> Result<Radius, String> {
        match r {
            RadiusText::Metres(m) if m >= 0.0 => Ok(Radius(m)),
            RadiusText::Word(w) if w.eq_ignore_ascii_case("inf") => Ok(Radius(f64::INFINITY)),
            RadiusText::Metres(m) => Err(format!("an observation radius must be ≥ 0 m, got {m}")),
            RadiusText::Word(w) => Err(format!(
                "an observation radius is metres or \"inf\", got {w:?}"
            )),
        }
    }
}

// ---- the file format ----

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteFile {
    name: String,
    description: String,
    #[serde(default)]
    notes: String,
    seeds: Vec<u64>,
    #[serde(default)]
    defaults: Defaults,
    quick: Option<Quick>,
    group: Vec<GroupFile>,
    #[serde(default)]
    reference: Vec<Reference>,
}

/// Scenario fields every group shares unless it sets its own.
#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Defaults {
    map: Option<String>,
    agents: Option<usize>,
    duration_s: Option<f64>,
    speed_mps: Option<f64>,
    speed_noise: Option<f64>,
    start: Option<StartMode>,
    model: Option<String>,
}

/// The `--quick` variant: fewer seeds, a shorter run; attrition schedules
/// are replaced so the robots are still lost inside the shorter run.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Quick {
    seeds: Option<Vec<u64>>,
    duration_s: Option<f64>,
    attrition_s: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GroupFile {
    name: String,
    #[serde(default)]
    description: String,
    strategies: Vec<String>,
    maps: Option<Vec<String>>,
    agents: Option<Vec<usize>>,
    conditions: Vec<Condition>,
    /// Attrition schedules, each a list of times in seconds (`[]`: none).
    attrition_s: Vec<Vec<f64>>,
    #[serde(default)]
    plots: Vec<PlotKind>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Condition {
    obs_radius_m: Radius,
    comms: f64,
    burst: Option<f64>,
}

/// What every group of a suite shares unless it sets its own: the
/// defaults, the run's length and, with `--quick`, its attrition schedule.
struct Shared {
    map: String,
    agents: usize,
    duration_s: f64,
    speed_mps: f64,
    speed_noise: f64,
    start: StartMode,
    model: String,
    quick_attrition: Option<Vec<f64>>,
}

/// One group's settings (every map × fleet size × condition × attrition),
/// checked; `invalid(field, problem)` makes the error for one of its fields.
fn group(
    g: &GroupFile,
    shared: &Shared,
    invalid: &dyn Fn(&str, String) -> SuiteError,
) -> Result<Group, SuiteError> {
    let strategies = g
        .strategies
        .iter()
        .map(|s| StrategyKind::parse(s).map_err(|e| invalid("strategies", e.to_string())))
        .collect::<Result<Vec<_>, _>>()?;
    let maps = g.maps.clone().unwrap_or_else(|| vec![shared.map.clone()]);
    let agents = g.agents.clone().unwrap_or_else(|| vec![shared.agents]);
    for (name, empty) in [
        ("strategies", strategies.is_empty()),
        ("maps", maps.is_empty()),
        ("agents", agents.is_empty()),
        ("conditions", g.conditions.is_empty()),
        ("attrition_s", g.attrition_s.is_empty()),
    ] {
        if empty {
            return Err(invalid(name, "must list at least one entry".into()));
        }
    }
    if agents.contains(&0) {
        return Err(invalid("agents", "a fleet needs at least one robot".into()));
    }
    for (ci, c) in g.conditions.iter().enumerate() {
        if !(0.0..=1.0).contains(&c.comms) {
            return Err(invalid(
                &format!("conditions[{ci}].comms"),
                format!("a delivered fraction between 0 and 1, got {}", c.comms),
            ));
        }
        if let Some(b) = c.burst
            && !(b.is_finite() && b >= 1.0)
        {
            return Err(invalid(
                &format!("conditions[{ci}].burst"),
                format!("a mean burst length ≥ 1 message, got {b}"),
            ));
        }
    }
    for times in &g.attrition_s {
        if let Some(t) = times.iter().find(|t| !(t.is_finite() && **t >= 0.0)) {
            return Err(invalid("attrition_s", format!("times are ≥ 0 s, got {t}")));
        }
    }
    let mut settings = Vec::new();
    for map in &maps {
        for &n in &agents {
            for c in &g.conditions {
                for times in &g.attrition_s {
                    let attrition_s = match (&shared.quick_attrition, times.is_empty()) {
                        (Some(q), false) => q.clone(),
                        _ => times.clone(),
                    };
                    settings.push(Setting {
                        map: map.clone(),
                        agents: n,
                        obs_radius_m: c.obs_radius_m.0,
                        comms: c.comms,
                        burst: c.burst,
                        attrition_s,
                        duration_s: shared.duration_s,
                        speed_mps: shared.speed_mps,
                        speed_noise: shared.speed_noise,
                        start: shared.start,
                        model: shared.model.clone(),
                    });
                }
            }
        }
    }
    Ok(Group {
        name: g.name.clone(),
        description: g.description.clone(),
        strategies,
        settings,
        plots: g.plots.clone(),
    })
}

impl Suite {
    /// A shipped suite by name, or a suite file by path.
    pub fn load(name_or_path: &str, quick: bool) -> Result<Suite, SuiteError> {
        if let Some((name, text)) = SHIPPED_SUITES.iter().find(|s| s.0 == name_or_path) {
            return Suite::parse(&format!("hil_sim/suites/{name}.toml"), text, quick);
        }
        let path = Path::new(name_or_path);
        if path.extension().is_none_or(|e| e != "toml") && !path.exists() {
            return Err(SuiteError::Unknown(name_or_path.to_string()));
        }
        let text = std::fs::read_to_string(path).map_err(|source| SuiteError::Io {
            path: name_or_path.to_string(),
            source,
        })?;
        Suite::parse(name_or_path, &text, quick)
    }

    /// Reads and checks a suite from its text; `file` names it in errors.
    pub fn parse(file: &str, text: &str, quick: bool) -> Result<Suite, SuiteError> {
        let raw: SuiteFile = toml::from_str(text).map_err(|source| SuiteError::Toml {
            file: file.to_string(),
            source: Box::new(source),
        })?;
        let invalid = |field: String, problem: String| SuiteError::Invalid {
            file: file.to_string(),
            field,
            problem,
        };
        let base = Scenario::default();
        let d = &raw.defaults;
        let mut duration_s = d.duration_s.unwrap_or(base.duration_s);
        let mut seeds = raw.seeds;
        let mut quick_attrition = None;
        if quick {
            let q = raw
                .quick
                .as_ref()
                .ok_or_else(|| invalid("quick".into(), "this suite has no quick variant".into()))?;
            seeds = q.seeds.clone().unwrap_or(seeds);
            duration_s = q.duration_s.unwrap_or(duration_s);
            quick_attrition = q.attrition_s.clone();
        }
        if seeds.is_empty() {
            return Err(invalid(
                "seeds".into(),
                "at least one seed is needed".into(),
            ));
        }
        let speed_mps = d.speed_mps.unwrap_or(base.speed_mps);
        let speed_noise = d.speed_noise.unwrap_or(base.speed_noise);
        check_positive(duration_s, "duration_s")
            .map_err(|p| invalid("defaults.duration_s".into(), p))?;
        check_positive(speed_mps, "speed_mps")
            .map_err(|p| invalid("defaults.speed_mps".into(), p))?;
        if !(speed_noise.is_finite() && speed_noise >= 0.0) {
            return Err(invalid(
                "defaults.speed_noise".into(),
                format!("must be ≥ 0, got {speed_noise}"),
            ));
        }
        if raw.group.is_empty() {
            return Err(invalid(
                "group".into(),
                "a suite needs at least one [[group]]".into(),
            ));
        }

        let shared = Shared {
            map: d.map.clone().unwrap_or(base.map.clone()),
            agents: d.agents.unwrap_or(base.agents),
            duration_s,
            speed_mps,
            speed_noise,
            start: d.start.unwrap_or(base.start),
            model: d.model.clone().unwrap_or(base.model.clone()),
            quick_attrition,
        };
        let mut groups: Vec<Group> = Vec::new();
        for (gi, g) in raw.group.iter().enumerate() {
            if groups.iter().any(|o| o.name == g.name) {
                return Err(invalid(
                    format!("group[{gi}] ({}).name", g.name),
                    "two groups have this name".into(),
                ));
            }
            groups.push(group(g, &shared, &|f: &str, problem| {
                invalid(format!("group[{gi}] ({}).{f}", g.name), problem)
            })?);
        }
        for (ri, r) in raw.reference.iter().enumerate() {
            let field = format!("reference[{ri}]");
            let group = groups.iter().find(|g| g.name == r.group).ok_or_else(|| {
                invalid(field.clone(), format!("no group is named {:?}", r.group))
            })?;
            let strategy = StrategyKind::parse(&r.strategy)
                .map_err(|e| invalid(field.clone(), e.to_string()))?;
            if !group.strategies.contains(&strategy) {
                return Err(invalid(
                    field,
                    format!("group {:?} does not run {}", r.group, r.strategy),
                ));
            }
        }
        Ok(Suite {
            name: raw.name,
            description: raw.description,
            notes: raw.notes,
            seeds,
            groups,
            references: raw.reference,
            quick,
        })
    }

    /// Number of (setting, strategy, seed) triples over all groups, the same
    /// scenario in two groups counted twice.
    /// The suite with MAGEC's actor replaced by `model` (a shipped name or
    /// an ONNX file) in every setting: to measure a candidate policy with a
    /// shipped suite.
    pub fn with_model(mut self, model: &str) -> Suite {
        for g in &mut self.groups {
            for s in &mut g.settings {
                s.model = model.to_string();
            }
        }
        self
    }

    pub fn planned_runs(&self) -> usize {
        self.groups
            .iter()
            .map(|g| g.settings.len() * g.strategies.len())
            .sum::<usize>()
            * self.seeds.len()
    }
}

fn check_positive(v: f64, name: &str) -> Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("{name} must be positive, got {v}"))
    }
}

/// Attrition times as text, `sep` between them (in run keys, records and
/// tables).
pub fn join_times(times: &[f64], sep: &str) -> String {
    times
        .iter()
        .map(|t| format!("{t}"))
        .collect::<Vec<_>>()
        .join(sep)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_suites_parse_both_ways() {
        for (name, _) in SHIPPED_SUITES {
            for quick in [false, true] {
                let s = Suite::load(name, quick).unwrap_or_else(|e| panic!("{name}: {e}"));
                assert!(s.planned_runs() > 0, "{name}");
            }
        }
    }

    /// The paper suite is the paper's grid: 10 strategies × 3 conditions ×
    /// 2 attrition schedules, MAGEC's 6-point sweep, 3 seeds (1 quick).
    #[test]
    fn paper_suite_is_the_papers_grid() {
        let s = Suite::load("paper", false).unwrap();
        assert_eq!(s.seeds, vec![0, 1, 2]);
        let main = &s.groups[0];
        assert_eq!(main.strategies.len(), 10);
        assert_eq!(main.settings.len(), 6);
        assert!(main.settings.iter().all(|x| x.map == "cumberland"
            && x.agents == 6
            && x.duration_s == 1800.0
            && x.speed_mps == 0.52));
        let sweep = &s.groups[1];
        let comms: Vec<f64> = sweep.settings.iter().map(|x| x.comms).collect();
        assert_eq!(comms, vec![0.0, 0.1, 0.3, 0.5, 0.7, 1.0]);
        assert!(
            sweep
                .settings
                .iter()
                .all(|x| x.attrition_s == vec![300.0, 1100.0])
        );
        let q = Suite::load("paper", true).unwrap();
        assert_eq!(q.seeds, vec![0]);
        assert!(q.groups[0].settings.iter().all(|x| x.duration_s == 600.0
            && (x.attrition_s.is_empty() || x.attrition_s.iter().all(|&t| t < 600.0))));
    }

    #[test]
    fn generalisation_covers_every_shipped_map() {
        let s = Suite::load("generalisation", false).unwrap();
        for map in firmware_agent::map::SHIPPED_MAPS {
            assert!(
                s.groups[0].settings.iter().any(|x| x.map == *map),
                "{map} missing from the generalisation suite"
            );
        }
    }

    fn err(text: &str) -> String {
        Suite::parse("t.toml", text, false).unwrap_err().to_string()
    }

    const OK: &str = r#"
name = "t"
description = "d"
seeds = [0]
[[group]]
name = "g"
strategies = ["cyclic"]
conditions = [{ obs_radius_m = "inf", comms = 1.0 }]
attrition_s = [[]]
"#;

    #[test]
    fn bad_suites_say_what_and_where() {
        assert!(Suite::parse("t.toml", OK, false).is_ok());
        let e = err(&OK.replace("\"cyclic\"", "\"cyclc\""));
        assert!(
            e.contains("t.toml: group[0] (g).strategies: unknown strategy \"cyclc\""),
            "{e}"
        );
        let e = err(&OK.replace("comms = 1.0", "comms = 1.5"));
        assert!(
            e.contains("conditions[0].comms") && e.contains("1.5"),
            "{e}"
        );
        let e = err(&OK.replace("\"inf\"", "\"far\""));
        assert!(e.contains("t.toml") && e.contains("\"far\""), "{e}");
        let e = err(&OK.replace("seeds = [0]", "seeds = [0]\nsedes = [1]"));
        assert!(e.contains("unknown field `sedes`"), "{e}");
        let e = err(&OK.replace("[[]]", "[[-5.0]]"));
        assert!(e.contains("attrition_s") && e.contains("-5"), "{e}");
        let e = Suite::parse("t.toml", OK, true).unwrap_err().to_string();
        assert!(e.contains("no quick variant"), "{e}");
        assert!(matches!(
            Suite::load("nosuch", false),
            Err(SuiteError::Unknown(_))
        ));
    }
}
