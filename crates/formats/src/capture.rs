//! Datagram capture files: UDP datagrams recorded in arrival order, each as its length (a
//! little-endian `u32`) followed by its bytes. The datagrams captured from AEStream
//! (`tests/data/aestream/`) are stored this way; tests replay them to a live acquire and
//! the benchmarks decode them.

use crate::recording::Malformed;

/// The datagrams of a capture file, in order, borrowed from `bytes`.
pub fn datagrams(bytes: &[u8]) -> Result<Vec<&[u8]>, Malformed> {
    let mut out = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let at = bytes.len() - rest.len();
        let Some((len, tail)) = rest.split_first_chunk::<4>() else {
            return Err(Malformed(format!(
                "capture file cut short at byte {at}: {} bytes where a 4-byte datagram \
                 length belongs (datagram {})",
                rest.len(),
                out.len()
            )));
        };
        let n = u32::from_le_bytes(*len) as usize;
        if tail.len() < n {
            return Err(Malformed(format!(
                "capture file cut short: datagram {} at byte {at} says {n} bytes, {} remain",
                out.len(),
                tail.len()
            )));
        }
        let (datagram, tail) = tail.split_at(n);
        out.push(datagram);
        rest = tail;
    }
    Ok(out)
}

/// Appends one datagram to a capture file's bytes.
pub fn push(out: &mut Vec<u8>, datagram: &[u8]) {
    let n = u32::try_from(datagram.len()).expect("a UDP datagram is under 4 GiB");
    out.extend_from_slice(&n.to_le_bytes());
    out.extend_from_slice(datagram);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn datagrams_come_back_in_order() {
        let mut file = Vec::new();
        for d in [&b"abc"[..], &[], &[7; 300]] {
            push(&mut file, d);
        }
        let back = datagrams(&file).unwrap();
        assert_eq!(back, [&b"abc"[..], &[], &[7; 300]]);
        assert_eq!(datagrams(&[]).unwrap(), Vec::<&[u8]>::new());
    }

    #[test]
    fn a_cut_file_is_an_error_that_says_where() {
        let mut file = Vec::new();
        push(&mut file, b"abcdef");
        push(&mut file, b"gh");
        let err = datagrams(&file[..file.len() - 1]).unwrap_err();
        assert!(
            err.0
                .contains("datagram 1 at byte 10 says 2 bytes, 1 remain"),
            "{err}"
        );
        let err = datagrams(&file[..12]).unwrap_err();
        assert!(err.0.contains("at byte 10: 2 bytes"), "{err}");
    }
}
