//! What a robot acts on.
pub mod config;
pub mod evaluate;
pub mod plan;
pub mod validate;

/// An error and its causes on one line, as a binary prints them (`{:#}`).
#[cfg(test)]
pub(crate) fn chain(e: &dyn std::error::Error) -> String {
    std::iter::successors(Some(e), |e| e.source())
        .map(|e| e.to_string())
        .collect::<Vec<_>>()
        .join(": ")
}
