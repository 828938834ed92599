//! Column storage that a dropped [`crate::Trace`] leaves for the next one on the same thread.
//!
//! A fig4 run writes 14 columns of 20 000 values: 2.2 MB of memory that glibc maps afresh for
//! every run and hands back to the kernel when the trace is dropped, so each run touches
//! about 550 new pages. On the VM of docs/BENCHMARKS.md a first touch costs about 2 µs (a
//! page fault), a third of a whole run. Columns kept here are already mapped: a sweep of
//! runs writes into the memory the run before it used.
//!
//! The pool is per thread (no locking, and a sweep's workers each keep their own), holds at
//! most [`MAX_COLUMNS`] columns and [`MAX_BYTES`] in all, and gives out the smallest column
//! that fits. What it cannot keep is freed as before.

use std::cell::RefCell;

/// Columns the pool keeps at most (a 6-DOF trace has 14; two traces' worth and then some).
pub const MAX_COLUMNS: usize = 64;

/// Bytes of column capacity the pool keeps at most per thread: three fig4 traces' worth and
/// more, and still little on a machine of many threads that each ran a sweep's share.
pub const MAX_BYTES: usize = 8 << 20;

#[derive(Default)]
struct Pool {
    columns: Vec<Vec<f64>>,
    bytes: usize,
}

thread_local! {
    static POOL: RefCell<Pool> = RefCell::new(Pool::default());
}

/// An empty column with room for at least `capacity` values: the smallest kept one that is
/// large enough, else a new one.
pub fn take(capacity: usize) -> Vec<f64> {
    if capacity == 0 {
        return Vec::new();
    }
    let kept = POOL
        .try_with(|pool| {
            let mut pool = pool.borrow_mut();
            let best = pool
                .columns
                .iter()
                .enumerate()
                .filter(|(_, c)| c.capacity() >= capacity)
                .min_by_key(|(_, c)| c.capacity())
                .map(|(i, _)| i)?;
            let column = pool.columns.swap_remove(best);
            pool.bytes -= bytes(&column);
            Some(column)
        })
        .ok()
        .flatten();
    kept.unwrap_or_else(|| Vec::with_capacity(capacity))
}

/// Keeps `column`'s storage for a later [`take`] on this thread, if there is room.
pub fn give(mut column: Vec<f64>) {
    if column.capacity() == 0 {
        return;
    }
    column.clear();
    // (During thread teardown the pool may be gone: the column is then simply freed.)
    let _ = POOL.try_with(|pool| {
        let Ok(mut pool) = pool.try_borrow_mut() else { return };
        if pool.columns.len() < MAX_COLUMNS && pool.bytes + bytes(&column) <= MAX_BYTES {
            pool.bytes += bytes(&column);
            pool.columns.push(column);
        }
    });
}

fn bytes(column: &Vec<f64>) -> usize {
    column.capacity() * std::mem::size_of::<f64>()
}

/// (Columns kept, bytes kept) on this thread.
#[cfg(test)]
pub fn kept() -> (usize, usize) {
    POOL.with(|pool| {
        let pool = pool.borrow();
        (pool.columns.len(), pool.bytes)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_given_column_comes_back_empty_and_the_smallest_that_fits_is_chosen() {
        // (Each test runs on its own thread: the pool starts empty.)
        let mut big = Vec::with_capacity(1000);
        big.extend([1.0, 2.0]);
        let small: Vec<f64> = Vec::with_capacity(100);
        let (big_at, small_at) = (big.as_ptr(), small.as_ptr());
        give(big);
        give(small);
        assert_eq!(kept(), (2, 1100 * 8));
        let c = take(50);
        assert_eq!((c.as_ptr(), c.len()), (small_at, 0), "the smallest that fits");
        let c = take(500);
        assert_eq!((c.as_ptr(), c.len()), (big_at, 0), "emptied");
        let c = take(500);
        assert!(c.capacity() >= 500 && c.as_ptr() != big_at, "a new one when none is kept");
        assert_eq!(kept(), (0, 0));
    }

    #[test]
    fn the_pool_keeps_no_more_than_its_bounds() {
        for _ in 0..MAX_COLUMNS + 10 {
            give(Vec::with_capacity(10));
        }
        assert_eq!(kept().0, MAX_COLUMNS);
        while take(1).capacity() > 0 && kept().0 > 0 {}
        assert_eq!(kept(), (0, 0));
        give(Vec::with_capacity(MAX_BYTES / 8 + 1));
        assert_eq!(kept(), (0, 0), "a column larger than the byte bound is freed");
        give(Vec::new());
        assert_eq!(kept(), (0, 0), "nothing to keep");
    }
}
