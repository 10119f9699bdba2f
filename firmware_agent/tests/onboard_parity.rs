//! One decision of the shipped int8 policy on a recorded observation,
//! checked against the output recorded on x86-64: the onboard (ARM) build
//! must decide as the desktop build does.
//!
//! `cargo test --workspace` runs it natively; `scripts/cross.sh
//! aarch64-unknown-linux-gnu test` (and so `.ci/run`) runs it under
//! qemu-aarch64. The fixture `tests/fixtures/int8-decision.json` holds the
//! observation (the exact input tensors), the x86-64 probabilities (also as
//! f32 bit patterns) and the chosen slot. Regenerate it, on x86-64 only,
//! whenever the shipped int8 model or the observation contract changes:
//!
//! ```sh
//! cargo test -p firmware_agent --test onboard_parity -- --ignored record_int8_decision
//! ```

use serde::{Deserialize, Serialize};

use firmware_agent::map::{MAX_DEGREE, Map, shipped};
use firmware_agent::observation::{EDGE_FEATURES, NODE_FEATURES, Observation, ObservationLimits};
use firmware_agent::policy::{
    self, Capacity, DEFAULT_MODEL, ObservationView, Policy, Precision, SHIPPED_MODELS, Selection,
};

mod common;
use common::{AGENTS, World};

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/int8-decision.json"
);

/// How far this build's probabilities may be from the recorded ones. The
/// decision itself must be the same; the fixture is chosen with a clear
/// winner ([`MIN_MARGIN`]) so that it can be.
///
/// The int8 file computes its graph layers in f32 with kernels tract picks
/// per CPU (vendor, SSE/AVX2/AVX-512, NEON), which may sum the same products
/// in another order: an activation then moves by at most `2·γ_K·Σ|terms|`
/// (`K ≤ 96`, `u = 2⁻²⁴`), about 1e-5 of its magnitude. The selector's
/// uint8 quantisation absorbs that unless an activation lies that close to
/// a rounding boundary, where it moves by one step instead. Measured on this
/// fixture by scaling every input by a random factor within `1 ± ε`, 300
/// times: at ε = 1e-4 no probability changed at all; at ε = 1e-3, 14 trials
/// crossed a boundary and moved a probability by 0.9e-3 to 2.3e-3. The
/// tolerance allows about two such crossings. Measured against the
/// fixture (recorded on an AMD EPYC with AVX2): bit-identical with each
/// `TRACT_X86_KIND` cohort, with an AVX2 CPU under qemu and with aarch64
/// under qemu; one ulp (6e-8) away with an SSE-only CPU under qemu, which
/// a bit-for-bit comparison would have failed (docs/onboard.md, "The
/// policy runtime").
const PROBABILITY_TOLERANCE: f32 = 5e-3;

/// The map the observation is taken on.
const MAP: &str = "cumberland";
/// The walk of `common::World` that gives the observation.
const SEED: u64 = 8;
/// A decision is recorded only if its best slot leads the second by this
/// much, so that no platform's rounding can flip it...
const MIN_MARGIN: f32 = 0.05;
/// ... and only if the others keep some weight, so that the probabilities
/// compared are not all rounded to 0 and 1.
const MAX_BEST: f32 = 0.9;

#[derive(Debug, Serialize, Deserialize)]
struct Fixture {
    about: String,
    /// `policy::SHIPPED_MODELS` entry, its size and FNV-1a 64 of its bytes
    /// (hex), to tell a stale fixture from a wrong result.
    model: String,
    model_bytes: usize,
    model_fnv1a64: String,
    map: String,
    seed: u64,
    steps: usize,
    capacity_nodes: usize,
    capacity_slots: usize,
    /// `target_arch` of the machine that recorded it.
    recorded_on: String,
    nodes: usize,
    node_features: Vec<f32>,
    edge_source: Vec<i64>,
    edge_target: Vec<i64>,
    edge_features: Vec<f32>,
    action_rows: [i64; MAX_DEGREE],
    action_mask: [bool; MAX_DEGREE],
    probabilities: [f32; MAX_DEGREE],
    /// `f32::to_bits` of `probabilities`, so the comparison does not rest
    /// on decimal round trips.
    probability_bits: [u32; MAX_DEGREE],
    action: usize,
}

fn map() -> Map {
    shipped(MAP).expect("the fixture's map is shipped")
}

fn capacity() -> Capacity {
    Capacity::for_map(&map(), AGENTS)
}

fn shipped_bytes() -> &'static [u8] {
    SHIPPED_MODELS
        .iter()
        .find(|(name, _)| *name == DEFAULT_MODEL)
        .map(|(_, bytes)| *bytes)
        .expect("the default model is shipped")
}

fn fnv1a64(bytes: &[u8]) -> String {
    let hash = bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    });
    format!("{hash:016x}")
}

/// The shipped default (int8) policy, as the agent loads it, greedy.
fn int8_policy() -> Policy {
    let model = policy::load(DEFAULT_MODEL, capacity()).expect("the shipped model loads");
    assert_eq!(model.info().precision, Precision::Int8);
    Policy::new(model.into(), Selection::Greedy).unwrap()
}

fn margin(p: &[f32; MAX_DEGREE], mask: &[bool; MAX_DEGREE]) -> f32 {
    let mut valid: Vec<f32> = (0..MAX_DEGREE).filter(|&a| mask[a]).map(|a| p[a]).collect();
    valid.sort_by(|a, b| b.total_cmp(a));
    valid[0] - valid.get(1).copied().unwrap_or(0.0)
}

