//! The learner's tests. Those marked *guard* fail on the learner as it was
//! before the critic was trained on its autodiff copy (checked by putting
//! the inference copy back into `Learner::step`: see the closing note of
//! the learning-machinery issue).

use std::path::PathBuf;

use firmware_agent::belief::Belief;
use firmware_agent::map::shipped;
use firmware_agent::observation::{Observation, ObservationLimits};

use super::*;

/// A few Cumberland decisions, as an environment would record them.
fn transitions(state_dim: usize, count: usize, seed: u64) -> Vec<Vec<Transition>> {
    let m = shipped("cumberland").unwrap();
    let n = m.node_count();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut belief = Belief::new(n);
    for u in 0..n {
        belief.record_visit(u as u16, rng.random_range(0.0..50.0));
    }
    let mut o = Observation::new(ObservationLimits::default());
    let observable = vec![true; n];
    let mut trajs = vec![Vec::new(), Vec::new()];
    // Cumberland has many dead ends; decide where there is a choice.
    let junctions: Vec<u16> = (0..n as u16)
        .filter(|&u| m.neighbours(u).len() >= 3)
        .collect();
    for k in 0..count {
        let node = junctions[rng.random_range(0..junctions.len())];
        o.build(&m, &belief, 60.0 + k as f64, node, &observable, &[])
            .unwrap();
        let mut obs = ObsBatch::new();
        obs.push(&o);
        let valid = o.action_count();
        trajs[k % 2].push(Transition {
            obs,
            state: (0..state_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect(),
            action: rng.random_range(0..valid),
            log_prob: -(valid as f32).ln(),
            value: rng.random_range(-0.5..0.5),
            reward: rng.random_range(0.0..2.0),
            dt: rng.random_range(5.0..20.0),
            done: false,
        });
    }
    // The first agent's episode ends; the second is cut short.
    trajs[0].last_mut().unwrap().done = true;
    trajs
}

fn logits(s: &Snapshot, obs: &ObsBatch) -> Vec<f32> {
    s.actor()
        .logits(obs, &Device::flex())
        .try_into_vec_as::<f32>()
        .unwrap()
}

fn smoke(preset: Preset, ppo: PpoConfig) {
    let state_dim = 24;
    let mut learner = Learner::with_configs(
        ActorConfig::preset(preset),
        CriticConfig::preset(preset),
        ppo,
        state_dim,
        7,
    )
    .unwrap();
    let data = transitions(state_dim, 6, 1);
    let probe = &data[0][0];
    let states = vec![probe.state.clone()];
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let before = learner.snapshot();
    let stats = learner.update(&data);
    assert_eq!(
        stats.samples, 5,
        "one cut-short transition is only a bootstrap"
    );
    assert!(stats.steps >= 1);
    for x in [
        stats.policy_loss,
        stats.value_loss,
        stats.entropy,
        stats.approx_kl,
        stats.clip_fraction,
        stats.explained_variance,
        stats.actor_grad_norm,
        stats.critic_grad_norm,
    ] {
        assert!(x.is_finite(), "{stats:?}");
    }
    assert!(stats.entropy > 0.0);
    let after = learner.snapshot();
    assert_ne!(logits(&before, &probe.obs), logits(&after, &probe.obs));
    assert_ne!(before.values(&states), after.values(&states));
    assert_eq!(
        after.act(&probe.obs, &mut rng, true).len(),
        before.act(&probe.obs, &mut rng, true).len()
    );
}

#[test]
fn one_update_moves_the_lean_networks() {
    smoke(Preset::Lean, PpoConfig::lean());
}

#[test]
fn one_update_moves_the_paper_networks() {
    smoke(
        Preset::Paper,
        PpoConfig {
            epochs: 1,
            ..PpoConfig::paper()
        },
    );
}

/// *Guard.* One update with a non-zero loss moves every parameter tensor of
/// both networks, and the critic's gradient is not empty. Compared on the
/// raw parameters, not on de-normalised values (which the value
/// normaliser's own update moves even when the critic does not).
#[test]
fn one_update_moves_every_parameter_of_both_networks() {
    let state_dim = 24;
    let mut learner = Learner::new(Preset::Lean, state_dim, 11);
    let data = transitions(state_dim, 8, 4);
    let (actor_before, critic_before) = (
        parameters(&learner.snapshot().actor),
        parameters(&learner.snapshot().critic),
    );
    let stats = learner.update(&data);
    assert!(
        stats.value_loss > 0.0 && stats.policy_loss != 0.0,
        "{stats:?}"
    );
    assert!(stats.critic_grad_norm > 0.0, "{stats:?}");
    assert!(stats.actor_grad_norm > 0.0, "{stats:?}");
    let snap = learner.snapshot();
    for (what, before, after) in [
        ("actor", actor_before, parameters(&snap.actor)),
        ("critic", critic_before, parameters(&snap.critic)),
    ] {
        assert_eq!(before.len(), after.len());
        for (k, (b, a)) in before.iter().zip(&after).enumerate() {
            assert_ne!(b, a, "{what} parameter tensor {k} did not move");
        }
    }
}

/// Single-step episodes whose return is a function of their state: a
/// one-hot "place" among 16 and 8 uniform values; the return is
/// `0.25 · place + 1.5 · u₀` (0 to 5.25).
fn value_problem(count: usize, seed: u64) -> Vec<Vec<Transition>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let obs = transitions(VALUE_STATE_DIM, 1, 0)[0][0].obs.clone();
    (0..count)
        .map(|_| {
            let place = rng.random_range(0..16usize);
            let mut state = vec![0.0f32; VALUE_STATE_DIM];
            state[place] = 1.0;
            for x in &mut state[16..] {
                *x = rng.random_range(0.0..1.0);
            }
            let reward = 0.25 * place as f32 + 1.5 * state[16];
            vec![Transition {
                obs: obs.clone(),
                state,
                action: 0,
                log_prob: 0.0,
                value: 0.0,
                reward,
                dt: 10.0,
                done: true,
            }]
        })
        .collect()
}

