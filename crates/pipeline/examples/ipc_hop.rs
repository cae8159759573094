//! Where the time of one shared-memory hop goes: acquire's publish of an event batch, step
//! by step (subscriber count, loan, header and copy, send, notify), on a real events
//! service with one subscriber that drains it, in a tight loop and at the live pipeline's
//! pace (a batch every 10 ms, the cache cold in between), with p50 and p99 of each step.
//!
//! `cargo run --release -p evgest-pipeline --example ipc_hop [-- EVENTS]`

use evgest_pipeline::ipc::{self, Names};
use evgest_wire::{BatchHeader, Event};
use std::time::{Duration, Instant};

const STEPS: [&str; 6] = [
    "subscribers",
    "loan",
    "header+copy",
    "send",
    "notify",
    "all",
];

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = std::env::args()
        .nth(1)
        .map_or(1000, |a| a.parse().expect("EVENTS"));
    let node = ipc::node("evgest-ipc-hop")?;
    let names = Names::new(&format!("evgest-ipc-hop-{}", std::process::id()));
    let sender = ipc::events_sender(&node, &names)?;
    // The subscriber: in the same thread (drained after each batch), or in a thread of its
    // own that waits on the listener as the framer does (a notify then wakes it).
    let receiver = ipc::events_receiver(&node, &names)?;
    let waiting = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let events = vec![Event::new(12345, 3, 4, true); n];
    // A cache-sized buffer touched between batches at the live pace: what the rest of a
    // stage (and the other stages) do to the cache between two publishes.
    let mut other = vec![0u8; 8 << 20];
    for (label, pause, waiter) in [
        ("tight loop", None, false),
        (
            "every 10 ms, cache flushed",
            Some(Duration::from_millis(10)),
            false,
        ),
        (
            "every 10 ms, a waiting subscriber woken",
            Some(Duration::from_millis(10)),
            true,
        ),
    ] {
        let woken = waiter.then(|| {
            let prefix = format!("evgest-ipc-hop-{}", std::process::id());
            let waiting = std::sync::Arc::clone(&waiting);
            std::thread::spawn(move || {
                let node = ipc::node("evgest-ipc-hop-rx").unwrap();
                let rx = ipc::events_receiver(&node, &Names::new(&prefix)).unwrap();
                let mut got = 0usize;
                while waiting.load(std::sync::atomic::Ordering::Relaxed) {
                    let _ = rx.listener.timed_wait(|_| {}, Duration::from_millis(50));
                    while rx.receive().unwrap().is_some() {
                        got += 1;
                    }
                }
                got
            })
        });
        if woken.is_some() {
            std::thread::sleep(Duration::from_millis(200));
        }
        let rounds = if pause.is_some() { 500 } else { 20_000 };
        let mut times: Vec<Vec<f64>> = vec![Vec::with_capacity(rounds); STEPS.len()];
        for round in 0..rounds {
            if let Some(p) = pause {
                std::thread::sleep(p);
                for b in other.iter_mut().step_by(64) {
                    *b = b.wrapping_add(round as u8);
                }
            }
            let t0 = Instant::now();
            let subs = sender.subscribers();
            let t1 = Instant::now();
            let mut sample = sender.publisher.loan_slice_uninit(n)?;
            let t2 = Instant::now();
            *sample.user_header_mut() = BatchHeader::default();
            let sample = sample.write_from_slice(&events);
            let t3 = Instant::now();
            let delivered = sample.send()?;
            let t4 = Instant::now();
            sender.notify();
            let t5 = Instant::now();
            assert_eq!(subs, delivered);
            for (i, (a, b)) in [(t0, t1), (t1, t2), (t2, t3), (t3, t4), (t4, t5), (t0, t5)]
                .into_iter()
                .enumerate()
            {
                times[i].push((b - a).as_secs_f64() * 1e6);
            }
            while receiver.receive()?.is_some() {}
        }
        if let Some(w) = woken {
            waiting.store(false, std::sync::atomic::Ordering::Relaxed);
            w.join().unwrap();
        }
        println!(
            "{n} events ({} KB), {label}, {rounds} batches:",
            n * 16 / 1000
        );
        for (name, t) in STEPS.iter().zip(times.iter_mut()) {
            println!(
                "  {name:<12} p50 {:>7.2} µs  p99 {:>7.2} µs",
                percentile(t, 0.5),
                percentile(t, 0.99)
            );
        }
    }
    Ok(())
}
