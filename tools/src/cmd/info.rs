//! `f2m info`: what this build is and what the CPU offers.

#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    println!("f2m {}", env!("CARGO_PKG_VERSION"));
    println!("target: {}-{}", std::env::consts::ARCH, std::env::consts::OS);
    #[cfg(target_arch = "x86_64")]
    {
        let feats = [
            ("avx2", std::arch::is_x86_feature_detected!("avx2")),
            ("fma", std::arch::is_x86_feature_detected!("fma")),
            ("avx512f", std::arch::is_x86_feature_detected!("avx512f")),
            ("avx512vnni", std::arch::is_x86_feature_detected!("avx512vnni")),
        ];
        let on: Vec<&str> = feats.iter().filter(|f| f.1).map(|f| f.0).collect();
        println!("cpu features: {}", on.join(" "));
    }
    #[cfg(target_arch = "aarch64")]
    {
        let fp16 = std::arch::is_aarch64_feature_detected!("fp16");
        let dot = std::arch::is_aarch64_feature_detected!("dotprod");
        println!("cpu features: fp16={fp16} dotprod={dot}");
    }
    Ok(())
}
