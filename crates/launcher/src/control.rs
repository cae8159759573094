//! The launcher's control socket: `evgest status` and `evgest down` talk to a running
//! `evgest up` over `<run dir>/<cell>/control.sock`, one request line each.

use anyhow::{Context, Result};
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::time::Duration;

/// What a client asks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// Each stage's state, pid and restarts; the answer ends when the socket closes.
    Status,
    /// Stop the cell; the answer ("cell NAME stopped") comes once every stage has stopped.
    Down,
}

impl Request {
    fn line(self) -> &'static str {
        match self {
            Request::Status => "status",
            Request::Down => "down",
        }
    }
}

/// The longest request line read; a client that sends more gets no answer.
const MAX_REQUEST: u64 = 64;

/// Reads a client's request (waits at most a second for each read, reads at most
/// [`MAX_REQUEST`] bytes: the supervision loop is never held by a client); `None` for
/// anything else.
pub fn read_request(stream: &UnixStream) -> Option<Request> {
    stream.set_nonblocking(false).ok()?;
    stream.set_read_timeout(Some(Duration::from_secs(1))).ok()?;
    let mut line = String::new();
    BufReader::new(stream.take(MAX_REQUEST))
        .read_line(&mut line)
        .ok()?;
    [Request::Status, Request::Down]
        .into_iter()
        .find(|r| r.line() == line.trim())
}

/// Sends a request to the launcher of the cell whose folder is `dir`; returns its answer.
pub fn ask(dir: &Path, cell: &str, request: Request, timeout: Duration) -> Result<String> {
    let path = dir.join("control.sock");
    let mut stream = UnixStream::connect(&path).with_context(|| {
        format!(
            "cell {cell} is not up (no launcher answers on {}): start it with `evgest up CELL.toml`",
            path.display()
        )
    })?;
    stream.set_read_timeout(Some(timeout))?;
    writeln!(stream, "{}", request.line())?;
    let mut answer = String::new();
    stream
        .read_to_string(&mut answer)
        .with_context(|| format!("no answer from cell {cell}'s launcher within {timeout:?}"))?;
    Ok(answer)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_are_one_short_line() {
        let ask = |bytes: &[u8]| {
            let (mut client, server) = UnixStream::pair().unwrap();
            client.write_all(bytes).unwrap();
            drop(client);
            read_request(&server)
        };
        assert_eq!(ask(b"status\n"), Some(Request::Status));
        assert_eq!(ask(b"down\n"), Some(Request::Down));
        assert_eq!(ask(b"reboot\n"), None);
        // A client that sends without end and never a newline: read no further than
        // MAX_REQUEST bytes, at once (unbounded, the read would never return).
        let (mut client, server) = UnixStream::pair().unwrap();
        let writer = std::thread::spawn(move || {
            let chunk = [b'x'; 4096];
            while client.write_all(&chunk).is_ok() {}
        });
        let (done, answer) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let _ = done.send(read_request(&server));
        });
        let got = answer.recv_timeout(Duration::from_secs(2));
        assert_eq!(got, Ok(None), "the read must end by itself");
        let _ = writer.join();
    }
}
