//! The event every decoder produces: one DVS event in image coordinates with 64-bit time.
//!
//! It is also the payload of the pipeline's event batches, so it is `#[repr(C)]` with no
//! padding, and with the `zero-copy` feature (which the pipeline crate turns on) it is
//! iceoryx2's `ZeroCopySend`; without the feature this crate needs nothing of iceoryx2.

#[cfg(feature = "zero-copy")]
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// One DVS event in image coordinates (column `x`, row `y`, row 0 at the top).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct Event {
    /// Unwrapped sensor time in µs within the batch's epoch.
    pub t: i64,
    /// Column in pixels, 0 at the left.
    pub x: u16,
    /// Row in pixels, 0 at the top.
    pub y: u16,
    /// 1 = ON, 0 = OFF.
    pub on: u8,
    /// Explicit padding to 16 bytes, so none is hidden; [`Event::new`] sets it to zero.
    pub _pad: [u8; 3],
}

impl Event {
    /// An event at time `t` (µs) and pixel (`x`, `y`); `on` is the polarity, true = ON.
    pub fn new(t: i64, x: u16, y: u16, on: bool) -> Event {
        Event {
            t,
            x,
            y,
            on: on as u8,
            _pad: [0; 3],
        }
    }
}
