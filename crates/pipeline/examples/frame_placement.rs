//! What writing a frame into its shared-memory sample costs, two ways, back to back on a
//! real frames service: the framer's field-by-field placement (header, values, the used part
//! of the TBR image, zeros after it), and the whole-payload default placement that
//! iceoryx2's `PlacementDefault` does (every byte of the 139 KB payload set first, then the
//! same copies).
//!
//! `cargo run --release -p evgest-pipeline --example frame_placement`

use evgest_pipeline::ipc::{self, Names};
use evgest_wire::{FRAME_VALUES, Frame, FrameHeader, MAX_TBR_PIXELS};
use std::time::Instant;

const FRAMES: usize = 20_000;
/// A DAVIS240C TBR image.
const TBR_PIXELS: usize = 240 * 180;

fn header() -> FrameHeader {
    // SAFETY: FrameHeader is plain integers; all zeros is a valid value.
    unsafe { std::mem::zeroed() }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let node = ipc::node("evgest-frame-placement")?;
    let names = Names::new(&format!("evgest-placement-{}", std::process::id()));
    let frames = ipc::frames_sender(&node, &names)?;
    let values = vec![0.5f32; FRAME_VALUES];
    let tbr = vec![7u8; TBR_PIXELS];
    for round in 0..3 {
        let t0 = Instant::now();
        for _ in 0..FRAMES {
            let mut sample = frames.publisher.loan_uninit()?;
            let p = sample.payload_mut().as_mut_ptr();
            // SAFETY: every field is written before `assume_init`, as in the framer.
            unsafe {
                std::ptr::addr_of_mut!((*p).header).write(header());
                let v = std::ptr::addr_of_mut!((*p).values).cast::<f32>();
                std::ptr::copy_nonoverlapping(values.as_ptr(), v, FRAME_VALUES);
                let t = std::ptr::addr_of_mut!((*p).tbr).cast::<u8>();
                std::ptr::copy_nonoverlapping(tbr.as_ptr(), t, TBR_PIXELS);
                std::ptr::write_bytes(t.add(TBR_PIXELS), 0, MAX_TBR_PIXELS - TBR_PIXELS);
            }
            let sample = unsafe { sample.assume_init() };
            std::hint::black_box(&sample);
        }
        let fields = t0.elapsed().as_secs_f64() * 1e6 / FRAMES as f64;
        let t0 = Instant::now();
        for _ in 0..FRAMES {
            let mut sample = frames.publisher.loan_uninit()?;
            // What PlacementDefault does for this payload: every field set to its default.
            unsafe { std::ptr::write_bytes(sample.payload_mut().as_mut_ptr(), 0, 1) };
            let mut sample = unsafe { sample.assume_init() };
            let f: &mut Frame = sample.payload_mut();
            f.header = header();
            f.values.copy_from_slice(&values);
            f.tbr[..TBR_PIXELS].copy_from_slice(&tbr);
            std::hint::black_box(&sample);
        }
        let default = t0.elapsed().as_secs_f64() * 1e6 / FRAMES as f64;
        println!(
            "round {round}: field by field {fields:.2} µs a frame, default placement {default:.2} µs ({:.2}x)",
            default / fields
        );
    }
    Ok(())
}
