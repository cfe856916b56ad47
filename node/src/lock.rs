//! Locking a mutex whose holder panicked: the node's shared state stays usable (its data is
//! counters and latest values, each consistent on its own), so a panic in one thread does not
//! take the others down with it.

use std::sync::{Mutex, MutexGuard};

/// `m`'s guard, also when a thread panicked while holding it.
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
