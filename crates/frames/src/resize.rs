//! Bilinear resize of 8-bit interleaved images with OpenCV's `INTER_LINEAR` semantics.
//!
//! OpenCV maps destination pixel centres to the source with `(d + 0.5)·scale − 0.5`, clamps
//! at the borders, and for 8-bit images computes in fixed point: 11-bit weights, a
//! horizontal pass into `i32`, then a vertical pass that rounds like its SIMD kernel
//! (`((h0>>4)·b0 >> 16) + ((h1>>4)·b1 >> 16) + 2) >> 2`). Reproducing that arithmetic makes
//! the result equal to `cv2.resize(img, (w, h))` bit for bit (tested against fixtures made
//! with OpenCV), so models trained in Python see the same frames.

const COEF_BITS: u32 = 11;
const COEF_SCALE: f32 = (1 << COEF_BITS) as f32;

/// One axis of the mapping: source index and the two fixed-point weights per output index.
#[derive(Clone, Debug)]
struct Axis {
    /// First source index (may be −1 on the vertical axis, clamped when read).
    src: Vec<i64>,
    w0: Vec<i32>,
    w1: Vec<i32>,
    /// The second source index, clamped to the image (what the horizontal pass reads).
    src1: Vec<usize>,
}

impl Axis {
    /// `reset_edges`: OpenCV zeroes the fraction at the borders horizontally; vertically it
    /// only clamps the two source rows and keeps the fraction (matters when upscaling).
    fn new(src_len: usize, dst_len: usize, reset_edges: bool) -> Axis {
        let scale = src_len as f64 / dst_len as f64;
        let mut axis = Axis {
            src: vec![],
            w0: vec![],
            w1: vec![],
            src1: vec![],
        };
        for d in 0..dst_len {
            let f = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let mut s = f.floor() as i64;
            let mut frac = f - s as f32;
            if reset_edges && s < 0 {
                s = 0;
                frac = 0.0;
            }
            if reset_edges && s >= src_len as i64 - 1 {
                s = src_len as i64 - 1;
                frac = 0.0;
            }
            axis.src.push(s);
            axis.w0
                .push(((1.0 - frac) * COEF_SCALE).round_ties_even() as i32);
            axis.w1.push((frac * COEF_SCALE).round_ties_even() as i32);
        }
        let last = src_len as i64 - 1;
        axis.src1 = axis
            .src
            .iter()
            .map(|&s| (s + 1).clamp(0, last) as usize)
            .collect();
        axis
    }
}

/// A precomputed resize from one image size to another, for `channels` interleaved bytes.
#[derive(Clone, Debug)]
pub struct Resizer {
    src_w: usize,
    src_h: usize,
    dst_w: usize,
    dst_h: usize,
    channels: usize,
    x: Axis,
    y: Axis,
    rows: [Vec<i32>; 2],
    /// [`Resizer::resize_lut`]'s horizontal rows `>> 4`, in 16 bits: what its vertical
    /// pass reads (buffer 0 the upper source row, 1 the lower).
    rows16: [Vec<i16>; 2],
    row_of: [usize; 2],
    /// The horizontal taps of [`Resizer::resize_lut`], one record a column: first and second
    /// source column (both inside the row) and their weights, read as one stream.
    taps: Vec<Tap>,
}

/// One output column's horizontal taps.
#[derive(Clone, Copy, Debug)]
struct Tap {
    s0: u32,
    s1: u32,
    a0: u32,
    a1: u32,
}

impl Resizer {
    /// A resize from `src_w × src_h` to `dst_w × dst_h` pixels of `channels` bytes each.
    /// Panics if any of them is 0.
    pub fn new(src_w: usize, src_h: usize, dst_w: usize, dst_h: usize, channels: usize) -> Self {
        assert!(src_w > 0 && src_h > 0 && dst_w > 0 && dst_h > 0 && channels > 0);
        let x = Axis::new(src_w, dst_w, true);
        let r = Resizer {
            src_w,
            src_h,
            dst_w,
            dst_h,
            channels,
            taps: (0..dst_w)
                .map(|d| Tap {
                    s0: x.src[d] as u32,
                    s1: x.src1[d] as u32,
                    a0: x.w0[d] as u32,
                    a1: x.w1[d] as u32,
                })
                .collect(),
            x,
            y: Axis::new(src_h, dst_h, false),
            rows: [vec![0; dst_w * channels], vec![0; dst_w * channels]],
            rows16: [vec![0; dst_w * channels], vec![0; dst_w * channels]],
            row_of: [usize::MAX; 2],
        };
        // What `hpass_lut`'s unchecked reads rely on.
        assert!(r.taps.iter().all(|t| (t.s0.max(t.s1) as usize) < src_w));
        r
    }

