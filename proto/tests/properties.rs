//! Property tests: the codec round-trips any valid message and turns any other
//! byte string into an error, never a panic; only the fleet key's tag opens a
//! frame.

use proptest::prelude::*;
use proto::{
    Body, DecodeError, Envelope, FleetKey, Heard, IdlenessVec, LastVisitVec, MAX_ENCODED_LEN,
    MAX_FLEET, MAX_IDLENESS_NODES, MAX_SEEN_NODES, Message, NodeId, PROTOCOL_VERSION, SeenNode,
    SeenPeer, decode, encode,
};

fn key() -> FleetKey {
    FleetKey::new(b"property-test fleet key, 32 byte").unwrap()
}

/// `payload` followed by its tag under [`key`].
fn sealed(payload: &[u8]) -> Vec<u8> {
    let mut frame = payload.to_vec();
    frame.extend_from_slice(&key().tag(payload));
    frame
}

fn time() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), -1.0e12..1.0e12f64]
}

fn cost() -> impl Strategy<Value = f32> {
    prop_oneof![Just(0.0f32), 0.0..1.0e7f32]
}

fn envelope() -> impl Strategy<Value = Envelope> {
    (
        any::<u32>(),
        any::<u16>(),
        any::<u32>(),
        any::<u32>(),
        time(),
    )
        .prop_map(|(fleet, sender, boot, seq, time_s)| Envelope {
            fleet,
            sender,
            boot,
            seq,
            time_s,
        })
}

fn idleness() -> impl Strategy<Value = Body> {
    (
        prop::collection::vec(cost(), 0..=MAX_IDLENESS_NODES),
        any::<u16>(),
    )
        .prop_flat_map(|(values, next)| {
            let last_first = NodeId::MAX - values.len().saturating_sub(1) as NodeId;
            (Just(values), 0..=last_first, Just(next))
        })
        .prop_map(|(values, first, next)| Body::Idleness {
            first,
            idleness_s: IdlenessVec::from_slice(&values).unwrap(),
            next,
        })
}

fn body() -> impl Strategy<Value = Body> {
    prop_oneof![
        (any::<u16>(), time()).prop_map(|(node, time_s)| Body::Visit { node, time_s }),
        (any::<u16>(), any::<u16>(), time()).prop_map(|(node, next, time_s)| Body::Intent {
            node,
            next,
            time_s
        }),
        idleness(),
        (any::<u16>(), cost()).prop_map(|(node, bid)| Body::TaskRequest { node, bid }),
        (any::<u16>(), cost()).prop_map(|(node, bid)| Body::Bid { node, bid }),
        any::<u16>().prop_map(|lost| Body::AttritionNotice { lost }),
        (coord(), coord(), any::<u16>(), any::<u16>()).prop_map(|(x_m, y_m, from, next)| {
            Body::State {
                x_m,
                y_m,
                from,
                next,
            }
        }),
        (
            prop::collection::vec(time(), 0..=MAX_IDLENESS_NODES),
            0..=NodeId::MAX - MAX_IDLENESS_NODES as NodeId
        )
            .prop_map(|(values, first)| Body::BeliefDigest {
                first,
                last_visit_s: LastVisitVec::from_slice(&values).unwrap(),
            }),
        (coord(), coord(), coord()).prop_map(|(x_m, y_m, heading_rad)| Body::Pose {
            x_m,
            y_m,
            heading_rad
        }),
        (any::<u16>(), coord(), coord()).prop_map(|(node, x_m, y_m)| Body::Goal { node, x_m, y_m }),
        time().prop_map(|time_s| Body::Clock { time_s }),
        (
            prop::collection::vec((any::<u16>(), time()), 0..=MAX_SEEN_NODES),
            prop::collection::vec(
                (any::<u16>(), any::<u16>(), any::<u16>(), coord(), coord()),
                0..=MAX_FLEET
            ),
        )
            .prop_map(|(nodes, peers)| Body::Sensed {
                nodes: nodes
                    .into_iter()
                    .map(|(node, last_visit_s)| SeenNode { node, last_visit_s })
                    .collect(),
                peers: peers
                    .into_iter()
                    .map(|(agent, from, to, x_m, y_m)| SeenPeer {
                        agent,
                        from,
                        to,
                        x_m,
                        y_m,
                    })
                    .collect(),
            }),
        (
            any::<(u16, u16, u16, u32, u32, u32)>(),
            prop::collection::vec(any::<(u32, u32, u32)>(), 0..=MAX_FLEET)
        )
            .prop_map(
                |((node, previous, goal, pose_seq, sensed_seq, gone), heard)| {
                    Body::Decision {
                        node,
                        previous,
                        goal,
                        pose_seq,
                        sensed_seq,
                        heard: heard
                            .into_iter()
                            .map(|(boot, first, last)| Heard { boot, first, last })
                            .collect(),
                        gone,
                    }
                }
            ),
    ]
}

