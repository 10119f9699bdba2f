//! The shipped ONNX actors compute what the trained checkpoint computes.
//!
//! Observations are recorded from simulated patrols with the shipped
//! checkpoint (`model_export::export::record`, seed 0, 1,000 per map): the
//! calibration set the int8 ranges come from (two training-distribution
//! graphs) and a held-out set that played no part in the export (Cumberland
//! in the headline scenario and a random graph from another seed stream),
//! then run through the onboard runtime (`firmware_agent::policy`, the
//! padded plan the robot uses) and through burn. Agreement is measured on
//! the held-out set.

use std::path::Path;
use std::sync::OnceLock;

use model_export::export::parity::{
    burn_probabilities, greedy_agreement, max_abs_diff, onnx_probabilities,
};
use model_export::export::record::{self, Recording};
use model_export::export::{self, Calibration, Provenance, quantise};
use model_export::mappo::{Learner, Snapshot};
use model_export::model::{Actor, ActorConfig};
use prost::Message;
use tract_onnx::pb;

const CHECKPOINT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/magec-lean.safetensors"
);
const F32: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/magec-lean.onnx");
const INT8: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/magec-lean-int8.onnx"
);

fn learner() -> &'static Learner {
    static L: OnceLock<Learner> = OnceLock::new();
    L.get_or_init(|| Learner::load(Path::new(CHECKPOINT)).expect("shipped checkpoint loads"))
}

/// The shipped actor, frozen.
fn actor() -> &'static Actor {
    static S: OnceLock<Snapshot> = OnceLock::new();
    S.get_or_init(|| learner().snapshot()).actor()
}

/// The calibration observations (recording is seeded).
fn calibration() -> &'static [Recording] {
    static R: OnceLock<Vec<Recording>> = OnceLock::new();
    R.get_or_init(|| {
        record::record(learner(), record::Set::Calibration, 1000, 0).expect("recording runs")
    })
}

/// The held-out observations.
fn held_out() -> &'static [Recording] {
    static R: OnceLock<Vec<Recording>> = OnceLock::new();
    R.get_or_init(|| {
        record::record(learner(), record::Set::HeldOut, 1000, 0).expect("recording runs")
    })
}

fn read(path: &str) -> Vec<u8> {
    std::fs::read(path).expect("shipped model present")
}

#[test]
fn calibration_and_held_out_observations_share_no_map() {
    let names = |r: &[Recording]| {
        r.iter()
            .map(|r| r.map.name().to_string())
            .collect::<Vec<_>>()
    };
    let (c, h) = (names(calibration()), names(held_out()));
    assert!(
        c[0].starts_with("office-60-") && c[1].starts_with("lattice-100-"),
        "{c:?}"
    );
    assert!(
        h[0] == "cumberland" && h[1].starts_with("random-150-"),
        "{h:?}"
    );
    for rec in calibration().iter().chain(held_out()) {
        assert_eq!(rec.observations.len(), 1000);
        assert!(rec.observations.iter().all(|o| o.graphs == 1));
    }
}

#[test]
fn f32_onnx_matches_burn_within_1e4() {
    let onnx = read(F32);
    for rec in calibration().iter().chain(held_out()) {
        let ours = onnx_probabilities(&onnx, rec).unwrap();
        let theirs = burn_probabilities(actor(), rec);
        assert_eq!(ours.len(), 1000);
        let d = max_abs_diff(&ours, &theirs);
        eprintln!("{}: f32 max |Δp| = {d:.2e}", rec.map.name());
        assert!(d <= 1e-4, "{}: max |Δp| = {d}", rec.map.name());
        assert_eq!(greedy_agreement(&ours, &theirs), 1.0);
    }
}

/// The exporter's graph is the actor's function, whatever the weights and
/// sizes: a fresh f32 export of the shipped actor and of a seeded actor of
/// other sizes (four layers of 16) gives burn's probabilities. (The test
/// above reads the shipped file; this one catches a wrong graph before any
/// file is re-exported with it.)
#[test]
fn a_fresh_f32_export_matches_burn_for_any_actor() {
    let provenance = Provenance {
        checkpoint_sha256: "0".repeat(64),
        training_command: "none (test)".into(),
        export_command: "none (test)".into(),
    };
    let seeded = Actor::seeded(
        &ActorConfig {
            layers: 4,
            hidden: 16,
            mlp_hidden: 24,
            mlp_layers: 2,
        },
        7,
        &Default::default(),
    );
    for (label, a) in [("shipped", actor()), ("seeded", &seeded)] {
        let onnx = export::export_f32(a, &provenance).unwrap();
        for rec in held_out() {
            let ours = onnx_probabilities(&onnx, rec).unwrap();
            let theirs = burn_probabilities(a, rec);
            let d = max_abs_diff(&ours, &theirs);
            eprintln!(
                "{label} on {}: fresh f32 max |Δp| = {d:.2e}",
                rec.map.name()
            );
            assert!(d <= 1e-4, "{label} on {}: max |Δp| = {d}", rec.map.name());
        }
    }
}

#[test]
fn int8_picks_the_f32_action_on_99_percent_of_held_out_observations() {
    let (f32, int8) = (read(F32), read(INT8));
    for rec in held_out() {
        let a = onnx_probabilities(&f32, rec).unwrap();
        let b = onnx_probabilities(&int8, rec).unwrap();
        let agreement = greedy_agreement(&a, &b);
        eprintln!(
            "{}: int8 = f32 greedy action on {:.1} %",
            rec.map.name(),
            100.0 * agreement
        );
        assert!(agreement >= 0.99, "{}: {agreement}", rec.map.name());
    }
}

