//! A real `firmware-agent` drives a Nav2 written with hiroz, an independent
//! pure-Rust rmw_zenoh, as on a robot: an rmw_zenohd-configured router
//! (hiroz's `RouterConfigBuilder`, rmw_zenoh's router settings) on
//! loopback, the Nav2 stand-in a peer session with rmw_zenoh's session
//! settings, and the agent's ROS session a peer that finds it through the
//! router and talks to it directly (peer to peer, as rmw_zenoh's nodes do).
//!
//! What must hold: goals go through hiroz's action server and succeed from
//! its results (none taken from the pose: the grace is longer than the
//! run), the pose comes from hiroz's TF with hiroz's own type hash, no
//! attachment, hash or payload is refused on either side, and hiroz's ROS
//! graph shows the agent's node with its TF subscription and its
//! `navigate_to_pose` client under the types a ROS tool would show.
//!
//! The agent is the one the project's workspace built
//! (`target/debug/firmware-agent` beside this test, or `MAGEC_AGENT_BIN`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hiroz::Builder;
use hiroz::config::RouterConfigBuilder;
use hiroz::context::ZContextBuilder;
use hiroz::entity::EndpointKind;
use hiroz_nav2::{Nav2, msgs};
use serde_json::Value;
use zenoh::Wait;

const NAMESPACE: &str = "/robot0";
const FLEET: u32 = 7;

/// The fixtures of the agent's own wire tests, generated with rosbags.
fn fixture_hashes() -> msgs::Hashes {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../firmware_agent/tests/fixtures/ros2_jazzy.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let doc: Value = serde_json::from_str(&text).expect("fixtures are JSON");
    doc["type_hashes"]
        .as_object()
        .expect("type_hashes")
        .iter()
        .map(|(k, v)| (k.clone(), v.as_str().expect("a RIHS01 string").to_owned()))
        .collect()
}

/// hiroz derives a message's RIHS01 hash from its declaration; for the
/// messages the stand-in publishes or nests, those must be the hashes
/// rosbags gave (and the agent pins): three computations, one answer.
#[test]
fn hiroz_derives_the_hashes_the_agent_pins() {
    let hashes = fixture_hashes();
    let derived = [
        (
            "tf2_msgs/msg/TFMessage",
            <msgs::TfMessage as hiroz::MessageTypeInfo>::type_hash(),
        ),
        (
            "geometry_msgs/msg/PoseStamped",
            <msgs::PoseStamped as hiroz::MessageTypeInfo>::type_hash(),
        ),
    ];
    for (ros, hash) in derived {
        assert_eq!(hash.to_rihs_string(), hashes[ros], "{ros}");
    }
}

/// The agent the project's workspace built: `MAGEC_AGENT_BIN` (as
/// `.ci/run` gives it), else `firmware-agent` beside this test (one
/// `CARGO_TARGET_DIR` for both workspaces), else in the project's
/// `target/debug`.
fn agent_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("MAGEC_AGENT_BIN") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test>-<hash>
    let beside = exe
        .parent()
        .and_then(Path::parent)
        .map(|d| d.join("firmware-agent"));
    let project = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/debug/firmware-agent");
    beside
        .into_iter()
        .chain([project])
        .find(|p| p.is_file())
        .expect(
            "no firmware-agent beside this test nor in the project's target/debug: build it \
             first (`cargo build -p firmware_agent` in the project's workspace) or set \
             MAGEC_AGENT_BIN",
        )
}

/// Kills the agent when the test ends, however it ends.
struct Agent(Child);

