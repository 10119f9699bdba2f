//! Message authentication: the fleet key, the tag every frame ends with, and
//! the per-sender replay window.
//!
//! A patrol fleet is a target: one forged message claiming that every node
//! was just visited would blind it. So every frame carries an HMAC-SHA256 tag
//! under a key only the fleet knows, truncated to [`TAG_LEN`] bytes, over
//! everything before it (version, envelope and body). A receiver checks the
//! tag before it parses anything, then keeps, per sender, a [`ReplayWindow`]
//! over the envelope's boot count and sequence number, so a captured genuine
//! frame sent again is refused.
//!
//! The key never appears in a `Debug` or `Display` output.

use core::fmt;

use hmac::{Hmac, Mac};
use sha2::Sha256;

/// Bytes of the authentication tag at the end of every frame: HMAC-SHA256
/// truncated to 128 bits, as RFC 4868 truncates it for IPsec (a forger must
/// guess 2¹²⁸ values; 96 bits would save 4 bytes a frame).
pub const TAG_LEN: usize = 16;

// At least 96 bits, and no more than SHA-256 gives.
const _: () = assert!(TAG_LEN >= 12 && TAG_LEN <= 32);

/// Fewest bytes a fleet key may have (128 bits).
pub const KEY_MIN_LEN: usize = 16;

/// Most bytes a fleet key may have: one SHA-256 block. A longer HMAC key is
/// hashed down first and gains nothing.
pub const KEY_MAX_LEN: usize = 64;

/// The fleet's shared secret, ready to tag and verify frames.
///
/// Holds the keyed HMAC state (the key's inner and outer pads already
/// hashed), so tagging a frame costs two SHA-256 passes over it and no
/// allocation.
#[derive(Clone)]
pub struct FleetKey {
    mac: Hmac<Sha256>,
}

/// Why bytes are not a usable fleet key.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KeyError {
    /// The key has `len` bytes, outside [`KEY_MIN_LEN`]`..=`[`KEY_MAX_LEN`].
    Length { len: usize },
    /// The hex text has a character that is not a hex digit, or an odd count.
    NotHex,
}

impl fmt::Display for KeyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KeyError::Length { len } => write!(
                f,
                "a fleet key has {KEY_MIN_LEN} to {KEY_MAX_LEN} bytes ({}–{} hex digits), not {len}",
                2 * KEY_MIN_LEN,
                2 * KEY_MAX_LEN
            ),
            KeyError::NotHex => f.write_str("a fleet key is written as hex digits (0-9, a-f)"),
        }
    }
}

impl core::error::Error for KeyError {}

impl FleetKey {
    /// A key from its raw bytes.
    pub fn new(secret: &[u8]) -> Result<FleetKey, KeyError> {
        if !(KEY_MIN_LEN..=KEY_MAX_LEN).contains(&secret.len()) {
            return Err(KeyError::Length { len: secret.len() });
        }
        let mac = Hmac::<Sha256>::new_from_slice(secret)
            .map_err(|_| KeyError::Length { len: secret.len() })?;
        Ok(FleetKey { mac })
    }

    /// A key from hex text, as configuration files hold it
    /// (`openssl rand -hex 32` makes one).
    pub fn from_hex(text: &str) -> Result<FleetKey, KeyError> {
        let text = text.trim();
        if !text.len().is_multiple_of(2) || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(KeyError::NotHex);
        }
        let len = text.len() / 2;
        if !(KEY_MIN_LEN..=KEY_MAX_LEN).contains(&len) {
            return Err(KeyError::Length { len });
        }
        let mut secret = [0u8; KEY_MAX_LEN];
        hex::decode_to_slice(text, &mut secret[..len]).map_err(|_| KeyError::NotHex)?;
        let key = FleetKey::new(&secret[..len]);
        secret.fill(0);
        key
    }

    /// The tag of `payload`: the first [`TAG_LEN`] bytes of its HMAC-SHA256.
    pub fn tag(&self, payload: &[u8]) -> [u8; TAG_LEN] {
        let mut mac = self.mac.clone();
        mac.update(payload);
        let full = mac.finalize().into_bytes();
        let mut tag = [0u8; TAG_LEN];
        tag.copy_from_slice(&full[..TAG_LEN]);
        tag
    }

    /// Whether `tag` is `payload`'s, compared in constant time.
    pub fn verify(&self, payload: &[u8], tag: &[u8]) -> bool {
        let mut mac = self.mac.clone();
        mac.update(payload);
        tag.len() == TAG_LEN && mac.verify_truncated_left(tag).is_ok()
    }
}

