//! The `evgest-acquire` executable: the stage's library ([`evgest_acquire`]) run by the stage runtime's
//! one `main`.

fn main() -> std::process::ExitCode {
    evgest_pipeline::runtime::stage_main::<evgest_acquire::Cli>()
}
