//! Every committed fuzz input, replayed on the stable toolchain: the seeds
//! (`fuzz/seeds/<target>/`) and the inputs that once crashed or panicked a
//! target (`fuzz/regressions/<target>/`), through exactly the calls the
//! fuzz targets make (`fuzz/src/lib.rs` is included below, not copied), so
//! a panic or a broken invariant the fuzzer found stays fixed. How to run
//! the fuzzer itself: `fuzz/README.md`.

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::Once;

#[path = "../../fuzz/src/lib.rs"]
mod checks;

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz")
}

/// Named input files: `(path under fuzz/, bytes)`.
type Inputs = Vec<(String, Vec<u8>)>;

/// The committed files of one target: `(seeds, regressions)`, each sorted.
fn inputs(target: &str) -> (Inputs, Inputs) {
    let read = |kind: &str| {
        let dir = fuzz_dir().join(kind).join(target);
        let mut files: Inputs = match std::fs::read_dir(&dir) {
            Ok(entries) => entries
                .map(|e| e.expect("readable directory entry").path())
                .filter(|p| p.is_file())
                .map(|p| {
                    let bytes = std::fs::read(&p).expect("readable input");
                    (
                        format!("{kind}/{target}/{}", p.file_name().unwrap().display()),
                        bytes,
                    )
                })
                .collect(),
            Err(_) => Vec::new(),
        };
        files.sort();
        files
    };
    let seeds = read("seeds");
    assert!(!seeds.is_empty(), "no seeds for {target}");
    (seeds, read("regressions"))
}

#[test]
fn map_parse_inputs() {
    let (seeds, regressions) = inputs("map_parse");
    for (name, bytes) in &seeds {
        assert!(checks::map_parse(bytes).is_some(), "{name} does not load");
    }
    for (_, bytes) in &regressions {
        let _ = checks::map_parse(bytes);
    }
}

#[test]
fn agent_config_inputs() {
    let (seeds, regressions) = inputs("agent_config");
    for (name, bytes) in &seeds {
        assert!(checks::agent_config(bytes).is_some(), "{name} is refused");
    }
    for (_, bytes) in &regressions {
        let _ = checks::agent_config(bytes);
    }
}

thread_local! {
    /// Set while this thread replays model inputs: the panic hook counts
    /// its panics, even those the loader's guard catches.
    static COUNT_PANICS: Cell<bool> = const { Cell::new(false) };
    static PANICS: Cell<usize> = const { Cell::new(0) };
}

#[test]
fn model_load_inputs() {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if COUNT_PANICS.get() {
                PANICS.set(PANICS.get() + 1);
            }
            previous(info);
        }));
    });
    let (seeds, regressions) = inputs("model_load");
    COUNT_PANICS.set(true);
    for (name, bytes) in &seeds {
        let p = checks::model_load(bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        let total: f32 = p.iter().sum();
        assert!((total - 1.0).abs() < 1e-4, "{name}: probabilities {p:?}");
    }
    for (name, bytes) in &regressions {
        // A malformed file is an error, and tract is never reached with it:
        // on the robot (`[profile.onboard]`) the guard around tract is the
        // last line, not the first.
        // Each is refused by the graph check (`policy::check`), not by
        // the contract in front of it: the files carry the current
        // observation version (fuzz/README.md, "Regressions").
        match checks::model_load(bytes) {
            Ok(_) => panic!("{name} loads"),
            Err(e) => assert!(
                e.to_string().contains("not a usable actor graph"),
                "{name} is refused before the graph check: {e}"
            ),
        }
    }
    COUNT_PANICS.set(false);
    assert_eq!(PANICS.get(), 0, "panics inside the loader (caught or not)");
}

#[test]
fn replay_log_inputs() {
    let (seeds, regressions) = inputs("replay_log");
    for (name, bytes) in &seeds {
        assert!(checks::replay_log(bytes).is_some(), "{name} does not read");
    }
    for (_, bytes) in &regressions {
        let _ = checks::replay_log(bytes);
    }
}

#[test]
fn recording_read_inputs() {
    let (seeds, regressions) = inputs("recording_read");
    assert!(!seeds.is_empty());
    for (name, bytes) in &seeds {
        assert!(
            checks::recording_read(bytes).is_some(),
            "{name} does not read"
        );
        // Cut anywhere, the same file is an error, never a panic.
        for cut in [0, 1, 8, bytes.len() / 3, bytes.len() / 2, bytes.len() - 1] {
            assert!(
                checks::recording_read(&bytes[..cut]).is_none(),
                "{name} cut at {cut}"
            );
        }
    }
    for (_, bytes) in &regressions {
        let _ = checks::recording_read(bytes);
    }
}

#[test]
fn proto_decode_inputs() {
    let (seeds, regressions) = inputs("proto_decode");
    for (name, bytes) in &seeds {
        // A seed is a frame without its tag: the target seals it.
        let (raw, authentic) = checks::proto_decode(bytes);
        assert!(raw.is_none(), "{name}: an untagged payload decodes");
        assert!(
            authentic.is_some(),
            "{name}: the sealed payload does not decode"
        );
    }
    for (_, bytes) in &regressions {
        let _ = checks::proto_decode(bytes);
    }
}