    /// The source image's `(width, height)`, pixels.
    pub fn src_size(&self) -> (usize, usize) {
        (self.src_w, self.src_h)
    }

    /// Horizontal pass of source row `r` into buffer `slot`.
    fn hpass(&mut self, src: &[u8], r: usize, slot: usize) {
        if self.row_of[slot] == r {
            return;
        }
        let c = self.channels;
        let row = &src[r * self.src_w * c..(r + 1) * self.src_w * c];
        let out = &mut self.rows[slot];
        for d in 0..self.dst_w {
            let s = self.x.src[d] as usize * c;
            let (a0, a1) = (self.x.w0[d], self.x.w1[d]);
            let s1 = if s + c < row.len() { s + c } else { s };
            for k in 0..c {
                out[d * c + k] = row[s + k] as i32 * a0 + row[s1 + k] as i32 * a1;
            }
        }
        self.row_of[slot] = r;
    }

    /// Resizes `src` (`src_h × src_w × channels`) into `dst` (`dst_h × dst_w × channels`).
    pub fn resize(&mut self, src: &[u8], dst: &mut [u8]) {
        assert_eq!(
            src.len(),
            self.src_w * self.src_h * self.channels,
            "source size"
        );
        assert_eq!(
            dst.len(),
            self.dst_w * self.dst_h * self.channels,
            "destination size"
        );
        self.row_of = [usize::MAX; 2];
        let n = self.dst_w * self.channels;
        for d in 0..self.dst_h {
            let last = self.src_h as i64 - 1;
            let r0 = self.y.src[d].clamp(0, last) as usize;
            let r1 = (self.y.src[d] + 1).clamp(0, last) as usize;
            // Keep a row already computed for the previous output row.
            let (slot0, slot1) = if self.row_of[1] == r0 { (1, 0) } else { (0, 1) };
            self.hpass(src, r0, slot0);
            self.hpass(src, r1, slot1);
            let (b0, b1) = (self.y.w0[d], self.y.w1[d]);
            let (h0, h1) = (&self.rows[slot0], &self.rows[slot1]);
            for i in 0..n {
                let v = (((h0[i] >> 4) * b0) >> 16) + (((h1[i] >> 4) * b1) >> 16) + 2;
                dst[d * n + i] = (v >> 2).clamp(0, 255) as u8;
            }
        }
    }
}

impl Resizer {
    /// The resize of `lut` applied to `grey` (a three-channel result), without colouring
    /// the whole image first: only the source pixels the resize samples (two rows and two
    /// columns per output pixel) are looked up. Bit for bit what [`crate::colormap::apply`]
    /// then [`Resizer::resize`] give; a TBR frame is 240×180 but the resize reads 128 of its
    /// rows and 128 of its columns.
    pub fn resize_lut(&mut self, grey: &[u8], lut: &[[u8; 3]; 256], dst: &mut [u8]) {
        assert_eq!(self.channels, 3, "a colour table gives three channels");
        assert_eq!(grey.len(), self.src_w * self.src_h, "source size");
        assert_eq!(dst.len(), self.dst_w * self.dst_h * 3, "destination size");
        self.row_of = [usize::MAX; 2];
        // Packed per call on the stack: measured 1.2 µs faster per frame than one table
        // kept in the frame processor (14.7 vs 13.4 µs), the 256 entries costing less.
        let mut packed = [0u64; 256];
        for (p, c) in packed.iter_mut().zip(lut) {
            *p = c[0] as u64 | (c[1] as u64) << 21 | (c[2] as u64) << 42;
        }
        let n = self.dst_w * 3;
        let last = self.src_h as i64 - 1;
        for d in 0..self.dst_h {
            let r0 = self.y.src[d].clamp(0, last) as usize;
            let r1 = (self.y.src[d] + 1).clamp(0, last) as usize;
            self.hpass_lut(grey, &packed, r0, r1);
            // In 16 bits, as OpenCV's SIMD kernel: a horizontal value is at most
            // 255 · 2049 (weights rounded apart may sum to 2049), so h >> 4 ≤ 32 655 fits,
            // and (h >> 4) · b >> 16 is a multiply-high (eight at a time even with SSE2).
            let (b0, b1) = (self.y.w0[d] as i16, self.y.w1[d] as i16);
            let (h0, h1) = (&self.rows16[0][..n], &self.rows16[1][..n]);
            vertical_row(h0, h1, b0, b1, &mut dst[d * n..(d + 1) * n]);
        }
    }

