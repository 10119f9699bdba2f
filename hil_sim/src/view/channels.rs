//! The fleet view as Foxglove channels, on one [`foxglove::Context`]: every
//! sink on it (an MCAP file, the live WebSocket server, or both at once in
//! `hil-sim sil --monitor`) receives exactly the same messages, so a
//! recording shows what the live view showed.
//!
//! Owns the channel list (topics, schemas, encodings) and the drawing of the
//! scene; what the fleet is doing comes from [`super::state`] and
//! [`super::frames`]. Every log call carries its log time explicitly (wall
//! nanoseconds for live fleets, simulated nanoseconds for the fast world):
//! nothing here reads a clock.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use firmware_agent::map::Map;
use foxglove::messages::{
    ArrowPrimitive, Color, LinePrimitive, Log, Point3, Pose, Quaternion, SceneEntity, SceneUpdate,
    SpherePrimitive, TextPrimitive, Timestamp, Vector3, line_primitive, log,
};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};
use proto::keys::Key;
use proto::{AgentId, FleetKey};
use serde::Serialize;

use super::frames::{FleetEvent, FrameReader, Level, Refusals};
use super::scale::IdlenessScale;
use super::state::{FleetView, RobotView};

/// Topics of the decoded channels.
pub const SCENE_TOPIC: &str = "/scene";
pub const IDLENESS_TOPIC: &str = "/idleness";
pub const ROBOTS_TOPIC: &str = "/robots";
pub const EVENTS_TOPIC: &str = "/events";
/// `/telemetry/<id>`: each agent's telemetry document as it is (unsigned
/// JSON: shown, never used for the scene).
pub const TELEMETRY_PREFIX: &str = "/telemetry/";
/// The harness's own events (spawn, kill, freeze, liveliness) and its
/// simulated clock, one message per step (recordings only).
pub const HARNESS_EVENTS_TOPIC: &str = "/harness/events";
pub const HARNESS_CLOCK_TOPIC: &str = "/harness/clock";
/// The message encoding of the raw fleet frames (topic: the Zenoh key, e.g.
/// `magec/3/agent/1/visit`; payload: the frame's bytes as published).
pub const FRAME_ENCODING: &str = "magec-frame";
/// The map frame every scene entity is drawn in.
pub const MAP_FRAME: &str = "map";

const IDLENESS_SCHEMA: &str = r#"{"title":"magec.Idleness","type":"object","properties":{
"time_s":{"type":"number","description":"fleet time, s"},
"average_s":{"type":"number","description":"mean idleness over the nodes, s"},
"worst_s":{"type":"number","description":"largest idleness, s"},
"worst_node":{"type":"integer"},
"nodes":{"type":"array","items":{"type":"number"},"description":"idleness by node id, s"}}}"#;
const ROBOTS_SCHEMA: &str = r#"{"title":"magec.Robots","type":"object","properties":{
"time_s":{"type":"number"},
"robots":{"type":"array","items":{"type":"object","properties":{
"id":{"type":"integer"},"x_m":{"type":["number","null"]},"y_m":{"type":["number","null"]},
"heading_rad":{"type":"number"},"goal":{"type":["integer","null"]},
"goal_x_m":{"type":["number","null"]},"goal_y_m":{"type":["number","null"]},
"lost":{"type":"boolean"},"boot":{"type":"integer"}}}}}}"#;
const HARNESS_EVENT_SCHEMA: &str = r#"{"title":"magec.HarnessEvent","type":"object","properties":{
"sim_s":{"type":"number"},"event":{"type":"string"},"agent":{"type":["integer","null"]}}}"#;
const HARNESS_CLOCK_SCHEMA: &str =
    r#"{"title":"magec.HarnessClock","type":"object","properties":{"sim_s":{"type":"number"}}}"#;

/// A harness event as recorded on [`HARNESS_EVENTS_TOPIC`].
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct HarnessEvent {
    pub sim_s: f64,
    pub event: String,
    pub agent: Option<AgentId>,
}