/// Writes `fuzz/seeds/proto_decode/`: one frame of each body type, encoded
/// under the target's key, without the tag (the target adds the right one).
/// `cargo test -p tests --test fuzz_inputs -- --ignored write_proto_seeds`.
#[test]
#[ignore = "writes seed files"]
fn write_proto_seeds() {
    use proto::{Body, Envelope, Message, SeenNode, SeenPeer, TAG_LEN};
    let envelope = Envelope {
        fleet: 3,
        sender: 1,
        boot: 2,
        seq: 40,
        time_s: 812.5,
    };
    let bodies = [
        (
            "visit",
            Body::Visit {
                node: 17,
                time_s: 811.0,
            },
        ),
        (
            "intent",
            Body::Intent {
                node: 17,
                next: 4,
                time_s: 811.0,
            },
        ),
        (
            "idleness",
            Body::Idleness {
                first: 0,
                idleness_s: [0.0, 12.5, 300.0, 41.25].into_iter().collect(),
                next: 4,
            },
        ),
        (
            "task_request",
            Body::TaskRequest {
                node: 9,
                bid: 120.5,
            },
        ),
        ("bid", Body::Bid { node: 9, bid: 80.0 }),
        ("attrition", Body::AttritionNotice { lost: 5 }),
        (
            "state",
            Body::State {
                x_m: 12.0,
                y_m: -3.5,
                from: 4,
                next: 5,
            },
        ),
        (
            "belief_digest",
            Body::BeliefDigest {
                first: 10,
                last_visit_s: [0.0, 700.0, 811.0].into_iter().collect(),
            },
        ),
        (
            "pose",
            Body::Pose {
                x_m: 1.0,
                y_m: 2.0,
                heading_rad: -1.5,
            },
        ),
        (
            "goal",
            Body::Goal {
                node: 3,
                x_m: 4.5,
                y_m: 6.0,
            },
        ),
        ("clock", Body::Clock { time_s: 812.0 }),
        (
            "sensed",
            Body::Sensed {
                nodes: [SeenNode {
                    node: 4,
                    last_visit_s: 810.0,
                }]
                .into_iter()
                .collect(),
                peers: [SeenPeer {
                    agent: 2,
                    from: 4,
                    to: 5,
                    x_m: 3.0,
                    y_m: 1.0,
                }]
                .into_iter()
                .collect(),
            },
        ),
        (
            "decision",
            Body::Decision {
                node: 4,
                previous: 3,
                goal: 5,
                pose_seq: 90,
                sensed_seq: 88,
                heard: [(1, 1, 12), (0, 0, 0), (2, 3, 31)]
                    .into_iter()
                    .map(|(boot, first, last)| proto::Heard { boot, first, last })
                    .collect(),
                gone: 0b100,
            },
        ),
    ];
    let dir = fuzz_dir().join("seeds/proto_decode");
    for (name, body) in bodies {
        let msg = Message { envelope, body };
        let mut buf = [0u8; proto::MAX_ENCODED_LEN];
        let frame = proto::encode(&msg, checks::proto_key(), &mut buf).expect("encodes");
        let payload = &frame[..frame.len() - TAG_LEN];
        std::fs::write(dir.join(format!("{name}.bin")), payload).expect("write the seed");
        assert_eq!(checks::proto_decode(payload).1, Some(msg));
    }
}

/// Writes `fuzz/seeds/model_load/tiny-{f32,int8}.onnx`: actors of nearly
/// the smallest shape (1 layer, width 2; the int8 one with a selector 16
/// wide, so that its head computes in int8), untrained (seeded weights),
/// exported by the project's own exporter. Small seeds are what make the
/// model target fast enough: the fuzzer's mutants of them reach the
/// structure of the graph, not one weight among thousands. Run it again
/// after a change of the exported graph:
/// `cargo test -p tests --test fuzz_inputs -- --ignored write_tiny_model_seeds`.
#[test]
#[ignore = "writes seed files"]
fn write_tiny_model_seeds() {
    use model_export::export::{ActivationRange, Calibration, Provenance, export_f32, export_int8};
    use model_export::model::{Actor, ActorConfig};
    let provenance = Provenance {
        checkpoint_sha256: "0".repeat(64),
        training_command: "none (untrained: fuzz seed)".into(),
        export_command:
            "cargo test -p tests --test fuzz_inputs -- --ignored write_tiny_model_seeds".into(),
    };
    let config = |mlp_hidden| ActorConfig {
        layers: 1,
        hidden: 2,
        mlp_hidden,
        mlp_layers: 1,
    };
    let f32_actor = Actor::seeded(&config(2), 0, &Default::default());
    let int8_actor = Actor::seeded(&config(16), 0, &Default::default());
    let calibration = Calibration {
        ranges: vec![ActivationRange { lo: -4.0, hi: 4.0 }; 8],
        description: "none (fuzz seed): every range [-4, 4]".into(),
    };
    let files = [
        (
            "tiny-f32.onnx",
            export_f32(&f32_actor, &provenance).expect("export"),
        ),
        (
            "tiny-int8.onnx",
            export_int8(&int8_actor, &calibration, &provenance).expect("export"),
        ),
    ];
    for (name, bytes) in files {
        let path = fuzz_dir().join("seeds/model_load").join(name);
        std::fs::write(&path, &bytes).expect("write the seed");
        checks::model_load(&bytes).expect("the tiny actor loads and runs");
        println!("{}: {} bytes", path.display(), bytes.len());
    }
}
