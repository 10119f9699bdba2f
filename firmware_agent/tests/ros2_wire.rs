//! The ROS 2 bridge's wire format against independent computations
//! (`firmware_agent/tests/fixtures/ros2_jazzy.json`, made by
//! `scripts/ros2/fixtures.sh` with rosbags and xxhash, never with this
//! crate): CDR bytes of every message the bridge writes or reads, the
//! RIHS01 type hashes pinned for Jazzy, GIDs and attachments; and key
//! expressions and liveliness tokens against the examples of rmw_zenoh's
//! `docs/design.md`.

use firmware_agent::robot::ros2::msgs::{self, GoalStatus, Quat, Stamped, Time};
use firmware_agent::robot::ros2::wire::{
    self, Attachment, Dialect, Distro, EntityKind, Qos, RosType,
};
use serde_json::Value;

fn fixtures() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/ros2_jazzy.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

const UID: [u8; 16] = [
    0x10, 0x11, 0x12, 0x13, 0x14, 0x15, 0x16, 0x17, 0x18, 0x19, 0x1a, 0x1b, 0x1c, 0x1d, 0x1e, 0x1f,
];
const UID2: [u8; 16] = [
    0xa0, 0xa1, 0xa2, 0xa3, 0xa4, 0xa5, 0xa6, 0xa7, 0xa8, 0xa9, 0xaa, 0xab, 0xac, 0xad, 0xae, 0xaf,
];
const STAMP: Time = Time {
    sec: 1_700_000_123,
    nanosec: 456_789_000,
};

fn q(z: f64, w: f64) -> Quat {
    Quat {
        x: 0.0,
        y: 0.0,
        z,
        w,
    }
}

fn pose<'a>(frame: &'a str, x: f64, y: f64, o: Quat) -> Stamped<'a> {
    Stamped {
        stamp: STAMP,
        frame_id: frame,
        child: "",
        x,
        y,
        z: 0.0,
        q: o,
    }
}

fn tf<'a>(parent: &'a str, child: &'a str, x: f64, y: f64, o: Quat) -> Stamped<'a> {
    Stamped {
        child,
        ..pose(parent, x, y, o)
    }
}

/// The samples of scripts/ros2/oracle.py (`SAMPLES`), written by this
/// crate: the action's messages, then the topics'.
fn samples() -> Vec<(&'static str, Vec<u8>)> {
    let mut out = action_samples();
    out.extend(topic_samples());
    out
}

fn action_samples() -> Vec<(&'static str, Vec<u8>)> {
    let mut out = Vec::new();
    let mut buf = [0u8; 2048];
    let mut put = |name: &'static str, bytes: &[u8]| out.push((name, bytes.to_vec()));
    let goal = pose(
        "map",
        12.5,
        -3.25,
        q(0.38268343236508984, 0.9238795325112867),
    );
    put(
        "SendGoal_Request",
        msgs::write_send_goal_request(&mut buf, &UID, &goal, "").unwrap(),
    );
    put(
        "SendGoal_Response",
        msgs::write_send_goal_response(&mut buf, true, STAMP).unwrap(),
    );
    put(
        "GetResult_Request",
        msgs::write_goal_id_request(&mut buf, &UID).unwrap(),
    );
    put(
        "GetResult_Response",
        msgs::write_get_result_response(&mut buf, 4, 0, "").unwrap(),
    );
    put(
        "GetResult_Response_aborted",
        msgs::write_get_result_response(&mut buf, 6, 9000, "no valid path").unwrap(),
    );
    let current = pose("map", 1.5, 2.5, q(0.0, 1.0));
    put(
        "FeedbackMessage",
        msgs::write_feedback(
            &mut buf,
            &UID,
            &current,
            Time {
                sec: 12,
                nanosec: 500_000_000,
            },
            Time { sec: 3, nanosec: 0 },
            1,
            4.75,
        )
        .unwrap(),
    );
    put(
        "CancelGoal_Request",
        msgs::write_cancel_request(&mut buf, &UID, Time::default()).unwrap(),
    );
    put(
        "CancelGoal_Response",
        msgs::write_cancel_response(&mut buf, 0, &[(UID, STAMP)]).unwrap(),
    );
    let statuses = [
        GoalStatus {
            goal_id: UID,
            stamp: STAMP,
            status: 2,
        },
        GoalStatus {
            goal_id: UID2,
            stamp: STAMP,
            status: 4,
        },
    ];
    put(
        "GoalStatusArray",
        msgs::write_status_array(&mut buf, &statuses).unwrap(),
    );
    out
}

