//! World decisions per second: Cumberland, 6 robots, every strategy, with
//! the headline faults (radius 40 m, 10 % comms, attrition at 300 s and
//! 1100 s), plus conscientious reactive without faults. One decision = one
//! robot choosing its next node on arrival (messages it sets off included).
//!
//! `cargo bench -p hil_sim` prints `thrpt` in decisions/s (criterion's
//! "elem/s"). Single-threaded by construction.

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use std::sync::Arc;

use firmware_agent::map::shipped;
use firmware_agent::policy::{self, Capacity};
use firmware_agent::strategy::{self, FleetPlan, StrategyKind};
use hil_sim::faults::LossModel;
use hil_sim::world::{Start, World, WorldConfig};

const DURATION_S: f64 = 36_000.0;

fn bench(c: &mut Criterion) {
    let map = shipped("cumberland").unwrap();
    let model = policy::load(policy::DEFAULT_MODEL, Capacity::for_map(&map, 6)).unwrap();
    let plan =
        FleetPlan::new(&map, (0..6u16).map(|i| i * 6).collect()).with_policy(Arc::new(model));
    let faults = WorldConfig {
        obs_radius_m: 40.0,
        loss: LossModel::Bernoulli { delivery: 0.1 },
        attrition_s: vec![300.0, 1100.0],
        ..Default::default()
    };
    let mut cases = vec![(
        "cr_no_faults".to_string(),
        StrategyKind::Cr,
        WorldConfig::default(),
    )];
    for k in StrategyKind::ALL {
        let cfg = WorldConfig {
            // As `Scenario::world_config`: MAGEC folds its perception into its belief.
            fuse_perception: k == StrategyKind::Magec,
            ..faults.clone()
        };
        cases.push((format!("{k}_headline_faults"), k, cfg));
    }
    let mut group = c.benchmark_group("world_cumberland");
    group.measurement_time(std::time::Duration::from_secs(3));
    group.warm_up_time(std::time::Duration::from_secs(1));
    for (name, kind, cfg) in cases {
        let build = || {
            let robots = (0..6u16)
                .map(|i| {
                    (
                        Start::AtNode(i * 6),
                        strategy::build(kind, &map, &plan, i, i as u64).unwrap(),
                    )
                })
                .collect();
            World::new(&map, cfg.clone(), robots)
        };
        let decisions = build().run(DURATION_S).decisions;
        group.throughput(Throughput::Elements(decisions));
        group.bench_function(&name, |b| {
            b.iter_batched(build, |mut w| w.run(DURATION_S), BatchSize::SmallInput)
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
