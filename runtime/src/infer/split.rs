//! How the runtime's own ops split one frame's work across the intra-op pool.
//!
//! tract's `par_chunks_mut` cuts a tensor into up to `4 x threads` pieces of whole rows,
//! and only above two of its element thresholds (64 Ki elements): sized for pools entered
//! from outside, where each launch is a cross-thread hand-off. [`Engine::run`] runs the
//! whole plan on one of the pool's own threads, so a split here is a rayon `join` on that
//! thread (the other half stolen by the next worker, a few microseconds), and the pieces
//! are the ones the kernels want: each a multiple of the kernel's row tile, so no piece
//! ends on a partial tile (a 512-row Linear cut by tract in 8 was 8 partial 6-row tiles
//! on AVX2), and between one per thread (small ops) and four per thread (large ones, one
//! per `MIN_WORK`), so a thread slowed by whatever else the core runs hands its last
//! pieces to the other instead of holding the whole op up.
//!
//! [`Engine::run`]: super::Engine::run

use tract_onnx::prelude::TractResult;
use tract_onnx::tract_core::tract_linalg::multithread::{self, Executor};

/// Work (multiply-adds, or element operations for row ops) below which one frame's op
/// stays on the calling thread: at about 1 ns an element and a few microseconds a
/// launch, a split of less gains nothing. `F2M_SPLIT_MIN_WORK` overrides it (measuring).
const MIN_WORK: usize = 16 * 1024;

fn min_work() -> usize {
    static MIN: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *MIN.get_or_init(|| {
        std::env::var("F2M_SPLIT_MIN_WORK").ok().and_then(|v| v.parse().ok()).unwrap_or(MIN_WORK)
    })
}

fn pieces_per_thread() -> usize {
    static P: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *P.get_or_init(|| std::env::var("F2M_SPLIT_PIECES").ok().and_then(|v| v.parse().ok()).unwrap_or(4))
}

/// Rows per piece when `rows` rows split over `pieces` pieces, each a multiple of `align`
/// rows (the last one takes the remainder); `None`: keep it whole.
pub(super) fn piece_rows(rows: usize, align: usize, pieces: usize) -> Option<usize> {
    let align = align.max(1);
    let tiles = rows.div_ceil(align);
    let pieces = pieces.min(tiles);
    if pieces < 2 {
        return None;
    }
    Some(tiles.div_ceil(pieces) * align)
}

/// The installed pool and the piece size, in units, for `units` units of work `work`
/// split in multiples of `align`: one to four pieces per thread (one per `MIN_WORK` of
/// `work`); `None`: stay inline (one thread, a small op, fewer than two tiles).
fn plan(units: usize, align: usize, work: usize) -> Option<(std::sync::Arc<rayon::ThreadPool>, usize)> {
    if work < min_work() || units < 2 {
        return None;
    }
    let pool = match multithread::current_tract_executor() {
        Executor::MultiThread(pool) if pool.current_num_threads() > 1 => pool,
        _ => return None,
    };
    let threads = pool.current_num_threads();
    let pieces = (work / min_work()).clamp(threads, pieces_per_thread().max(1) * threads);
    let piece = piece_rows(units, align, pieces)?;
    Some((pool, piece))
}

/// `f(first_row, rows)` over `out`, viewed as rows of `row_len`, split across the pool
/// that [`Engine::run`](super::Engine::run) installed, in one to four pieces per thread
/// (one per `MIN_WORK` of `work`), each a multiple of `align` rows, when `work` is at
/// least the split threshold; inline otherwise (one thread, a small op, fewer than two
/// tiles). Each piece is whole rows, so a row's arithmetic, and its result, do not depend
/// on the thread count.
pub(super) fn par_rows<T: Send>(
    out: &mut [T],
    row_len: usize,
    align: usize,
    work: usize,
    f: impl Fn(usize, &mut [T]) -> TractResult<()> + Sync + Send,
) -> TractResult<()> {
    let row_len = row_len.max(1);
    debug_assert!(out.len().is_multiple_of(row_len));
    let Some((pool, piece)) = plan(out.len() / row_len, align, work) else {
        return f(0, out);
    };
    use rayon::prelude::*;
    // Inside the pool (the Engine's case) `install` runs the closure right here.
    pool.install(|| {
        out.par_chunks_mut(piece * row_len)
            .enumerate()
            .try_for_each(|(i, chunk)| f(i * piece, chunk))
    })
}

/// `f(range)` over `0..units` (a Linear's weight panels), split across the installed pool
/// as [`par_rows`] splits rows: ranges of whole units, one to four per thread by `work`,
/// inline when small. Each unit is computed whole by one call, so results do not depend
/// on the thread count.
pub(super) fn par_ranges(units: usize, work: usize, f: impl Fn(std::ops::Range<usize>) -> TractResult<()> + Sync + Send) -> TractResult<()> {
    let Some((pool, per)) = plan(units, 1, work) else {
        return f(0..units);
    };
    use rayon::prelude::*;
    pool.install(|| (0..units.div_ceil(per)).into_par_iter().try_for_each(|i| f(i * per..((i + 1) * per).min(units))))
}