fn topic_samples() -> Vec<(&'static str, Vec<u8>)> {
    let mut out = Vec::new();
    let mut buf = [0u8; 2048];
    let mut put = |name: &'static str, bytes: &[u8]| out.push((name, bytes.to_vec()));
    let transforms = [
        tf(
            "map",
            "odom",
            1.5,
            -2.0,
            q(0.09983341664682815, 0.9950041652780258),
        ),
        tf(
            "odom",
            "base_link",
            10.25,
            4.5,
            q(-0.479425538604203, 0.8775825618903728),
        ),
    ];
    put("TFMessage", msgs::write_tf(&mut buf, &transforms).unwrap());
    put(
        "PoseStamped",
        msgs::write_pose_stamped(&mut buf, &pose("map", 12.5, -3.25, q(0.0, 1.0))).unwrap(),
    );
    let mut cov = [0.0; 36];
    cov[0] = 0.25;
    cov[7] = 0.25;
    put(
        "PoseWithCovarianceStamped",
        msgs::write_pose_with_covariance(&mut buf, &pose("map", 7.0, 8.5, q(0.0, 1.0)), &cov)
            .unwrap(),
    );
    let odom = tf(
        "odom",
        "base_link",
        10.25,
        4.5,
        q(-0.479425538604203, 0.8775825618903728),
    );
    put(
        "Odometry",
        msgs::write_odometry(
            &mut buf,
            &odom,
            &[0.0; 36],
            [0.52, 0.0, 0.0, 0.0, 0.0, 0.1],
            &[0.0; 36],
        )
        .unwrap(),
    );
    out
}

#[test]
fn every_message_is_written_byte_for_byte_as_rosbags_writes_it() {
    let f = fixtures();
    let cdr = f["cdr"].as_object().unwrap();
    let ours = samples();
    assert_eq!(
        ours.len(),
        cdr.len(),
        "a fixture without a Rust sample, or the reverse"
    );
    for (name, bytes) in ours {
        let want = cdr[name]
            .as_str()
            .unwrap_or_else(|| panic!("no fixture {name}"));
        assert_eq!(hex(&bytes), want, "{name}");
    }
}

