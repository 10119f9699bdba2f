//! The onboard policy runtime against the shipped actors: they load, decide
//! validly on real observations, agree with each other, and every broken
//! file or misfit input is a typed [`PolicyError`], never a panic.
//!
//! Models are loaded once per precision (tract's optimisation is the slow
//! part), so the whole file runs in a few seconds even in debug.

use std::path::Path;
use std::sync::{Arc, OnceLock};

use firmware_agent::map::{MAX_DEGREE, Map, shipped};
use firmware_agent::observation::{Observation, ObservationLimits};
use firmware_agent::policy::{
    self, Capacity, Model, Policy, PolicyError, Precision, Selection, contract,
};
use prost::Message;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tract_onnx::pb;

mod common;
use common::{AGENTS, World};

const F32_MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/magec-lean.onnx");
const INT8_MODEL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/magec-lean-int8.onnx"
);

fn cumberland() -> Map {
    shipped("cumberland").expect("cumberland is shipped")
}

fn capacity() -> Capacity {
    Capacity::for_map(&cumberland(), AGENTS)
}

/// The shipped actor of `precision`, loaded once for the whole file.
fn model(precision: Precision) -> Arc<Model> {
    static F32: OnceLock<Arc<Model>> = OnceLock::new();
    static INT8: OnceLock<Arc<Model>> = OnceLock::new();
    let (cell, path) = match precision {
        Precision::F32 => (&F32, F32_MODEL),
        Precision::Int8 => (&INT8, INT8_MODEL),
    };
    cell.get_or_init(|| {
        Arc::new(Model::load(Path::new(path), capacity()).expect("shipped model loads"))
    })
    .clone()
}

fn observation() -> Observation {
    Observation::new(ObservationLimits {
        max_map_nodes: cumberland().node_count(),
        max_agents: AGENTS,
    })
}

/// The lowest most probable valid slot (what `Selection::Greedy` promises).
fn argmax(p: &[f32; MAX_DEGREE], mask: &[bool; MAX_DEGREE]) -> usize {
    (0..MAX_DEGREE)
        .filter(|&a| mask[a])
        .fold(None, |best: Option<usize>, a| match best {
            Some(b) if p[b] >= p[a] => Some(b),
            _ => Some(a),
        })
        .expect("a valid slot")
}

#[test]
fn shipped_models_load_and_decide_validly() {
    let mut world = World::new(cumberland(), 1);
    for _ in 0..5 {
        world.step();
    }
    let mut obs = observation();
    world.build(&mut obs);
    assert!(obs.action_count() > 0);
    for (precision, path) in [(Precision::F32, F32_MODEL), (Precision::Int8, INT8_MODEL)] {
        let model = model(precision);
        let info = model.info();
        assert_eq!(info.precision, precision);
        assert_eq!(
            info.file_bytes as u64,
            std::fs::metadata(path).unwrap().len()
        );
        assert_eq!(model.capacity(), capacity());
        assert!(model.load_time().as_nanos() > 0);

        let mut policy = Policy::new(model.clone(), Selection::Greedy).unwrap();
        let action = policy.decide(&obs).unwrap();
        assert!(
            action < MAX_DEGREE && obs.action_mask[action],
            "{precision:?}: slot {action}"
        );

        let p = *policy.probabilities(&obs.view()).unwrap();
        let sum: f32 = p.iter().sum();
        assert!(
            (sum - 1.0).abs() <= 1e-5,
            "{precision:?}: probabilities sum to {sum}"
        );
        for (a, (&p, &valid)) in p.iter().zip(&obs.action_mask).enumerate() {
            if valid {
                assert!((0.0..=1.0).contains(&p), "{precision:?}: p[{a}] = {p}");
            } else {
                assert_eq!(p, 0.0, "{precision:?}: masked slot {a} has {p}");
            }
        }
    }
}

/// The shipped f32 file, decoded.
fn shipped_proto() -> pb::ModelProto {
    pb::ModelProto::decode(std::fs::read(F32_MODEL).unwrap().as_slice()).unwrap()
}

fn load_bytes(bytes: &[u8]) -> Result<Model, PolicyError> {
    Model::from_bytes(bytes, "test bytes", capacity())
}

