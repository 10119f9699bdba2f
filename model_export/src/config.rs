//! Training configuration, read from TOML (`model_export/configs/*.toml`).
//!
//! Every field has a default (the `lean` preset's training); unknown fields
//! are errors, so a misspelt key cannot silently fall back to a default.
//!
//! It only reads and checks: it must not create environments, graphs or the
//! learner (`train` does, from the checked fields; the `[env]` section only
//! becomes an `EnvConfig` here).

use serde::{Deserialize, Serialize};

use firmware_agent::inform::{InformationModel, LossNotices};
use firmware_agent::map::Family;

use crate::env::{EnvConfig, Reward};

/// The training graphs: each graph's family is drawn uniformly from
/// `families`, its node count log-uniformly from `min_nodes..=max_nodes`
/// (as many small graphs as large ones, per factor of size), and its
/// spacing (a lattice's step, a random graph's typical distance, an office
/// corridor's node step) uniformly from `min_spacing_m..=max_spacing_m`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphConfig {
    pub families: Vec<Family>,
    pub min_nodes: usize,
    pub max_nodes: usize,
    pub min_spacing_m: f32,
    pub max_spacing_m: f32,
    /// A fresh graph every this many episodes (the reference: every 20th reset).
    pub new_graph_every: usize,
}

impl Default for GraphConfig {
    /// The paper's training map statistics: 40-node lattices, 5 m spacing.
    fn default() -> Self {
        GraphConfig {
            families: vec![Family::Lattice],
            min_nodes: 40,
            max_nodes: 40,
            min_spacing_m: 5.0,
            max_spacing_m: 5.0,
            new_graph_every: 1,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvSection {
    /// Robots per episode: drawn uniformly from `agents..=agents_max`.
    pub agents: usize,
    /// Largest team (defaults to `agents`: a fixed team size).
    pub agents_max: usize,
    /// Up to this many robots are lost per episode, at uniformly random times
    /// (the paper trained without attrition; its resilience was zero-shot).
    pub attrition_max: usize,
    pub speed_mps: f64,
    /// Observation radius, metres: drawn uniformly from
    /// `obs_radius_min_m..=obs_radius_m` per episode (a fixed radius by
    /// default).
    pub obs_radius_m: f64,
    pub obs_radius_min_m: Option<f64>,
    /// Fraction of messages delivered: drawn uniformly from
    /// `comms_min..=comms` per episode (fixed by default).
    pub comms: f64,
    pub comms_min: Option<f64>,
    /// The chance that an episode delivers exactly `comms` (independent
    /// losses, no bursts) instead of a drawn rate: with `comms = 1`, how
    /// often training meets complete delivery, which a uniform draw never
    /// gives. Not written when 0, so that saved configs from before it
    /// existed still match on `--resume`.
    #[serde(skip_serializing_if = "is_zero")]
    pub comms_full_chance: f64,
    /// The chance that an episode's losses come in bursts (Gilbert–Elliott)
    /// rather than independently, with a mean burst length drawn from
    /// `burst_min..=burst_max` messages.
    pub burst_chance: f64,
    pub burst_min: f64,
    pub burst_max: f64,
    /// Episode length, seconds; with `episode_cover_factor` > 0, at least
    /// that many times the fleet's coverage time `N·ℓ̄/(k·v)` (nodes, mean
    /// edge length, robots, speed), so that large maps with few robots
    /// reach their steady state too, and at most `episode_max_s`.
    pub episode_s: f64,
    pub episode_cover_factor: f64,
    pub episode_max_s: f64,
    /// `visit` (the paper's, the default), `fleet` or `both` (`env::Reward`). Not
    /// written when it is the default, so that saved configs from before
    /// it existed still match on `--resume`.
    #[serde(skip_serializing_if = "Reward::is_visit")]
    pub reward: Reward,
    pub alpha: f64,
    pub beta: f64,
    /// Belief digests every this many seconds (0: none), through the lossy
    /// links (`firmware_agent::inform`; the onboard agent's by default).
    pub digest_period_s: f64,
    pub loss_notices: LossNotices,
}

impl Default for EnvSection {
    fn default() -> Self {
        let e = EnvConfig::default();
        EnvSection {
            agents: e.agents,
            agents_max: 0,
            attrition_max: 0,
            speed_mps: e.speed_mps,
            obs_radius_m: e.obs_radius_m,
            obs_radius_min_m: None,
            comms: e.comms,
            comms_min: None,
            comms_full_chance: 0.0,
            burst_chance: 0.0,
            burst_min: 2.0,
            burst_max: 10.0,
            episode_s: 600.0,
            episode_cover_factor: 0.0,
            episode_max_s: 3600.0,
            reward: e.reward,
            alpha: e.alpha,
            beta: e.beta,
            digest_period_s: e.info.digest_period_s.unwrap_or(0.0),
            loss_notices: e.info.loss_notices,
        }
    }
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl EnvSection {
    pub fn env_config(&self) -> EnvConfig {
        EnvConfig {
            agents: self.agents,
            speed_mps: self.speed_mps,
            obs_radius_m: self.obs_radius_m,
            comms: self.comms,
            burst: None,
            episode_s: self.episode_s,
            attrition_s: Vec::new(),
            reward: self.reward,
            alpha: self.alpha,
            beta: self.beta,
            info: InformationModel {
                digest_period_s: (self.digest_period_s > 0.0).then_some(self.digest_period_s),
                loss_notices: self.loss_notices,
            },
        }
    }
}

/// PPO settings; per-second discounting because decisions are irregular.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoSection {
    /// Discount per second of patrol time (`γ^Δt`).
    pub gamma_per_s: f64,
    /// GAE λ per second (`(γλ)^Δt`).
    pub lambda_per_s: f64,
    pub epochs: usize,
    pub minibatches: usize,
    pub clip: f64,
    pub entropy_coef: f64,
    pub value_coef: f64,
    pub max_grad_norm: f64,
    pub huber_delta: f64,
    pub actor_lr: f64,
    pub critic_lr: f64,
    /// Threads a gradient step's mini-batch is split over
    /// (`mappo::PpoConfig::threads`).
    pub threads: usize,
}

impl Default for PpoSection {
    fn default() -> Self {
        // The reference: γ = 0.99 and λ = 0.95 per env step; a training-map
        // edge (5 m at 0.52 m/s ≈ 9.6 s) took it about 2.5 steps, so one step
        // ≈ 3.85 s: γ_s = 0.99^(1/3.85), λ_s = 0.95^(1/3.85).
        PpoSection {
            gamma_per_s: 0.99f64.powf(1.0 / 3.85),
            lambda_per_s: 0.95f64.powf(1.0 / 3.85),
            epochs: 8,
            minibatches: 2,
            clip: 0.2,
            entropy_coef: 0.01,
            value_coef: 1.0,
            max_grad_norm: 10.0,
            huber_delta: 10.0,
            actor_lr: 3e-4,
            critic_lr: 5e-4,
            threads: 2,
        }
    }
}

/// A whole training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// `lean` or `paper`.
    pub preset: String,
    pub seed: u64,
    pub updates: usize,
    /// Episodes collected (in parallel, in lock-step) per PPO update.
    pub episodes_per_update: usize,
    /// Score on the validation set every this many updates (0: never; the
    /// last update is always scored when this is not 0).
    pub eval_every: usize,
    /// Write the resumable checkpoint every this many updates (and after
    /// the last one).
    pub checkpoint_every: usize,
    /// Threads that collect the episodes of an update (each runs its share
    /// in lock-step with its own sampling stream). Results depend on it, so
    /// it is part of the configuration; 1 collects on the calling thread.
    pub rollout_threads: usize,
    /// The actor's sizes where they differ from the preset's. Not written
    /// when empty, so that a run's saved `config.toml` from before this
    /// section existed still matches on `--resume` (which compares the text).
    #[serde(skip_serializing_if = "ActorSection::is_empty")]
    pub actor: ActorSection,
    pub env: EnvSection,
    pub graphs: GraphConfig,
    pub ppo: PpoSection,
    pub validation: ValidationSection,
}

/// Overrides of the preset's actor sizes (`crate::model::ActorConfig`);
/// each absent field keeps the preset's. An actor that differs from both
/// presets is exported as preset `custom`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActorSection {
    pub layers: Option<usize>,
    pub hidden: Option<usize>,
    pub mlp_hidden: Option<usize>,
    pub mlp_layers: Option<usize>,
}

impl ActorSection {
    /// No override.
    pub fn is_empty(&self) -> bool {
        *self == ActorSection::default()
    }

