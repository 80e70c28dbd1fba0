//! Does this x86 host stall on a legacy-SSE instruction in AVX code?
//!
//! ```text
//! cargo run --release -p f2m-runtime --example sse_avx_mix
//! ```
//!
//! tract-linalg 0.23.10's AVX2 int8 kernel (`avx2_mmm_i32_8x8`, the one tract runs for the
//! int8 graph on x86 without VNNI) loads its A panel with a legacy-SSE `movq xmm8, [rax]`
//! in the inner loop, between VEX `ymm` instructions. Where mixing the two encodings with
//! dirty upper YMM halves is expensive, every k step of every tile pays for it. This probe
//! times the kernel's inner-loop shape twice, once with that `movq` and once with the VEX
//! `vmovq` (same result: the following `vpmovsxbw` reads only the low 64 bits), and prints
//! ns per iteration. On the 2-core AMD EPYC (Zen 3) VM of `models/edge/MODEL_CARD.md`:
//! 118-180 ns with `movq`, 1.3-2.3 ns with `vmovq` (the same loop in C with gcc: 180 / 1.3).

#[cfg(target_arch = "x86_64")]
fn main() {
    use std::arch::asm;
    use std::time::Instant;

    if !std::arch::is_x86_feature_detected!("avx2") {
        println!("this CPU has no AVX2: tract does not run avx2_mmm_i32_8x8 here");
        return;
    }
    let a = [1i8; 64];
    let b = [2i8; 64];
    let iters: u64 = 2_000_000;
    for legacy in [true, false, true, false] {
        let t = Instant::now();
        // SAFETY: AVX2 is present (checked above); the asm reads 8 bytes of `a` and 1 of
        // `b`, and clobbers only the registers it declares.
        unsafe {
            // Dirty the upper halves of ymm0 first, as the kernel's accumulators are.
            asm!("vpcmpeqd ymm0, ymm0, ymm0", out("ymm0") _);
            // The kernel's inner-loop shape, with the A-panel load given: `movq` or `vmovq`.
            macro_rules! inner_loop {
                ($load:literal) => {
                    asm!(
                        "2:",
                        concat!($load, " xmm8, qword ptr [{a}]"),
                        "vpmovsxbw ymm8, xmm8",
                        "vpbroadcastb ymm9, byte ptr [{b}]",
                        "vpmovsxbw ymm9, xmm9",
                        "vpmullw ymm9, ymm9, ymm8",
                        "vpmovsxwd ymm9, xmm9",
                        "vpaddd ymm0, ymm0, ymm9",
                        "dec {n}",
                        "jnz 2b",
                        a = in(reg) a.as_ptr(),
                        b = in(reg) b.as_ptr(),
                        n = inout(reg) iters => _,
                        out("ymm0") _, out("ymm8") _, out("ymm9") _,
                        options(nostack, readonly),
                    )
                };
            }
            if legacy {
                inner_loop!("movq");
            } else {
                inner_loop!("vmovq");
            }
            asm!("vzeroupper", clobber_abi("C"));
        }
        let ns = t.elapsed().as_secs_f64() * 1e9 / iters as f64;
        let what = if legacy { "movq  (legacy SSE, as in avx2_mmm_i32_8x8)" } else { "vmovq (VEX)" };
        println!("{what:44} {ns:8.2} ns per inner-loop iteration");
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn main() {
    println!("x86_64 only: the probe is about tract's x86 AVX2 int8 kernel");
}
