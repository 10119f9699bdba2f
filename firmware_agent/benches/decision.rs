//! One learned decision on the robot: `Observation::build` plus
//! `Policy::decide`, Cumberland with 6 agents, for the shipped f32 and int8
//! actors; the latency report also for the largest generated test map
//! (`lattice-200`), where the observation's shortest-path features cost
//! the most (`O(N·K)` for the pull, `K` the owned nodes) and the sums over
//! each row's incoming edges grow with rows × slots. Single-threaded: tract runs
//! on the calling thread unless told otherwise, and nothing here tells it.
//!
//! Before criterion runs, `main` prints what criterion does not: file sizes,
//! load-and-optimise time (median of 5 `Model::load`s), the latency
//! distribution of single decisions (median and p99 of 5,000, each timed
//! on its own, since a tail is what a control loop feels), the multiply-adds
//! of one decision (tract's count) and the rate they run at against tract's
//! rate on one large product here, and where tract's time goes
//! (`Policy::profile`, by operator and by node), and int8 against f32 in
//! pairs of decisions on the same state, back to back (`print_paired`).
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
/// Side of the square product behind tract's peak rate.
const PEAK_SIZE: usize = 256;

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
fn report(map_name: &str, peak: f64) -> Setup {
    let map = shipped(map_name).expect("a shipped map");
    let capacity = Capacity::for_map(&map, AGENTS);
    let states = states(&map);
    let mut obs = Observation::new(ObservationLimits {
        max_map_nodes: map.node_count(),
        max_agents: AGENTS,
    });
    println!(
        "decision/{map_name}-{AGENTS}: {} map nodes, plan {} rows × {} incoming slots, \
         {STATES} states",
        map.node_count(),
        capacity.nodes,
        capacity.slots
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
        let multiply_adds = print_profile(name, &map, &states, &mut obs, &mut policy);
        let rate = multiply_adds as f64 / quantile(&times, 0.5).as_secs_f64();
        println!(
            "  {name:>4}: {:.2} G multiply-adds/s at the median decision: {:.1} % of tract's f32 \
             peak here ({:.1} G/s, one {PEAK_SIZE}³ product)",
            rate / 1e9,
            100.0 * rate / peak,
            peak / 1e9,
        );
        policies.push((name, policy));
    }
    print_paired(&map, &states, &mut obs, &mut policies);
    Setup {
        map,
        states,
        obs,
        policies,
    }
}