/// Not an actor file: either not a protobuf at all, or one that happens to
/// decode (an empty message is a valid, empty model) but says nothing.
fn assert_not_an_actor(err: &PolicyError, what: &str) {
    let text = err.to_string();
    match err {
        PolicyError::Decode { .. } => {
            assert!(text.contains("not an ONNX protobuf"), "{what}: {text}")
        }
        PolicyError::Metadata { key, .. } => {
            assert_eq!(*key, contract::KEY_FORMAT, "{what}: {text}");
            assert!(
                text.contains(contract::KEY_FORMAT) && text.contains("missing"),
                "{what}: {text}"
            );
        }
        other => panic!("{what}: expected Decode or Metadata, got {other:?}"),
    }
    assert!(
        text.contains("test bytes"),
        "{what}: {text} does not name the origin"
    );
}

#[test]
fn undecodable_bytes_are_typed_errors() {
    assert_not_an_actor(&load_bytes(&[]).unwrap_err(), "empty");

    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for len in [1, 16, 1000, 100_000] {
        let mut bytes = vec![0u8; len];
        rng.fill_bytes(&mut bytes);
        assert_not_an_actor(
            &load_bytes(&bytes).unwrap_err(),
            &format!("{len} random bytes"),
        );
    }

    let shipped = std::fs::read(F32_MODEL).unwrap();
    let err = load_bytes(&shipped[..shipped.len() / 2]).unwrap_err();
    assert!(
        matches!(err, PolicyError::Decode { .. }),
        "truncated: {err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("test bytes") && text.contains("not an ONNX protobuf"),
        "{text}"
    );
}

/// Loading the shipped f32 file with metadata `key` set to `value`: the
/// error it must give.
fn load_with_metadata(key: &str, value: &str) -> PolicyError {
    let mut proto = shipped_proto();
    let entry = proto
        .metadata_props
        .iter_mut()
        .find(|p| p.key == key)
        .unwrap_or_else(|| panic!("the shipped file records {key}"));
    entry.value = value.into();
    load_bytes(&proto.encode_to_vec()).unwrap_err()
}

#[test]
fn another_observation_version_is_refused() {
    let err = load_with_metadata(contract::KEY_OBSERVATION_VERSION, "999");
    match &err {
        PolicyError::ObservationVersion { found, .. } => assert_eq!(*found, 999),
        other => panic!("expected ObservationVersion, got {other:?}"),
    }
    let text = err.to_string();
    assert!(text.contains("observation version 999"), "{text}");
}

#[test]
fn a_file_of_an_earlier_actor_format_is_refused() {
    for old in ["magec-actor-1", "magec-actor-2"] {
        let err = load_with_metadata(contract::KEY_FORMAT, old);
        match &err {
            PolicyError::Metadata { key, .. } => assert_eq!(*key, contract::KEY_FORMAT),
            other => panic!("expected Metadata, got {other:?}"),
        }
        let text = err.to_string();
        assert!(
            text.contains(old) && text.contains(contract::FORMAT_ACTOR),
            "{text}"
        );
        assert!(text.contains("re-export"), "{text}");
    }
}

