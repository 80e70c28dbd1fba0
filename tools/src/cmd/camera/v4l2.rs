//! The V4L2 side of `f2m camera` (the `v4l` feature).

use std::os::raw::c_void;
use anyhow::{bail, Context, Result};

use super::Args;
use v4l::v4l2::vidioc;
use v4l::v4l_sys::{v4l2_control, v4l2_querymenu, v4l2_queryctrl};
use v4l::video::Capture;


// videodev2.h
const CTRL_FLAG_DISABLED: u32 = 0x0001;
const CTRL_FLAG_READ_ONLY: u32 = 0x0004;
const CTRL_FLAG_INACTIVE: u32 = 0x0010;
const CTRL_FLAG_WRITE_ONLY: u32 = 0x0040;
const CTRL_FLAG_NEXT_CTRL: u32 = 0x8000_0000;
const TYPE_INTEGER: u32 = 1;
const TYPE_BOOLEAN: u32 = 2;
const TYPE_MENU: u32 = 3;
const TYPE_BUTTON: u32 = 4;
const TYPE_CTRL_CLASS: u32 = 6;
const TYPE_BITMASK: u32 = 8;
const TYPE_INTEGER_MENU: u32 = 9;

/// One control as `VIDIOC_QUERYCTRL` describes it.
struct Ctrl {
    id: u32,
    typ: u32,
    name: String,
    minimum: i32,
    maximum: i32,
    step: i32,
    default: i32,
    flags: u32,
    /// (index, label) of menu items.
    menu: Vec<(u32, String)>,
}

impl Ctrl {
    fn type_name(&self) -> &'static str {
        match self.typ {
            TYPE_INTEGER => "int",
            TYPE_BOOLEAN => "bool",
            TYPE_MENU => "menu",
            TYPE_BUTTON => "button",
            5 => "int64",
            TYPE_CTRL_CLASS => "class",
            7 => "string",
            TYPE_BITMASK => "bitmask",
            TYPE_INTEGER_MENU => "intmenu",
            _ => "other",
        }
    }

    /// Whether `VIDIOC_G_CTRL` / `VIDIOC_S_CTRL` carry this control's value.
    fn has_s32_value(&self) -> bool {
        matches!(self.typ, TYPE_INTEGER | TYPE_BOOLEAN | TYPE_MENU | TYPE_BITMASK | TYPE_INTEGER_MENU)
    }
}

fn c_str(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// Letters and digits, lowercased: how names are compared.
fn normalise(name: &str) -> String {
    name.chars().filter(|c| c.is_ascii_alphanumeric()).map(|c| c.to_ascii_lowercase()).collect()
}

fn ioctl<T>(fd: i32, request: vidioc::_IOC_TYPE, arg: &mut T) -> std::io::Result<()> {
    // SAFETY: `arg` is the struct that `request` is declared with in videodev2.h (the
    // callers pair them), valid and exclusively borrowed for the call.
    unsafe { v4l::v4l2::ioctl(fd, request, arg as *mut T as *mut c_void) }
}

fn query_controls(fd: i32, device: &str) -> Result<Vec<Ctrl>> {
    let mut out = Vec::new();
    let mut next_id = CTRL_FLAG_NEXT_CTRL;
    loop {
        // SAFETY: v4l2_queryctrl is plain old data; all zeroes is a valid value.
        let mut q: v4l2_queryctrl = unsafe { std::mem::zeroed() };
        q.id = next_id;
        match ioctl(fd, vidioc::VIDIOC_QUERYCTRL, &mut q) {
            Ok(()) => {}
            // EINVAL ends the enumeration.
            Err(e) if e.raw_os_error() == Some(libc::EINVAL) => break,
            Err(e) => return Err(e).with_context(|| format!("{device}: VIDIOC_QUERYCTRL after id {:#x}", next_id & !CTRL_FLAG_NEXT_CTRL)),
        }
        next_id = q.id | CTRL_FLAG_NEXT_CTRL;
        let mut ctrl = Ctrl {
            id: q.id,
            typ: q.type_,
            name: c_str(&q.name),
            minimum: q.minimum,
            maximum: q.maximum,
            step: q.step,
            default: q.default_value,
            flags: q.flags,
            menu: Vec::new(),
        };
        if matches!(ctrl.typ, TYPE_MENU | TYPE_INTEGER_MENU) && ctrl.minimum >= 0 {
            for index in ctrl.minimum..=ctrl.maximum {
                // SAFETY: plain old data, as above.
                let mut m: v4l2_querymenu = unsafe { std::mem::zeroed() };
                m.id = ctrl.id;
                m.index = index as u32;
                // Drivers may leave holes in a menu (EINVAL for an index): skip those.
                if ioctl(fd, vidioc::VIDIOC_QUERYMENU, &mut m).is_ok() {
                    // The struct is packed: copy the union out before reading it.
                    let item = m.__bindgen_anon_1;
                    // SAFETY: the union holds `name` for menus and `value` for integer menus.
                    let label = unsafe {
                        if ctrl.typ == TYPE_MENU {
                            c_str(&item.name)
                        } else {
                            let value = item.value;
                            value.to_string()
                        }
                    };
                    ctrl.menu.push((index as u32, label));
                }
            }
        }
        out.push(ctrl);
    }
    Ok(out)
}

fn get_value(fd: i32, id: u32) -> std::io::Result<i32> {
    let mut c = v4l2_control { id, value: 0 };
    ioctl(fd, vidioc::VIDIOC_G_CTRL, &mut c)?;
    Ok(c.value)
}

pub fn run(a: Args) -> Result<()> {
    let device = a.device.display().to_string();
    let dev = v4l::Device::with_path(&a.device).with_context(|| format!("{device}: cannot open"))?;
    let fd = dev.handle().fd();
    let controls = query_controls(fd, &device)?;
    for spec in &a.set {
        set_one(fd, &device, &controls, spec)?;
    }
    if a.list || a.set.is_empty() {
        list(&dev, &device, &controls)?;
    }
    Ok(())
}

fn find<'a>(controls: &'a [Ctrl], device: &str, key: &str) -> Result<&'a Ctrl> {
    let key = key.trim();
    let id = match key.strip_prefix("0x").or_else(|| key.strip_prefix("0X")) {
        Some(hex) => u32::from_str_radix(hex, 16).ok(),
        None => key.parse::<u32>().ok(),
    };
    if let Some(id) = id {
        return controls
            .iter()
            .find(|c| c.id == id)
            .with_context(|| format!("{device}: no control with id {id:#x} (`f2m camera {device} --list` shows them)"));
    }
    let want = normalise(key);
    let hits: Vec<&Ctrl> = controls.iter().filter(|c| c.typ != TYPE_CTRL_CLASS && normalise(&c.name) == want).collect();
    match hits.as_slice() {
        [one] => Ok(one),
        [] => {
            let names: Vec<&str> =
                controls.iter().filter(|c| c.typ != TYPE_CTRL_CLASS).map(|c| c.name.as_str()).collect();
            bail!("{device}: no control named `{key}`; it has: {}", names.join(", "))
        }
        many => bail!(
            "{device}: control name `{key}` is ambiguous: {}; give its id instead",
            many.iter().map(|c| format!("{} ({:#010x})", c.name, c.id)).collect::<Vec<_>>().join(", ")
        ),
    }
}