#[test]
fn every_message_the_bridge_reads_decodes_from_the_independent_bytes() {
    let f = fixtures();
    let bytes = |name: &str| unhex(f["cdr"][name].as_str().unwrap());

    let b = bytes("SendGoal_Request");
    let (id, goal, bt) = msgs::read_send_goal_request(&b).unwrap();
    assert_eq!(
        (id, goal.frame_id, goal.x, goal.y, bt),
        (UID, "map", 12.5, -3.25, "")
    );
    assert!((goal.q.yaw() - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
    assert_eq!(
        msgs::read_send_goal_response(&bytes("SendGoal_Response")).unwrap(),
        (true, STAMP)
    );
    assert_eq!(
        msgs::read_goal_id_request(&bytes("GetResult_Request")).unwrap(),
        UID
    );
    assert_eq!(
        msgs::read_get_result_response(&bytes("GetResult_Response")).unwrap(),
        (4, Some((0, "")))
    );
    let b = bytes("GetResult_Response_aborted");
    assert_eq!(
        msgs::read_get_result_response(&b).unwrap(),
        (6, Some((9000, "no valid path")))
    );
    let b = bytes("FeedbackMessage");
    let (id, current, remaining) = msgs::read_feedback(&b).unwrap();
    assert_eq!((id, current.x, current.y, remaining), (UID, 1.5, 2.5, 4.75));
    assert_eq!(
        msgs::read_cancel_request(&bytes("CancelGoal_Request")).unwrap(),
        (UID, Time::default())
    );
    assert_eq!(
        msgs::read_cancel_response(&bytes("CancelGoal_Response")).unwrap(),
        (0, 1)
    );
    let mut seen = Vec::new();
    msgs::for_each_status(&bytes("GoalStatusArray"), |s| {
        seen.push((s.goal_id, s.status))
    })
    .unwrap();
    assert_eq!(seen, vec![(UID, 2), (UID2, 4)]);
    let b = bytes("TFMessage");
    let mut frames = Vec::new();
    msgs::for_each_transform(&b, |t| {
        frames.push((t.frame_id.to_owned(), t.child.to_owned(), t.x, t.q.yaw()))
    })
    .unwrap();
    assert_eq!(frames.len(), 2);
    assert_eq!(
        (frames[0].0.as_str(), frames[0].1.as_str(), frames[0].2),
        ("map", "odom", 1.5)
    );
    assert!((frames[0].3 - 0.2).abs() < 1e-12);
    assert!((frames[1].3 + 1.0).abs() < 1e-12);
    let b = bytes("PoseWithCovarianceStamped");
    let p = msgs::read_pose_with_covariance(&b).unwrap();
    assert_eq!((p.frame_id, p.x, p.y), ("map", 7.0, 8.5));
    let b = bytes("PoseStamped");
    let p = msgs::read_pose_stamped_msg(&b).unwrap();
    assert_eq!((p.frame_id, p.x, p.y), ("map", 12.5, -3.25));
}

#[test]
fn pinned_type_hashes_are_the_independently_computed_ones() {
    let f = fixtures();
    let hashes = f["type_hashes"].as_object().unwrap();
    assert_eq!(hashes.len(), wire::ALL_TYPES.len());
    for t in wire::ALL_TYPES {
        assert_eq!(hashes[t.name].as_str(), Some(t.jazzy_hash), "{}", t.name);
        assert_eq!(t.hash(Distro::Humble), "TypeHashNotSupported");
        // The DDS name is the ROS name's, as rmw_zenoh writes it.
        let (pkg, rest) = t.name.split_once('/').unwrap();
        let (kind, ty) = rest.split_once('/').unwrap();
        assert_eq!(t.dds, format!("{pkg}::{kind}::dds_::{ty}_"));
    }
}

/// A type of the design document's examples.
const STRING: RosType = RosType {
    name: "std_msgs/msg/String",
    dds: "std_msgs::msg::dds_::String_",
    jazzy_hash: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
};
const ADD_TWO_INTS: RosType = RosType {
    name: "example_interfaces/srv/AddTwoInts",
    dds: "example_interfaces::srv::dds_::AddTwoInts_",
    jazzy_hash: "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a",
};

#[test]
fn keys_and_tokens_are_those_of_the_design_document() {
    let j = Distro::Jazzy;
    let r = Dialect::RmwZenoh;
    assert_eq!(
        wire::key(r, j, 0, &wire::qualify("", "chatter"), &STRING),
        "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    );
    assert_eq!(
        wire::key(r, j, 0, &wire::qualify("/robot1", "chatter"), &STRING),
        "0/robot1/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    );
    assert_eq!(
        wire::key(r, j, 2, "/add_two_ints", &ADD_TWO_INTS),
        "2/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
    );
    // zenoh-bridge-ros2dds: the name only.
    assert_eq!(
        wire::key(
            Dialect::Ros2dds,
            j,
            0,
            "/robot1/navigate_to_pose/_action/send_goal",
            &wire::NAV_SEND_GOAL
        ),
        "robot1/navigate_to_pose/_action/send_goal"
    );

    let zid = "aac3178e146ba6f1fc6e6a4085e77f21";
    assert_eq!(
        wire::liveliness_token(2, zid, 0, 0, EntityKind::Node, "", "listener", None),
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    );
    assert_eq!(
        wire::liveliness_token(
            2,
            zid,
            0,
            10,
            EntityKind::Subscription,
            "",
            "listener",
            Some(("/chatter", &STRING, j, Qos::DEFAULT_10))
        ),
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,"
    );
    assert_eq!(
        wire::liveliness_token(
            2,
            "e1dc8d1b45ae8717fce78689cc655685",
            0,
            10,
            EntityKind::Client,
            "",
            "add_two_ints_client",
            Some(("/add_two_ints", &ADD_TWO_INTS, j, Qos::DEFAULT_10))
        ),
        "@ros2_lv/2/e1dc8d1b45ae8717fce78689cc655685/0/10/SC/%/%/add_two_ints_client/%add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a/::,10:,:,:,,"
    );
    let server = "@ros2_lv/2/f9980ee0495eaafb3e38f0d19e2eae12/0/10/SS/%/%/add_two_ints_server/%add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a/::,10:,:,:,,";
    let t = wire::parse_server_token(server).unwrap();
    assert_eq!(
        (t.node, t.service, t.hash),
        (
            "add_two_ints_server",
            "%add_two_ints",
            ADD_TWO_INTS.jazzy_hash
        )
    );
    // In a namespace, with a transient-local depth-1 subscription.
    assert_eq!(
        wire::liveliness_token(
            0,
            zid,
            0,
            4,
            EntityKind::Subscription,
            "/robot1",
            "magec_agent",
            Some((
                "/robot1/navigate_to_pose/_action/status",
                &wire::GOAL_STATUS_ARRAY,
                j,
                Qos {
                    reliable: true,
                    transient_local: true,
                    depth: 1
                }
            ))
        ),
        format!(
            "@ros2_lv/0/{zid}/0/4/MS/%/%robot1/magec_agent/%robot1%navigate_to_pose%_action%status/action_msgs::msg::dds_::GoalStatusArray_/{}/:1:,1:,:,:,,",
            wire::GOAL_STATUS_ARRAY.jazzy_hash
        )
    );
}

#[test]
fn gids_and_attachments_match_the_independent_ones() {
    let f = fixtures();
    let token = f["gid"]["token"].as_str().unwrap();
    assert_eq!(hex(&wire::gid(token)), f["gid"]["gid"].as_str().unwrap());
    let a = &f["attachment"];
    let gid: [u8; 16] = unhex(a["gid"].as_str().unwrap()).try_into().unwrap();
    let att = Attachment {
        sequence_number: a["sequence_number"].as_i64().unwrap(),
        source_timestamp_ns: a["source_timestamp_ns"].as_i64().unwrap(),
        gid,
    };
    let compact = unhex(a["compact"].as_str().unwrap());
    let kv = unhex(a["key_value"].as_str().unwrap());
    assert_eq!(att.encode().to_vec(), compact);
    assert_eq!(att.encode_key_value().to_vec(), kv);
    assert_eq!(Attachment::decode(&compact), Ok(att));
    assert_eq!(Attachment::decode(&kv), Ok(att));
}