    /// `preset` with these overrides.
    pub fn apply(&self, preset: crate::model::ActorConfig) -> crate::model::ActorConfig {
        crate::model::ActorConfig {
            layers: self.layers.unwrap_or(preset.layers),
            hidden: self.hidden.unwrap_or(preset.hidden),
            mlp_hidden: self.mlp_hidden.unwrap_or(preset.mlp_hidden),
            mlp_layers: self.mlp_layers.unwrap_or(preset.mlp_layers),
        }
    }
}

/// The validation set (`crate::validation`): synthetic graphs of the
/// training families on seeds training never draws, with several fleet
/// sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValidationSection {
    /// Graphs in the set.
    pub graphs: usize,
    /// Fleet sizes, each run on every graph.
    pub agents: Vec<usize>,
    /// Fractions of messages delivered, each run with every graph and fleet
    /// size (empty: the training's `env.comms`).
    pub comms: Vec<f64>,
    /// Observation radius of every validation episode, metres.
    pub obs_radius_m: f64,
    pub duration_s: f64,
}

impl Default for ValidationSection {
    fn default() -> Self {
        ValidationSection {
            graphs: 4,
            agents: vec![2, 4, 6],
            comms: Vec::new(),
            obs_radius_m: 40.0,
            duration_s: 1800.0,
        }
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            preset: "lean".into(),
            seed: 1,
            updates: 60,
            episodes_per_update: 4,
            eval_every: 10,
            checkpoint_every: 5,
            rollout_threads: 2,
            actor: ActorSection::default(),
            env: EnvSection::default(),
            graphs: GraphConfig::default(),
            ppo: PpoSection::default(),
            validation: ValidationSection::default(),
        }
    }
}

