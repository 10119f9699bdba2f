//! Short real training runs: seconds of MAPPO on the training lattice must
//! give a policy clearly better than a random walk on a map it never saw,
//! with a critic that predicts returns of episodes it never trained on; and
//! a run stopped and resumed must train to the same weights, bit for bit,
//! as one that never stopped.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use model_export::config::TrainConfig;
use model_export::mappo::{Learner, explained_variance, gae};
use model_export::rollout::{self, Episode, LearnerPolicy, RandomPolicy};
use model_export::train::{Start, evaluate_on_cumberland, train, training_graph_with_seed};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn tiny() -> TrainConfig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/tiny.toml");
    TrainConfig::load(path).expect("tiny config")
}

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("magec-{tag}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

/// The critic's explained variance of the returns of fresh episodes
/// (graphs and seeds the run never trained on): the λ-returns PPO trains it
/// towards (`mappo::gae` with the run's γ and λ per second), computed from
/// the held-out episodes' rewards.
fn held_out_explained_variance(cfg: &TrainConfig, learner: &Learner) -> f64 {
    let maps: Vec<_> = (0..2)
        .map(|k| training_graph_with_seed(cfg, k, 0xfeed_0000 + k as u64).expect("graph"))
        .collect();
    let episodes: Vec<Episode> = maps
        .iter()
        .enumerate()
        .map(|(k, map)| Episode {
            map,
            env: cfg.env.env_config(),
            seed: 0xbeef_0000 + k as u64,
            world: None,
        })
        .collect();
    let mut policy = LearnerPolicy::new(learner, 77);
    let r = rollout::run(&episodes, &mut policy, false, true).expect("runs");
    let ppo = learner.ppo();
    let (mut predicted, mut returns) = (Vec::new(), Vec::new());
    for traj in &r.trajectories {
        // Only whole episodes: every trajectory ends with `done`.
        assert!(traj.last().unwrap().done);
        let col =
            |f: fn(&model_export::mappo::Transition) -> f32| traj.iter().map(f).collect::<Vec<_>>();
        let dones: Vec<bool> = traj.iter().map(|t| t.done).collect();
        let (_, ret) = gae(
            &col(|t| t.reward),
            &col(|t| t.value),
            &col(|t| t.dt),
            &dones,
            0.0,
            ppo.gamma_per_s,
            ppo.lambda_per_s,
        );
        returns.extend(ret);
        predicted.extend(traj.iter().map(|t| t.value));
    }
    explained_variance(&predicted, &returns)
}

#[test]
fn a_short_training_run_beats_random_and_its_critic_predicts_held_out_returns() {
    let cfg = tiny();
    let dir = scratch("tiny");
    let (learner, rows) =
        train(&cfg, &dir, Start::Fresh, |_| ControlFlow::Continue(())).expect("trains");
    assert_eq!(rows.len(), cfg.updates);
    for f in [
        "config.toml",
        "progress.csv",
        "checkpoint.safetensors",
        "checkpoint.optim",
    ] {
        assert!(dir.join(f).exists(), "{f}");
    }
    // The value loss falls as the critic learns (it never did while the
    // critic was not trained).
    let first = rows[0].value_loss;
    let late = rows[rows.len() - 5..]
        .iter()
        .map(|r| r.value_loss)
        .sum::<f64>()
        / 5.0;
    eprintln!(
        "value loss {first:.3} → {late:.3}; explained variance while training {:.3}",
        rows.last().unwrap().explained_variance
    );
    assert!(late < 0.5 * first, "value loss {first} → {late}");
    let ev = held_out_explained_variance(&cfg, &learner);
    eprintln!("held-out explained variance {ev:.3}");
    assert!(ev >= 0.5, "held-out explained variance {ev}");
    // Zero-shot on Cumberland (6 robots, radius 40 m, 10 % comms), greedy,
    // against a random walk in the same episode.
    let mut greedy = LearnerPolicy::new(&learner, 0);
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

/// `progress.csv` without its timing column, which differs run to run.
fn progress_without_timing(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("progress.csv"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: Vec<&str> = l.split(',').collect();
            v.remove(10);
            v.join(",")
        })
        .collect()
}

#[test]
fn a_stopped_and_resumed_run_trains_the_same_weights_as_an_unbroken_one() {
    let mut cfg = tiny();
    cfg.updates = 3;
    cfg.episodes_per_update = 2;
    cfg.env.episode_s = 300.0;
    cfg.checkpoint_every = 1;
    cfg.eval_every = 2;
    cfg.validation.graphs = 1;
    cfg.validation.agents = vec![2];
    cfg.validation.duration_s = 300.0;
    let unbroken = scratch("unbroken");
    let (a, _) = train(&cfg, &unbroken, Start::Fresh, |_| ControlFlow::Continue(())).unwrap();
    let broken = scratch("broken");
    // Stopped after the first update: the checkpoint holds one update.
    train(&cfg, &broken, Start::Fresh, |_| ControlFlow::Break(())).unwrap();
    assert_eq!(
        Learner::load(&broken.join("checkpoint.safetensors"))
            .unwrap()
            .updates(),
        1
    );
    // A fresh start over an existing run is refused unless resumed with
    // the same configuration.
    let mut other = cfg.clone();
    other.seed += 1;
    let e = train(
        &other,
        &broken,
        Start::Resume,
        |_| ControlFlow::Continue(()),
    )
    .err()
    .expect("another config")
    .to_string();
    assert!(e.contains("config.toml"), "{e}");
    let (b, rows) = train(&cfg, &broken, Start::Resume, |_| ControlFlow::Continue(())).unwrap();
    assert_eq!(rows.len(), 3);
    assert!(
        a.parameters() == b.parameters(),
        "the resumed run's weights differ"
    );
    assert_eq!(a.value_norm(), b.value_norm());
    assert_eq!(
        progress_without_timing(&unbroken),
        progress_without_timing(&broken)
    );
    std::fs::remove_dir_all(&unbroken).ok();
    std::fs::remove_dir_all(&broken).ok();
}
