//! What each fuzz target does with its input, one public function per
//! target: the bytes go to one public parser of the project, and whatever
//! that parser accepts is checked against the invariants its callers rely
//! on (an `assert!` that fails is a finding, like a panic).
//!
//! The targets in `fuzz_targets/` are one line around these functions, and
//! `tests/tests/fuzz_inputs.rs` includes this very file (`#[path]`), so the
//! stable test suite runs every committed seed and regression input through
//! exactly the calls the fuzzer makes. Only `proto`, `firmware_agent`,
//! `hil_sim` and `serde_json` may be used here: the test crate has those.

use std::sync::{Arc, OnceLock};

use firmware_agent::config::AgentConfig;
use firmware_agent::map::{self, MAX_DEGREE, MAX_NODES, MIN_EDGE_LENGTH_M, Map};
use firmware_agent::observation::{EDGE_FEATURES, NODE_FEATURES};
use firmware_agent::policy::{Capacity, Model, ObservationView, Policy, PolicyError, Selection};
use firmware_agent::strategy::StrategyKind;
use hil_sim::sil::record::{self, Log, Record};
use hil_sim::view::recording;
use proto::keys::Key;
use proto::{FleetKey, MAX_ENCODED_LEN, Message, NodeId};

// ---------------------------------------------------------------- map_parse

/// `map_parse`: the patrolling_sim `.graph` reader. A map it accepts must be
/// one every consumer can use: finite positions and a positive resolution,
/// edges listed from both ends with finite lengths of at least
/// [`MIN_EDGE_LENGTH_M`], at most [`MAX_DEGREE`] distinct neighbours, finite
/// shortest-path distances (it is connected) whose first hops are
/// neighbours, and the writer takes it.
pub fn map_parse(data: &[u8]) -> Option<Map> {
    let map = map::parse_graph("fuzz.graph", data).ok()?;
    check_map(&map);
    let _ = map::to_graph_format(&map);
    Some(map)
}

fn check_map(map: &Map) {
    let n = map.node_count();
    assert!((1..=MAX_NODES).contains(&n), "{n} nodes");
    let res = map.resolution_m_per_px();
    assert!(res.is_finite() && res > 0.0, "resolution {res} m/px");
    for u in 0..n as NodeId {
        let p = map.position(u);
        assert!(p.x.is_finite() && p.y.is_finite(), "node {u} at {p:?}");
        let neighbours = map.neighbours(u);
        assert!(neighbours.len() <= MAX_DEGREE, "node {u}: degree");
        for (i, (&v, &len)) in neighbours.iter().zip(map.neighbour_lengths(u)).enumerate() {
            assert!(v != u && usize::from(v) < n, "node {u}: neighbour {v}");
            assert!(!neighbours[..i].contains(&v), "node {u}: {v} twice");
            assert!(
                len.is_finite() && len >= MIN_EDGE_LENGTH_M,
                "edge {u}-{v}: {len} m"
            );
            assert_eq!(map.edge_length(v, u), Some(len), "edge {u}-{v}: one-sided");
        }
    }
    for u in 0..n as NodeId {
        for v in 0..n as NodeId {
            let d = map.distance(u, v);
            assert!(d.is_finite() && d >= 0.0, "distance {u}->{v}: {d}");
            let hop = map.next_hop(u, v);
            assert!(
                if u == v {
                    hop == u
                } else {
                    map.neighbours(u).contains(&hop)
                },
                "next hop {u}->{v}: {hop}"
            );
        }
    }
    assert!(map.diameter().is_finite(), "diameter {}", map.diameter());
}

// ------------------------------------------------------------- agent_config

/// Shipped maps up to this many nodes are loaded and the agent's parts built
/// ([`AgentConfig::setup_with_boot`]) for a configuration that passes its checks;
/// larger ones only get the checks (setup solves the fleet's tour, which
/// would make each run take milliseconds).
pub const CONFIG_SETUP_MAX_NODES: usize = 16;