/// The fleet view and the channels it is published on.
pub struct Viewer {
    ctx: Arc<Context>,
    inner: Mutex<Inner>,
    scene: Channel<SceneUpdate>,
    events: Channel<Log>,
    idleness: Arc<RawChannel>,
    robots: Arc<RawChannel>,
    harness_events: Arc<RawChannel>,
    harness_clock: Arc<RawChannel>,
    scale: IdlenessScale,
}

struct Inner {
    view: FleetView,
    reader: FrameReader,
    /// Raw frame channels by key, telemetry channels by agent (created on
    /// first use: any fleet size).
    frames: HashMap<String, Arc<RawChannel>>,
    telemetry: HashMap<AgentId, Arc<RawChannel>>,
    pending: Vec<FleetEvent>,
    cadence: Cadence,
}

fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    schema: Option<(&str, &'static str)>,
) -> Arc<RawChannel> {
    let b = ctx.channel_builder(topic).message_encoding("json");
    let b = match schema {
        Some((name, text)) => b.schema(Schema::new(name, "jsonschema", text.as_bytes())),
        None => b,
    };
    // Only a topic already taken by another schema fails, and these are
    // this module's own, distinct topics.
    b.build_raw()
        .unwrap_or_else(|e| unreachable!("channel {topic}: {e}"))
}

fn at(log_ns: u64) -> PartialMetadata {
    PartialMetadata::with_log_time(log_ns)
}

fn stamp(log_ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new(
        (log_ns / 1_000_000_000) as u32,
        (log_ns % 1_000_000_000) as u32,
    ))
}

impl Viewer {
    /// A view of `view`'s fleet on a new context; frames verified with `key`.
    pub fn new(
        view: FleetView,
        fleet: proto::FleetId,
        key: FleetKey,
        scale: IdlenessScale,
    ) -> Viewer {
        let ctx = Context::new();
        let reader = FrameReader::new(fleet, key, view.robots().len());
        Viewer {
            scene: ctx.channel_builder(SCENE_TOPIC).build::<SceneUpdate>(),
            events: ctx.channel_builder(EVENTS_TOPIC).build::<Log>(),
            idleness: json_channel(
                &ctx,
                IDLENESS_TOPIC,
                Some(("magec.Idleness", IDLENESS_SCHEMA)),
            ),
            robots: json_channel(&ctx, ROBOTS_TOPIC, Some(("magec.Robots", ROBOTS_SCHEMA))),
            harness_events: json_channel(
                &ctx,
                HARNESS_EVENTS_TOPIC,
                Some(("magec.HarnessEvent", HARNESS_EVENT_SCHEMA)),
            ),
            harness_clock: json_channel(
                &ctx,
                HARNESS_CLOCK_TOPIC,
                Some(("magec.HarnessClock", HARNESS_CLOCK_SCHEMA)),
            ),
            inner: Mutex::new(Inner {
                view,
                reader,
                frames: HashMap::new(),
                telemetry: HashMap::new(),
                pending: Vec::new(),
                cadence: Cadence::default(),
            }),
            ctx,
            scale,
        }
    }

    /// The context the sinks attach to.
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panic elsewhere while holding the lock leaves plain data behind.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Frames refused so far.
    pub fn refusals(&self) -> Refusals {
        self.lock().reader.refusals()
    }

    /// One frame seen on the fleet's keys at `log_ns`: recorded on its raw
    /// channel (recordings), telemetry shown as it is, and applied.
    pub fn frame(&self, key_text: &str, bytes: &[u8], log_ns: u64) {
        let mut guard = self.lock();
        let inner = &mut *guard;
        if key_text.starts_with("magec/") {
            let ch = inner.frames.entry(key_text.to_string()).or_insert_with(|| {
                let b = self
                    .ctx
                    .channel_builder(key_text)
                    .message_encoding(FRAME_ENCODING);
                b.build_raw()
                    .unwrap_or_else(|e| unreachable!("channel {key_text}: {e}"))
            });
            ch.log_with_meta(bytes, at(log_ns));
        }
        let key = Key::parse(key_text);
        if let Some(Key::Telemetry { id, .. }) = key {
            let ch = inner.telemetry.entry(id).or_insert_with(|| {
                json_channel(&self.ctx, &format!("{TELEMETRY_PREFIX}{id}"), None)
            });
            ch.log_with_meta(bytes, at(log_ns));
        }
        if let Some(key) = key {
            inner
                .reader
                .frame(&mut inner.view, key, key_text, bytes, &mut inner.pending);
        }
        self.flush_events(inner, log_ns);
    }

