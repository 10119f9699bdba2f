//! One learned decision on the robot: `Observation::build` plus
//! `Policy::decide`, Cumberland with 6 agents, for the shipped f32 and int8
//! actors; the latency report also for the largest generated test map
//! (`lattice-200`), where the observation's shortest-path features cost
//! the most (`O(N²)` lookups). Single-threaded: tract runs on the calling thread unless told
//! otherwise, and nothing here tells it.
//!
//! Before criterion runs, `main` prints what criterion does not: file sizes,
//! load-and-optimise time (median of 5 `Model::load`s) and the latency
//! distribution of single decisions (median and p99 of 5,000, each timed
//! on its own, since a tail is what a control loop feels).
//!
//! `cargo bench -p firmware_agent --bench decision` (add `-- --quick` for a
//! short criterion run).

use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::Criterion;
use firmware_agent::NodeId;
use firmware_agent::belief::Belief;
use firmware_agent::map::{Map, shipped};
use firmware_agent::observation::{KnownAgent, Observation, ObservationLimits};
use firmware_agent::perception::Location;
use firmware_agent::policy::{Capacity, Model, Policy, Selection};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const AGENTS: usize = 6;
/// Distinct states cycled through, so no decision sees the previous one's
/// inputs again (branch predictors and caches would flatter a fixed input).
const STATES: usize = 50;
const LOADS: usize = 5;
const TIMED: usize = 5_000;

const MODELS: [(&str, &str); 2] = [
    (
        "f32",
        concat!(env!("CARGO_MANIFEST_DIR"), "/../models/magec-lean.onnx"),
    ),
    (
        "int8",
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/magec-lean-int8.onnx"
        ),
    ),
];

/// Everything `Observation::build` reads, for one moment of a patrol.
struct State {
    belief: Belief,
    now: f64,
    node: NodeId,
    observable: Vec<bool>,
    peers: Vec<KnownAgent>,
}

/// `STATES` moments of a seeded random walk of the fleet: every step each
/// agent moves to a random neighbour; the ego's and even peers' visits are
/// in the belief; odd peers are shown halfway along their next edge.
fn states(map: &Map) -> Vec<State> {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let n = map.node_count();
    let mut at: [NodeId; AGENTS] = std::array::from_fn(|_| rng.random_range(0..n) as NodeId);
    let mut belief = Belief::new(n);
    let mut now = 0.0;
    (0..STATES)
        .map(|_| {
            now += rng.random_range(1.0..20.0);
            let mut next = at;
            for k in 0..AGENTS {
                let ns = map.neighbours(at[k]);
                next[k] = ns[rng.random_range(0..ns.len())];
            }
            for k in (0..AGENTS).step_by(2) {
                belief.record_visit(at[k], now);
            }
            let mut observable = vec![false; n];
            for &u in &at {
                observable[u as usize] = true;
                for &v in map.neighbours(u) {
                    observable[v as usize] = true;
                }
            }
            let peers = (1..AGENTS)
                .map(|k| {
                    let (from, to) = (at[k], next[k]);
                    let location = if k % 2 == 0 {
                        Location::AtNode(from)
                    } else {
                        let mid = (map.position(from).coords + map.position(to).coords) / 2.0;
                        Location::OnEdge {
                            from,
                            to,
                            position: mid.into(),
                        }
                    };
                    KnownAgent {
                        id: k as u16,
                        location,
                    }
                })
                .collect();
            let state = State {
                belief: belief.clone(),
                now,
                node: at[0],
                observable,
                peers,
            };
            at = next;
            state
        })
        .collect()
}

/// One decision, as the robot makes it.
fn decide(map: &Map, s: &State, obs: &mut Observation, policy: &mut Policy) -> usize {
    obs.build(map, &s.belief, s.now, s.node, &s.observable, &s.peers)
        .expect("observation builds");
    policy.decide(obs).expect("policy decides")
}

fn median(mut xs: Vec<Duration>) -> Duration {
    xs.sort();
    xs[xs.len() / 2]
}