/// The two tables the graph sums each row's incoming edges by: every
/// edge's source under its target, slot by slot in edge order, the rest the
/// zero row (`rows`); and each row's incoming features summed. A row with
/// more edges than the plan's slots, or an end that is no row, is an error.
#[test]
fn incoming_tables_list_each_source_under_its_target() {
    let sources = [3, 1, 0, 0, 1];
    let targets = [2, 0, 2, 1, 2];
    let features = [1.0, 10.0, 2.0, 20.0, 3.0, 30.0, 4.0, 40.0, 5.0, 50.0];
    let (rows, slots) = (4, 3);
    let mut table = [0i64; 12];
    // The sums, from scratch that is not zero (the tables are overwritten).
    let run = |source: &[i64], target: &[i64], features: &[f32], slots, table: &mut [i64]| {
        let mut sums = [7.0f32; 8];
        policy::incoming(
            source,
            target,
            features,
            rows,
            slots,
            policy::IncomingTables {
                sources: table,
                feature_sums: &mut sums,
            },
            &mut [9usize; 4],
        )
        .map(|()| sums)
    };
    let sums = run(&sources, &targets, &features, slots, &mut table).unwrap();
    // Slot-major: slot 0 of rows 0..4, then slot 1, then slot 2.
    assert_eq!(table, [1, 0, 3, 4, 4, 4, 0, 4, 4, 4, 1, 4]);
    assert_eq!(sums, [2.0, 20.0, 4.0, 40.0, 9.0, 90.0, 0.0, 0.0]);
    assert_eq!(policy::most_incoming(&targets, rows), 3);

    let err = run(&sources, &targets, &features, 2, &mut table[..8]).unwrap_err();
    assert!(
        err.to_string()
            .contains("row 2 receives more than the plan's 2 edges"),
        "{err}"
    );
    let two = &features[..4];
    let err = run(&[0, 1], &[0, 4], two, slots, &mut table).unwrap_err();
    assert!(err.to_string().contains("edge 1 ends at row 4"), "{err}");
    let err = run(&[0, 1], &[0, -1], two, slots, &mut table).unwrap_err();
    assert!(err.to_string().contains("edge 1 ends at row -1"), "{err}");
    let err = run(&[0, 4], &[0, 1], two, slots, &mut table).unwrap_err();
    assert!(err.to_string().contains("edge 1 starts at row 4"), "{err}");
    let err = run(&sources, &targets, &features, slots, &mut table[..11]).unwrap_err();
    assert!(matches!(err, PolicyError::Observation(_)), "{err:?}");
    let err = run(&sources, &targets, &features[..9], slots, &mut table).unwrap_err();
    assert!(matches!(err, PolicyError::Observation(_)), "{err:?}");
}

/// `Capacity::for_map` leaves room for what any row receives: along a long
/// walk with the whole fleet, no row's incoming edges exceed its slots.
#[test]
fn the_plan_has_slots_for_every_row_on_a_walk() {
    let capacity = capacity();
    let mut obs = observation();
    let mut world = World::new(cumberland(), 3);
    for _ in 0..500 {
        world.step();
        world.build(&mut obs);
        let targets = &obs.edge_target[..obs.edges];
        let most = policy::most_incoming(targets, obs.nodes);
        assert!(
            most <= capacity.slots,
            "a row receives {most} edges, the plan has {} slots",
            capacity.slots
        );
    }
}

#[test]
fn a_renamed_input_is_a_graph_error() {
    let mut proto = shipped_proto();
    let graph = proto.graph.as_mut().unwrap();
    let input = graph
        .input
        .iter_mut()
        .find(|i| i.name == contract::INPUTS[contract::INCOMING_SOURCES_INPUT])
        .unwrap();
    input.name = "edge_origin".into();
    let err = load_bytes(&proto.encode_to_vec()).unwrap_err();
    assert!(matches!(err, PolicyError::Graph { .. }), "{err:?}");
    let text = err.to_string();
    assert!(
        text.contains("edge_origin") && text.contains("incoming_sources"),
        "{text}"
    );
}

#[test]
fn missing_metadata_is_a_metadata_error() {
    let mut proto = shipped_proto();
    proto
        .metadata_props
        .retain(|p| p.key != contract::KEY_PRESET);
    let err = load_bytes(&proto.encode_to_vec()).unwrap_err();
    match &err {
        PolicyError::Metadata { key, .. } => assert_eq!(*key, contract::KEY_PRESET),
        other => panic!("expected Metadata, got {other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains(contract::KEY_PRESET) && text.contains("missing"),
        "{text}"
    );
}

#[test]
fn a_missing_file_is_an_io_error() {
    let path = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/no-such-actor.onnx"
    ));
    let err = Model::load(path, capacity()).unwrap_err();
    assert!(matches!(err, PolicyError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("no-such-actor.onnx"), "{err}");
}

#[test]
fn an_observation_larger_than_the_plan_is_refused() {
    // A plan for the ego and one peer; the observation has five peers.
    let small = Capacity::for_map(&cumberland(), 2);
    let model =
        Arc::new(Model::from_bytes(&std::fs::read(F32_MODEL).unwrap(), "f32", small).unwrap());
    let mut policy = Policy::new(model, Selection::Greedy).unwrap();
    let mut obs = observation();
    World::new(cumberland(), 2).build(&mut obs);
    let err = policy.decide(&obs).unwrap_err();
    assert!(matches!(err, PolicyError::Observation(_)), "{err:?}");
    assert!(err.to_string().contains("does not fit the plan"), "{err}");
}