/// `agent_config`: the agent's JSON configuration. Parses it, runs its field
/// checks ([`AgentConfig::check`], the fleet key's included) and the link
/// settings' (the Zenoh configuration is built, nothing is opened), and for
/// a small shipped map and a classic strategy builds the agent's parts
/// ([`AgentConfig::setup_with_boot`]: map, tour, strategy; no boot file is
/// read or written, no network). A configuration that passes its checks
/// must come back unchanged through JSON (the SIL run log stores
/// configurations so).
pub fn agent_config(data: &[u8]) -> Option<AgentConfig> {
    let config: AgentConfig = serde_json::from_slice(data).ok()?;
    let _ = firmware_agent::link::zenoh_config(&config.link);
    let kind = config.check().ok()?;
    let text = serde_json::to_string(&config).expect("a config serialises");
    let back: AgentConfig = serde_json::from_str(&text).expect("a written config parses");
    assert_eq!(back, config, "JSON round trip of {text}");
    let small_shipped = map::SHIPPED_MAPS.contains(&config.map.as_str())
        && map::shipped(&config.map).is_some_and(|m| m.node_count() <= CONFIG_SETUP_MAX_NODES);
    if small_shipped && kind != StrategyKind::Magec {
        let _ = config.setup_with_boot(1);
    }
    Some(config)
}

// --------------------------------------------------------------- model_load

/// The padded size every fuzzed model is planned for (small: tract's
/// planning, not the size, is what costs).
pub const MODEL_CAPACITY: Capacity = Capacity { nodes: 6, slots: 4 };

/// `model_load`: the ONNX actor loader ([`Model::from_bytes`]). A file that
/// loads must also run: one decision on a small observation, which must give
/// an error or probabilities, never a panic.
pub fn model_load(data: &[u8]) -> Result<[f32; MAX_DEGREE], PolicyError> {
    let model = Model::from_bytes(data, "fuzz.onnx", MODEL_CAPACITY)?;
    let mut policy = Policy::new(Arc::new(model), Selection::Greedy)?;
    let p = policy.probabilities(&observation())?;
    Ok(*p)
}

/// Three rows (a node, its neighbour, the ego agent on the first), the
/// edges between them both ways, one valid action.
fn observation() -> ObservationView<'static> {
    const NODES: usize = 3;
    static NODE_FEATURES_DATA: [f32; NODES * NODE_FEATURES] = [0.5; NODES * NODE_FEATURES];
    static SOURCE: [i64; 4] = [0, 1, 2, 0];
    static TARGET: [i64; 4] = [1, 0, 0, 2];
    static EDGE_FEATURES_DATA: [f32; 4 * EDGE_FEATURES] = [0.25; 4 * EDGE_FEATURES];
    static ROWS: [i64; MAX_DEGREE] = [1; MAX_DEGREE];
    static MASK: [bool; MAX_DEGREE] = {
        let mut m = [false; MAX_DEGREE];
        m[0] = true;
        m
    };
    ObservationView {
        nodes: NODES,
        node_features: &NODE_FEATURES_DATA,
        edge_source: &SOURCE,
        edge_target: &TARGET,
        edge_features: &EDGE_FEATURES_DATA,
        action_rows: &ROWS,
        action_mask: &MASK,
    }
}

// --------------------------------------------------------------- replay_log