/// The value at fraction `q` of the sorted samples (nearest rank).
fn quantile(sorted: &[Duration], q: f64) -> Duration {
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

fn micros(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

struct Setup {
    map: Map,
    states: Vec<State>,
    obs: Observation,
    policies: Vec<(&'static str, Policy)>,
}

/// Prints sizes, load times and latency quantiles on `map_name`; returns
/// what criterion measures next.
fn report(map_name: &str) -> Setup {
    let map = shipped(map_name).expect("a shipped map");
    let capacity = Capacity::for_map(&map, AGENTS);
    let states = states(&map);
    let mut obs = Observation::new(ObservationLimits {
        max_map_nodes: map.node_count(),
        max_agents: AGENTS,
    });
    println!(
        "decision/{map_name}-{AGENTS}: {} map nodes, plan {} rows × {} edges, {STATES} states",
        map.node_count(),
        capacity.nodes,
        capacity.edges
    );

    let sizes: Vec<u64> = MODELS
        .iter()
        .map(|(_, path)| std::fs::metadata(path).expect("shipped model").len())
        .collect();
    for ((name, _), size) in MODELS.iter().zip(&sizes) {
        println!("  {name:>4}: file {size} bytes");
    }
    println!(
        "  int8/f32 size ratio: {:.3}",
        sizes[1] as f64 / sizes[0] as f64
    );

    // The builder's share of a decision, so the rest can be read as tract's.
    let mut builds: Vec<Duration> = states
        .iter()
        .cycle()
        .take(TIMED)
        .map(|s| {
            let start = Instant::now();
            obs.build(&map, &s.belief, s.now, s.node, &s.observable, &s.peers)
                .expect("observation builds");
            black_box(&obs);
            start.elapsed()
        })
        .collect();
    builds.sort();
    println!(
        "  Observation::build alone: median {:.2} µs, p99 {:.2} µs over {TIMED}",
        micros(quantile(&builds, 0.5)),
        micros(quantile(&builds, 0.99)),
    );

    let mut policies = Vec::new();
    for (name, path) in MODELS {
        let loads: Vec<(Duration, Model)> = (0..LOADS)
            .map(|_| {
                let start = Instant::now();
                let model = Model::load(Path::new(path), capacity).expect("shipped model loads");
                (start.elapsed(), model)
            })
            .collect();
        let walls: Vec<Duration> = loads.iter().map(|(d, _)| *d).collect();
        let inner = median(loads.iter().map(|(_, m)| m.load_time()).collect());
        let model = Arc::new(loads.into_iter().next().unwrap().1);
        let mut policy = Policy::new(model, Selection::Greedy).expect("policy");

        for s in states.iter().cycle().take(2 * STATES) {
            black_box(decide(&map, s, &mut obs, &mut policy));
        }
        let mut times: Vec<Duration> = states
            .iter()
            .cycle()
            .take(TIMED)
            .map(|s| {
                let start = Instant::now();
                black_box(decide(&map, s, &mut obs, &mut policy));
                start.elapsed()
            })
            .collect();
        times.sort();
        let mean = times.iter().sum::<Duration>() / TIMED as u32;
        println!(
            "  {name:>4}: load+optimise {:.1} ms (median of {LOADS} Model::load, wall; {:.1} ms inside from_bytes); \
             decision median {:.1} µs, p99 {:.1} µs, mean {:.1} µs, max {:.1} µs over {TIMED}",
            micros(median(walls)) / 1e3,
            micros(inner) / 1e3,
            micros(quantile(&times, 0.5)),
            micros(quantile(&times, 0.99)),
            micros(mean),
            micros(times[TIMED - 1]),
        );
        policies.push((name, policy));
    }
    Setup {
        map,
        states,
        obs,
        policies,
    }
}

fn main() {
    report("lattice-200");
    let Setup {
        map,
        states,
        mut obs,
        policies,
    } = report("cumberland");
    let mut c = Criterion::default().configure_from_args();
    let mut group = c.benchmark_group(format!("decision/cumberland-{AGENTS}"));
    for (name, mut policy) in policies {
        let mut next = states.iter().cycle();
        group.bench_function(name, |b| {
            b.iter(|| decide(&map, next.next().unwrap(), &mut obs, &mut policy))
        });
    }
    group.finish();
    c.final_summary();
}
