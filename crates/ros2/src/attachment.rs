//! The attachment rmw_zenoh (Jazzy 0.2.4 and later) puts on every sample and its
//! subscribers require: the publisher's sequence number (i64, from 1), the source time
//! (i64 UNIX ns) and the publisher's GID (16 bytes), in zenoh-ext's serialisation: the two
//! integers little-endian, then the array with its LEB128 length (one byte, 16) in front.
//! A sample without it is dropped by rmw_zenoh with an error, so every sample carries one.

/// Bytes of an attachment.
pub const ATTACHMENT_LEN: usize = 8 + 8 + 1 + GID_LEN;
/// Bytes of a publisher GID.
pub const GID_LEN: usize = 16;

/// One sample's attachment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    pub sequence_number: i64,
    pub source_timestamp_ns: i64,
    pub gid: [u8; GID_LEN],
}

impl Attachment {
    pub fn to_bytes(&self) -> [u8; ATTACHMENT_LEN] {
        let mut b = [0u8; ATTACHMENT_LEN];
        b[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        b[16] = GID_LEN as u8;
        b[17..].copy_from_slice(&self.gid);
        b
    }

    /// Reads an attachment; `None` when the bytes are not one.
    pub fn from_bytes(b: &[u8]) -> Option<Attachment> {
        if b.len() != ATTACHMENT_LEN || b[16] != GID_LEN as u8 {
            return None;
        }
        Some(Attachment {
            sequence_number: i64::from_le_bytes(b[..8].try_into().ok()?),
            source_timestamp_ns: i64::from_le_bytes(b[8..16].try_into().ok()?),
            gid: b[17..].try_into().ok()?,
        })
    }
}

/// A publisher's GID: 16 bytes that name it, taken from the SHA-256 of its liveliness
/// token (rmw_zenoh hashes the token too, with XXH3; subscribers only pass the GID on to
/// the application as the message's publisher).
pub fn gid(token: &str) -> [u8; GID_LEN] {
    use sha2::Digest;
    let digest = sha2::Sha256::digest(token.as_bytes());
    digest[..GID_LEN].try_into().expect("SHA-256 is 32 bytes")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_is_zenoh_exts_serialisation_of_two_i64_and_a_16_byte_array() {
        let a = Attachment {
            sequence_number: 1,
            source_timestamp_ns: 0x0102_0304_0506_0708,
            gid: [0xAB; GID_LEN],
        };
        let b = a.to_bytes();
        assert_eq!(b.len(), 33);
        assert_eq!(&b[..8], &[1, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(&b[8..16], &[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(b[16], 16);
        assert_eq!(Attachment::from_bytes(&b), Some(a));
        assert_eq!(Attachment::from_bytes(&b[..32]), None);
    }

    #[test]
    fn gids_differ_per_publisher_and_stay_the_same_for_one() {
        assert_eq!(gid("a"), gid("a"));
        assert_ne!(gid("a"), gid("b"));
    }
}
