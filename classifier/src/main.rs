//! `evgest-classifier`: sliding windows of frames → a 3D CNN (tract-onnx) → classifications.

mod live;
mod network;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = live::LiveArgs::parse();
    match live::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("evgest-classifier: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
