//! The SVG plot of the runs' end-to-end and stage latencies (`--svg`).

use super::*;

const COLOURS: [&str; N_STAGES] = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#d62728"];

/// A hand-written SVG: per run, a timeline (one line per stage, frame index against
/// microseconds) and one histogram per stage (40 linear bins between min and max).
pub(super) fn plot_svg(runs: &[Run]) -> String {
    let (w, tl_h, hist_h, pad) = (960.0f64, 260.0f64, 140.0f64, 50.0f64);
    let block_h = tl_h + hist_h + 3.0 * pad;
    let total_h = block_h * runs.len() as f64;
    let mut s = String::new();
    let _ = writeln!(s, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{total_h}" font-family="sans-serif" font-size="11">"#);
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    for (ri, r) in runs.iter().enumerate() {
        let y0 = ri as f64 * block_h + pad;
        let _ = writeln!(s, r#"<text x="{pad}" y="{}" font-size="13">{} : latency per frame (us)</text>"#, y0 - 15.0, xml(&r.label));
        let n = r.per_frame_us.len();
        let ymax = r.per_frame_us.iter().flat_map(|v| v.iter()).fold(1.0f32, |m, &x| m.max(x)) as f64;
        let (x_l, x_r) = (pad, w - pad);
        let _ = writeln!(s, r##"<rect x="{x_l}" y="{y0}" width="{}" height="{tl_h}" fill="none" stroke="#888"/>"##, x_r - x_l);
        for t in 0..=4 {
            let v = ymax * f64::from(t) / 4.0;
            let y = y0 + tl_h - tl_h * f64::from(t) / 4.0;
            let _ = writeln!(s, r##"<text x="{}" y="{}" text-anchor="end">{:.0}</text><line x1="{x_l}" x2="{x_r}" y1="{y}" y2="{y}" stroke="#eee"/>"##, x_l - 4.0, y + 4.0, v);
        }
        let _ = writeln!(s, r#"<text x="{x_r}" y="{}" text-anchor="end">frame (0..{})</text>"#, y0 + tl_h + 14.0, n.saturating_sub(1));
        for (st, colour) in COLOURS.iter().enumerate() {
            let mut pts = String::new();
            for (i, v) in r.per_frame_us.iter().enumerate() {
                let x = x_l + (x_r - x_l) * i as f64 / (n.max(2) - 1) as f64;
                let y = y0 + tl_h - tl_h * f64::from(v[st]) / ymax;
                let _ = write!(pts, "{x:.1},{y:.1} ");
            }
            let _ = writeln!(s, r#"<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="1.2"/>"#);
            let _ = writeln!(s, r#"<text x="{}" y="{}" fill="{colour}">{}</text>"#, x_l + 10.0 + 120.0 * st as f64, y0 + 14.0, STAGES[st]);
        }
        // Histograms.
        let hy = y0 + tl_h + 2.0 * pad;
        let hw = (w - 2.0 * pad) / N_STAGES as f64;
        for (st, colour) in COLOURS.iter().enumerate() {
            let vals: Vec<f64> = r.per_frame_us.iter().map(|v| f64::from(v[st])).collect();
            let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let hx = pad + hw * st as f64;
            let _ = writeln!(s, r#"<text x="{hx}" y="{}">{} (us)</text>"#, hy - 6.0, STAGES[st]);
            let _ = writeln!(s, r##"<rect x="{hx}" y="{hy}" width="{}" height="{hist_h}" fill="none" stroke="#888"/>"##, hw - 10.0);
            if vals.is_empty() || !lo.is_finite() {
                continue;
            }
            const BINS: usize = 40;
            let mut bins = [0u32; BINS];
            let span = (hi - lo).max(1e-9);
            for v in &vals {
                let b = (((v - lo) / span) * BINS as f64).floor() as usize;
                if let Some(c) = bins.get_mut(b.min(BINS - 1)) {
                    *c += 1;
                }
            }
            let top = bins.iter().copied().max().unwrap_or(1).max(1) as f64;
            let bw = (hw - 10.0) / BINS as f64;
            for (b, &c) in bins.iter().enumerate() {
                let bh = hist_h * f64::from(c) / top;
                let _ = writeln!(s, r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{colour}"/>"#, hx + bw * b as f64, hy + hist_h - bh, bw.max(0.5), bh);
            }
            let _ = writeln!(s, r#"<text x="{hx}" y="{}">{lo:.0}</text><text x="{}" y="{}" text-anchor="end">{hi:.0}</text>"#, hy + hist_h + 12.0, hx + hw - 10.0, hy + hist_h + 12.0);
        }
    }
    s.push_str("</svg>\n");
    s
}

fn xml(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}