impl fmt::Debug for FleetKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("FleetKey(<secret>)")
    }
}

/// Sequence numbers a [`ReplayWindow`] remembers below the highest one
/// seen: a frame delayed by up to this many later frames of the same sender
/// is still accepted.
pub const REPLAY_WINDOW: u32 = 64;

/// Which `(boot, seq)` pairs of one sender have been accepted, as an
/// IPsec-style sliding window (RFC 4303 §3.4.3): the highest sequence number
/// of the sender's current boot and a bit per each of the
/// [`REPLAY_WINDOW`] numbers below it.
///
/// A sender counts its boots (a number it keeps across restarts) and numbers
/// its frames from 1 in every boot, so a restarted sender is not mistaken for
/// a replay, and a frame of an earlier boot is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplayWindow {
    /// `None` until the first frame is accepted.
    current: Option<(u32, u32)>,
    /// Bit `i`: sequence number `top − i` was accepted.
    seen: u64,
}

/// Why a [`ReplayWindow`] refused a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Replayed {
    /// This `(boot, seq)` was accepted before.
    Duplicate,
    /// From an earlier boot of the sender, or too far below its latest
    /// sequence number to tell.
    Stale,
}

impl ReplayWindow {
    /// Accepts `(boot, seq)` if it was not accepted before, and remembers it.
    /// Call it only for frames whose tag verified: a forged frame must not
    /// move the window.
    pub fn accept(&mut self, boot: u32, seq: u32) -> Result<(), Replayed> {
        let Some((cur_boot, top)) = self.current else {
            self.restart(boot, seq);
            return Ok(());
        };
        if boot > cur_boot {
            self.restart(boot, seq);
            return Ok(());
        }
        if boot < cur_boot {
            return Err(Replayed::Stale);
        }
        if seq > top {
            let ahead = seq - top;
            self.seen = if ahead >= REPLAY_WINDOW {
                0
            } else {
                self.seen << ahead
            };
            self.seen |= 1;
            self.current = Some((boot, seq));
            return Ok(());
        }
        let back = top - seq;
        if back >= REPLAY_WINDOW {
            return Err(Replayed::Stale);
        }
        let bit = 1u64 << back;
        if self.seen & bit != 0 {
            return Err(Replayed::Duplicate);
        }
        self.seen |= bit;
        Ok(())
    }

    /// The sender's boot and highest sequence number accepted so far.
    pub fn latest(&self) -> Option<(u32, u32)> {
        self.current
    }

