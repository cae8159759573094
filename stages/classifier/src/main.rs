//! The `evgest-classifier` executable: the stage's library ([`evgest_classifier`]) run by the stage runtime's
//! one `main`.

fn main() -> std::process::ExitCode {
    evgest_pipeline::runtime::stage_main::<evgest_classifier::Cli>()
}
