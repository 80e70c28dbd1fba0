//! `f2m`: the desktop command-line tool of the Fish2Mesh edge runtime.
//!
//! One binary, one subcommand per job. Each subcommand lives in `cmd/<name>.rs` with its
//! own `Args` and `run`. Errors are reported once, here, with their whole cause chain,
//! and mapped to exit code 1 (clap uses 2 for usage errors).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;
mod session;
mod draw;

#[derive(Parser)]
#[command(name = "f2m", version, about = "Fish2Mesh edge runtime: desktop tools")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the build: version, enabled features, CPU features tract can use.
    Info(cmd::info::Args),
    /// Render a synthetic egocentric fisheye recording with SMPL ground truth.
    Synth(cmd::synth::Args),
    /// Pose an SMPL-layout body model from JSON, or write the joint decoder's flash blob.
    Smpl(cmd::smpl::Args),
    /// Receive the joints link (UDP, or a file of serial COBS frames) and report drops, corruption and latency.
    Receive(cmd::receive::Args),
    /// List a V4L2 camera's formats, frame sizes and controls, or set controls (VIDIOC_S_CTRL).
    Camera(cmd::camera::Args),
    /// Inspect, export and import `.f2mrec` recordings.
    Recording(cmd::recording::Args),
    /// Build the remap and EPE tables for a calibration and a model.
    Tables(cmd::tables::Args),
    /// Compile ONNX graphs for the device (shapes pinned, decluttered, NNEF beside each): half the cold start.
    Compile(cmd::compile::Args),
    /// Remap a fisheye image to the model's equirect view (PNG).
    Equirect(cmd::equirect::Args),
    /// Run a recording through the device pipeline: poses, overlays, latency, accuracy.
    Replay(cmd::replay::Args),
    /// Per-stage latency of the pipeline on a recording: percentiles, fps, drops, jitter.
    Profile(cmd::profile::Args),
    /// Accuracy against ground truth: MPJPE, PA-MPJPE, MPVPE, PA-MPVPE, per joint, by visibility.
    Eval(cmd::eval::Args),
    /// Compare two runs of the same input pose by pose (e.g. aarch64 vs x86), within a tolerance.
    Compare(cmd::compare::Args),
    /// Make a pre-shared key for the sealed joints link (`--key` of fish2meshd and receive).
    Keygen(cmd::keygen::Args),
    /// Make an Ed25519 key pair for signing artefacts (STEM.secret, STEM.pub).
    SignKeygen(cmd::sign::KeygenArgs),
    /// Sign artefacts (model, tables, body blob, config): writes FILE.sig.
    Sign(cmd::sign::SignArgs),
    /// Verify artefacts against their FILE.sig under a trusted public key.
    Verify(cmd::sign::VerifyArgs),
    /// Export poses for animation tools: `export bvh <replay.jsonl | recording> --out x.bvh`.
    Export(cmd::export::Args),
}

fn main() -> ExitCode {
    // Like other Unix filters: a closed pipe (`f2m replay ... | head`) ends the process
    // quietly instead of panicking in `println!`.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.cmd {
        Cmd::Info(a) => cmd::info::run(a),
        Cmd::Synth(a) => cmd::synth::run(a),
        Cmd::Smpl(a) => cmd::smpl::run(a),
        Cmd::Receive(a) => cmd::receive::run(a),
        Cmd::Camera(a) => cmd::camera::run(a),
        Cmd::Recording(a) => cmd::recording::run(a),
        Cmd::Tables(a) => cmd::tables::run(a),
        Cmd::Compile(a) => cmd::compile::run(a),
        Cmd::Equirect(a) => cmd::equirect::run(a),
        Cmd::Replay(a) => cmd::replay::run(a),
        Cmd::Profile(a) => cmd::profile::run(a),
        Cmd::Eval(a) => cmd::eval::run(a),
        Cmd::Compare(a) => cmd::compare::run(a),
        Cmd::Export(a) => cmd::export::run(a),
        Cmd::Keygen(a) => cmd::keygen::run(a),
        Cmd::SignKeygen(a) => cmd::sign::keygen(a),
        Cmd::Sign(a) => cmd::sign::sign(a),
        Cmd::Verify(a) => cmd::sign::verify(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
