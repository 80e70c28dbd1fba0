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
