//! Shared helpers for the integration tests: paths to committed golden vectors and
//! shipped artefacts, resolved from the workspace root so tests run from any directory.

use std::path::PathBuf;

/// The workspace root (the folder holding the root `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// A file under `tests/golden/`.
pub fn golden(name: &str) -> PathBuf {
    workspace_root().join("tests").join("golden").join(name)
}

/// A file under `models/`.
pub fn models(name: &str) -> PathBuf {
    workspace_root().join("models").join(name)
}

/// A counting global allocator for the allocation tests. A test binary installs it with
/// `#[global_allocator] static GLOBAL: f2m_tests::alloc::Counting = f2m_tests::alloc::Counting;`
/// and reads [`alloc::this_thread`] (what the calling thread allocated: the test
/// harness's own threads do not disturb it) or [`alloc::all_threads`] (every thread,
/// for paths that span threads; keep such a binary to one test). Allocations, zeroed
/// allocations and reallocations count; frees do not.
/// xorshift64*: deterministic mutations and draws for tests, without a dependency.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

pub mod alloc {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;
    use std::sync::atomic::{AtomicU64, Ordering};

    pub struct Counting;

    static ALL: AtomicU64 = AtomicU64::new(0);
    thread_local! {
        static MINE: Cell<u64> = const { Cell::new(0) };
    }

    fn bump() {
        ALL.fetch_add(1, Ordering::Relaxed);
        // `try_with`: the slot may be gone while a thread shuts down.
        let _ = MINE.try_with(|c| c.set(c.get() + 1));
    }

    // SAFETY: forwards every call to the system allocator unchanged; counting touches
    // only an atomic and a const-initialised thread-local (neither allocates).
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            bump();
            unsafe { System.alloc(layout) }
        }
        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            bump();
            unsafe { System.alloc_zeroed(layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            bump();
            unsafe { System.realloc(ptr, layout, new_size) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            unsafe { System.dealloc(ptr, layout) }
        }
    }

    /// Allocations made so far by the calling thread.
    pub fn this_thread() -> u64 {
        MINE.with(Cell::get)
    }

    /// Allocations made so far by every thread.
    pub fn all_threads() -> u64 {
        ALL.load(Ordering::SeqCst)
    }
}