fn coord() -> impl Strategy<Value = f32> {
    prop_oneof![Just(0.0f32), -1.0e6..1.0e6f32]
}

fn message() -> impl Strategy<Value = Message> {
    (envelope(), body()).prop_map(|(envelope, body)| Message { envelope, body })
}

/// `msg` encoded, with its length.
fn encoded(msg: &Message) -> ([u8; MAX_ENCODED_LEN], usize) {
    let mut buf = [0u8; MAX_ENCODED_LEN];
    let len = encode(msg, &key(), &mut buf).unwrap().len();
    (buf, len)
}

proptest! {
    #[test]
    fn valid_messages_round_trip(msg in message()) {
        let (buf, len) = encoded(&msg);
        prop_assert!(len <= MAX_ENCODED_LEN);
        prop_assert_eq!(decode(&buf[..len], &key()), Ok(msg));
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2 * MAX_ENCODED_LEN)) {
        let _ = decode(&bytes, &key());
    }

    /// Random bodies behind the right version byte and a valid tag, so they
    /// get past the tag check into the parser.
    #[test]
    fn random_payloads_with_valid_tag_never_panic(
        bytes in prop::collection::vec(any::<u8>(), 0..2 * MAX_ENCODED_LEN)
    ) {
        let mut payload = vec![PROTOCOL_VERSION];
        payload.extend_from_slice(&bytes);
        if let Ok(msg) = decode(&sealed(&payload), &key()) {
            prop_assert_eq!(msg.validate(), Ok(()));
        }
    }

    /// A frame made under any other key is refused before it is parsed.
    #[test]
    fn other_keys_are_refused(msg in message(), secret in prop::collection::vec(any::<u8>(), 16..=64)) {
        let other = FleetKey::new(&secret).unwrap();
        prop_assume!(other.tag(b"probe") != key().tag(b"probe"));
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let frame = encode(&msg, &other, &mut buf).unwrap();
        prop_assert_eq!(decode(frame, &key()), Err(DecodeError::BadTag));
    }

    #[test]
    fn truncations_are_rejected(msg in message(), cut in any::<prop::sample::Index>()) {
        let (buf, len) = encoded(&msg);
        let cut = cut.index(len);
        prop_assert!(decode(&buf[..cut], &key()).is_err());
    }

    #[test]
    fn bit_flips_are_rejected(msg in message(), bit in any::<prop::sample::Index>()) {
        let (mut buf, len) = encoded(&msg);
        let bit = bit.index(len * 8);
        buf[bit / 8] ^= 1 << (bit % 8);
        prop_assert_eq!(decode(&buf[..len], &key()), Err(DecodeError::BadTag));
    }

    #[test]
    fn wrong_version_is_rejected(msg in message(), version in any::<u8>()) {
        prop_assume!(version != PROTOCOL_VERSION);
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let payload = postcard::to_slice(&(version, &msg), &mut buf).unwrap();
        prop_assert_eq!(
            decode(&sealed(payload), &key()),
            Err(DecodeError::UnsupportedVersion { found: version })
        );
    }
}