/// int8 against f32 decision by decision: each pair makes the same
/// decision with both actors back to back, in alternating order, so a
/// machine that speeds up or slows down between runs (this one does, by a
/// third) moves both alike. The ratio of each pair is what a speed target
/// on int8 / f32 reads; the separate medians above are of runs that may be
/// seconds apart.
fn print_paired(
    map: &Map,
    states: &[State],
    obs: &mut Observation,
    policies: &mut [(&'static str, Policy)],
) {
    let [(_, f32_policy), (_, int8_policy)] = policies else {
        panic!("the f32 and the int8 policy");
    };
    let mut time = |policy: &mut Policy, s: &State| {
        let start = Instant::now();
        black_box(decide(map, s, obs, policy));
        start.elapsed()
    };
    let (mut ratios, mut f32_times, mut int8_times) = (Vec::new(), Vec::new(), Vec::new());
    for (k, s) in states.iter().cycle().take(TIMED).enumerate() {
        let (f, q) = if k % 2 == 0 {
            let f = time(f32_policy, s);
            (f, time(int8_policy, s))
        } else {
            let q = time(int8_policy, s);
            (time(f32_policy, s), q)
        };
        ratios.push(q.as_secs_f64() / f.as_secs_f64());
        f32_times.push(f);
        int8_times.push(q);
    }
    ratios.sort_by(f64::total_cmp);
    let at = |q: f64| ratios[((q * TIMED as f64) as usize).min(TIMED - 1)];
    println!(
        "  int8/f32, paired: median ratio {:.3} (quartiles {:.3}-{:.3}) over {TIMED} pairs; \
         medians in the pairs: int8 {:.1} µs, f32 {:.1} µs",
        at(0.5),
        at(0.25),
        at(0.75),
        micros(median(int8_times)),
        micros(median(f32_times)),
    );
}

/// Runs of each state, timed node by node, behind the profile.
const PROFILED: usize = 20;

/// Where tract's time goes: the median time of each node over `PROFILED`
/// passes of every state, summed by operator kind, and the costliest
/// nodes. Medians, not means: one pass preempted on a busy machine would
/// otherwise move a node's figure far more than its cost. (Timing each
/// node adds its own overhead, so the total is above the decision's
/// median.) Returns the plan's multiply-adds per decision.
fn print_profile(
    name: &str,
    map: &Map,
    states: &[State],
    obs: &mut Observation,
    policy: &mut Policy,
) -> u64 {
    let mut by_node: Vec<(String, String, Vec<Duration>)> = Vec::new();
    let mut multiply_adds = 0;
    let runs = PROFILED * states.len();
    for s in states.iter().cycle().take(runs) {
        obs.build(map, &s.belief, s.now, s.node, &s.observable, &s.peers)
            .expect("observation builds");
        let times = policy.profile(&obs.view()).expect("profiled pass").nodes;
        if by_node.is_empty() {
            by_node = times
                .iter()
                .map(|t| (t.name.clone(), t.op.clone(), Vec::with_capacity(runs)))
                .collect();
            multiply_adds = times.iter().map(|t| t.multiply_adds).sum();
        }
        for (slot, t) in by_node.iter_mut().zip(&times) {
            slot.2.push(t.time);
        }
    }
    let mut by_node: Vec<(String, String, Duration)> = by_node
        .into_iter()
        .map(|(node, op, times)| (node, op, median(times)))
        .collect();
    let total: Duration = by_node.iter().map(|n| n.2).sum();
    let mut by_op: Vec<(String, usize, Duration)> = Vec::new();
    for (_, op, time) in &by_node {
        match by_op.iter_mut().find(|(o, _, _)| o == op) {
            Some(slot) => {
                slot.1 += 1;
                slot.2 += *time;
            }
            None => by_op.push((op.clone(), 1, *time)),
        }
    }
    by_op.sort_by_key(|o| std::cmp::Reverse(o.2));
    println!(
        "  {name:>4}: profile, {} nodes, {multiply_adds} multiply-adds (tract's count), \
         {:.1} µs per decision, the nodes' medians summed; by operator:",
        by_node.len(),
        micros(total)
    );
    for (op, count, time) in by_op.iter().take(8) {
        println!("        {:>7.1} µs  {count:>3} × {op}", micros(*time));
    }
    by_node.sort_by_key(|n| std::cmp::Reverse(n.2));
    println!("        costliest nodes:");
    for (node, op, time) in by_node.iter().take(6) {
        println!("        {:>7.1} µs  {op} {node}", micros(*time));
    }
    multiply_adds
}

/// tract's rate on one large f32 product (`PEAK_SIZE`³, one thread): the
/// most this machine gives through tract's kernels, in multiply-adds per
/// second, against which a decision's rate is read.
fn tract_peak() -> f64 {
    use tract_onnx::prelude::*;
    use tract_onnx::tract_core::ops::einsum::EinSum;
    let plan = (|| -> TractResult<_> {
        let mut m = TypedModel::default();
        let a = m.add_source("a", f32::fact([PEAK_SIZE, PEAK_SIZE]))?;
        let b = m.add_const("b", Tensor::zero::<f32>(&[PEAK_SIZE, PEAK_SIZE])?)?;
        let c = m.wire_node(
            "product",
            EinSum::new("mk,kn->mn".parse()?, f32::datum_type()),
            &[a, b],
        )?;
        m.select_output_outlets(&c)?;
        m.into_optimized()?.into_runnable()
    })()
    .expect("tract builds a product");
    let input: TValue = Tensor::zero::<f32>(&[PEAK_SIZE, PEAK_SIZE]).unwrap().into();
    let mut state = TypedSimpleState::new(&plan).expect("state");
    let run = |state: &mut TypedSimpleState| {
        let start = Instant::now();
        black_box(state.run(tvec![input.clone()]).expect("product runs"));
        start.elapsed()
    };
    for _ in 0..5 {
        run(&mut state);
    }
    let time = median((0..31).map(|_| run(&mut state)).collect());
    (PEAK_SIZE as f64).powi(3) / time.as_secs_f64()
}

fn main() {
    let peak = tract_peak();
    report("lattice-200", peak);
    let Setup {
        map,
        states,
        mut obs,
        policies,
    } = report("cumberland", peak);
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
