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
    /// A processor for grey TBR images of `width × height` pixels, coloured in `order`.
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

    /// The channel order of the frames it makes.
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

/// The model frame of a TBR image without a single event: what a window is padded with
/// where a sequence is shorter than the window (the dataset builder, the robustness
/// evaluation).
pub fn empty_frame(width: u16, height: u16, order: ChannelOrder) -> Vec<f32> {
    let mut out = vec![0.0; FRAME_VALUES];
    FrameProcessor::new(width, height, order)
        .process(&vec![0; width as usize * height as usize], &mut out);
    out
}

/// Divides every value of `src` by the image's maximum into `out` (values in [0, 1], the
/// f32 division's quotient bit for bit); an all-zero image gives zeros.
pub fn normalize_by_max(src: &[u8], out: &mut [f32]) {
    let max = src.iter().copied().max().unwrap_or(0);
    if max == 0 {
        out.fill(0.0);
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (detected above).
        if unsafe { normalize_avx2(src, out, max) } {
            return;
        }
    }
    normalize_by_table(src, out, max);
}

/// One division per value that occurs rather than per pixel: the same quotients.
fn normalize_by_table(src: &[u8], out: &mut [f32], max: u8) {
    let m = max as f32;
    let mut quotient = [0f32; 256];
    for (v, q) in quotient.iter_mut().enumerate().take(max as usize + 1) {
        *q = v as f32 / m;
    }
    for (o, &v) in out.iter_mut().zip(src) {
        *o = quotient[v as usize];
    }
}

/// `v / m` as `q₀ = v·r` (`r = 1/m` rounded) corrected by the residual `v − q₀·m`, which a
/// fused multiply-add computes exactly: `q₀ + (v − q₀·m)·r`. Usually the correctly rounded
/// quotient; [`normalize_avx2`] checks that it is for every value before using it.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn by_reciprocal(v: f32, m: f32, r: f32) -> f32 {
    let q0 = v * r;
    let residual = (-q0).mul_add(m, v);
    residual.mul_add(r, q0)
}

/// [`normalize_by_max`] eight values at a time by [`by_reciprocal`], if that gives the
/// division's quotient `v / max` for every `v` up to `max` (checked first, with the same
/// fused operations; then the frame is the division's bit for bit); `false`, having written
/// nothing, if it does not.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn normalize_avx2(src: &[u8], out: &mut [f32], max: u8) -> bool {
    use core::arch::x86_64::*;
    let m = max as f32;
    let r = 1.0 / m;
    if !(0..=max).all(|v| by_reciprocal(v as f32, m, r).to_bits() == (v as f32 / m).to_bits()) {
        return false;
    }
    let n = src.len().min(out.len());
    let (vm, vr) = (_mm256_set1_ps(m), _mm256_set1_ps(r));
    let mut i = 0;
    while i + 8 <= n {
        // SAFETY: i + 8 ≤ n values are in `src` and `out`; unaligned loads and stores.
        unsafe {
            let bytes = _mm_loadl_epi64(src.as_ptr().add(i).cast());
            let v = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(bytes));
            let q0 = _mm256_mul_ps(v, vr);
            let residual = _mm256_fnmadd_ps(q0, vm, v);
            _mm256_storeu_ps(out.as_mut_ptr().add(i), _mm256_fmadd_ps(residual, vr, q0));
        }
        i += 8;
    }
    for (o, &v) in out[i..n].iter_mut().zip(&src[i..n]) {
        *o = by_reciprocal(v as f32, m, r);
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation_is_the_division_for_every_maximum_and_value() {
        // Every maximum, every value up to it, at every position of an 8-wide block and the
        // tail: the quotient of the division, bit for bit, whichever way it was computed.
        for max in 1..=255u8 {
            let src: Vec<u8> = (0..=max).chain((0..=max).rev()).chain([max; 5]).collect();
            let mut out = vec![0f32; src.len()];
            normalize_by_max(&src, &mut out);
            for (&v, &o) in src.iter().zip(&out) {
                assert_eq!(
                    o.to_bits(),
                    (v as f32 / max as f32).to_bits(),
                    "{v} / {max}"
                );
            }
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_vector_way_is_taken_and_gives_the_table_s_floats() {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return;
        }
        let mut taken = 0;
        for max in 1..=255u8 {
            let src: Vec<u8> = (0..=max).rev().chain(0..=max).collect();
            let (mut vector, mut table) = (vec![0f32; src.len()], vec![0f32; src.len()]);
            normalize_by_table(&src, &mut table, max);
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            if unsafe { normalize_avx2(&src, &mut vector, max) } {
                taken += 1;
                assert_eq!(
                    vector.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    table.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "max {max}"
                );
            }
        }
        // The reciprocal and one correction give the division's floats for every maximum.
        assert_eq!(taken, 255);
    }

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
