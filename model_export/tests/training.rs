//! A short real training run: on a small graph, a few seconds of MAPPO must
//! give a policy clearly better than a random walk; and the same seed must
//! train to the same policy.

use firmware_agent::map::{RandomGraphParams, random_graph};
use model_export::config::TrainConfig;
use model_export::rollout::{self, Episode, Policy};
use model_export::train::{LearnerPolicy, RandomPolicy, train};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn tiny() -> TrainConfig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/tiny.toml");
    TrainConfig::load(path).expect("tiny config")
}

/// Mean time-averaged idleness of `policy` over a few evaluation episodes
/// on the tiny config's graph (greedy for the learner).
fn idleness(cfg: &TrainConfig, policy: &mut dyn Policy, greedy: bool) -> f64 {
    let g = &cfg.graphs;
    let map = model_export::train::training_graph(cfg, 0).expect("graph");
    assert_eq!(map.node_count(), g.min_nodes);
    let episodes: Vec<Episode> = (0..4)
        .map(|k| Episode {
            map: &map,
            env: cfg.env.env_config(),
            seed: 900 + k,
            world: None,
        })
        .collect();
    let r = rollout::run(&episodes, policy, greedy, false).expect("runs");
    r.summaries
        .iter()
        .map(|s| s.idleness.avg_idleness_s)
        .sum::<f64>()
        / r.summaries.len() as f64
}

#[test]
fn a_short_training_run_beats_random_clearly() {
    let cfg = tiny();
    let dir = std::env::temp_dir().join(format!("magec-tiny-{}", std::process::id()));
    let (learner, rows) = train(&cfg, &dir, None, |_| {}).expect("trains");
    assert_eq!(rows.len(), cfg.updates);
    assert!(dir.join("progress.csv").exists() && dir.join("checkpoint.safetensors").exists());
    let trained = idleness(
        &cfg,
        &mut LearnerPolicy {
            learner: &learner,
            rng: ChaCha8Rng::seed_from_u64(0),
        },
        true,
    );
    let random = idleness(&cfg, &mut RandomPolicy(ChaCha8Rng::seed_from_u64(0)), false);
    eprintln!("tiny graph: trained {trained:.1} s, random {random:.1} s");
    assert!(
        trained < 0.8 * random,
        "trained {trained:.1} s vs random {random:.1} s"
    );
    std::fs::remove_dir_all(&dir).ok();
    // Sanity: the evaluation graph is a real one.
    assert!(random_graph(&RandomGraphParams::default(), 0).is_ok());
}

#[test]
fn the_same_seed_trains_the_same_policy() {
    let mut cfg = tiny();
    cfg.updates = 2;
    let run = |tag: &str| {
        let dir = std::env::temp_dir().join(format!("magec-det-{tag}-{}", std::process::id()));
        let (learner, rows) = train(&cfg, &dir, None, |_| {}).expect("trains");
        std::fs::remove_dir_all(&dir).ok();
        let probe = idleness(
            &cfg,
            &mut LearnerPolicy {
                learner: &learner,
                rng: ChaCha8Rng::seed_from_u64(1),
            },
            false,
        );
        let losses: Vec<(u64, u64)> = rows
            .iter()
            .map(|r| (r.policy_loss.to_bits(), r.value_loss.to_bits()))
            .collect();
        (losses, probe.to_bits())
    };
    assert_eq!(run("a"), run("b"));
}
