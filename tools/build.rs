// Empty: here only so that `[build-dependencies]` (a feature pin, Cargo.toml) applies.
fn main() {}
