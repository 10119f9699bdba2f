//! Encoding and decoding: postcard with an authentication tag, into and out
//! of caller-owned buffers.
//!
//! A frame is `[PROTOCOL_VERSION] [Envelope] [Body] [tag]`, the tag
//! ([`TAG_LEN`] bytes, see [`auth`](crate::auth)) an HMAC-SHA256 under the
//! fleet's key over everything before it. Decoding checks the tag first, in
//! constant time and before parsing anything, so a frame that was corrupted,
//! forged, or made under another fleet's key is [`DecodeError::BadTag`]
//! whatever its content, and only an authentic frame reaches the parser. An
//! authentic frame of another protocol version is
//! [`DecodeError::UnsupportedVersion`], even when that version lays out its
//! fields differently. The version byte and the tag trailer are the part of
//! the format that must never change.
//!
//! Radio input is untrusted: [`decode`] turns any byte string into a message
//! or a typed error, never a panic. A truncated frame is always an error: its
//! tag fails, and even under a correct tag the payload is a strict prefix of a
//! valid encoding, which postcard cannot finish parsing.
//!
//! Maximum frame sizes (bytes, all included), checked by the tests:
//!
//! | body | max frame |
//! |---|---|
//! | `Visit` | 55 |
//! | `Intent` | 58 |
//! | `Idleness` (256 values) | 1076 |
//! | `TaskRequest`, `Bid` | 51 |
//! | `AttritionNotice` | 47 |
//! | `State` | 58 |
//! | `BeliefDigest` (256 values) | 2097 |
//! | `Pose` | 56 |
//! | `Goal` | 55 |
//! | `Clock` | 52 |
//! | `Sensed` (256 nodes, 32 peers) | 3407 |
//! | `Decision` (32 senders) | 549 |
//! | any ([`MAX_ENCODED_LEN`]) | 3407 |
//!
//! An idleness vector of `n` values takes `4·n` bytes plus a length prefix.

use core::fmt;

use postcard::experimental::max_size::MaxSize;

use crate::auth::{FleetKey, TAG_LEN};
use crate::message::{Envelope, Invalid, Message};

/// The protocol version every frame starts with. Bump it whenever the layout
/// of [`Envelope`] or [`Body`](crate::Body) changes (adding or reordering body
/// variants included: the variant index is the tag on the wire) or the frame
/// around them does. Version 3: the HMAC tag replaced the CRC32 trailer and
/// the envelope gained the sender's boot count. Version 4: a decision
/// record's `heard` names each sender's boot and the first sequence number
/// heard of it ([`Heard`](crate::Heard)).
pub const PROTOCOL_VERSION: u8 = 4;

/// Most bytes the encoded envelope takes (26: varints for fleet, sender,
/// boot and sequence number, 8 for the time).
pub const ENVELOPE_MAX_LEN: usize = Envelope::POSTCARD_MAX_SIZE;

/// Most bytes a frame adds around its body: version, envelope and tag (43).
pub const FRAME_OVERHEAD: usize = 1 + ENVELOPE_MAX_LEN + TAG_LEN;

/// Most bytes any encoded message takes (3407); a buffer this large always
/// suffices for [`encode`].
pub const MAX_ENCODED_LEN: usize = 1 + Message::POSTCARD_MAX_SIZE + TAG_LEN;

/// Why a message could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// The buffer is smaller than the frame; [`MAX_ENCODED_LEN`] always fits.
    BufferTooSmall,
    /// The message holds a value peers would refuse.
    Invalid(Invalid),
}

/// Why a byte string is not a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// Too short to be a frame, or the frame ends inside a field.
    Truncated,
    /// The tag is not this fleet key's: the frame was corrupted, forged, or
    /// made with another key.
    BadTag,
    /// An authentic frame of another protocol version.
    UnsupportedVersion { found: u8 },
    /// The bytes are not a message of this version (unknown body tag, bad
    /// varint, idleness vector over capacity, ...).
    Malformed,
    /// A complete message is followed by bytes that belong to none.
    TrailingBytes,
    /// A well-formed message with a value no correct sender produces.
    Invalid(Invalid),
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EncodeError::BufferTooSmall => write!(
                f,
                "buffer too small for the message ({MAX_ENCODED_LEN} bytes always suffice)"
            ),
            EncodeError::Invalid(e) => write!(f, "invalid message: {e}"),
        }
    }
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::Truncated => f.write_str("frame truncated"),
            DecodeError::BadTag => f.write_str(
                "authentication tag mismatch: frame corrupted, forged or of another fleet key",
            ),
            DecodeError::UnsupportedVersion { found } => {
                write!(f, "protocol version {found}, expected {PROTOCOL_VERSION}")
            }
            DecodeError::Malformed => f.write_str("malformed message"),
            DecodeError::TrailingBytes => f.write_str("trailing bytes after the message"),
            DecodeError::Invalid(e) => write!(f, "invalid message: {e}"),
        }
    }
}