    fn restart(&mut self, boot: u32, seq: u32) {
        self.current = Some((boot, seq));
        self.seen = 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SECRET: [u8; 32] = [7; 32];

    #[test]
    fn tag_is_truncated_hmac_sha256() {
        // RFC 4231 test case 1: key 20 × 0x0b, data "Hi There"; the tag is
        // the first 16 bytes of its HMAC-SHA256.
        let key = FleetKey::new(&[0x0b; 20]).unwrap();
        let tag = key.tag(b"Hi There");
        let expected = [
            0xb0, 0x34, 0x4c, 0x61, 0xd8, 0xdb, 0x38, 0x53, 0x5c, 0xa8, 0xaf, 0xce, 0xaf, 0x0b,
            0xf1, 0x2b,
        ];
        assert_eq!(tag, expected);
        assert!(key.verify(b"Hi There", &expected));
        assert!(!key.verify(b"Hi there", &expected));
        assert!(!key.verify(b"Hi There", &expected[..12]));
    }

    #[test]
    fn keys_are_checked_and_never_shown() {
        assert_eq!(
            FleetKey::new(&[1; 15]).unwrap_err(),
            KeyError::Length { len: 15 }
        );
        assert_eq!(
            FleetKey::new(&[1; 65]).unwrap_err(),
            KeyError::Length { len: 65 }
        );
        assert_eq!(FleetKey::from_hex("0g").unwrap_err(), KeyError::NotHex);
        assert_eq!(FleetKey::from_hex("abc").unwrap_err(), KeyError::NotHex);
        assert_eq!(
            FleetKey::from_hex("abcd").unwrap_err(),
            KeyError::Length { len: 2 }
        );
        let hex_key = "07".repeat(32);
        let a = FleetKey::from_hex(&hex_key).unwrap();
        let b = FleetKey::new(&SECRET).unwrap();
        assert_eq!(a.tag(b"frame"), b.tag(b"frame"));
        let mut shown = heapless::String::<64>::new();
        core::fmt::write(&mut shown, format_args!("{a:?}")).unwrap();
        assert_eq!(shown, "FleetKey(<secret>)");
    }

    #[test]
    fn window_accepts_each_pair_once_and_tolerates_reordering() {
        let mut w = ReplayWindow::default();
        assert_eq!(w.accept(1, 10), Ok(()));
        assert_eq!(w.accept(1, 10), Err(Replayed::Duplicate));
        // Late but inside the window: once.
        assert_eq!(w.accept(1, 5), Ok(()));
        assert_eq!(w.accept(1, 5), Err(Replayed::Duplicate));
        assert_eq!(w.accept(1, 12), Ok(()));
        assert_eq!(w.accept(1, 11), Ok(()));
        assert_eq!(w.accept(1, 10), Err(Replayed::Duplicate));
        // Far ahead: the old ones fall out of the window and are refused.
        assert_eq!(w.accept(1, 12 + REPLAY_WINDOW), Ok(()));
        assert_eq!(w.accept(1, 12), Err(Replayed::Stale));
        assert_eq!(w.accept(1, 13), Ok(()));
        assert_eq!(w.latest(), Some((1, 12 + REPLAY_WINDOW)));
    }

    #[test]
    fn a_new_boot_restarts_the_window_and_old_boots_are_stale() {
        let mut w = ReplayWindow::default();
        for seq in 1..=100 {
            assert_eq!(w.accept(3, seq), Ok(()));
        }
        // The sender restarted: numbering starts again.
        assert_eq!(w.accept(4, 1), Ok(()));
        assert_eq!(w.accept(4, 2), Ok(()));
        // Frames captured before the restart are refused, even unseen ones.
        assert_eq!(w.accept(3, 101), Err(Replayed::Stale));
        assert_eq!(w.accept(3, 50), Err(Replayed::Stale));
        assert_eq!(w.accept(4, 1), Err(Replayed::Duplicate));
    }

    #[test]
    fn shifting_by_exactly_the_window_clears_it() {
        let mut w = ReplayWindow::default();
        assert_eq!(w.accept(0, 0), Ok(()));
        assert_eq!(w.accept(0, REPLAY_WINDOW - 1), Ok(()));
        assert_eq!(w.accept(0, 0), Err(Replayed::Duplicate));
        assert_eq!(w.accept(0, REPLAY_WINDOW), Ok(()));
        assert_eq!(w.accept(0, 0), Err(Replayed::Stale));
        assert_eq!(w.accept(0, u32::MAX), Ok(()));
        assert_eq!(w.accept(0, u32::MAX), Err(Replayed::Duplicate));
    }
}
