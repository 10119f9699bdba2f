//! The `ros2` robot interface's configuration and session: the
//! configuration of `docs/ros2.md` parses and checks as written, bad values
//! are refused with the field named, and an opened interface declares the
//! agent's node and entities in the robot's ROS graph (rmw_zenoh liveliness
//! tokens, read back from a Zenoh router on loopback as `ros2 node list`
//! would).

use std::time::Duration;

use firmware_agent::agent::RobotMode;
use firmware_agent::config::{AgentConfig, ConfigError};
use firmware_agent::robot::RobotSettings;
use firmware_agent::robot::ros2::{Ros2Robot, Ros2Settings, wire};
use zenoh::Wait;

const ROS2_MD: &str = include_str!("../../docs/ros2.md");

/// The JSON block after `marker` in docs/ros2.md.
fn documented(marker: &str) -> String {
    let at = ROS2_MD
        .find(marker)
        .unwrap_or_else(|| panic!("docs/ros2.md has no {marker}"));
    let rest = &ROS2_MD[at..];
    let start = rest
        .find("```json\n")
        .expect("a json block after the marker")
        + 8;
    let end = rest[start..].find("```").expect("the block's end");
    rest[start..start + end].to_owned()
}

#[test]
fn the_documented_configuration_parses_and_checks() {
    let text = documented("<!-- ros2_config.rs: agent-config -->");
    let c: AgentConfig = serde_json::from_str(&text).unwrap();
    c.check().unwrap();
    let RobotSettings::Ros2(r) = &c.robot else {
        panic!("not a ros2 interface: {:?}", c.robot)
    };
    // Every documented value is the default but the namespace.
    let defaults = Ros2Settings {
        namespace: "/robot1".to_owned(),
        ..Ros2Settings::default()
    };
    assert_eq!(r, &defaults);
    assert_eq!(c.robot.mode(), RobotMode::ROS2);
    // And the default interface is still this project's keys.
    let mut doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    doc.as_object_mut().unwrap().remove("robot");
    let plain: AgentConfig = serde_json::from_value(doc).unwrap();
    assert_eq!(plain.robot, RobotSettings::Magec {});
    assert_eq!(plain.robot.mode(), RobotMode::MAGEC);
}

#[test]
fn sense_frames_replace_onboard_perception_when_asked() {
    let mut doc: serde_json::Value =
        serde_json::from_str(&documented("<!-- ros2_config.rs: agent-config -->")).unwrap();
    doc["robot"]["sensing"] = "frames".into();
    let c: AgentConfig = serde_json::from_value(doc).unwrap();
    c.check().unwrap();
    assert_eq!(
        c.robot.mode(),
        RobotMode {
            onboard_perception: false,
            ..RobotMode::ROS2
        }
    );
}