impl core::error::Error for EncodeError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            EncodeError::Invalid(e) => Some(e),
            EncodeError::BufferTooSmall => None,
        }
    }
}

impl core::error::Error for DecodeError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            DecodeError::Invalid(e) => Some(e),
            _ => None,
        }
    }
}

/// Encodes `msg` into `buf`, tagged with `key`, and returns the frame, a
/// prefix of `buf`.
pub fn encode<'a>(
    msg: &Message,
    key: &FleetKey,
    buf: &'a mut [u8],
) -> Result<&'a [u8], EncodeError> {
    msg.validate().map_err(EncodeError::Invalid)?;
    let room = buf
        .len()
        .checked_sub(TAG_LEN)
        .ok_or(EncodeError::BufferTooSmall)?;
    // Running out of buffer is the only way postcard can fail on these types.
    let len = postcard::to_slice(&(PROTOCOL_VERSION, msg), &mut buf[..room])
        .map_err(|_| EncodeError::BufferTooSmall)?
        .len();
    let tag = key.tag(&buf[..len]);
    buf[len..len + TAG_LEN].copy_from_slice(&tag);
    Ok(&buf[..len + TAG_LEN])
}

/// Decodes one whole frame, as [`encode`] wrote it with the same `key`.
pub fn decode(bytes: &[u8], key: &FleetKey) -> Result<Message, DecodeError> {
    let payload_len = bytes
        .len()
        .checked_sub(TAG_LEN)
        .filter(|&n| n > 0)
        .ok_or(DecodeError::Truncated)?;
    let (payload, tag) = bytes.split_at(payload_len);
    if !key.verify(payload, tag) {
        return Err(DecodeError::BadTag);
    }
    let (&version, rest) = payload.split_first().ok_or(DecodeError::Truncated)?;
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::UnsupportedVersion { found: version });
    }
    let (msg, rest) = postcard::take_from_bytes::<Message>(rest).map_err(|e| match e {
        postcard::Error::DeserializeUnexpectedEnd => DecodeError::Truncated,
        _ => DecodeError::Malformed,
    })?;
    if !rest.is_empty() {
        return Err(DecodeError::TrailingBytes);
    }
    msg.validate().map_err(DecodeError::Invalid)?;
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        AgentId, Body, Heard, IdlenessVec, MAX_FLEET, MAX_IDLENESS_NODES, MAX_SEEN_NODES, NodeId,
        SeenNode, SeenPeer,
    };

    /// The largest message of each body type, with its documented frame size.
    fn largest() -> [(Message, usize); 13] {
        let envelope = Envelope {
            fleet: u32::MAX,
            sender: AgentId::MAX,
            boot: u32::MAX,
            seq: u32::MAX,
            time_s: 1.0e9,
        };
        let m = |body| Message { envelope, body };
        let full: IdlenessVec = (0..MAX_IDLENESS_NODES).map(|i| i as f32 * 0.5).collect();
        [
            (
                m(Body::Visit {
                    node: NodeId::MAX,
                    time_s: 1799.5,
                }),
                55,
            ),
            (
                m(Body::Intent {
                    node: NodeId::MAX,
                    next: NodeId::MAX - 1,
                    time_s: 0.25,
                }),
                58,
            ),
            (
                m(Body::Idleness {
                    first: NodeId::MAX - (MAX_IDLENESS_NODES as NodeId - 1),
                    idleness_s: full,
                    next: NodeId::MAX,
                }),
                1076,
            ),
            (
                m(Body::TaskRequest {
                    node: NodeId::MAX,
                    bid: 999_999.0,
                }),
                51,
            ),
            (
                m(Body::Bid {
                    node: NodeId::MAX,
                    bid: 12.5,
                }),
                51,
            ),
            (m(Body::AttritionNotice { lost: AgentId::MAX }), 47),
            (
                m(Body::State {
                    x_m: 1.0,
                    y_m: 2.0,
                    from: NodeId::MAX,
                    next: NodeId::MAX,
                }),
                58,
            ),
            (
                m(Body::BeliefDigest {
                    first: NodeId::MAX - (MAX_IDLENESS_NODES as NodeId - 1),
                    last_visit_s: (0..MAX_IDLENESS_NODES).map(|i| i as f64).collect(),
                }),
                2097,
            ),
            (
                m(Body::Pose {
                    x_m: 1.0,
                    y_m: -2.0,
                    heading_rad: 3.0,
                }),
                56,
            ),
            (
                m(Body::Goal {
                    node: NodeId::MAX,
                    x_m: 1.0,
                    y_m: 2.0,
                }),
                55,
            ),
            (m(Body::Clock { time_s: 1.0e9 }), 52),
            (
                m(Body::Sensed {
                    nodes: (0..MAX_SEEN_NODES)
                        .map(|i| SeenNode {
                            node: NodeId::MAX - i as NodeId,
                            last_visit_s: 1.0,
                        })
                        .collect(),
                    peers: (0..MAX_FLEET)
                        .map(|_| SeenPeer {
                            agent: AgentId::MAX,
                            from: NodeId::MAX,
                            to: NodeId::MAX,
                            x_m: 1.0,
                            y_m: 2.0,
                        })
                        .collect(),
                }),
                3407,
            ),
            (
                m(Body::Decision {
                    node: NodeId::MAX,
                    previous: NodeId::MAX,
                    goal: NodeId::MAX,
                    pose_seq: u32::MAX,
                    sensed_seq: u32::MAX,
                    heard: (0..MAX_FLEET)
                        .map(|_| Heard {
                            boot: u32::MAX,
                            first: u32::MAX,
                            last: u32::MAX,
                        })
                        .collect(),
                    gone: u32::MAX,
                }),
                549,
            ),
        ]
    }

    fn small() -> Message {
        Message {
            envelope: Envelope {
                fleet: 7,
                sender: 3,
                boot: 1,
                seq: 42,
                time_s: 300.0,
            },
            body: Body::Intent {
                node: 5,
                next: 6,
                time_s: 299.5,
            },
        }
    }

    fn key() -> FleetKey {
        FleetKey::new(&[0x5a; 32]).unwrap()
    }

    /// A frame with any version and no validation, as a faulty peer holding
    /// the key might send.
    fn raw_frame<'a>(version: u8, msg: &Message, buf: &'a mut [u8]) -> &'a [u8] {
        let n = postcard::to_slice(&(version, msg), &mut buf[..])
            .unwrap()
            .len();
        with_tag(buf, n)
    }

    #[test]
    fn constants_match_the_documentation() {
        assert_eq!(ENVELOPE_MAX_LEN, 26);
        assert_eq!(FRAME_OVERHEAD, 43);
        assert_eq!(MAX_ENCODED_LEN, 3407);
    }

    #[test]
    fn every_body_type_round_trips_at_its_documented_maximum() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        for (msg, max) in largest() {
            let frame = encode(&msg, &key(), &mut buf).unwrap();
            assert_eq!(frame.len(), max, "{:?}", msg.body);
            assert!(frame.len() <= MAX_ENCODED_LEN);
            assert_eq!(decode(frame, &key()), Ok(msg));
        }
    }

    #[test]
    fn small_values_take_fewer_bytes() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let msg = Message {
            envelope: Envelope {
                fleet: 0,
                sender: 0,
                boot: 0,
                seq: 0,
                time_s: 0.0,
            },
            body: Body::Idleness {
                first: 0,
                idleness_s: IdlenessVec::from_slice(&[100.0; 40]).unwrap(),
                next: 3,
            },
        };
        let frame = encode(&msg, &key(), &mut buf).unwrap();
        // version, 4 one-byte varints + f64, body tag, first, len, 40 f32,
        // next, authentication tag
        assert_eq!(frame.len(), 1 + 4 + 8 + 1 + 1 + 1 + 160 + 1 + TAG_LEN);
        assert_eq!(decode(frame, &key()), Ok(msg));
    }

    #[test]
    fn frame_is_postcard_then_the_tag_of_it() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let frame = encode(&small(), &key(), &mut buf).unwrap();
        assert_eq!(frame[0], PROTOCOL_VERSION);
        let (payload, tag) = frame.split_at(frame.len() - TAG_LEN);
        let (v, m): (u8, Message) = postcard::from_bytes(payload).unwrap();
        assert_eq!((v, m), (PROTOCOL_VERSION, small()));
        assert_eq!(tag, key().tag(payload));
    }

    #[test]
    fn another_fleets_key_is_a_bad_tag() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let frame = encode(&small(), &key(), &mut buf).unwrap();
        let other = FleetKey::new(&[0x5b; 32]).unwrap();
        assert_eq!(decode(frame, &other), Err(DecodeError::BadTag));
        assert_eq!(decode(frame, &key()), Ok(small()));
    }

    #[test]
    fn wrong_version_is_rejected() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        for version in [0, 1, 2, 3, 5, 255] {
            let frame = raw_frame(version, &small(), &mut buf);
            assert_eq!(
                decode(frame, &key()),
                Err(DecodeError::UnsupportedVersion { found: version })
            );
        }
    }

    #[test]
    fn non_finite_times_are_rejected_both_ways() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let mut msg = small();
        msg.envelope.time_s = f64::NAN;
        assert_eq!(
            encode(&msg, &key(), &mut buf),
            Err(EncodeError::Invalid(Invalid::NonFinite))
        );
        let frame = raw_frame(PROTOCOL_VERSION, &msg, &mut buf);
        assert_eq!(
            decode(frame, &key()),
            Err(DecodeError::Invalid(Invalid::NonFinite))
        );
        msg.envelope.time_s = 1.0;
        msg.body = Body::Visit {
            node: 1,
            time_s: f64::INFINITY,
        };
        let frame = raw_frame(PROTOCOL_VERSION, &msg, &mut buf);
        assert_eq!(
            decode(frame, &key()),
            Err(DecodeError::Invalid(Invalid::NonFinite))
        );
    }

    #[test]
    fn small_buffer_is_an_error() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let len = encode(&small(), &key(), &mut buf).unwrap().len();
        assert_eq!(
            encode(&small(), &key(), &mut buf[..len - 1]),
            Err(EncodeError::BufferTooSmall)
        );
        assert!(encode(&small(), &key(), &mut buf[..len]).is_ok());
    }

    #[test]
    fn every_truncation_and_bit_flip_is_rejected() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        for (msg, _) in largest().into_iter().chain([(small(), 0)]) {
            let frame = encode(&msg, &key(), &mut buf).unwrap();
            for len in 0..frame.len() {
                assert!(
                    decode(&frame[..len], &key()).is_err(),
                    "{len} of {}",
                    frame.len()
                );
            }
            let mut copy = [0u8; MAX_ENCODED_LEN];
            let copy = &mut copy[..frame.len()];
            for bit in 0..frame.len() * 8 {
                copy.copy_from_slice(frame);
                copy[bit / 8] ^= 1 << (bit % 8);
                assert_eq!(decode(copy, &key()), Err(DecodeError::BadTag), "bit {bit}");
            }
        }
    }

    #[test]
    fn trailing_bytes_and_unknown_tags_are_rejected() {
        // A valid message followed by a stray byte, under a valid tag.
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let frame = raw_frame(PROTOCOL_VERSION, &small(), &mut buf);
        let mut payload = [0u8; 64];
        let n = frame.len() - TAG_LEN;
        payload[..n].copy_from_slice(&frame[..n]);
        payload[n] = 0;
        let frame = with_tag(&mut payload, n + 1);
        assert_eq!(decode(frame, &key()), Err(DecodeError::TrailingBytes));

        // Body tag 13 does not exist: version, envelope (four zero varints and
        // a zero f64), body tag.
        let mut payload = [0u8; 14 + TAG_LEN];
        payload[0] = PROTOCOL_VERSION;
        payload[13] = 13;
        assert_eq!(
            decode(with_tag(&mut payload, 14), &key()),
            Err(DecodeError::Malformed)
        );
    }

    #[test]
    fn idleness_over_capacity_is_malformed() {
        // Version, zero envelope, Idleness tag 2, first 0, then a length of 257
        // (varint 0x81 0x02).
        let mut payload = [0u8; 1200];
        let head = [
            PROTOCOL_VERSION,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            2,
            0,
            0x81,
            0x02,
        ];
        payload[..head.len()].copy_from_slice(&head);
        let n = head.len() + 257 * 4 + 1;
        assert_eq!(
            decode(with_tag(&mut payload, n), &key()),
            Err(DecodeError::Malformed)
        );
    }

    #[test]
    fn errors_display() {
        use core::fmt::Write;
        let mut s = heapless::String::<128>::new();
        write!(s, "{}", DecodeError::UnsupportedVersion { found: 9 }).unwrap();
        assert_eq!(s, "protocol version 9, expected 4");
    }

    /// Appends the tag of `buf[..n]` and returns the frame.
    fn with_tag(buf: &mut [u8], n: usize) -> &[u8] {
        let tag = key().tag(&buf[..n]);
        buf[n..n + TAG_LEN].copy_from_slice(&tag);
        &buf[..n + TAG_LEN]
    }
}
