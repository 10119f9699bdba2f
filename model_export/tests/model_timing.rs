//! Timing of the actor's forward and backward pass on a training-sized
//! batch. Ignored by default (it measures, it does not check); run with
//!
//! ```sh
//! RAYON_NUM_THREADS=1 cargo test --release -p model_export --test model_timing -- --ignored --nocapture
//! ```

use std::time::Instant;

use burn::module::Module;
use burn::tensor::Device;
use burn::tensor::activation::log_softmax;
use firmware_agent::belief::Belief;
use firmware_agent::map::shipped;
use firmware_agent::observation::{KnownAgent, Observation, ObservationLimits};
use firmware_agent::perception::Location;
use model_export::batch::ObsBatch;
use model_export::model::{Actor, ActorConfig, parameter_count};

/// `graphs` Cumberland observations, each with 5 peers (6 robots).
fn batch(graphs: usize) -> ObsBatch {
    let mut batch = ObsBatch::new();
    for single in observations(graphs) {
        batch.extend(&single);
    }
    batch
}

/// The same observations, one graph each.
fn observations(graphs: usize) -> Vec<ObsBatch> {
    let m = shipped("cumberland").unwrap();
    let n = m.node_count();
    let mut b = Belief::new(n);
    for u in 0..n {
        b.record_visit(u as u16, (u * 7 % 13) as f64);
    }
    let mut o = Observation::new(ObservationLimits::default());
    let observable: Vec<bool> = (0..n).map(|u| u % 3 != 0).collect();
    let mut out = Vec::new();
    for g in 0..graphs {
        let peers: Vec<KnownAgent> = (1..6)
            .map(|k| KnownAgent {
                id: k,
                location: Location::AtNode(((g + 7 * k as usize) % n) as u16),
            })
            .collect();
        o.build(&m, &b, 30.0, (g % n) as u16, &observable, &peers)
            .unwrap();
        let mut single = ObsBatch::new();
        single.push(&o);
        out.push(single);
    }
    out
}

fn time(label: &str, config: &ActorConfig, graphs: usize, reps: usize) {
    let dev = Device::flex().autodiff();
    let actor = Actor::seeded(config, 1, &dev);
    let b = batch(graphs);
    let mut fwd = Vec::new();
    let mut total = Vec::new();
    for _ in 0..reps {
        let t0 = Instant::now();
        let lp = log_softmax(actor.logits(&b, &dev), 1);
        let loss = lp.sum();
        let _ = loss.clone().into_scalar::<f32>();
        let t1 = Instant::now();
        let grads = loss.backward();
        drop(grads);
        let t2 = Instant::now();
        fwd.push((t1 - t0).as_secs_f64() * 1e3);
        total.push((t2 - t0).as_secs_f64() * 1e3);
    }
    let eval = Device::flex();
    let inference = actor.valid();
    let t0 = Instant::now();
    for _ in 0..reps {
        let _ = inference
            .logits(&b, &eval)
            .try_into_vec_as::<f32>()
            .unwrap();
    }
    let infer = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
    let median = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v[v.len() / 2]
    };
    println!(
        "{label}: {} params; {graphs} graphs, {} nodes, {} edges: forward {:.1} ms, forward+backward {:.1} ms (median of {reps}); inference forward {:.1} ms",
        parameter_count(&actor),
        b.nodes,
        b.edges(),
        median(&mut fwd),
        median(&mut total),
        infer
    );
}

#[test]
#[ignore]
fn actor_forward_backward_timing() {
    time("lean", &ActorConfig::lean(), 200, 7);
    time("lean, 1 graph", &ActorConfig::lean(), 1, 20);
    time("paper", &ActorConfig::paper(), 200, 3);
}

/// One lean PPO update (8 epochs × 2 mini-batches) on 1 000 Cumberland
/// decisions of 6 robots, in 10 trajectories.
#[test]
#[ignore]
fn lean_update_timing() {
    use model_export::mappo::{Learner, Transition};
    use model_export::model::Preset;
    let state_dim = model_export::env::STATE_DIM;
    let mut learner = Learner::new(Preset::Lean, state_dim, 1);
    let mut trajectories = vec![Vec::new(); 10];
    for (g, obs) in observations(1000).into_iter().enumerate() {
        trajectories[g % 10].push(Transition {
            obs,
            state: vec![0.1; state_dim],
            action: 0,
            log_prob: -1.0,
            value: 0.0,
            reward: 1.0,
            dt: 10.0,
            done: false,
        });
    }
    for t in &mut trajectories {
        t.last_mut().unwrap().done = true;
    }
    let t0 = Instant::now();
    let stats = learner.update(&trajectories);
    println!(
        "lean update: {} samples, {} steps in {:.2} s ({stats:?})",
        stats.samples,
        stats.steps,
        t0.elapsed().as_secs_f64()
    );
}
