//! MAGEC through the onboard runtime (ONNX + tract, `hil-sim run --strategy
//! magec`) against the trained checkpoint (burn, `model-export eval`), in the
//! default scenario (Cumberland, 6 robots, radius 40 m, 10 % of messages,
//! robots lost at 300 s and 1100 s), seeds 0–2.

use std::path::Path;

use firmware_agent::strategy::StrategyKind;
use hil_sim::scenario::Scenario;
use model_export::mappo::Learner;
use model_export::rollout::{self, LearnerPolicy};

const SEEDS: u64 = 3;

fn onnx_avg(model: &str, seed: u64) -> f64 {
    let s = Scenario {
        strategy: StrategyKind::Magec,
        model: model.into(),
        seed,
        ..Scenario::default()
    };
    s.run(false).expect("runs").summary.idleness.avg_idleness_s
}

/// The f32 file on the robot's code path makes the checkpoint's decisions:
/// the whole run comes out the same.
#[test]
fn f32_onnx_reproduces_the_checkpoint_run() {
    let checkpoint = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/magec-lean.safetensors"
    );
    let learner = Learner::load(Path::new(checkpoint)).expect("loads");
    for seed in 0..SEEDS {
        let s = Scenario {
            seed,
            ..Scenario::default()
        };
        let mut policy = LearnerPolicy::new(&learner, seed);
        let burn = rollout::run_scenario(&s, &mut policy, true, false).unwrap();
        let onnx = onnx_avg("magec-lean", seed);
        eprintln!(
            "seed {seed}: burn {:.2} s, onnx f32 {onnx:.2} s",
            burn.summary.idleness.avg_idleness_s
        );
        assert!(
            (burn.summary.idleness.avg_idleness_s - onnx).abs() < 1e-6,
            "seed {seed}"
        );
    }
}

/// Seeds for the int8-against-f32 comparison. One different decision sends
/// a run down another trajectory, so the two files are compared as
/// populations: over seeds a run's idleness varies by about 2 s (sd, 3 % of
/// the mean), so the mean of 12 has a standard error near 0.6 s (1 %) and
/// the 3 % bound is about three standard errors of the difference. Three
/// seeds (the old test) left the bound within one standard error.
const INT8_SEEDS: u64 = 12;

#[test]
fn int8_idleness_is_within_3_percent_of_f32() {
    let mean =
        |model: &str| (0..INT8_SEEDS).map(|s| onnx_avg(model, s)).sum::<f64>() / INT8_SEEDS as f64;
    let (f32, int8) = (mean("magec-lean"), mean("magec-lean-int8"));
    eprintln!(
        "avg idleness over seeds 0-{}: f32 {f32:.2} s, int8 {int8:.2} s",
        INT8_SEEDS - 1
    );
    assert!((int8 - f32).abs() <= 0.03 * f32, "f32 {f32}, int8 {int8}");
}

#[test]
fn magec_is_deterministic_for_a_seed() {
    let run = |seed| {
        let s = Scenario {
            strategy: StrategyKind::Magec,
            seed,
            ..Scenario::default()
        };
        let out = s.run(true).unwrap();
        (
            out.summary.idleness.avg_idleness_s,
            out.summary.decisions,
            out.series.len(),
        )
    };
    assert_eq!(run(4), run(4));
    assert_ne!(run(4).0, run(5).0);
}