/// Decisions of `policy` along 200 steps of the walk from `seed`.
fn decisions(policy: &mut Policy, seed: u64) -> Vec<usize> {
    let mut world = World::new(cumberland(), seed);
    let mut obs = observation();
    (0..200)
        .map(|_| {
            world.step();
            world.build(&mut obs);
            policy.decide(&obs).unwrap()
        })
        .collect()
}

#[test]
fn sampling_is_reproducible_and_greedy_is_the_argmax() {
    let model = model(Precision::F32);
    let sample = |seed| Policy::new(model.clone(), Selection::Sample { seed }).unwrap();
    let a = decisions(&mut sample(11), 3);
    let b = decisions(&mut sample(11), 3);
    let c = decisions(&mut sample(12), 3);
    assert_eq!(a, b, "the same seed gave different decisions");
    assert_ne!(a, c, "seeds 11 and 12 gave the same 200 decisions");

    let mut greedy = Policy::new(model, Selection::Greedy).unwrap();
    let mut world = World::new(cumberland(), 4);
    let mut obs = observation();
    for _ in 0..200 {
        world.step();
        world.build(&mut obs);
        let p = *greedy.probabilities(&obs.view()).unwrap();
        assert_eq!(greedy.decide(&obs).unwrap(), argmax(&p, &obs.action_mask));
    }
}

#[test]
fn f32_and_int8_mostly_agree() {
    let mut f32 = Policy::new(model(Precision::F32), Selection::Greedy).unwrap();
    let mut int8 = Policy::new(model(Precision::Int8), Selection::Greedy).unwrap();
    let mut world = World::new(cumberland(), 5);
    let mut obs = observation();
    let total = 300;
    let agree = (0..total)
        .filter(|_| {
            world.step();
            world.build(&mut obs);
            f32.decide(&obs).unwrap() == int8.decide(&obs).unwrap()
        })
        .count();
    println!("f32 and int8 agree on {agree} of {total} greedy decisions");
    assert!(agree * 100 >= total * 95, "only {agree} of {total} agree");
}

/// The profile runs the same plan: the probabilities its pass computes are
/// the decision's, bit for bit, and it names every node with tract's count of
/// its multiply-adds (the products have some, the plan as a whole the
/// actor's share of them).
#[test]
fn the_profile_computes_what_a_decision_does() {
    for precision in [Precision::F32, Precision::Int8] {
        // Two runners of one model: the profiled one never decides, so a
        // profile that reused an earlier pass's inputs or outputs would show.
        let mut policy = Policy::new(model(precision), Selection::Greedy).unwrap();
        let mut profiled = Policy::new(model(precision), Selection::Greedy).unwrap();
        let mut world = World::new(cumberland(), 9);
        let mut obs = observation();
        for _ in 0..20 {
            world.step();
            world.build(&mut obs);
            let decided = *policy.probabilities(&obs.view()).unwrap();
            let profile = profiled.profile(&obs.view()).unwrap();
            assert_eq!(
                decided.map(f32::to_bits),
                profile.probabilities.map(f32::to_bits)
            );
            let nodes = profile.nodes;
            assert!(nodes.iter().all(|n| !n.name.is_empty() && !n.op.is_empty()));
            let products: Vec<_> = nodes.iter().filter(|n| n.op == "OptMatMul").collect();
            assert!(
                !products.is_empty(),
                "{precision:?}: no product in the plan"
            );
            assert!(products.iter().all(|n| n.multiply_adds > 0));
            // The two hidden message-passing layers' products alone, on
            // 47 rows: `h·W_node` (32 × 32) and `[h | Σf]·[W_root; W_edge]`
            // (34 × 32) each.
            let total: u64 = nodes.iter().map(|n| n.multiply_adds).sum();
            assert!(
                total >= 2 * 47 * (32 + 34) * 32,
                "{precision:?}: {total} multiply-adds"
            );
        }
    }
}