    /// Agent `id`'s liveliness token came (`up`) or went.
    pub fn token(&self, id: AgentId, up: bool, log_ns: u64) {
        let mut guard = self.lock();
        let inner = &mut *guard;
        inner
            .reader
            .token(&mut inner.view, id, up, &mut inner.pending);
        self.flush_events(inner, log_ns);
    }

    /// Changes the view directly (the fast world, which has no frames).
    pub fn update(&self, f: impl FnOnce(&mut FleetView)) {
        f(&mut self.lock().view);
    }

    /// A fleet event from outside the frames (the fast world's attrition).
    pub fn event(&self, ev: FleetEvent, log_ns: u64) {
        let mut guard = self.lock();
        guard.pending.push(ev);
        self.flush_events(&mut guard, log_ns);
    }

    /// A harness event (recordings; the replay reads them back).
    pub fn harness_event(&self, ev: &HarnessEvent, log_ns: u64) {
        if let Ok(text) = serde_json::to_vec(ev) {
            self.harness_events.log_with_meta(&text, at(log_ns));
        }
    }

    /// The harness's simulated clock at `log_ns`.
    pub fn harness_clock(&self, sim_s: f64, log_ns: u64) {
        let text = format!("{{\"sim_s\":{sim_s}}}");
        self.harness_clock
            .log_with_meta(text.as_bytes(), at(log_ns));
    }

    fn flush_events(&self, inner: &mut Inner, log_ns: u64) {
        for e in inner.pending.drain(..) {
            self.events.log_with_meta(
                &Log {
                    timestamp: stamp(log_ns),
                    level: match e.level {
                        Level::Info => log::Level::Info,
                        Level::Warning => log::Level::Warning,
                        Level::Error => log::Level::Error,
                    } as i32,
                    message: format!("[t={:.1} s] {}", e.time_s, e.text),
                    name: e.source,
                    file: String::new(),
                    line: 0,
                },
                at(log_ns),
            );
        }
    }

    /// Publishes the scene, the idleness and the robots as they are now.
    pub fn publish(&self, log_ns: u64) {
        let mut inner = self.lock();
        let now = inner.view.now_s();
        let parts = inner.cadence.next(now);
        let idle = inner.view.idleness_doc();
        let robots = inner.view.robots_doc();
        let scene = scene(&inner.view, &idle.nodes, &self.scale, log_ns, parts);
        drop(inner);
        self.scene.log_with_meta(&scene, at(log_ns));
        if let Ok(text) = serde_json::to_vec(&idle) {
            self.idleness.log_with_meta(&text, at(log_ns));
        }
        if let Ok(text) = serde_json::to_vec(&robots) {
            self.robots.log_with_meta(&text, at(log_ns));
        }
    }
}

fn colour((r, g, b): (f64, f64, f64), a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

fn position(x: f64, y: f64, z: f64) -> Option<Pose> {
    Some(Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    })
}

fn entity(id: &str, log_ns: u64) -> SceneEntity {
    SceneEntity {
        timestamp: stamp(log_ns),
        frame_id: MAP_FRAME.into(),
        id: id.into(),
        ..SceneEntity::default()
    }
}

/// Grey for lost robots; one hue per live robot.
const LOST: (f64, f64, f64) = (0.55, 0.55, 0.55);

fn robot_colour(id: AgentId) -> (f64, f64, f64) {
    const HUES: [(f64, f64, f64); 6] = [
        (0.12, 0.47, 0.71),
        (0.58, 0.40, 0.74),
        (0.09, 0.75, 0.81),
        (0.89, 0.47, 0.76),
        (0.17, 0.63, 0.17),
        (0.55, 0.34, 0.29),
    ];
    HUES[usize::from(id) % HUES.len()]
}

