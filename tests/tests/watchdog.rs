//! The systemd watchdog heartbeat comes from the stage's main loop: `Watchdog::tick` sends
//! WATCHDOG=1 at half the period only while the loop calls it, so a loop that is stuck (in
//! a process that is otherwise alive) stops the heartbeats and systemd restarts the stage.
//! Its own test binary: it sets the notify variables for this process.

use evgest_pipeline::runtime::Watchdog;
use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

fn beats(socket: &UnixDatagram) -> usize {
    let mut buf = [0u8; 256];
    let mut n = 0;
    while let Ok(len) = socket.recv(&mut buf) {
        n += String::from_utf8_lossy(&buf[..len])
            .matches("WATCHDOG=1")
            .count();
    }
    n
}

#[test]
fn heartbeats_stop_when_the_loop_stops_ticking() {
    let dir = std::env::temp_dir().join(format!("evgest-watchdog-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("notify.sock");
    let _ = std::fs::remove_file(&path);
    let socket = UnixDatagram::bind(&path).unwrap();
    socket.set_nonblocking(true).unwrap();
    // SAFETY: this test binary has one test and no other thread reads the environment.
    unsafe {
        std::env::set_var("NOTIFY_SOCKET", &path);
        std::env::set_var("WATCHDOG_USEC", "100000");
    }
    let mut watchdog = Watchdog::from_env();
    // A loop that runs: a heartbeat every 50 ms.
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(500) {
        watchdog.tick();
        std::thread::sleep(Duration::from_millis(5));
    }
    let running = beats(&socket);
    assert!(
        (8..=11).contains(&running),
        "{running} heartbeats in 500 ms"
    );
    // A stuck loop (the process lives on, the loop never ticks): none.
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(beats(&socket), 0, "no heartbeat without the loop");
    // Running again: at once.
    watchdog.tick();
    assert_eq!(beats(&socket), 1);
}