/// The graph of a file without its metadata (which names the exporting
/// command line).
fn graph_of(bytes: &[u8]) -> pb::ModelProto {
    let mut m = pb::ModelProto::decode(bytes).expect("ONNX");
    m.metadata_props
        .retain(|p| p.key != firmware_agent::policy::contract::KEY_EXPORT_COMMAND);
    m
}

/// The provenance an exported file carries (its export command aside).
fn provenance(file: &[u8]) -> Provenance {
    let m = pb::ModelProto::decode(file).unwrap();
    let get = |k: &str| {
        m.metadata_props
            .iter()
            .find(|p| p.key == k)
            .map(|p| p.value.clone())
            .unwrap()
    };
    Provenance {
        checkpoint_sha256: get(firmware_agent::policy::contract::KEY_CHECKPOINT_SHA256),
        training_command: get(firmware_agent::policy::contract::KEY_TRAINING_COMMAND),
        export_command: String::new(),
    }
}

/// The f32 file is a function of the checkpoint alone, the int8 file of the
/// checkpoint and its committed activation ranges: both are pure
/// arithmetic on stored numbers (IEEE division and rounding), so
/// re-exporting gives the shipped graphs bit for bit on any CPU.
#[test]
fn the_shipped_files_are_reproduced_from_the_checkpoint_and_the_ranges() {
    let checkpoint = std::fs::read(CHECKPOINT).unwrap();
    let shipped_f32 = read(F32);
    let p = provenance(&shipped_f32);
    assert_eq!(p.checkpoint_sha256, export::sha256_hex(&checkpoint));
    let f32 = export::export_f32(actor(), &p).unwrap();
    assert_eq!(graph_of(&f32), graph_of(&shipped_f32));

    let shipped_int8 = read(INT8);
    let ranges = Calibration::load(&quantise::ranges_path(Path::new(INT8))).unwrap();
    let int8 = export::export_int8(actor(), &ranges, &provenance(&shipped_int8)).unwrap();
    assert_eq!(graph_of(&int8), graph_of(&shipped_int8));
}

/// How far a recalibration on another CPU may move a range bound, as a
/// fraction of the range's width.
///
/// The ranges are extremes of activations that tract computes with f32
/// kernels it picks per CPU (vendor cost model, SSE/AVX2/AVX-512): the same
/// products summed in another order, with or without fused multiply-adds.
/// Two such sums of `K` terms differ by at most `2·γ_K·Σ|xᵢwᵢ|`,
/// `γ_K = K·u/(1 − K·u)`, `u = 2⁻²⁴`. On the way to the int8 products an
/// activation goes through at most `D = 9` products (3 message-passing
/// layers of two, JK, the scorer's 3, the selector) of at most `K = 96`
/// terms (JK's input), each a sum whose absolute terms are within
/// `κ = 16` times its value at the extremes recorded here (the LayerNorms
/// rescale every block, so the bound does not compound through them):
/// `D · 2·γ_K · κ ≈ 1.7e-3` of a bound's magnitude, which is never more
/// than the width here (every range holds 0). Measured between this
/// machine's kernels and those forced by `TRACT_X86_KIND` and by an
/// SSE-only CPU under qemu: below 1e-6 (docs/onboard.md).
const RANGE_TOLERANCE: f32 = 2e-3;

/// Calibrating on this machine gives the committed ranges within
/// [`RANGE_TOLERANCE`] (the exporter's default calibration: 1,000
/// observations per map, seed 0, what `calibration()` holds).
#[test]
fn the_committed_ranges_are_what_calibration_computes_here() {
    let committed = Calibration::load(&quantise::ranges_path(Path::new(INT8))).unwrap();
    let here = quantise::calibrate(
        actor(),
        &record::all_observations(calibration()),
        committed.description.clone(),
    )
    .unwrap();
    assert_eq!(here.ranges.len(), committed.ranges.len());
    let mut worst = 0.0f32;
    for (k, (a, b)) in here.ranges.iter().zip(&committed.ranges).enumerate() {
        let width = (b.hi.max(0.0) - b.lo.min(0.0)).max(f32::MIN_POSITIVE);
        let d = (a.lo - b.lo).abs().max((a.hi - b.hi).abs()) / width;
        worst = worst.max(d);
        assert!(
            d <= RANGE_TOLERANCE,
            "range {k}: here {a:?}, committed {b:?} ({d:.2e} of its width)"
        );
    }
    eprintln!("ranges within {worst:.2e} of their width of the committed ones");
}

#[test]
fn the_int8_file_computes_in_int8_and_is_smaller() {
    let m = pb::ModelProto::decode(read(INT8).as_slice()).unwrap();
    let ops: Vec<&str> = m
        .graph
        .as_ref()
        .unwrap()
        .node
        .iter()
        .map(|n| n.op_type.as_str())
        .collect();
    let count = |op| ops.iter().filter(|&&o| o == op).count();
    // The selector's two inner blocks and the head.
    assert_eq!(count("MatMulInteger"), 3);
    assert!(count("QuantizeLinear") >= 1);
    let (a, b) = (read(F32).len(), read(INT8).len());
    eprintln!(
        "f32 {a} bytes, int8 {b} bytes ({:.1} %)",
        100.0 * b as f64 / a as f64
    );
    // Every weight matrix but the first layer's is int8 (36 % today).
    assert!(b * 100 < a * 37, "{b} vs {a}");
}
