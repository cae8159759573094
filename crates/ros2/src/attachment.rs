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
    /// The publisher's sequence number of the sample, from 1.
    pub sequence_number: i64,
    /// When the sample was published (source time), UNIX ns.
    pub source_timestamp_ns: i64,
    /// The publisher's GID ([`gid()`]).
    pub gid: [u8; GID_LEN],
}

impl Attachment {
    /// The attachment's [`ATTACHMENT_LEN`] bytes, laid out as rmw_zenoh reads them.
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

/// A publisher's GID as rmw_zenoh makes it (`Entity::Entity` in its
/// `liveliness_utils.cpp`): the XXH3-128 of the publisher's liveliness token, its low
/// 64 bits then its high 64 bits, each in the machine's (little-endian) order. So
/// `ros2 topic info -v` and a subscriber's `message_info.publisher_gid` agree on it.
pub fn gid(token: &str) -> [u8; GID_LEN] {
    let hash = twox_hash::XxHash3_128::oneshot(token.as_bytes());
    let mut gid = [0u8; GID_LEN];
    gid[..8].copy_from_slice(&(hash as u64).to_le_bytes());
    gid[8..].copy_from_slice(&((hash >> 64) as u64).to_le_bytes());
    gid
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

    #[test]
    fn a_gid_is_xxh3_128_low_half_first() {
        // XXH3-128 of no bytes, from xxHash's own test vectors: high 99aa06d3014798d8,
        // low 6001c324468d497f.
        let mut want = 0x6001_c324_468d_497fu64.to_le_bytes().to_vec();
        want.extend(0x99aa_06d3_0147_98d8u64.to_le_bytes());
        assert_eq!(gid("").to_vec(), want);
    }
}