/// An output buffer that pieces on several threads write in disjoint parts of (the
/// columns of a Linear's rows). Whoever calls [`SharedOut::get`] promises disjointness.
#[derive(Clone, Copy)]
pub(super) struct SharedOut(pub *mut f32);
// SAFETY: only a pointer; the writes through it are the callers' promise (disjoint parts,
// the buffer outliving the split, which `par_ranges` joins before it returns).
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}
impl SharedOut {
    pub(super) fn get(self) -> *mut f32 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;
    use tract_onnx::tract_core::tract_linalg::multithread::multithread_tract_scope;

    #[test]
    fn pieces_are_whole_tiles() {
        assert_eq!(piece_rows(512, 6, 2), Some(258)); // 43 + 43 tiles (the last one short)
        assert_eq!(piece_rows(512, 8, 2), Some(256));
        assert_eq!(piece_rows(10, 6, 2), Some(6)); // a tile and a partial one
        assert_eq!(piece_rows(6, 6, 2), None); // one tile: nothing to split
        assert_eq!(piece_rows(100, 1, 1), None);
        assert_eq!(piece_rows(7, 1, 3), Some(3));
    }

    #[test]
    fn every_row_is_visited_once_in_order_on_a_pool_and_inline() {
        let pool = Arc::new(rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap());
        let run = |data: &mut Vec<u32>, calls: &AtomicUsize| {
            par_rows(data, 4, 6, 1 << 20, |first, chunk| {
                calls.fetch_add(1, Ordering::Relaxed);
                assert_eq!(chunk.len() % 4, 0);
                assert!(first % 6 == 0, "a piece starts on a tile: row {first}");
                for (j, row) in chunk.chunks_exact_mut(4).enumerate() {
                    row.iter_mut().for_each(|x| *x += (first + j) as u32);
                }
                Ok(())
            })
            .unwrap()
        };
        let want: Vec<u32> = (0..100).flat_map(|r| [r; 4]).collect();
        // Inside the pool, as the Engine runs it, and entered from outside it.
        for inside in [true, false] {
            let (mut data, calls) = (vec![0u32; 400], AtomicUsize::new(0));
            let ex = Executor::MultiThread(pool.clone());
            if inside {
                pool.install(|| multithread_tract_scope(ex, || run(&mut data, &calls)));
            } else {
                multithread_tract_scope(ex, || run(&mut data, &calls));
            }
            assert_eq!(data, want);
            // 17 tiles of 6 rows, 1 Mi of work: the most pieces, four per thread, of 3 tiles.
            let per_thread = pieces_per_thread().max(1);
            let calls = calls.load(Ordering::Relaxed);
            assert!((2..=per_thread * 2).contains(&calls), "{calls} pieces for 2 threads");
            if per_thread == 4 {
                assert_eq!(calls, 6, "pieces of 18 rows");
            }
        }
        // No pool: one call.
        let (mut data, calls) = (vec![0u32; 400], AtomicUsize::new(0));
        run(&mut data, &calls);
        assert_eq!((data, calls.load(Ordering::Relaxed)), (want, 1));
    }

    #[test]
    fn pieces_grow_with_the_work_from_one_per_thread() {
        let pool = Arc::new(rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap());
        let count = |work: usize| {
            let calls = AtomicUsize::new(0);
            let mut data = vec![0u8; 1024];
            multithread_tract_scope(Executor::MultiThread(pool.clone()), || {
                par_rows(&mut data, 1, 1, work, |_, _| {
                    calls.fetch_add(1, Ordering::Relaxed);
                    Ok(())
                })
            })
            .unwrap();
            calls.load(Ordering::Relaxed)
        };
        assert_eq!(count(min_work()), 2, "at the threshold: one piece per thread");
        assert_eq!(count(3 * min_work()), 3);
        assert_eq!(count(1000 * min_work()), 2 * pieces_per_thread().max(1), "capped per thread");
    }

    #[test]
    fn every_range_is_covered_once() {
        let pool = Arc::new(rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap());
        for units in [1usize, 2, 3, 7, 48, 100] {
            let hits: Vec<AtomicUsize> = (0..units).map(|_| AtomicUsize::new(0)).collect();
            let calls = AtomicUsize::new(0);
            pool.install(|| {
                multithread_tract_scope(Executor::MultiThread(pool.clone()), || {
                    par_ranges(units, 1 << 20, |r| {
                        calls.fetch_add(1, Ordering::Relaxed);
                        r.for_each(|u| {
                            hits[u].fetch_add(1, Ordering::Relaxed);
                        });
                        Ok(())
                    })
                })
            })
            .unwrap();
            assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1), "{units} units: each once");
            let calls = calls.load(Ordering::Relaxed);
            assert!(if units < 2 { calls == 1 } else { (2..=8).contains(&calls) }, "{units} units: {calls} pieces");
        }
    }

    #[test]
    fn small_work_stays_inline() {
        let pool = Arc::new(rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap());
        let calls = AtomicUsize::new(0);
        let mut data = vec![0u8; 64];
        multithread_tract_scope(Executor::MultiThread(pool), || {
            par_rows(&mut data, 1, 1, min_work() - 1, |_, _| {
                calls.fetch_add(1, Ordering::Relaxed);
                Ok(())
            })
        })
        .unwrap();
        assert_eq!(calls.load(Ordering::Relaxed), 1);
    }
}