#[test]
fn int8_decision_matches_the_recorded_x86_64_output() {
    let text = std::fs::read_to_string(FIXTURE).expect("the fixture is committed");
    let fx: Fixture = serde_json::from_str(&text).expect("the fixture parses");
    let bytes = shipped_bytes();
    assert!(
        fx.model == DEFAULT_MODEL
            && fx.model_bytes == bytes.len()
            && fx.model_fnv1a64 == fnv1a64(bytes),
        "the fixture was recorded for another model file ({} bytes, {}); regenerate it on x86-64 \
         (see this file's header)",
        fx.model_bytes,
        fx.model_fnv1a64
    );
    let cap = capacity();
    assert_eq!(
        (fx.capacity_nodes, fx.capacity_slots),
        (cap.nodes, cap.slots),
        "the plan's padded sizes changed; regenerate the fixture"
    );
    assert_eq!(fx.node_features.len(), fx.nodes * NODE_FEATURES);
    assert_eq!(fx.edge_features.len(), fx.edge_source.len() * EDGE_FEATURES);
    for (p, bits) in fx.probabilities.iter().zip(fx.probability_bits) {
        assert_eq!(
            p.to_bits(),
            bits,
            "the fixture's decimals and bits disagree"
        );
    }

    let view = ObservationView {
        nodes: fx.nodes,
        node_features: &fx.node_features,
        edge_source: &fx.edge_source,
        edge_target: &fx.edge_target,
        edge_features: &fx.edge_features,
        action_rows: &fx.action_rows,
        action_mask: &fx.action_mask,
    };
    let mut policy = int8_policy();
    let p = *policy.probabilities(&view).unwrap();
    let action = policy.decide_view(&view).unwrap();

    let diffs: Vec<f32> = p
        .iter()
        .zip(&fx.probabilities)
        .map(|(a, b)| (a - b).abs())
        .collect();
    let max_diff = diffs.iter().copied().fold(0.0_f32, f32::max);
    let identical = p
        .iter()
        .zip(fx.probability_bits)
        .all(|(a, bits)| a.to_bits() == bits);
    println!(
        "{}: slot {action} (recorded on {}: slot {}); max |Δp| = {max_diff:e}; bit-identical: {identical}",
        std::env::consts::ARCH,
        fx.recorded_on,
        fx.action
    );
    println!("this build: {p:?}\nrecorded:   {:?}", fx.probabilities);
    assert_eq!(action, fx.action, "a different decision than x86-64's");
    assert!(
        max_diff <= PROBABILITY_TOLERANCE,
        "probabilities differ from x86-64's by up to {max_diff:e} (per slot: {diffs:?})"
    );
}

/// Writes the fixture from this machine's run. Not part of the suite: run
/// it on x86-64 when the model or the observation contract changes.
#[test]
#[ignore = "writes tests/fixtures/int8-decision.json; run on x86-64 to regenerate it"]
fn record_int8_decision() {
    assert_eq!(
        std::env::consts::ARCH,
        "x86_64",
        "the fixture is the x86-64 reference; record it there"
    );
    let mut world = World::new(map(), SEED);
    let mut obs = Observation::new(ObservationLimits {
        max_map_nodes: map().node_count(),
        max_agents: AGENTS,
    });
    let mut policy = int8_policy();
    // The first step whose decision has at least three choices and a clear
    // but not overwhelming winner.
    let p = loop {
        world.step();
        world.build(&mut obs);
        assert!(world.steps < 1000, "no clear decision in 1000 steps");
        let p = *policy.probabilities(&obs.view()).unwrap();
        let best = p.iter().copied().fold(0.0_f32, f32::max);
        if obs.action_count() >= 3 && margin(&p, &obs.action_mask) >= MIN_MARGIN && best <= MAX_BEST
        {
            break p;
        }
    };
    let action = policy.decide(&obs).unwrap();
    let view = obs.view();
    let bytes = shipped_bytes();
    let cap = capacity();
    let fixture = Fixture {
        about: "One observation and the shipped int8 policy's output on it (greedy), recorded on \
                x86-64 by `cargo test -p firmware_agent --test onboard_parity -- --ignored \
                record_int8_decision`; tests/onboard_parity.rs checks every build against it."
            .into(),
        model: DEFAULT_MODEL.into(),
        model_bytes: bytes.len(),
        model_fnv1a64: fnv1a64(bytes),
        map: MAP.into(),
        seed: SEED,
        steps: world.steps,
        capacity_nodes: cap.nodes,
        capacity_slots: cap.slots,
        recorded_on: std::env::consts::ARCH.into(),
        nodes: view.nodes,
        node_features: view.node_features.to_vec(),
        edge_source: view.edge_source.to_vec(),
        edge_target: view.edge_target.to_vec(),
        edge_features: view.edge_features.to_vec(),
        action_rows: *view.action_rows,
        action_mask: *view.action_mask,
        probabilities: p,
        probability_bits: p.map(f32::to_bits),
        action,
    };
    let text = serde_json::to_string(&fixture).unwrap() + "\n";
    // The inputs must read back exactly, or the check would run on
    // another observation than the one recorded.
    let back: Fixture = serde_json::from_str(&text).unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&back.node_features), bits(&fixture.node_features));
    assert_eq!(bits(&back.edge_features), bits(&fixture.edge_features));
    assert_eq!(bits(&back.probabilities), bits(&fixture.probabilities));
    std::fs::create_dir_all(std::path::Path::new(FIXTURE).parent().unwrap()).unwrap();
    std::fs::write(FIXTURE, text).unwrap();
    println!(
        "wrote {FIXTURE}: step {}, {} rows, {} edges, slot {action} of {}, p = {p:?}",
        world.steps,
        view.nodes,
        view.edge_source.len(),
        obs.action_count()
    );
}