/// Which parts of the scene an update carries. Scene entities persist in
/// Foxglove until replaced (no lifetime is set), so the graph and legend,
/// which never change, go out every [`GRAPH_PERIOD_S`] (for viewers that
/// join late or seek), the nodes every [`NODES_PERIOD_S`] (their idleness
/// text is in whole seconds) and the robots in every update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Parts {
    graph: bool,
    nodes: bool,
}

/// When the graph and the nodes last went out (fleet seconds).
#[derive(Clone, Copy, Debug, Default)]
struct Cadence {
    graph_s: Option<f64>,
    nodes_s: Option<f64>,
}

impl Cadence {
    /// The parts due at fleet time `now` (all of them at the first update,
    /// and again if time went back: a new run on the same fleet).
    fn next(&mut self, now: f64) -> Parts {
        let due = |last: &mut Option<f64>, period: f64| {
            let d = last.is_none_or(|t| now - t >= period - 1e-9 || now < t);
            if d {
                *last = Some(now);
            }
            d
        };
        Parts {
            graph: due(&mut self.graph_s, GRAPH_PERIOD_S),
            nodes: due(&mut self.nodes_s, NODES_PERIOD_S),
        }
    }
}

/// Fleet seconds between updates carrying the graph and legend.
pub const GRAPH_PERIOD_S: f64 = 5.0;
/// Fleet seconds between updates carrying the nodes.
pub const NODES_PERIOD_S: f64 = 1.0;

/// The scene: the graph's edges, its nodes coloured by idleness with their
/// id and idleness as text, a legend, and the robots as arrows with their
/// ids and a line to their goals (the parts `parts` asks for). Sizes scale
/// with the map's spacing, so any map draws legibly.
fn scene(
    view: &FleetView,
    idleness: &[f64],
    scale: &IdlenessScale,
    log_ns: u64,
    parts: Parts,
) -> SceneUpdate {
    let map = view.map();
    let spacing = f64::from(map.total_edge_length()) / map.edge_count().max(1) as f64;
    let node_d = (spacing * 0.18).clamp(0.2, 5.0);
    let mut update = SceneUpdate::default();
    if parts.graph {
        update
            .entities
            .extend(graph_entities(map, scale, node_d, log_ns));
    }
    if parts.nodes {
        update
            .entities
            .push(node_entity(map, idleness, scale, node_d, log_ns));
    }
    for r in view.robots() {
        if let (Some(x), Some(y)) = (r.x_m, r.y_m) {
            update.entities.push(robot_entity(r, x, y, node_d, log_ns));
        }
    }
    update
}

/// The graph's edges (each once) and the idleness legend above the map.
fn graph_entities(map: &Map, scale: &IdlenessScale, node_d: f64, log_ns: u64) -> [SceneEntity; 2] {
    let pos = map.positions();
    let font = node_d * 0.9;
    let mut graph = entity("graph", log_ns);
    let mut points = Vec::new();
    for u in 0..map.node_count() {
        for &v in map.neighbours(u as proto::NodeId) {
            if usize::from(v) > u {
                for q in [pos[u], pos[usize::from(v)]] {
                    points.push(Point3 {
                        x: f64::from(q.x),
                        y: f64::from(q.y),
                        z: 0.0,
                    });
                }
            }
        }
    }
    graph.lines.push(LinePrimitive {
        r#type: line_primitive::Type::LineList as i32,
        pose: position(0.0, 0.0, 0.0),
        thickness: 2.0,
        scale_invariant: true,
        points,
        color: colour((0.6, 0.6, 0.6), 1.0),
        ..LinePrimitive::default()
    });
    let (lo_x, hi_y) = pos
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(x, y), q| {
            (x.min(f64::from(q.x)), y.max(f64::from(q.y)))
        });
    let mut legend = entity("legend", log_ns);
    legend.texts.push(TextPrimitive {
        pose: position(lo_x, hi_y + 3.0 * node_d, 0.0),
        billboard: true,
        font_size: font * 1.2,
        scale_invariant: false,
        color: colour((0.1, 0.1, 0.1), 1.0),
        text: scale.legend(),
    });
    [graph, legend]
}