fn parse_value(ctrl: &Ctrl, device: &str, text: &str) -> Result<i32> {
    let t = text.trim();
    let parsed = match t.to_ascii_lowercase().as_str() {
        "true" | "on" => Some(1),
        "false" | "off" => Some(0),
        low => match low.strip_prefix("0x") {
            Some(hex) => u32::from_str_radix(hex, 16).ok().map(|v| v as i32),
            None => low.parse::<i32>().ok(),
        },
    };
    let value = match parsed {
        Some(v) => v,
        None => match ctrl.menu.iter().find(|(_, label)| normalise(label) == normalise(t)) {
            Some((index, _)) => *index as i32,
            None => bail!(
                "{device}: control `{}` ({:#010x}): value `{t}` is not an integer, true/false{}",
                ctrl.name,
                ctrl.id,
                if ctrl.menu.is_empty() { String::new() } else { " or a menu item".to_string() }
            ),
        },
    };
    if ctrl.typ != TYPE_BUTTON && ctrl.typ != TYPE_BITMASK && (value < ctrl.minimum || value > ctrl.maximum) {
        bail!(
            "{device}: control `{}` ({:#010x}): value {value} is outside {}..={}",
            ctrl.name,
            ctrl.id,
            ctrl.minimum,
            ctrl.maximum
        );
    }
    Ok(value)
}

fn set_one(fd: i32, device: &str, controls: &[Ctrl], spec: &str) -> Result<()> {
    let (key, text) = spec
        .split_once('=')
        .with_context(|| format!("--set `{spec}`: expected `<name or id>=<value>` (buttons: `=1`)"))?;
    let ctrl = find(controls, device, key)?;
    if !ctrl.has_s32_value() && ctrl.typ != TYPE_BUTTON {
        bail!(
            "{device}: control `{}` ({:#010x}) is of type {}: VIDIOC_S_CTRL sets only int, bool, menu, button and bitmask controls",
            ctrl.name,
            ctrl.id,
            ctrl.type_name()
        );
    }
    if ctrl.flags & CTRL_FLAG_READ_ONLY != 0 {
        bail!("{device}: control `{}` ({:#010x}) is read-only", ctrl.name, ctrl.id);
    }
    let value = parse_value(ctrl, device, text)?;
    let mut c = v4l2_control { id: ctrl.id, value };
    ioctl(fd, vidioc::VIDIOC_S_CTRL, &mut c)
        .with_context(|| format!("{device}: VIDIOC_S_CTRL `{}` ({:#010x}) = {value}", ctrl.name, ctrl.id))?;
    if ctrl.typ == TYPE_BUTTON {
        println!("{device}: pressed `{}` ({:#010x})", ctrl.name, ctrl.id);
    } else if ctrl.flags & CTRL_FLAG_WRITE_ONLY != 0 {
        println!("{device}: set `{}` ({:#010x}) = {value}", ctrl.name, ctrl.id);
    } else {
        let back = get_value(fd, ctrl.id)
            .with_context(|| format!("{device}: VIDIOC_G_CTRL `{}` ({:#010x})", ctrl.name, ctrl.id))?;
        println!("{device}: set `{}` ({:#010x}) = {value}, reads back {back}", ctrl.name, ctrl.id);
    }
    Ok(())
}