/// A configuration file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: {field} {problem}")]
    Invalid {
        path: String,
        field: &'static str,
        problem: String,
    },
}

impl TrainConfig {
    /// Reads and checks a TOML file.
    pub fn load(path: &str) -> Result<TrainConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.into(),
            source,
        })?;
        TrainConfig::parse(path, &text)
    }

    /// Parses and checks TOML text; `path` names it in errors.
    pub fn parse(path: &str, text: &str) -> Result<TrainConfig, ConfigError> {
        let cfg: TrainConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.into(),
            message: e.to_string().trim().replace('\n', " "),
        })?;
        cfg.check(path)?;
        Ok(cfg)
    }

    fn check(&self, path: &str) -> Result<(), ConfigError> {
        let bad = |field, problem: &str| {
            Err(ConfigError::Invalid {
                path: path.into(),
                field,
                problem: problem.into(),
            })
        };
        if self.preset != "lean" && self.preset != "paper" {
            return bad(
                "preset",
                &format!("must be \"lean\" or \"paper\", not {:?}", self.preset),
            );
        }
        if self.rollout_threads == 0 {
            return bad("rollout_threads", "must be at least 1");
        }
        if let Some(preset) = crate::model::Preset::parse(&self.preset)
            && let Err(e) = self
                .actor
                .apply(crate::model::ActorConfig::preset(preset))
                .validate()
        {
            return bad("actor", &e.to_string());
        }
        if self.updates == 0 || self.episodes_per_update == 0 {
            return bad("updates", "and episodes_per_update must be at least 1");
        }
        if self.env.agents == 0 {
            return bad("env.agents", "must be at least 1");
        }
        if self.env.agents_max != 0 && self.env.agents_max < self.env.agents {
            return bad(
                "env.agents_max",
                "must be at least env.agents (or 0 for a fixed team)",
            );
        }
        if !(self.env.speed_mps > 0.0 && self.env.episode_s > 0.0) {
            return bad("env.speed_mps", "and env.episode_s must be positive");
        }
        if !(self.env.digest_period_s.is_finite() && self.env.digest_period_s >= 0.0) {
            return bad("env.digest_period_s", "must be ≥ 0 seconds (0: no digests)");
        }
        if !(0.0..=1.0).contains(&self.env.comms) {
            return bad("env.comms", "must be a fraction between 0 and 1");
        }
        let unit = |x: f64| 0.0 < x && x <= 1.0;
        if !unit(self.ppo.gamma_per_s) || !unit(self.ppo.lambda_per_s) {
            return bad("ppo.gamma_per_s", "and ppo.lambda_per_s must be in (0, 1]");
        }
        let g = &self.graphs;
        if g.families.is_empty() {
            return bad("graphs.families", "must name at least one family");
        }
        if g.min_nodes < 4 || g.max_nodes < g.min_nodes || g.max_nodes > 256 {
            return bad(
                "graphs.min_nodes",
                "must be ≥ 4, ≤ graphs.max_nodes, and graphs.max_nodes ≤ 256",
            );
        }
        if !(g.min_spacing_m > 0.0
            && g.max_spacing_m >= g.min_spacing_m
            && g.max_spacing_m.is_finite())
        {
            return bad(
                "graphs.min_spacing_m",
                "must be positive and ≤ graphs.max_spacing_m",
            );
        }
        let e = &self.env;
        if e.comms_min.is_some_and(|c| !(0.0..=e.comms).contains(&c)) {
            return bad("env.comms_min", "must be between 0 and env.comms");
        }
        // Written as what is valid, so that NaN is refused too.
        let radius_ok = e.obs_radius_m > 0.0
            && e.obs_radius_min_m
                .is_none_or(|r| (0.0..=e.obs_radius_m).contains(&r));
        if !radius_ok {
            return bad(
                "env.obs_radius_min_m",
                "must be ≤ env.obs_radius_m, which must be positive",
            );
        }
        if !(0.0..=1.0).contains(&e.comms_full_chance) {
            return bad("env.comms_full_chance", "must be a fraction");
        }
        let burst_ok = (0.0..=1.0).contains(&e.burst_chance)
            && e.burst_min >= 1.0
            && e.burst_max >= e.burst_min
            && e.burst_max.is_finite();
        if !burst_ok {
            return bad(
                "env.burst_chance",
                "must be a fraction, with 1 ≤ env.burst_min ≤ env.burst_max",
            );
        }
        let v = &self.validation;
        if v.agents.is_empty() != (v.graphs == 0) || v.agents.contains(&0) {
            return bad(
                "validation.agents",
                "must list fleet sizes of at least 1 robot when validation.graphs is not 0",
            );
        }
        let validation_ok =
            v.obs_radius_m >= 0.0 && v.comms.iter().all(|c| (0.0..=1.0).contains(c));
        if !validation_ok {
            return bad(
                "validation.obs_radius_m",
                "must be ≥ 0 and validation.comms fractions between 0 and 1",
            );
        }
        if !(e.episode_cover_factor >= 0.0 && e.episode_max_s >= e.episode_s) {
            return bad(
                "env.episode_cover_factor",
                "must be ≥ 0, with env.episode_max_s ≥ env.episode_s",
            );
        }
        if !(v.duration_s.is_finite() && v.duration_s > 0.0) {
            return bad("validation.duration_s", "must be positive");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every committed config, the experiments' included, parses.
    #[test]
    fn shipped_configs_parse() {
        let dir = format!("{}/configs", env!("CARGO_MANIFEST_DIR"));
        let mut names = Vec::new();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            TrainConfig::load(path.to_str().unwrap()).unwrap_or_else(|e| panic!("{e}"));
            names.push(path.file_stem().unwrap().to_string_lossy().into_owned());
        }
        for name in [
            "lean",
            "paper",
            "tiny",
            "lean-fleet",
            "lean-both",
            "lean-full",
            "lean-batch",
        ] {
            assert!(
                names.iter().any(|n| n == name),
                "configs/{name}.toml is missing"
            );
        }
    }

    /// The shipped policy's committed run (models/magec-lean.md) resumes:
    /// `train --resume` compares its saved config.toml with the config's
    /// serialisation as text, so a new config field must not change that
    /// text for configs that do not use it.
    #[test]
    fn the_committed_lean_run_still_resumes() {
        let dir = env!("CARGO_MANIFEST_DIR");
        let cfg = TrainConfig::load(&format!("{dir}/configs/lean.toml")).unwrap();
        let saved =
            std::fs::read_to_string(format!("{dir}/../models/training/lean-v2/config.toml"))
                .unwrap();
        assert_eq!(toml::to_string(&cfg).unwrap(), saved);
    }

    #[test]
    fn actor_sizes_override_the_preset() {
        let cfg = TrainConfig::parse("x.toml", "[actor]\nlayers = 5\nhidden = 48").unwrap();
        let actor = cfg.actor.apply(crate::model::ActorConfig::lean());
        assert_eq!((actor.layers, actor.hidden), (5, 48));
        assert_eq!(
            actor.mlp_hidden,
            crate::model::ActorConfig::lean().mlp_hidden
        );
        // Written only when it overrides something (runs saved before the
        // section existed resume on their config text).
        let text = toml::to_string(&cfg).unwrap();
        assert!(
            text.contains("[actor]") && text.contains("layers = 5"),
            "{text}"
        );
        let plain = toml::to_string(&TrainConfig::default()).unwrap();
        assert!(!plain.contains("[actor]"), "{plain}");
        let e = TrainConfig::parse("x.toml", "[actor]\nlayers = 0")
            .unwrap_err()
            .to_string();
        assert!(e.contains("actor") && e.contains("layers"), "{e}");
        let e = TrainConfig::parse("x.toml", "[actor]\ndepth = 3")
            .unwrap_err()
            .to_string();
        assert!(e.contains("depth"), "{e}");
    }

    #[test]
    fn bad_configs_say_what_is_wrong() {
        let e = TrainConfig::parse("x.toml", "updatez = 3")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.toml: ") && e.contains("updatez"), "{e}");
        let e = TrainConfig::parse("x.toml", "[env]\nagents = \"four\"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("agents"), "{e}");
        let e = TrainConfig::parse("x.toml", "preset = \"huge\"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("preset") && e.contains("huge"), "{e}");
        let e = TrainConfig::parse("x.toml", "[env]\ncomms = 2.0")
            .unwrap_err()
            .to_string();
        assert!(e.contains("env.comms"), "{e}");
        assert!(matches!(
            TrainConfig::load("/nonexistent.toml"),
            Err(ConfigError::Io { .. })
        ));
    }
}
