//! `evgest-bridge`: the classifier's classifications (iceoryx2) → JSON samples on Zenoh,
//! for robot controllers (directly, or ROS 2 through rmw_zenoh).

mod keys;
mod live;
mod ros2;
mod session;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = live::Args::parse();
    evgest_pipeline::runtime::exit_code("evgest-bridge", live::run(args))
}