impl Drop for Agent {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn ports() -> (u16, u16) {
    let base = 30_000 + (std::process::id() % 10_000) as u16 * 2;
    (base, base + 1)
}

#[test]
fn the_agent_drives_a_hiroz_nav2_through_an_rmw_zenoh_router() {
    msgs::set_action_hashes(fixture_hashes()).unwrap();
    let (router_port, fleet_port) = ports();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let _guard = rt.enter();

    let router_cfg = RouterConfigBuilder::new()
        .with_listen_endpoint(&format!("tcp/127.0.0.1:{router_port}"))
        .build()
        .expect("router config");
    let router = zenoh::open(router_cfg).wait().expect("router");
    let ctx = ZContextBuilder::default()
        .with_domain_id(0)
        .with_router_endpoint(format!("tcp/127.0.0.1:{router_port}"))
        .expect("session config")
        .with_listen_endpoints(["tcp/127.0.0.1:0"])
        .build()
        .expect("hiroz context");
    let nav2 = Nav2::start(&ctx, NAMESPACE, (0.0, 0.0)).expect("Nav2 stand-in");

    // The agent: a fleet of one on the example map, cyclic, its robot this
    // Nav2; results must come from Nav2 (a grace longer than the run).
    let dir = std::env::temp_dir().join(format!("magec-hiroz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = serde_json::json!({
        "fleet": FLEET, "agent": 0, "fleet_size": 1,
        "fleet_key": "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f",
        "boot_file": dir.join("boot"),
        "map": "example", "strategy": "cyclic", "clock": "system",
        "link": { "listen": [format!("tcp/127.0.0.1:{fleet_port}")], "connect": [], "lease_ms": 1000 },
        "robot": {
            "interface": "ros2",
            "namespace": NAMESPACE,
            "router": format!("tcp/127.0.0.1:{router_port}"),
            "result_grace_s": 600.0
        }
    });
    let config_path = dir.join("agent.json");
    std::fs::File::create(&config_path)
        .and_then(|mut f| f.write_all(config.to_string().as_bytes()))
        .unwrap();
    let log = std::fs::File::create(dir.join("agent.log")).unwrap();
    let _agent = Agent(
        Command::new(agent_bin())
            .arg("--config")
            .arg(&config_path)
            .args(["--log-format", "json"])
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("start firmware-agent"),
    );

    // The agent's telemetry, on the fleet's link.
    let telemetry: Arc<Mutex<Option<Value>>> = Arc::default();
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_owned()),
        (
            "connect/endpoints",
            format!("[\"tcp/127.0.0.1:{fleet_port}\"]"),
        ),
        ("listen/endpoints", "[]".to_owned()),
        ("scouting/multicast/enabled", "false".to_owned()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    let fleet = zenoh::open(c).wait().expect("fleet session");
    let t = Arc::clone(&telemetry);
    let _sub = fleet
        .declare_subscriber(format!("magec/{FLEET}/telemetry/0"))
        .callback(move |s| {
            if let Ok(doc) = serde_json::from_slice::<Value>(&s.payload().to_bytes()) {
                *t.lock().unwrap() = Some(doc);
            }
        })
        .wait()
        .expect("telemetry subscriber");

    // Until four goals have succeeded through Nav2's results.
    let started = Instant::now();
    let robot = loop {
        std::thread::sleep(Duration::from_millis(500));
        let doc = telemetry.lock().unwrap().clone();
        let robot = doc.as_ref().map(|d| d["robot"].clone());
        let done = robot
            .as_ref()
            .and_then(|r| r["goals_succeeded"].as_u64())
            .is_some_and(|n| n >= 4);
        if done {
            break robot.unwrap();
        }
        assert!(
            started.elapsed() < Duration::from_secs(90),
            "no four goals in 90 s: telemetry {doc:#?}, Nav2 {:?}, agent log {}",
            nav2.counters(),
            std::fs::read_to_string(dir.join("agent.log")).unwrap_or_default()
        );
    };
    eprintln!("agent's robot telemetry: {robot:#}");
    eprintln!("Nav2: {:?}", nav2.counters());

    assert_eq!(robot["dialect"], "rmw_zenoh", "{robot:#}");
    assert_eq!(robot["pose_source"], "tf", "{robot:#}");
    assert_eq!(robot["server_up"], true, "{robot:#}");
    for clean in [
        "type_hash_mismatch",
        "missing_attachment",
        "bad_attachment",
        "malformed",
        "oversized",
        "wrong_frame",
        "query_errors",
        "no_response",
        "results_late",
        "results_lost",
        "results_from_status",
        "succeeded_far",
        "goals_rejected",
        "goals_aborted",
    ] {
        assert_eq!(robot[clean], 0, "{clean}: {robot:#}");
    }
    let n = nav2.counters();
    assert!(n.goals_succeeded >= 4, "{n:?}");
    assert!(n.tf_published > 0, "{n:?}");

    // hiroz's ROS graph, built from the liveliness tokens: what `ros2 node
    // list`, `ros2 topic info` and `ros2 action info` would show.
    let graph = nav2_graph(&ctx);
    let nodes = graph.get_node_names();
    assert!(
        nodes.contains(&("magec_agent".to_owned(), NAMESPACE.to_owned())),
        "the agent's node is not in the graph: {nodes:?}"
    );
    // The agent's subscriptions, each with the type and hash its token
    // carries, as hiroz decodes them; the TF one must be what hiroz's own
    // publisher declared (hiroz derives that hash from the message
    // definitions, the agent pins it).
    let me = (NAMESPACE.to_owned(), "magec_agent".to_owned());
    let subs: Vec<(String, String, String)> = graph
        .get_entities_by_node(EndpointKind::Subscription, me.clone())
        .into_iter()
        .map(|e| {
            let t = e.type_info.expect("a type in the token");
            (e.topic, t.name, t.hash.to_rihs_string())
        })
        .collect();
    eprintln!("the agent's subscriptions: {subs:#?}");
    let tf_hash = <msgs::TfMessage as hiroz::MessageTypeInfo>::type_hash().to_rihs_string();
    assert!(
        subs.contains(&(
            "/robot0/tf".to_owned(),
            "tf2_msgs::msg::dds_::TFMessage_".to_owned(),
            tf_hash
        )),
        "{subs:#?}"
    );
    let hashes = fixture_hashes();
    for (topic, dds, ros) in [
        (
            "/robot0/navigate_to_pose/_action/status",
            "action_msgs::msg::dds_::GoalStatusArray_",
            "action_msgs/msg/GoalStatusArray",
        ),
        (
            "/robot0/navigate_to_pose/_action/feedback",
            "nav2_msgs::action::dds_::NavigateToPose_FeedbackMessage_",
            "nav2_msgs/action/NavigateToPose_FeedbackMessage",
        ),
    ] {
        let want = (topic.to_owned(), dds.to_owned(), hashes[ros].clone());
        assert!(subs.contains(&want), "{want:?} not in {subs:#?}");
    }
    // hiroz names an action by its feedback topic's type.
    let clients = graph.get_action_client_names_and_types_by_node(me);
    assert_eq!(
        clients,
        vec![(
            "/robot0/navigate_to_pose".to_owned(),
            "nav2_msgs::action::dds_::NavigateToPose_FeedbackMessage_".to_owned()
        )],
        "the agent's action clients"
    );

    drop(nav2);
    let _ = fleet.close().wait();
    let _ = router.close().wait();
    std::fs::remove_dir_all(&dir).ok();
}

/// The graph as hiroz's Nav2 node sees it.
fn nav2_graph(ctx: &hiroz::context::ZContext) -> std::sync::Arc<hiroz::graph::Graph> {
    let node = ctx
        .create_node("graph_probe")
        .with_namespace(NAMESPACE)
        .build()
        .expect("probe node");
    // Give the probe's liveliness subscriber time to hear every token.
    std::thread::sleep(Duration::from_secs(1));
    std::sync::Arc::clone(node.graph())
}
