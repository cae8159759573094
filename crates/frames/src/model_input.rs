//! From a grey TBR image to the model's input frame: Jet → resize to 64×64 → ÷ maximum.

use crate::colormap::{self, ChannelOrder};
use crate::resize::Resizer;

/// Frame edge in pixels, as the model sees it.
pub const FRAME_SIDE: usize = 64;
/// Colour channels of a model frame.
pub const FRAME_CHANNELS: usize = 3;
/// f32 values in one model frame (64×64×3, HWC).
pub const FRAME_VALUES: usize = FRAME_SIDE * FRAME_SIDE * FRAME_CHANNELS;

/// Turns TBR images of one sensor size into 64×64×3 f32 frames (HWC, values in [0, 1]).
#[derive(Clone, Debug)]
pub struct FrameProcessor {
    lut: [[u8; 3]; 256],
    order: ChannelOrder,
    resizer: Resizer,
    small: Vec<u8>,
}

impl FrameProcessor {
    pub fn new(width: u16, height: u16, order: ChannelOrder) -> Self {
        FrameProcessor {
            lut: colormap::jet(order),
            order,
            resizer: Resizer::new(
                width as usize,
                height as usize,
                FRAME_SIDE,
                FRAME_SIDE,
                FRAME_CHANNELS,
            ),
            small: vec![0; FRAME_VALUES],
        }
    }

    pub fn channel_order(&self) -> ChannelOrder {
        self.order
    }

    /// Colours, resizes and normalises `grey` into `out` (64×64×3 values).
    pub fn process(&mut self, grey: &[u8], out: &mut [f32]) {
        // Jet of only the pixels the resize samples (bit for bit Jet, then resize).
        self.resizer.resize_lut(grey, &self.lut, &mut self.small);
        normalize_by_max(&self.small, out);
    }

    /// The 8-bit 64×64×3 image of the last [`FrameProcessor::process`] call, before ÷ max.
    pub fn last_resized(&self) -> &[u8] {
        &self.small
    }
}

/// Divides by the image's maximum; an all-zero image stays zero.
/// The model frame of a TBR image without a single event: what a window is padded with
/// where a sequence is shorter than the window (the dataset builder, the robustness
/// evaluation).
pub fn empty_frame(width: u16, height: u16, order: ChannelOrder) -> Vec<f32> {
    let mut out = vec![0.0; FRAME_VALUES];
    FrameProcessor::new(width, height, order)
        .process(&vec![0; width as usize * height as usize], &mut out);
    out
}

pub fn normalize_by_max(src: &[u8], out: &mut [f32]) {
    let max = src.iter().copied().max().unwrap_or(0);
    if max == 0 {
        out.fill(0.0);
        return;
    }
    // One division per value that occurs rather than per pixel: the same quotients.
    let m = max as f32;
    let mut quotient = [0f32; 256];
    for (v, q) in quotient.iter_mut().enumerate().take(max as usize + 1) {
        *q = v as f32 / m;
    }
    for (o, &v) in out.iter_mut().zip(src) {
        *o = quotient[v as usize];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation_by_hand() {
        let mut out = [9.0f32; 3];
        normalize_by_max(&[0, 50, 200], &mut out);
        assert_eq!(out, [0.0, 0.25, 1.0]);
        normalize_by_max(&[0, 0, 0], &mut out);
        assert_eq!(out, [0.0; 3]);
    }

    #[test]
    fn the_empty_frame_is_the_frame_of_an_empty_image() {
        let mut p = FrameProcessor::new(240, 180, ChannelOrder::Rgb);
        let mut out = vec![0.0; FRAME_VALUES];
        p.process(&vec![0; 240 * 180], &mut out);
        assert_eq!(empty_frame(240, 180, ChannelOrder::Rgb), out);
        assert!(out.chunks(3).all(|c| c == [0.0, 0.0, 1.0]));
    }

    #[test]
    fn an_empty_tbr_frame_is_jet_blue_everywhere() {
        // Grey 0 is Jet's dark blue, so an idle frame is blue at 128/128 = 1.0 in B.
        let mut p = FrameProcessor::new(240, 180, ChannelOrder::Bgr);
        let mut out = vec![0.0; FRAME_VALUES];
        p.process(&vec![0; 240 * 180], &mut out);
        assert!(out.chunks(3).all(|c| c == [1.0, 0.0, 0.0]));
    }
}