/// Every node as a sphere coloured by its idleness, with its id and
/// idleness as text.
fn node_entity(
    map: &Map,
    idleness: &[f64],
    scale: &IdlenessScale,
    node_d: f64,
    log_ns: u64,
) -> SceneEntity {
    let pos = map.positions();
    let font = node_d * 0.9;
    let mut nodes = entity("nodes", log_ns);
    for (u, q) in pos.iter().enumerate() {
        let v = idleness.get(u).copied().unwrap_or(0.0);
        let (x, y) = (f64::from(q.x), f64::from(q.y));
        nodes.spheres.push(SpherePrimitive {
            pose: position(x, y, 0.0),
            size: Some(Vector3 {
                x: node_d,
                y: node_d,
                z: node_d,
            }),
            color: colour(scale.rgb(v), 1.0),
        });
        nodes.texts.push(TextPrimitive {
            pose: position(x, y, node_d),
            billboard: true,
            font_size: font,
            scale_invariant: false,
            color: colour((0.1, 0.1, 0.1), 1.0),
            text: format!("{u}: {v:.0} s"),
        });
    }
    nodes
}

/// Robot `r` at `(x, y)`: an arrow along its heading, its id, and a line to
/// its goal (grey and without a goal when lost).
fn robot_entity(r: &RobotView, x: f32, y: f32, node_d: f64, log_ns: u64) -> SceneEntity {
    let font = node_d * 0.9;
    let (x, y) = (f64::from(x), f64::from(y));
    let c = if r.lost { LOST } else { robot_colour(r.id) };
    let mut e = entity(&format!("robot-{}", r.id), log_ns);
    let half = f64::from(r.heading_rad) / 2.0;
    e.arrows.push(ArrowPrimitive {
        pose: Some(Pose {
            position: Some(Vector3 { x, y, z: node_d }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: half.sin(),
                w: half.cos(),
            }),
        }),
        shaft_length: node_d * 1.5,
        shaft_diameter: node_d * 0.35,
        head_length: node_d * 0.8,
        head_diameter: node_d * 0.8,
        color: colour(c, 1.0),
    });
    e.texts.push(TextPrimitive {
        pose: position(x, y, 2.5 * node_d),
        billboard: true,
        font_size: font * 1.1,
        scale_invariant: false,
        color: colour(c, 1.0),
        text: if r.lost {
            format!("robot {} (lost)", r.id)
        } else {
            format!("robot {}", r.id)
        },
    });
    if let (false, Some(gx), Some(gy)) = (r.lost, r.goal_x_m, r.goal_y_m) {
        e.lines.push(LinePrimitive {
            r#type: line_primitive::Type::LineStrip as i32,
            pose: position(0.0, 0.0, 0.0),
            thickness: 3.0,
            scale_invariant: true,
            points: vec![
                Point3 { x, y, z: node_d },
                Point3 {
                    x: f64::from(gx),
                    y: f64::from(gy),
                    z: node_d,
                },
            ],
            color: colour(c, 0.8),
            ..LinePrimitive::default()
        });
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_agent::map::{RandomGraphParams, random_graph};

    /// Any map and fleet size: every node a sphere with its text, every
    /// edge once, every robot with a pose an arrow, lost ones grey and
    /// without a goal line.
    #[test]
    fn the_scene_holds_every_node_edge_and_robot_of_a_large_map() {
        for (nodes, robots) in [(200, 8), (12, 2)] {
            let p = RandomGraphParams {
                nodes,
                ..RandomGraphParams::default()
            };
            let map = random_graph(&p, 7).unwrap();
            let edges: usize = (0..nodes)
                .map(|u| map.degree(u as proto::NodeId))
                .sum::<usize>()
                / 2;
            let mut view = FleetView::new(map.clone(), robots);
            for i in 0..robots {
                let q = map.position((i * 3) as proto::NodeId);
                view.pose(i as AgentId, q.x, q.y, 0.5, 25.0).unwrap();
                view.goal(i as AgentId, (i * 3 + 1) as proto::NodeId)
                    .unwrap();
            }
            view.set_lost(1, true);
            view.advance(30.0);
            let idle = view.idleness_doc();
            let all = Parts {
                graph: true,
                nodes: true,
            };
            let s = scene(&view, &idle.nodes, &IdlenessScale::default(), 5, all);
            let by_id: HashMap<&str, &SceneEntity> =
                s.entities.iter().map(|e| (e.id.as_str(), e)).collect();
            assert_eq!(by_id["nodes"].spheres.len(), nodes);
            assert_eq!(by_id["nodes"].texts.len(), nodes);
            assert_eq!(by_id["graph"].lines[0].points.len(), 2 * edges);
            assert!(s.entities.iter().all(|e| e.frame_id == MAP_FRAME));
            for i in 0..robots {
                let e = by_id[format!("robot-{i}").as_str()];
                assert_eq!(e.arrows.len(), 1);
                let c = e.arrows[0].color.as_ref().unwrap();
                let grey = (c.r, c.g, c.b) == LOST;
                assert_eq!(grey, i == 1, "robot {i}");
                assert_eq!(
                    e.lines.len(),
                    usize::from(i != 1),
                    "robot {i}: a goal line unless lost"
                );
            }
            // A node visited 5 s ago is less red than one never visited.
            let c = |u: usize| by_id["nodes"].spheres[u].color.unwrap();
            assert!(c(0).r < c(1).r, "{:?} {:?}", c(0), c(1));
        }
    }

    #[test]
    fn the_graph_goes_out_every_5_s_the_nodes_every_second() {
        let mut c = Cadence::default();
        let parts: Vec<Parts> = (0..=60).map(|k| c.next(f64::from(k) * 0.1)).collect();
        let at = |f: fn(&Parts) -> bool| -> Vec<usize> {
            (0..parts.len()).filter(|&k| f(&parts[k])).collect()
        };
        assert_eq!(at(|p| p.graph), [0, 50]);
        assert_eq!(at(|p| p.nodes), [0, 10, 20, 30, 40, 50, 60]);
        // A new run: time back to 0, everything again.
        assert_eq!(
            c.next(0.0),
            Parts {
                graph: true,
                nodes: true
            }
        );
    }

    /// One log call per channel reaches an MCAP sink with the given time.
    #[test]
    fn publications_reach_a_sink_with_their_log_times() {
        let p = RandomGraphParams {
            nodes: 10,
            ..RandomGraphParams::default()
        };
        let map = random_graph(&p, 1).unwrap();
        let key = FleetKey::new(&[1; 32]).unwrap();
        let v = Viewer::new(FleetView::new(map, 2), 1, key, IdlenessScale::default());
        let dir = std::env::temp_dir().join(format!("magec-view-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let mcap = super::super::sinks::record(v.context(), &path).unwrap();
        v.publish(7_000);
        v.harness_clock(0.5, 7_001);
        v.event(
            FleetEvent {
                time_s: 0.5,
                level: Level::Warning,
                source: "x".into(),
                text: "agent 1 lost".into(),
            },
            7_002,
        );
        super::super::sinks::close(mcap, &path).unwrap();
        let rec = super::super::recording::read(&path).unwrap();
        let times: Vec<(&str, u64)> = rec
            .messages
            .iter()
            .map(|m| (m.topic.as_str(), m.log_time_ns))
            .collect();
        assert_eq!(
            times,
            [
                (SCENE_TOPIC, 7_000),
                (IDLENESS_TOPIC, 7_000),
                (ROBOTS_TOPIC, 7_000),
                (HARNESS_CLOCK_TOPIC, 7_001),
                (EVENTS_TOPIC, 7_002)
            ]
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