    /// The horizontal pass of rows `r0` and `r1` (into buffers 0 and 1; a row already in
    /// a buffer is moved, not recomputed) through `packed`, straight into 16 bits (`>> 4`,
    /// what the vertical pass reads), without a branch: the three channels of a table entry
    /// are packed in one `u64`, 21 bits apart, so `p0·w0 + p1·w1` is two multiplies for all
    /// three (a lane holds at most 255 · 2049 · 2 < 2²¹: no lane overflows into the next),
    /// the same integers as channel by channel. Both rows share each column's taps.
    fn hpass_lut(&mut self, grey: &[u8], packed: &[u64; 256], r0: usize, r1: usize) {
        if self.row_of == [r0, r1] {
            return;
        }
        if self.row_of[1] == r0 {
            self.rows16.swap(0, 1);
            self.row_of = [r0, usize::MAX];
        }
        let w = self.src_w;
        let (row0, row1) = (&grey[r0 * w..(r0 + 1) * w], &grey[r1 * w..(r1 + 1) * w]);
        let [out0, out1] = &mut self.rows16;
        const LANE: u64 = (1 << 21) - 1;
        let put = |px: &mut [i16], v: u64| {
            px[0] = ((v & LANE) >> 4) as i16;
            px[1] = (((v >> 21) & LANE) >> 4) as i16;
            px[2] = ((v >> 42) >> 4) as i16;
        };
        // Every tap's columns are inside the row (asserted in `new`; neither changes after),
        // so reading them unchecked is sound; checked reads cost a compare and a branch each.
        let sample = |row: &[u8], t: &Tap| {
            // SAFETY: s0, s1 < src_w = row.len() (asserted in `new`).
            let (g0, g1) = unsafe {
                (
                    *row.get_unchecked(t.s0 as usize),
                    *row.get_unchecked(t.s1 as usize),
                )
            };
            packed[g0 as usize] * t.a0 as u64 + packed[g1 as usize] * t.a1 as u64
        };
        if self.row_of[0] != r0 {
            for ((px0, px1), t) in out0
                .chunks_exact_mut(3)
                .zip(out1.chunks_exact_mut(3))
                .zip(&self.taps)
            {
                put(px0, sample(row0, t));
                put(px1, sample(row1, t));
            }
        } else {
            for (px1, t) in out1.chunks_exact_mut(3).zip(&self.taps) {
                put(px1, sample(row1, t));
            }
        }
        self.row_of = [r0, r1];
    }
}

/// One output row of the vertical pass in 16 bits:
/// `clamp((mul_hi(h0, b0) + mul_hi(h1, b1) + 2) >> 2, 0, 255)`, `mul_hi(h, b) = (h·b) >> 16`.
/// On x86-64, eight values at a time with SSE2 (every x86-64 has it), as OpenCV does;
/// the compiler does not find the multiply-high itself.
fn vertical_row(h0: &[i16], h1: &[i16], b0: i16, b1: i16, out: &mut [u8]) {
    assert!(h0.len() >= out.len() && h1.len() >= out.len());
    #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    {
        use core::arch::x86_64::*;
        // SAFETY: SSE2 is part of x86-64, so these instructions exist on every such CPU.
        let (vb0, vb1, two) =
            unsafe { (_mm_set1_epi16(b0), _mm_set1_epi16(b1), _mm_set1_epi16(2)) };
        while done + 8 <= out.len() {
            // SAFETY: SSE2 as above; `done + 8` values are in `h0`, `h1` and `out`
            // (asserted above); the loads and stores are unaligned ones.
            unsafe {
                let a = _mm_loadu_si128(h0.as_ptr().add(done).cast());
                let b = _mm_loadu_si128(h1.as_ptr().add(done).cast());
                let v = _mm_add_epi16(
                    _mm_add_epi16(_mm_mulhi_epi16(a, vb0), _mm_mulhi_epi16(b, vb1)),
                    two,
                );
                // packus saturates to 0..=255: the clamp.
                let bytes = _mm_packus_epi16(_mm_srai_epi16(v, 2), _mm_setzero_si128());
                _mm_storel_epi64(out.as_mut_ptr().add(done).cast(), bytes);
            }
            done += 8;
        }
    }
    vertical_row_portable(&h0[done..], &h1[done..], b0, b1, &mut out[done..]);
}