#[test]
fn bad_robot_settings_name_the_field() {
    let base = documented("<!-- ros2_config.rs: agent-config -->");
    let cases = [
        ("namespace", r#""robot1""#, "robot.namespace"),
        ("namespace", r#""/robot 1""#, "robot.namespace"),
        ("namespace", r#""/robot1/""#, "robot.namespace"),
        ("domain_id", "300", "robot.domain_id"),
        ("router", r#""localhost:7447""#, "robot.router"),
        ("router", r#""quic/localhost:7447""#, "robot.router"),
        ("tf_topic", r#""tf//x""#, "robot.tf_topic"),
        ("action", r#""2nav""#, "robot.action"),
        ("node_name", r#""a/b""#, "robot.node_name"),
        ("service_timeout_s", "0", "robot.service_timeout_s"),
        ("result_grace_s", "-1", "robot.result_grace_s"),
        ("pose_timeout_s", "-0.5", "robot.pose_timeout_s"),
        ("retry_delay_s", "-1", "robot.retry_delay_s"),
        ("amcl_pose_topic", r#""amcl pose""#, "robot.amcl_pose_topic"),
        ("goal_retries", "1000", "robot.goal_retries"),
        (
            "frames",
            r#"{"map": "map", "odom": "map", "base": "base_link"}"#,
            "robot.frames",
        ),
        (
            "frames",
            r#"{"map": "map", "odom": "odom", "base": "map"}"#,
            "robot.frames",
        ),
        (
            "frames",
            r#"{"map": "", "odom": "odom", "base": "base_link"}"#,
            "robot.frames.map",
        ),
        (
            "frames",
            r#"{"map": "map", "odom": "od om", "base": "base_link"}"#,
            "robot.frames.odom",
        ),
    ];
    for (key, value, name) in cases {
        let mut doc: serde_json::Value = serde_json::from_str(&base).unwrap();
        doc["robot"][key] = serde_json::from_str(value).unwrap();
        let c: AgentConfig = serde_json::from_value(doc).unwrap();
        match c.check() {
            Err(ConfigError::Field { field, problem }) => {
                assert_eq!(field, name, "{key} = {value}: {problem}");
                eprintln!("{field}: {problem}");
            }
            other => panic!("{key} = {value}: {other:?}"),
        }
    }
    // A behaviour tree path past 1024 bytes.
    let mut doc: serde_json::Value = serde_json::from_str(&base).unwrap();
    doc["robot"]["behavior_tree"] = "x".repeat(1025).into();
    let c: AgentConfig = serde_json::from_value(doc).unwrap();
    assert!(
        matches!(
            c.check(),
            Err(ConfigError::Field {
                field: "robot.behavior_tree",
                ..
            })
        ),
        "{:?}",
        c.check()
    );
    // Not finite (JSON has no infinity: only a program can build it).
    let mut c: AgentConfig = serde_json::from_str(&base).unwrap();
    if let RobotSettings::Ros2(r) = &mut c.robot {
        r.pose_timeout_s = f64::INFINITY;
    }
    match c.check() {
        Err(ConfigError::Field { field, .. }) => assert_eq!(field, "robot.pose_timeout_s"),
        other => panic!("infinite pose_timeout_s: {other:?}"),
    }
    // Unknown fields and interfaces are refused by the parser, naming them.
    for (bad, word) in [
        (r#"{"interface": "ros2", "namespcae": "/r"}"#, "namespcae"),
        (r#"{"interface": "ros3"}"#, "ros3"),
        (r#"{"interface": "ros2", "dialect": "dds"}"#, "dds"),
        (r#"{"interface": "ros2", "sensing": "camera"}"#, "camera"),
        (r#"{"interface": "magec", "namespace": "/r"}"#, "namespace"),
    ] {
        let mut doc: serde_json::Value = serde_json::from_str(&base).unwrap();
        doc["robot"] = serde_json::from_str(bad).unwrap();
        let e = serde_json::from_value::<AgentConfig>(doc)
            .unwrap_err()
            .to_string();
        assert!(e.contains(word), "{bad}: {e}");
    }
}

#[test]
fn an_opened_interface_shows_the_agent_in_the_robots_ros_graph() {
    // The robot's router, on loopback.
    let port = 27_000 + (std::process::id() % 2000) as u16;
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"router\"").unwrap();
    c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    let router = zenoh::open(c).wait().unwrap();

    let settings = Ros2Settings {
        namespace: "/robot1".to_owned(),
        router: format!("tcp/127.0.0.1:{port}"),
        ..Ros2Settings::default()
    };
    let robot = Ros2Robot::open(&settings, 0, 0.5, std::thread::current()).unwrap();
    let ours = robot.token_keys().to_vec();
    assert_eq!(ours.len(), 8, "{ours:#?}");
    let zid = ours[0].split('/').nth(2).unwrap().to_owned();
    assert_eq!(
        ours[0],
        format!("@ros2_lv/0/{zid}/0/0/NN/%/%robot1/magec_agent")
    );
    let send_goal = format!(
        "@ros2_lv/0/{zid}/0/5/SC/%/%robot1/magec_agent/%robot1%navigate_to_pose%_action%send_goal/\
         nav2_msgs::action::dds_::NavigateToPose_SendGoal_/{}/::,10:,:,:,,",
        wire::NAV_SEND_GOAL.jazzy_hash
    );
    assert!(ours.contains(&send_goal), "{ours:#?}");
    let tf = format!(
        "@ros2_lv/0/{zid}/0/1/MS/%/%robot1/magec_agent/%robot1%tf/tf2_msgs::msg::dds_::TFMessage_/{}/::,100:,:,:,,",
        wire::TF_MESSAGE.jazzy_hash
    );
    assert!(ours.contains(&tf), "{ours:#?}");

    // What the robot's graph sees: every token, once the session is up.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let seen = loop {
        let replies = router
            .liveliness()
            .get("@ros2_lv/0/**")
            .timeout(Duration::from_secs(2))
            .wait()
            .unwrap();
        let mut seen: Vec<String> = Vec::new();
        while let Ok(r) = replies.recv() {
            if let Ok(s) = r.result() {
                seen.push(s.key_expr().as_str().to_owned());
            }
        }
        if seen.len() >= ours.len() || std::time::Instant::now() > deadline {
            break seen;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let mut a = seen.clone();
    a.sort();
    let mut b = ours.clone();
    b.sort();
    assert_eq!(a, b);
    drop(robot);
    let _ = router.close().wait();
}