/// `replay_log`: the SIL run-log reader ([`record::parse_log`]). A log it
/// reads must come back the same when written again the way the recorder
/// writes it (header, frames with their bytes in hex, events), and every
/// frame's key must read back from its own text.
pub fn replay_log(data: &[u8]) -> Option<Log> {
    let log = record::parse_log("fuzz.log", data).ok()?;
    let mut text = String::new();
    let mut line = |r: &Record| {
        text.push_str(&serde_json::to_string(r).expect("a record serialises"));
        text.push('\n');
    };
    line(&Record::Header(log.header.clone()));
    for f in &log.frames {
        let key = f.key.to_key_string();
        assert_eq!(Key::parse(&key), Some(f.key), "key {key}");
        line(&Record::Frame {
            wall_ns: f.wall_ns,
            sim_s: f.sim_s,
            key: key.to_string(),
            hex: hex(&f.bytes),
        });
    }
    for (wall_ns, sim_s, event, agent) in &log.events {
        line(&Record::Event {
            wall_ns: *wall_ns,
            sim_s: *sim_s,
            event: event.clone(),
            agent: *agent,
        });
    }
    let back = record::parse_log("rewritten.log", text.as_bytes())
        .unwrap_or_else(|e| panic!("the rewritten log does not read: {e}\n{text}"));
    assert_eq!(back.header, log.header);
    assert_eq!(back.frames, log.frames);
    assert_eq!(back.events, log.events);
    assert_eq!(back.foreign_frames, 0);
    Some(log)
}

// ---------------------------------------------------------- recording_read

/// `recording_read`: the MCAP recording reader ([`recording::parse`]) and
/// the run log taken from a recording ([`record::log_from_recording`]), as
/// `hil-sim replay` and `hil-sim snapshot` use them. Whatever the bytes, a
/// typed error or a recording; an error names the file and an offset
/// within it.
pub fn recording_read(data: &[u8]) -> Option<Log> {
    let rec = match recording::parse("fuzz.mcap", data) {
        Ok(rec) => rec,
        Err(e) => {
            let recording::RecordingError::Format { offset, .. } = &e else {
                panic!("reading memory is not I/O: {e}");
            };
            assert!(
                *offset as usize <= data.len(),
                "offset {offset} past the end: {e}"
            );
            assert!(e.to_string().starts_with("fuzz.mcap: "), "{e}");
            return None;
        }
    };
    let _ = hil_sim::view::snapshot::moment("fuzz.mcap", &rec, None);
    record::log_from_recording("fuzz.mcap", &rec).ok()
}

fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    bytes
        .iter()
        .flat_map(|b| [DIGITS[usize::from(b >> 4)], DIGITS[usize::from(b & 15)]])
        .map(char::from)
        .collect()
}

// ------------------------------------------------------------- proto_decode

/// The fleet key of the `proto_decode` target (any valid key would do).
pub const PROTO_KEY: [u8; 32] = *b"magec-fuzz proto_decode key 0001";

/// [`PROTO_KEY`], ready to use.
pub fn proto_key() -> &'static FleetKey {
    static KEY: OnceLock<FleetKey> = OnceLock::new();
    KEY.get_or_init(|| FleetKey::new(&PROTO_KEY).expect("a 32-byte key"))
}

/// `proto_decode`: the fleet protocol's decoder ([`proto::decode`]), twice
/// per input: on the raw bytes (a radio frame as received: nearly always a
/// bad tag), and on the input sealed with the key's correct tag
/// (`input ‖ tag(input)`), so that the postcard parser behind the tag sees
/// every input. A message either decode accepts must encode again, and the
/// frame written must decode to the same message. Returns the messages of
/// the raw and of the sealed input.
pub fn proto_decode(data: &[u8]) -> (Option<Message>, Option<Message>) {
    let key = proto_key();
    let raw = proto::decode(data, key).ok();
    let mut sealed = Vec::with_capacity(data.len() + proto::TAG_LEN);
    sealed.extend_from_slice(data);
    sealed.extend_from_slice(&key.tag(data));
    let authentic = proto::decode(&sealed, key).ok();
    for msg in raw.iter().chain(&authentic) {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let frame = proto::encode(msg, key, &mut buf)
            .unwrap_or_else(|e| panic!("{msg:?} decoded but does not encode: {e}"));
        let back = proto::decode(frame, key)
            .unwrap_or_else(|e| panic!("{msg:?} encoded does not decode: {e}"));
        assert_eq!(&back, msg, "round trip");
    }
    (raw, authentic)
}