/// [`vertical_row`] one value at a time, on any CPU: the tail of the x86-64 path, and the
/// whole row elsewhere (aarch64); 16-bit sums wrap as SSE2's `paddw` does.
fn vertical_row_portable(h0: &[i16], h1: &[i16], b0: i16, b1: i16, out: &mut [u8]) {
    let mul_hi = |h: i16, b: i16| ((h as i32 * b as i32) >> 16) as i16;
    for ((o, &v0), &v1) in out.iter_mut().zip(h0).zip(h1) {
        let v = mul_hi(v0, b0).wrapping_add(mul_hi(v1, b1)).wrapping_add(2);
        *o = (v >> 2).clamp(0, 255) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_vector_and_portable_vertical_rows_agree_on_every_kind_of_input() {
        // Whichever path this CPU takes (SSE2 on x86-64, the portable loop elsewhere), the
        // same bytes as the portable loop, for rows of every length around the 8-wide
        // blocks and 16-bit values across their whole range (sums that wrap included).
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state as i16
        };
        for len in 0..40 {
            for _ in 0..50 {
                let h0: Vec<i16> = (0..len).map(|_| next()).collect();
                let h1: Vec<i16> = (0..len).map(|_| next()).collect();
                let (b0, b1) = (next(), next());
                let (mut fast, mut portable) = (vec![0u8; len], vec![0u8; len]);
                vertical_row(&h0, &h1, b0, b1, &mut fast);
                vertical_row_portable(&h0, &h1, b0, b1, &mut portable);
                assert_eq!(fast, portable, "len {len}");
            }
        }
    }

    #[test]
    fn resizing_through_the_table_equals_colouring_then_resizing() {
        use crate::colormap::{ChannelOrder, apply, jet};
        let lut = jet(ChannelOrder::Bgr);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for (w, h, density) in [(240, 180, 4), (240, 180, 64), (346, 260, 16), (64, 64, 2)] {
            let grey: Vec<u8> = (0..w * h)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    if state.is_multiple_of(density) {
                        (state >> 32) as u8
                    } else {
                        0
                    }
                })
                .collect();
            let mut coloured = vec![0u8; w * h * 3];
            apply(&lut, &grey, &mut coloured);
            let mut r = Resizer::new(w, h, 64, 64, 3);
            let (mut want, mut got) = (vec![0u8; 64 * 64 * 3], vec![1u8; 64 * 64 * 3]);
            r.resize(&coloured, &mut want);
            r.resize_lut(&grey, &lut, &mut got);
            assert_eq!(got, want, "{w}x{h}, 1 in {density}");
        }
    }

    #[test]
    fn identity_size_keeps_the_image() {
        let src: Vec<u8> = (0..4 * 3 * 3).map(|v| (v * 7) as u8).collect();
        let mut r = Resizer::new(4, 3, 4, 3, 3);
        let mut dst = vec![0; src.len()];
        r.resize(&src, &mut dst);
        assert_eq!(dst, src);
    }

    #[test]
    fn halving_averages_pairs() {
        // 4x1 → 2x1: centres map to 0.5 and 2.5, the mean of each pair.
        let mut r = Resizer::new(4, 1, 2, 1, 1);
        let mut dst = [0u8; 2];
        r.resize(&[0, 100, 200, 250], &mut dst);
        assert_eq!(dst, [50, 225]);
    }

    #[test]
    fn constant_image_stays_constant() {
        let src = vec![77u8; 240 * 180 * 3];
        let mut r = Resizer::new(240, 180, 64, 64, 3);
        let mut dst = vec![0; 64 * 64 * 3];
        r.resize(&src, &mut dst);
        assert!(dst.iter().all(|&v| v == 77));
    }
}
