//! Encoding and decoding: postcard with a CRC32 trailer, into and out of
//! caller-owned buffers.
//!
//! A frame is `[PROTOCOL_VERSION] [Envelope] [Body] [CRC32, little endian]`,
//! the CRC (CRC-32/ISCSI, as `postcard::to_slice_crc32` writes it) covering
//! everything before it. Decoding checks the CRC itself, before parsing, so a
//! corrupted frame is reported as [`DecodeError::BadCrc`] and an intact frame
//! from another protocol version as [`DecodeError::UnsupportedVersion`], even
//! when that version lays out its fields differently. The version byte and the
//! CRC trailer are the part of the format that must never change.
//!
//! Radio input is untrusted: [`decode`] turns any byte string into a message
//! or a typed error, never a panic. A truncated frame is always an error: its
//! CRC almost surely fails, and if it happens to match, the payload is a strict
//! prefix of a valid encoding, which postcard cannot finish parsing.
//!
//! Maximum frame sizes (bytes, all included), checked by the tests:
//!
//! | body | max frame |
//! |---|---|
//! | `Visit` | 38 |
//! | `Intent` | 41 |
//! | `Idleness` (256 values) | 1059 |
//! | `TaskRequest`, `Bid` | 34 |
//! | `AttritionNotice` | 30 |
//! | `State` | 41 |
//! | `BeliefDigest` (256 values) | 2080 |
//! | `Pose` | 39 |
//! | `Goal` | 38 |
//! | `Clock` | 35 |
//! | `Sensed` (256 nodes, 32 peers) | 3390 |
//! | `Decision` (32 senders) | 212 |
//! | any ([`MAX_ENCODED_LEN`]) | 3390 |
//!
//! An idleness vector of `n` values takes `4·n` bytes plus a length prefix.

use core::fmt;

use crc::{CRC_32_ISCSI, Crc};
use postcard::experimental::max_size::MaxSize;

use crate::message::{Envelope, Invalid, Message};

/// The protocol version every frame starts with. Bump it whenever the layout
/// of [`Envelope`] or [`Body`](crate::Body) changes (adding or reordering body
/// variants included: the variant index is the tag on the wire).
pub const PROTOCOL_VERSION: u8 = 2;

/// Bytes of the CRC32 trailer.
pub const CRC_LEN: usize = 4;

/// Most bytes the encoded envelope takes (21: varints for fleet, sender and
/// sequence number, 8 for the time).
pub const ENVELOPE_MAX_LEN: usize = Envelope::POSTCARD_MAX_SIZE;

/// Most bytes a frame adds around its body: version, envelope and CRC (26).
pub const FRAME_OVERHEAD: usize = 1 + ENVELOPE_MAX_LEN + CRC_LEN;

/// Most bytes any encoded message takes (3390); a buffer this large always
/// suffices for [`encode`].
pub const MAX_ENCODED_LEN: usize = 1 + Message::POSTCARD_MAX_SIZE + CRC_LEN;

const CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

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
    /// The CRC does not match: the frame was corrupted.
    BadCrc,
    /// An intact frame of another protocol version.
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
            DecodeError::BadCrc => f.write_str("CRC mismatch: frame corrupted"),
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

/// Encodes `msg` into `buf` and returns the frame, a prefix of `buf`.
pub fn encode<'a>(msg: &Message, buf: &'a mut [u8]) -> Result<&'a [u8], EncodeError> {
    msg.validate().map_err(EncodeError::Invalid)?;
    // Running out of buffer is the only way postcard can fail on these types.
    let frame = postcard::to_slice_crc32(&(PROTOCOL_VERSION, msg), buf, CRC.digest())
        .map_err(|_| EncodeError::BufferTooSmall)?;
    Ok(frame)
}