/// A fourcc as text, or in hex when it is not printable (e.g. the big-endian bit).
fn fourcc_str(f: &v4l::FourCC) -> String {
    if f.repr.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
        String::from_utf8_lossy(&f.repr).into_owned()
    } else {
        format!("{:#010x}", u32::from_le_bytes(f.repr))
    }
}

fn fps_of(f: &v4l::Fraction) -> String {
    if f.numerator == 0 {
        "?".into()
    } else {
        format!("{:.3}", f.denominator as f64 / f.numerator as f64)
    }
}

fn list(dev: &v4l::Device, device: &str, controls: &[Ctrl]) -> Result<()> {
    let caps = dev.query_caps().with_context(|| format!("{device}: VIDIOC_QUERYCAP"))?;
    println!("{device}: driver {} card `{}` bus {} capabilities {}", caps.driver, caps.card, caps.bus, caps.capabilities);
    match dev.format() {
        Ok(f) => println!(
            "current format: {} {}x{} stride {} size {} field {}",
            fourcc_str(&f.fourcc), f.width, f.height, f.stride, f.size, f.field_order
        ),
        Err(e) => println!("current format: VIDIOC_G_FMT failed: {e}"),
    }
    match Capture::params(dev) {
        Ok(p) => println!("frame rate: {} fps ({}/{} s per frame)", fps_of(&p.interval), p.interval.numerator, p.interval.denominator),
        Err(e) => println!("frame rate: VIDIOC_G_PARM failed: {e}"),
    }
    let formats = dev.enum_formats().with_context(|| format!("{device}: VIDIOC_ENUM_FMT"))?;
    println!("formats ({}):", formats.len());
    for f in &formats {
        println!("  {} `{}`", fourcc_str(&f.fourcc), f.description);
        match dev.enum_framesizes(f.fourcc) {
            Ok(sizes) => {
                for s in sizes {
                    match s.size {
                        v4l::framesize::FrameSizeEnum::Discrete(d) => {
                            let ivals = dev
                                .enum_frameintervals(f.fourcc, d.width, d.height)
                                .map(|iv| {
                                    iv.iter()
                                        .map(|i| match &i.interval {
                                            v4l::frameinterval::FrameIntervalEnum::Discrete(fr) => fps_of(fr),
                                            v4l::frameinterval::FrameIntervalEnum::Stepwise(st) => {
                                                format!("{}..{}", fps_of(&st.max), fps_of(&st.min))
                                            }
                                        })
                                        .collect::<Vec<_>>()
                                        .join(" ")
                                })
                                .unwrap_or_else(|e| format!("not enumerable: {e}"));
                            println!("    {}x{}  fps: {ivals}", d.width, d.height);
                        }
                        v4l::framesize::FrameSizeEnum::Stepwise(st) => println!(
                            "    {}x{} .. {}x{} in steps of {}x{}",
                            st.min_width, st.min_height, st.max_width, st.max_height, st.step_width, st.step_height
                        ),
                    }
                }
            }
            Err(e) => println!("    frame sizes not enumerable: {e}"),
        }
    }
    println!("controls ({}):", controls.iter().filter(|c| c.typ != TYPE_CTRL_CLASS).count());
    for c in controls {
        if c.typ == TYPE_CTRL_CLASS {
            println!("  [{}]", c.name);
            continue;
        }
        if c.flags & CTRL_FLAG_DISABLED != 0 {
            continue;
        }
        let value = if c.has_s32_value() && c.flags & CTRL_FLAG_WRITE_ONLY == 0 {
            match get_value(dev.handle().fd(), c.id) {
                Ok(v) if c.typ == TYPE_BITMASK => format!("{:#010x}", v as u32),
                Ok(v) => v.to_string(),
                Err(e) => format!("? ({e})"),
            }
        } else {
            "-".into()
        };
        let mut flags = String::new();
        if c.flags & CTRL_FLAG_READ_ONLY != 0 {
            flags.push_str(" read-only");
        }
        if c.flags & CTRL_FLAG_INACTIVE != 0 {
            flags.push_str(" inactive");
        }
        let range = match c.typ {
            TYPE_BUTTON => String::new(),
            TYPE_BITMASK => format!(" mask {:#010x} default {:#010x}", c.maximum as u32, c.default as u32),
            _ => format!(" {}..={} step {} default {}", c.minimum, c.maximum, c.step, c.default),
        };
        println!("  {:#010x} {:<7} {:<36} = {value}{range}{flags}", c.id, c.type_name(), c.name);
        for (index, label) in &c.menu {
            println!("  {:>18} {index}: {label}", "");
        }
    }
    Ok(())
}
