//! fish2meshd: the headset daemon. Being written (issue 7).
#![allow(dead_code)]

mod gpio;
mod handoff;

fn main() -> std::process::ExitCode {
    eprintln!("fish2meshd: the daemon is not built yet (issue 7)");
    std::process::ExitCode::from(2)
}