/// Decodes one whole frame, as [`encode`] wrote it.
pub fn decode(bytes: &[u8]) -> Result<Message, DecodeError> {
    let payload_len = bytes
        .len()
        .checked_sub(CRC_LEN)
        .filter(|&n| n > 0)
        .ok_or(DecodeError::Truncated)?;
    let (payload, trailer) = bytes.split_at(payload_len);
    if CRC.checksum(payload).to_le_bytes() != trailer {
        return Err(DecodeError::BadCrc);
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
        AgentId, Body, IdlenessVec, MAX_FLEET, MAX_IDLENESS_NODES, MAX_SEEN_NODES, NodeId,
        SeenNode, SeenPeer,
    };

    /// The largest message of each body type, with its documented frame size.
    fn largest() -> [(Message, usize); 13] {
        let envelope = Envelope {
            fleet: u32::MAX,
            sender: AgentId::MAX,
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
                38,
            ),
            (
                m(Body::Intent {
                    node: NodeId::MAX,
                    next: NodeId::MAX - 1,
                    time_s: 0.25,
                }),
                41,
            ),
            (
                m(Body::Idleness {
                    first: NodeId::MAX - (MAX_IDLENESS_NODES as NodeId - 1),
                    idleness_s: full,
                    next: NodeId::MAX,
                }),
                1059,
            ),
            (
                m(Body::TaskRequest {
                    node: NodeId::MAX,
                    bid: 999_999.0,
                }),
                34,
            ),
            (
                m(Body::Bid {
                    node: NodeId::MAX,
                    bid: 12.5,
                }),
                34,
            ),
            (m(Body::AttritionNotice { lost: AgentId::MAX }), 30),
            (
                m(Body::State {
                    x_m: 1.0,
                    y_m: 2.0,
                    from: NodeId::MAX,
                    next: NodeId::MAX,
                }),
                41,
            ),
            (
                m(Body::BeliefDigest {
                    first: NodeId::MAX - (MAX_IDLENESS_NODES as NodeId - 1),
                    last_visit_s: (0..MAX_IDLENESS_NODES).map(|i| i as f64).collect(),
                }),
                2080,
            ),
            (
                m(Body::Pose {
                    x_m: 1.0,
                    y_m: -2.0,
                    heading_rad: 3.0,
                }),
                39,
            ),
            (
                m(Body::Goal {
                    node: NodeId::MAX,
                    x_m: 1.0,
                    y_m: 2.0,
                }),
                38,
            ),
            (m(Body::Clock { time_s: 1.0e9 }), 35),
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
                3390,
            ),
            (
                m(Body::Decision {
                    node: NodeId::MAX,
                    previous: NodeId::MAX,
                    goal: NodeId::MAX,
                    pose_seq: u32::MAX,
                    sensed_seq: u32::MAX,
                    heard: (0..MAX_FLEET).map(|_| u32::MAX).collect(),
                    gone: u32::MAX,
                }),
                212,
            ),
        ]
    }

    fn small() -> Message {
        Message {
            envelope: Envelope {
                fleet: 7,
                sender: 3,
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

    /// A frame with any version and no validation, as a faulty or foreign
    /// peer might send.
    fn raw_frame<'a>(version: u8, msg: &Message, buf: &'a mut [u8]) -> &'a [u8] {
        postcard::to_slice_crc32(&(version, msg), buf, CRC.digest()).unwrap()
    }

    #[test]
    fn constants_match_the_documentation() {
        assert_eq!(ENVELOPE_MAX_LEN, 21);
        assert_eq!(FRAME_OVERHEAD, 26);
        assert_eq!(MAX_ENCODED_LEN, 3390);
    }

    #[test]
    fn every_body_type_round_trips_at_its_documented_maximum() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        for (msg, max) in largest() {
            let frame = encode(&msg, &mut buf).unwrap();
            assert_eq!(frame.len(), max, "{:?}", msg.body);
            assert!(frame.len() <= MAX_ENCODED_LEN);
            assert_eq!(decode(frame), Ok(msg));
        }
    }

    #[test]
    fn small_values_take_fewer_bytes() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let msg = Message {
            envelope: Envelope {
                fleet: 0,
                sender: 0,
                seq: 0,
                time_s: 0.0,
            },
            body: Body::Idleness {
                first: 0,
                idleness_s: IdlenessVec::from_slice(&[100.0; 40]).unwrap(),
                next: 3,
            },
        };
        let frame = encode(&msg, &mut buf).unwrap();
        // version, 3 one-byte varints + f64, tag, first, len, 40 f32, next, CRC
        assert_eq!(frame.len(), 1 + 3 + 8 + 1 + 1 + 1 + 160 + 1 + 4);
        assert_eq!(decode(frame), Ok(msg));
    }

    #[test]
    fn frame_is_postcards_crc32_format() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let frame = encode(&small(), &mut buf).unwrap();
        assert_eq!(frame[0], PROTOCOL_VERSION);
        let (v, m): (u8, Message) = postcard::from_bytes_crc32(frame, CRC.digest()).unwrap();
        assert_eq!((v, m), (PROTOCOL_VERSION, small()));
    }

    #[test]
    fn wrong_version_is_rejected() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        for version in [0, 1, 3, 255] {
            let frame = raw_frame(version, &small(), &mut buf);
            assert_eq!(
                decode(frame),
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
            encode(&msg, &mut buf),
            Err(EncodeError::Invalid(Invalid::NonFinite))
        );
        let frame = raw_frame(PROTOCOL_VERSION, &msg, &mut buf);
        assert_eq!(decode(frame), Err(DecodeError::Invalid(Invalid::NonFinite)));
        msg.envelope.time_s = 1.0;
        msg.body = Body::Visit {
            node: 1,
            time_s: f64::INFINITY,
        };
        let frame = raw_frame(PROTOCOL_VERSION, &msg, &mut buf);
        assert_eq!(decode(frame), Err(DecodeError::Invalid(Invalid::NonFinite)));
    }

    #[test]
    fn small_buffer_is_an_error() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let len = encode(&small(), &mut buf).unwrap().len();
        assert_eq!(
            encode(&small(), &mut buf[..len - 1]),
            Err(EncodeError::BufferTooSmall)
        );
        assert!(encode(&small(), &mut buf[..len]).is_ok());
    }

    #[test]
    fn every_truncation_and_bit_flip_is_rejected() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        for (msg, _) in largest().into_iter().chain([(small(), 0)]) {
            let frame = encode(&msg, &mut buf).unwrap();
            for len in 0..frame.len() {
                assert!(decode(&frame[..len]).is_err(), "{len} of {}", frame.len());
            }
            let mut copy = [0u8; MAX_ENCODED_LEN];
            let copy = &mut copy[..frame.len()];
            for bit in 0..frame.len() * 8 {
                copy.copy_from_slice(frame);
                copy[bit / 8] ^= 1 << (bit % 8);
                assert_eq!(decode(copy), Err(DecodeError::BadCrc), "bit {bit}");
            }
        }
    }

    #[test]
    fn trailing_bytes_and_unknown_tags_are_rejected() {
        // A valid message followed by a stray byte, under a valid CRC.
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let frame = raw_frame(PROTOCOL_VERSION, &small(), &mut buf);
        let mut payload = [0u8; 64];
        let n = frame.len() - CRC_LEN;
        payload[..n].copy_from_slice(&frame[..n]);
        payload[n] = 0;
        let frame = with_crc(&mut payload, n + 1);
        assert_eq!(decode(frame), Err(DecodeError::TrailingBytes));

        // Body tag 13 does not exist: version, envelope (three zero varints and
        // a zero f64), tag.
        let mut payload = [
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
            13,
            0,
            0,
            0,
            0,
        ];
        assert_eq!(
            decode(with_crc(&mut payload, 13)),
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
            2,
            0,
            0x81,
            0x02,
        ];
        payload[..head.len()].copy_from_slice(&head);
        let n = head.len() + 257 * 4 + 1;
        assert_eq!(
            decode(with_crc(&mut payload, n)),
            Err(DecodeError::Malformed)
        );
    }

    #[test]
    fn errors_display() {
        use core::fmt::Write;
        let mut s = heapless::String::<128>::new();
        write!(s, "{}", DecodeError::UnsupportedVersion { found: 9 }).unwrap();
        assert_eq!(s, "protocol version 9, expected 2");
    }

    /// Appends the CRC of `buf[..n]` and returns the frame.
    fn with_crc(buf: &mut [u8], n: usize) -> &[u8] {
        let crc = CRC.checksum(&buf[..n]).to_le_bytes();
        buf[n..n + CRC_LEN].copy_from_slice(&crc);
        &buf[..n + CRC_LEN]
    }
}
