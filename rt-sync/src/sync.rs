//! What the buffers are built on: std's atomics, `Arc` and `UnsafeCell`, or loom's under
//! `cfg(loom)`, so the loom models check the very code the servo runs.

#[cfg(loom)]
pub(crate) use loom::sync::Arc;
#[cfg(loom)]
pub(crate) use loom::sync::atomic::{AtomicU8, AtomicU32, AtomicUsize, Ordering, fence};
#[cfg(not(loom))]
pub(crate) use std::sync::Arc;
#[cfg(not(loom))]
pub(crate) use std::sync::atomic::{AtomicU8, AtomicU32, AtomicUsize, Ordering, fence};

/// An `UnsafeCell` whose accesses loom can check. A borrow handed out from [`read_ptr`] or
/// [`write_ptr`] lasts until the owner gives the slot away; the owner calls [`end_read`] /
/// [`end_write`] at that point, so under loom an access by the other side that is not ordered
/// after the whole borrow is reported as a data race (in a normal build both are no-ops).
///
/// [`read_ptr`]: UnsafeCell::read_ptr
/// [`write_ptr`]: UnsafeCell::write_ptr
/// [`end_read`]: UnsafeCell::end_read
/// [`end_write`]: UnsafeCell::end_write
pub(crate) struct UnsafeCell<T> {
    #[cfg(not(loom))]
    cell: std::cell::UnsafeCell<T>,
    #[cfg(loom)]
    cell: loom::cell::UnsafeCell<T>,
}

#[cfg(not(loom))]
impl<T> UnsafeCell<T> {
    pub(crate) fn new(v: T) -> Self {
        Self {
            cell: std::cell::UnsafeCell::new(v),
        }
    }
    #[inline(always)]
    pub(crate) fn read_ptr(&self) -> *const T {
        self.cell.get()
    }
    #[inline(always)]
    pub(crate) fn write_ptr(&self) -> *mut T {
        self.cell.get()
    }
    #[inline(always)]
    pub(crate) fn end_read(&self) {}
    #[inline(always)]
    pub(crate) fn end_write(&self) {}
}

#[cfg(loom)]
impl<T> UnsafeCell<T> {
    pub(crate) fn new(v: T) -> Self {
        Self {
            cell: loom::cell::UnsafeCell::new(v),
        }
    }
    pub(crate) fn read_ptr(&self) -> *const T {
        self.cell.with(|p| p)
    }
    pub(crate) fn write_ptr(&self) -> *mut T {
        self.cell.with_mut(|p| p)
    }
    pub(crate) fn end_read(&self) {
        self.cell.with(|_| ());
    }
    pub(crate) fn end_write(&self) {
        self.cell.with_mut(|_| ());
    }
}