const VALUE_STATE_DIM: usize = 24;

/// *Guard.* On a learnable value problem (states that encode their own
/// return, not constant), the value loss falls at least 5× within a few
/// updates and the critic explains more than 90 % of the variance of
/// returns it never trained on.
#[test]
fn the_critic_learns_a_value_problem() {
    let mut learner = Learner::with_configs(
        ActorConfig::lean(),
        CriticConfig::lean(),
        PpoConfig {
            critic_lr: 1e-3,
            ..PpoConfig::lean()
        },
        VALUE_STATE_DIM,
        3,
    )
    .unwrap();
    let mut losses = Vec::new();
    for k in 0..12 {
        let mut data = value_problem(256, 100 + k);
        // The values the acting policy would have recorded.
        let states: Vec<Vec<f32>> = data.iter().map(|t| t[0].state.clone()).collect();
        let values = learner.snapshot().values(&states);
        for (t, v) in data.iter_mut().zip(values) {
            t[0].value = v;
        }
        losses.push(learner.update(&data).value_loss);
    }
    let (first, last) = (losses[0], *losses.last().unwrap());
    assert!(last * 5.0 <= first, "value loss {losses:?}");
    let held_out = value_problem(512, 999);
    let states: Vec<Vec<f32>> = held_out.iter().map(|t| t[0].state.clone()).collect();
    let returns: Vec<f32> = held_out.iter().map(|t| t[0].reward).collect();
    let ev = explained_variance(&learner.snapshot().values(&states), &returns);
    eprintln!("value losses {losses:?}; held-out explained variance {ev:.3}");
    assert!(ev > 0.9, "explained variance {ev} (losses {losses:?})");
}

