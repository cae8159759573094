//! Datagrams the kernel dropped because acquire's receive buffer was full.
//!
//! UDP gives no error for these: without a sequence number (SPIF) they would vanish
//! silently. Linux counts them per socket in `/proc/self/net/udp{,6}` (the `drops` column);
//! acquire reads that for its socket's inode once per stats interval.

use std::os::fd::AsRawFd;

/// Reads the kernel's drop counter of one socket.
pub struct KernelDrops {
    inode: Option<u64>,
}

impl KernelDrops {
    pub fn new(socket: &impl AsRawFd) -> Self {
        let link = std::fs::read_link(format!("/proc/self/fd/{}", socket.as_raw_fd())).ok();
        let inode = link
            .and_then(|l| l.to_str().map(str::to_owned))
            .and_then(|l| l.strip_prefix("socket:[")?.strip_suffix(']')?.parse().ok());
        KernelDrops { inode }
    }

    /// Datagrams dropped since the socket was opened (`None` where /proc does not tell).
    pub fn read(&self) -> Option<u64> {
        let inode = self.inode?;
        ["/proc/self/net/udp", "/proc/self/net/udp6"]
            .iter()
            .filter_map(|p| std::fs::read_to_string(p).ok())
            .find_map(|text| drops_of(&text, inode))
    }
}

/// The `drops` column of the line whose `inode` column is `inode`.
fn drops_of(proc_net_udp: &str, inode: u64) -> Option<u64> {
    proc_net_udp.lines().skip(1).find_map(|line| {
        let f: Vec<&str> = line.split_whitespace().collect();
        // sl local rem st tx:rx tr:when retrnsmt uid timeout inode ref pointer drops
        (f.len() >= 13 && f[9].parse() == Ok(inode)).then(|| f[12].parse().ok())?
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_line_of_the_inode() {
        let text = "   sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref pointer drops\n\
            12972: 0100007F:BD24 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 268975 2 000000001d11c8cd 0\n\
            12973: 0100007F:0D05 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 268999 2 000000001d11c8ce 17\n";
        assert_eq!(drops_of(text, 268999), Some(17));
        assert_eq!(drops_of(text, 268975), Some(0));
        assert_eq!(drops_of(text, 1), None);
    }

    #[test]
    fn reads_its_own_socket() {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        assert_eq!(KernelDrops::new(&s).read(), Some(0));
    }
}
