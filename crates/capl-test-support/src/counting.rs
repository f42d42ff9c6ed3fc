//! A counting global allocator for the workspace's `no_alloc` tests.
#![allow(unsafe_code)] // a counting global allocator needs `unsafe impl GlobalAlloc`

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The counting allocator: forwards to the system allocator and counts every allocation and
/// reallocation, on all threads and per thread. A `no_alloc` test installs it with
/// `#[global_allocator] static GLOBAL: Counting = Counting;`.
#[derive(Debug)]
pub struct Counting;

static ALL: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Allocations made by this thread: what a single-threaded hot path is charged with
    /// (the global count also sees the test harness and idle worker threads).
    static HERE: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    ALL.fetch_add(1, Ordering::SeqCst);
    // (`try_with`: a thread being torn down has no counter left; nothing to charge)
    let _ = HERE.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations made by the calling thread so far.
pub fn here() -> usize {
    HERE.with(Cell::get)
}

/// Allocations made by every thread so far.
pub fn everywhere() -> usize {
    ALL.load(Ordering::SeqCst)
}

/// Panics unless the counter sees an allocation on this thread (so a zero count means
/// something): the test binary must have installed [`Counting`] as its global allocator.
///
/// # Panics
/// As said.
pub fn assert_counting() {
    let before = here();
    drop(std::hint::black_box(vec![0u8; 16]));
    assert!(here() > before, "the allocation counter counts");
}
