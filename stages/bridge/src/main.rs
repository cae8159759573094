//! `evgest-bridge`: the classifier's classifications (iceoryx2) → JSON samples on Zenoh,
//! for robot controllers (directly, or ROS 2 through rmw_zenoh).

mod keys;
mod live;
mod ros2;
mod session;

use evgest_pipeline::cell::StageName;

fn main() -> std::process::ExitCode {
    let args = evgest_pipeline::cell::parse_args::<live::Args>(StageName::Bridge, |args| {
        live::check(args).map_err(|e| format!("{e:#}"))
    });
    evgest_pipeline::runtime::exit_code("evgest-bridge", live::run(args))
}
