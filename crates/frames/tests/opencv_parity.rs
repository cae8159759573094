//! Jet, resize and normalisation against outputs made by OpenCV itself
//! (`tests/fixtures/opencv/make_fixtures.py`, opencv-python-headless 4.14; 4.5–5.1 agree).

use evgest_frames::colormap::{self, ChannelOrder};
use evgest_frames::model_input::FrameProcessor;
use evgest_frames::resize::Resizer;
use ndarray::{Array2, Array3};
use ndarray_npy::read_npy;
use std::path::PathBuf;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/opencv")
        .join(name)
}

#[test]
fn jet_table_is_opencvs() {
    let lut: Array2<u8> = read_npy(fixture("jet_lut_bgr.npy")).unwrap();
    let ours = colormap::jet(ChannelOrder::Bgr);
    for i in 0..256 {
        assert_eq!(
            ours[i],
            [lut[[i, 0]], lut[[i, 1]], lut[[i, 2]]],
            "index {i}"
        );
    }
}

#[test]
fn jet_resize_and_normalise_match_opencv_bit_for_bit() {
    for k in 0..6 {
        let grey: Array2<u8> = read_npy(fixture(&format!("grey_{k}.npy"))).unwrap();
        let jet: Array3<u8> = read_npy(fixture(&format!("jet_{k}.npy"))).unwrap();
        let resized: Array3<u8> = read_npy(fixture(&format!("resized_{k}.npy"))).unwrap();
        let model: Array3<f32> = read_npy(fixture(&format!("model_{k}.npy"))).unwrap();
        let (h, w) = (grey.nrows(), grey.ncols());
        let grey = grey
            .as_standard_layout()
            .to_owned()
            .into_raw_vec_and_offset()
            .0;

        let mut coloured = vec![0u8; h * w * 3];
        colormap::apply(&colormap::jet(ChannelOrder::Bgr), &grey, &mut coloured);
        assert_eq!(
            coloured,
            jet.as_standard_layout().iter().copied().collect::<Vec<_>>(),
            "jet {k}"
        );

        let mut small = vec![0u8; 64 * 64 * 3];
        Resizer::new(w, h, 64, 64, 3).resize(&coloured, &mut small);
        let want: Vec<u8> = resized.iter().copied().collect();
        let diff = small.iter().zip(&want).filter(|(a, b)| a != b).count();
        assert_eq!(diff, 0, "resize {k}: {diff} values differ from cv2.resize");

        let mut p = FrameProcessor::new(w as u16, h as u16, ChannelOrder::Bgr);
        let mut values = vec![0f32; 64 * 64 * 3];
        p.process(&grey, &mut values);
        let want: Vec<f32> = model.iter().copied().collect();
        assert_eq!(values, want, "model frame {k}");
    }
}

#[test]
fn davis346_sized_images_match_too() {
    let grey: Array2<u8> = read_npy(fixture("grey_346.npy")).unwrap();
    let resized: Array3<u8> = read_npy(fixture("resized_346.npy")).unwrap();
    let grey: Vec<u8> = grey.iter().copied().collect();
    let mut coloured = vec![0u8; 346 * 260 * 3];
    colormap::apply(&colormap::jet(ChannelOrder::Bgr), &grey, &mut coloured);
    let mut small = vec![0u8; 64 * 64 * 3];
    Resizer::new(346, 260, 64, 64, 3).resize(&coloured, &mut small);
    assert_eq!(small, resized.iter().copied().collect::<Vec<_>>());
}
