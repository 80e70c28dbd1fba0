//! `f2m camera`: look at a V4L2 camera and set its controls.
//!
//! ```text
//! f2m camera /dev/video0 --list
//! f2m camera /dev/video0 --set "Inject V4L2_BUF_FLAG_ERROR=1" --set brightness=140
//! ```
//!
//! `--list` (the default when nothing is set) prints the driver, the current format and
//! frame rate, every capture format with its frame sizes and intervals, and every control
//! with its id, type, range, default and current value (menu items by index).
//! `--set <name or id>=<value>` sets one control with `VIDIOC_S_CTRL`, in the order given;
//! names match case-insensitively, ignoring everything but letters and digits
//! (`inject-v4l2-buf-flag-error` is `Inject V4L2_BUF_FLAG_ERROR`); ids are decimal or
//! `0x` hex; values are integers, `true`/`false`, or a menu item's name; buttons take
//! `1`. Controls are enumerated with `VIDIOC_QUERYCTRL` (compound controls are not listed).

//!
//! V4L2 is the `v4l` feature of `f2m-tools` (it needs libclang to build the bindings);
//! without it this command says how to get it.

use std::path::PathBuf;

#[cfg(feature = "v4l")]
mod v4l2;

#[derive(clap::Args)]
pub struct Args {
    /// The camera's device node, e.g. /dev/video0.
    device: PathBuf,
    /// List formats, frame sizes, frame intervals and controls (the default without --set).
    #[arg(long)]
    list: bool,
    /// Set a control: `<name or id>=<value>` (repeatable, applied in order; buttons: `=1`).
    #[arg(long = "set", value_name = "CONTROL=VALUE")]
    set: Vec<String>,
}

#[cfg(feature = "v4l")]
pub fn run(a: Args) -> anyhow::Result<()> {
    v4l2::run(a)
}

#[cfg(not(feature = "v4l"))]
pub fn run(a: Args) -> anyhow::Result<()> {
    let _ = (a.list, &a.set);
    anyhow::bail!("{}: {}", a.device.display(), crate::cmd::NO_V4L2)
}
