//! How fast training runs on this machine, for the shipped lean
//! configuration (`model_export/configs/lean.toml`: 40-node training
//! lattices, Cumberland's size):
//!
//! - the matrix-multiply rate burn reaches on the shapes the networks
//!   multiply (the peak the other figures are measured against);
//! - rollouts: decisions per second of one update's episodes (world,
//!   observations, batched actor and critic inference), as training
//!   collects them;
//! - the PPO update: samples per second through forward, backward and the
//!   optimiser (every epoch counted), and its FLOP rate against the peak;
//! - the whole loop: decisions per second of collect + update.
//!
//! ```sh
//! cargo bench -p model_export --bench training
//! ```
//!
//! A timed binary rather than criterion: one measurement is a whole update
//! (seconds), and the figures wanted are rates, not a sampled distribution.

use std::time::Instant;

use burn::tensor::{Device, Tensor, TensorData};
use model_export::config::TrainConfig;
use model_export::mappo::Learner;
use model_export::model::{actor_forward_flops, critic_forward_flops};
use model_export::train;

const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/lean.toml");

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// GFLOP/s of `[rows, k] × [k, n]` products on the flex backend (median of
/// 7 after a warm-up).
fn matmul_rate(rows: usize, k: usize, n: usize) -> f64 {
    let dev = Device::flex();
    let a = Tensor::<2>::from_data(TensorData::new(vec![0.5f32; rows * k], [rows, k]), &dev);
    let b = Tensor::<2>::from_data(TensorData::new(vec![0.25f32; k * n], [k, n]), &dev);
    let run = || {
        let t = Instant::now();
        let c = a.clone().matmul(b.clone());
        let _ = c.slice([0..1, 0..1]).into_scalar::<f32>();
        t.elapsed().as_secs_f64()
    };
    run();
    let s = median((0..7).map(|_| run()).collect());
    2.0 * (rows * k * n) as f64 / s / 1e9
}

fn main() {
    model_export::alloc::keep_freed_memory();
    let cfg = TrainConfig::load(CONFIG).expect("the lean config");
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into());
    println!(
        "lean config: {} episodes × {} s per update, {}–{} robots; RAYON_NUM_THREADS={threads}",
        cfg.episodes_per_update,
        cfg.env.episode_s,
        cfg.env.agents,
        cfg.env.agents_max.max(cfg.env.agents)
    );

    // The peak: the products of the update's largest batches.
    let shapes = [(65_536, 32, 32), (65_536, 64, 64), (65_536, 20, 64)];
    let mut peak = 0.0f64;
    for (r, k, n) in shapes {
        let g = matmul_rate(r, k, n);
        peak = peak.max(g);
        println!("matmul [{r} × {k}] · [{k} × {n}]: {g:.1} GFLOP/s");
    }

    let mut learner = Learner::from_config(&cfg, model_export::env::STATE_DIM).unwrap();
    let (mut collect_s, mut update_s, mut decisions, mut flops, mut samples) =
        (Vec::new(), Vec::new(), 0u64, 0.0f64, 0usize);
    for update in 0..3 {
        let t = Instant::now();
        let data = train::collect(&cfg, &learner, update).unwrap();
        let c = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let stats = learner.update(&data.trajectories);
        let u = t.elapsed().as_secs_f64();
        let (nodes, edges): (usize, usize) = data
            .trajectories
            .iter()
            .flatten()
            .map(|t| (t.obs.nodes, t.obs.edges()))
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        let epochs = learner.ppo().epochs as f64;
        // Forward and backward ≈ 3 forwards.
        let f = 3.0
            * epochs
            * (actor_forward_flops(&cfg_actor(&learner), nodes, edges, stats.samples)
                + critic_forward_flops(
                    learner.snapshot().critic().config(),
                    learner.state_dim(),
                    stats.samples,
                ));
        println!(
            "update {update}: {} decisions collected in {c:.2} s ({:.0}/s), update of {} samples × {epochs} epochs in {u:.2} s ({:.0} samples/s, {:.2} GFLOP/s)",
            data.decisions,
            data.decisions as f64 / c,
            stats.samples,
            stats.samples as f64 * epochs / u,
            f / u / 1e9
        );
        collect_s.push(c);
        update_s.push(u);
        decisions += data.decisions;
        flops += f;
        samples += stats.samples * epochs as usize;
    }
    let (c, u): (f64, f64) = (collect_s.iter().sum(), update_s.iter().sum());
    println!("rollouts: {:.0} decisions/s", decisions as f64 / c);
    println!(
        "PPO update: {:.0} samples/s (forward + backward + optimiser, every epoch), {:.2} GFLOP/s = {:.1} % of the {peak:.1} GFLOP/s matmul peak",
        samples as f64 / u,
        flops / u / 1e9,
        100.0 * flops / u / 1e9 / peak
    );
    println!(
        "whole loop: {:.0} decisions/s (collect {:.0} % of the time)",
        decisions as f64 / (c + u),
        100.0 * c / (c + u)
    );
}

fn cfg_actor(learner: &Learner) -> model_export::model::ActorConfig {
    learner.snapshot().actor().config().clone()
}
