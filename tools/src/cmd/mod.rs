//! One module per `f2m` subcommand.
pub mod info;
pub mod synth;
pub mod smpl;
pub mod receive;
pub mod camera;
pub mod recording;
pub mod tables;
pub mod compile;
pub mod equirect;
pub mod replay;
pub mod profile;
pub mod eval;
pub mod compare;
pub mod export;
pub mod keygen;
pub mod sign;

/// What a V4L2 command says in an `f2m` built without the `v4l` feature.
#[cfg(not(feature = "v4l"))]
pub const NO_V4L2: &str = "this f2m was built without V4L2 cameras; build it with them: \
    `cargo build --release -p f2m-tools --features v4l` (needs libclang: `apt-get install libclang-dev`)";
