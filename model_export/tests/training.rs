//! A short real training run: seconds of MAPPO on the training lattice must
//! give a policy clearly better than a random walk on a map it never saw;
//! and the same seed must train to the same policy.

use model_export::config::TrainConfig;
use model_export::rollout::{self, Episode, Policy};
use model_export::train::{LearnerPolicy, RandomPolicy, evaluate_on_cumberland, train};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn tiny() -> TrainConfig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/tiny.toml");
    TrainConfig::load(path).expect("tiny config")
}

/// Mean time-averaged idleness of `policy` over a few evaluation episodes
/// on the config's first training graph.
fn idleness(cfg: &TrainConfig, policy: &mut dyn Policy, greedy: bool) -> f64 {
    let map = model_export::train::training_graph(cfg, 0).expect("graph");
    let episodes: Vec<Episode> = (0..2)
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
    // Zero-shot on Cumberland (6 robots, radius 40 m, 10 % comms), greedy,
    // against a random walk in the same episode.
    let mut greedy = LearnerPolicy {
        learner: &learner,
        rng: ChaCha8Rng::seed_from_u64(0),
    };
    let trained = evaluate_on_cumberland(&mut greedy).expect("evaluates");
    let random =
        evaluate_on_cumberland(&mut RandomPolicy(ChaCha8Rng::seed_from_u64(0))).expect("evaluates");
    eprintln!(
        "after {} updates: trained {trained:.1} s, random {random:.1} s",
        cfg.updates
    );
    assert!(
        trained < 0.8 * random,
        "trained {trained:.1} s vs random {random:.1} s"
    );
    std::fs::remove_dir_all(&dir).ok();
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