#[test]
fn sampling_respects_the_mask_and_is_reproducible() {
    let snap = Learner::new(Preset::Lean, 4, 3).snapshot();
    let data = transitions(4, 4, 2);
    let mut batch = ObsBatch::new();
    for t in data.iter().flatten() {
        batch.extend(&t.obs);
    }
    let draw = |seed| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..50)
            .flat_map(|_| snap.act(&batch, &mut rng, false))
            .collect::<Vec<_>>()
    };
    let a = draw(5);
    assert_eq!(a, draw(5));
    assert_ne!(a, draw(6));
    let mut counts = vec![[0usize; MAX_DEGREE]; batch.graphs];
    for (k, &(action, lp)) in a.iter().enumerate() {
        let g = k % batch.graphs;
        assert!(
            batch.action_mask[g * MAX_DEGREE + action],
            "masked slot {action} drawn"
        );
        assert!(lp.is_finite() && lp <= 0.0);
        counts[g][action] += 1;
    }
    // The initial policy is near uniform: every valid slot shows up.
    for (g, c) in counts.iter().enumerate() {
        for (a, &n) in c.iter().enumerate() {
            if batch.action_mask[g * MAX_DEGREE + a] {
                assert!(n > 0, "graph {g} slot {a} never drawn");
            }
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let greedy = snap.act(&batch, &mut rng, true);
    let lp = log_softmax(snap.actor().logits(&batch, &Device::flex()), 1)
        .try_into_vec_as::<f32>()
        .unwrap();
    for (g, &(a, p)) in greedy.iter().enumerate() {
        let row = &lp[g * MAX_DEGREE..(g + 1) * MAX_DEGREE];
        assert_eq!(p, row[a]);
        assert!(row.iter().all(|&x| x <= p));
    }
    assert!(snap.act(&ObsBatch::new(), &mut rng, false).is_empty());
}

/// The whole loop on a contextual bandit: at a junction of Cumberland,
/// slot 1 pays 1 and the others 0. A few updates must make it the likely
/// choice (a sign error anywhere in the losses, the advantages or the
/// optimiser step would push it the other way).
#[test]
fn learns_a_bandit() {
    let mut learner = Learner::with_configs(
        ActorConfig::lean(),
        CriticConfig::lean(),
        PpoConfig {
            actor_lr: 1e-3,
            ..PpoConfig::lean()
        },
        4,
        5,
    )
    .unwrap();
    let obs = transitions(4, 1, 9)[0][0].obs.clone();
    let valid = obs.action_mask.iter().filter(|&&m| m).count();
    assert!(valid >= 3);
    let state = vec![0.5f32; 4];
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let p_target = |l: &Learner| {
        let lp = log_softmax(l.snapshot().actor().logits(&obs, &Device::flex()), 1)
            .try_into_vec_as::<f32>()
            .unwrap();
        lp[1].exp()
    };
    let start = p_target(&learner);
    assert!(start < 0.5, "{start}");
    for _ in 0..15 {
        let snap = learner.snapshot();
        let value = snap.values(std::slice::from_ref(&state))[0];
        let trajectories: Vec<Vec<Transition>> = (0..32)
            .map(|_| {
                let (action, log_prob) = snap.act(&obs, &mut rng, false)[0];
                vec![Transition {
                    obs: obs.clone(),
                    state: state.clone(),
                    action,
                    log_prob,
                    value,
                    reward: if action == 1 { 1.0 } else { 0.0 },
                    dt: 10.0,
                    done: true,
                }]
            })
            .collect();
        learner.update(&trajectories);
    }
    let end = p_target(&learner);
    assert!(end > 0.9, "p(slot 1) went from {start} to {end}");
}

#[test]
fn choose_edge_cases() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let lp = [-1.0f32, -0.5, -2.0];
    assert_eq!(choose(&lp, &[false; 3], &mut rng, false), 0);
    assert_eq!(choose(&lp, &[true, false, true], &mut rng, true), 0);
    assert_eq!(choose(&lp, &[true; 3], &mut rng, true), 1);
    for _ in 0..20 {
        assert_eq!(choose(&lp, &[false, false, true], &mut rng, false), 2);
    }
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("magec-learner-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn learner_save_load_round_trip() {
    let dir = temp_dir("roundtrip");
    let mut learner = Learner::new(Preset::Lean, 10, 11);
    let data = transitions(10, 4, 3);
    learner.update(&data);
    let path = dir.join("checkpoint.safetensors");
    learner.save(&path).unwrap();
    assert!(optimiser_path(&path).exists());
    let mut back = Learner::load(&path).unwrap();
    assert_eq!(back.value_norm(), learner.value_norm());
    assert_eq!(back.ppo(), learner.ppo());
    assert_eq!(back.updates(), 1);
    let probe = &data[0][0];
    assert_eq!(
        logits(&learner.snapshot(), &probe.obs),
        logits(&back.snapshot(), &probe.obs)
    );
    let states = vec![probe.state.clone()];
    assert_eq!(
        learner.snapshot().values(&states),
        back.snapshot().values(&states)
    );
    // The actor alone can be read from the learner's checkpoint.
    let actor = Actor::load(&path, &Device::flex()).unwrap();
    assert_eq!(
        actor
            .logits(&probe.obs, &Device::flex())
            .try_into_vec_as::<f32>()
            .unwrap(),
        logits(&learner.snapshot(), &probe.obs)
    );
    // A loaded learner still trains.
    let before = logits(&back.snapshot(), &probe.obs);
    back.update(&data);
    assert_ne!(before, logits(&back.snapshot(), &probe.obs));
    // Not a learner file.
    let apath = dir.join("actor.safetensors");
    actor.save(&apath).unwrap();
    assert!(Learner::load(&apath).is_err());
    std::fs::write(&apath, b"garbage").unwrap();
    assert!(Learner::load(&apath).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

/// *Guard* (of exact resumption). A learner saved after an update and
/// resumed continues bit for bit as the one that went on; one loaded
/// without its optimiser state (fresh Adam moments) does not.
#[test]
fn resume_continues_bit_for_bit() {
    let dir = temp_dir("resume");
    let path = dir.join("checkpoint.safetensors");
    let (first, second) = (transitions(10, 6, 20), transitions(10, 6, 21));
    let mut going_on = Learner::new(Preset::Lean, 10, 5);
    going_on.update(&first);
    going_on.save(&path).unwrap();
    going_on.update(&second);
    let mut resumed = Learner::resume(&path).unwrap();
    resumed.update(&second);
    let mut fresh_moments = Learner::load(&path).unwrap();
    fresh_moments.update(&second);
    assert!(
        going_on.parameters() == resumed.parameters(),
        "resumed learner diverged"
    );
    assert!(going_on.parameters() != fresh_moments.parameters());
    assert_eq!(going_on.value_norm(), resumed.value_norm());
    assert_eq!(resumed.updates(), 2);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn damaged_optimiser_state_is_refused_with_the_file_named() {
    let dir = temp_dir("optim");
    let path = dir.join("checkpoint.safetensors");
    let mut l = Learner::new(Preset::Lean, 10, 5);
    l.update(&transitions(10, 4, 1));
    l.save(&path).unwrap();
    let state = optimiser_path(&path);
    let bytes = std::fs::read(&state).unwrap();
    for (what, damaged) in [
        ("truncated", bytes[..bytes.len() / 2].to_vec()),
        ("foreign", b"not an optimiser file at all".to_vec()),
        ("trailing", [bytes.as_slice(), b"xx"].concat()),
    ] {
        std::fs::write(&state, damaged).unwrap();
        let e = Learner::resume(&path).err().expect(what).to_string();
        assert!(e.contains("checkpoint.optim"), "{what}: {e}");
    }
    std::fs::remove_file(&state).unwrap();
    let e = Learner::resume(&path).err().expect("missing").to_string();
    assert!(e.contains("checkpoint.optim"), "{e}");
    // Evaluation does not need it.
    assert!(Learner::load(&path).is_ok());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_configurations_are_refused() {
    let bad = PpoConfig {
        gamma_per_s: 1.5,
        ..PpoConfig::lean()
    };
    assert!(Learner::with_configs(ActorConfig::lean(), CriticConfig::lean(), bad, 4, 0).is_err());
    let bad = PpoConfig {
        epochs: 0,
        ..PpoConfig::lean()
    };
    assert!(bad.validate().is_err());
    assert!(
        Learner::with_configs(
            ActorConfig::lean(),
            CriticConfig::lean(),
            PpoConfig::lean(),
            0,
            0
        )
        .is_err()
    );
    let zero = ActorConfig {
        layers: 0,
        ..ActorConfig::lean()
    };
    assert!(Learner::with_configs(zero, CriticConfig::lean(), PpoConfig::lean(), 4, 0).is_err());
    // Nothing to learn from: nothing changes.
    let mut l = Learner::new(Preset::Lean, 4, 0);
    assert_eq!(l.update(&[]), UpdateStats::default());
    assert_eq!(l.update(&[Vec::new()]), UpdateStats::default());
    assert_eq!(l.updates(), 0);
}
