//! What a robot acts on: the logic between raw classifications and a decision, the same in
//! the live bridge and in offline evaluation.
//!
//! How the parts connect: [`validate::Validator`] smooths the class probabilities, gates
//! them on confidence and a minimum dwell time, and says `uncertain` when no action is
//! trustworthy; [`plan::PlanTracker`] follows the validated actions through an assembly plan
//! and says what comes next; [`config::Config`] reads both from one TOML file; [`evaluate`]
//! scores a stream of decisions against ground truth as a robot lives it, and [`online`]
//! a continuous stream's episodes (onset-to-decision latency, false triggers, flicker,
//! uncertain time) and the calibration of its confidences.
//! [`derive`](mod@derive) runs the validator and the plan on the bridge's classification
//! stream, one model's at a time, and makes the `action` and `next` payloads; [`payload`]
//! holds every JSON payload the bridge publishes, with its schema. `schema_check` (test
//! support, with the `schema-check` feature) checks payloads against those schemas.
//!
//! ```
//! use evgest_robot::config::Config;
//! use evgest_robot::plan::PlanTracker;
//! use evgest_robot::validate::{State, Validator};
//!
//! let config = Config::parse(
//!     "[validation]\nmin_dwell_ms = 300\n[plan]\nsteps = [\"pick\", \"place\"]\n",
//!     std::path::Path::new("."),
//! )
//! .unwrap();
//! let mut validator = Validator::new(config.validation.unwrap());
//! let mut plan = PlanTracker::new(config.plan.unwrap());
//! // Classes idle, pick: a confident "pick" every 200 ms of sensor time.
//! let mut states = Vec::new();
//! for k in 0..5 {
//!     states.push(validator.push(k * 200_000, &[0.1, 0.9]).state);
//! }
//! // Uncertain until "pick" has held for the dwell time, then "pick".
//! assert_eq!(states[0], State::Uncertain);
//! assert_eq!(states[4], State::Action(1));
//! plan.observe("pick");
//! assert_eq!(plan.position().expected_next.as_deref(), Some("place"));
//! ```

#![deny(missing_docs)]

pub mod config;
pub mod derive;
pub mod evaluate;
pub mod online;
pub mod payload;
pub mod plan;
/// Test support, not the robot API: the JSON Schema subset checker the payload tests use,
/// and with the `schema-check` feature the integration tests.
#[cfg(any(test, feature = "schema-check"))]
pub mod schema_check;
pub mod validate;

/// An error and its causes on one line, as a binary prints them (`{:#}`).
#[cfg(test)]
pub(crate) fn chain(e: &dyn std::error::Error) -> String {
    std::iter::successors(Some(e), |e| e.source())
        .map(|e| e.to_string())
        .collect::<Vec<_>>()
        .join(": ")
}
