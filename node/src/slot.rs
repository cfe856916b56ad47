//! The latest-frame slot between the DDS receive side and the inference thread.
//!
//! It holds at most one item: putting a new one replaces (drops) one that was not taken
//! yet, and counts it, so however fast frames arrive, memory stays bounded and the
//! inference thread always gets the newest. Taking blocks (with a timeout) until an item
//! is there or the slot is closed; after [`LatestSlot::close`] takers get what is left,
//! then `None`.

use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// Counts of a slot's traffic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SlotCounters {
    pub put: u64,
    pub taken: u64,
    /// Replaced before the inference thread took them.
    pub dropped: u64,
}

impl SlotCounters {
    /// The counts of this slot and `next`, which takes what this one gives, as one: put
    /// into the first, taken from the second, dropped by either.
    pub fn then(self, next: SlotCounters) -> SlotCounters {
        SlotCounters {
            put: self.put,
            taken: next.taken,
            dropped: self.dropped + next.dropped,
        }
    }
}

struct Inner<T> {
    item: Option<T>,
    closed: bool,
    counters: SlotCounters,
}

/// A single-item mailbox where the newest item wins.
pub struct LatestSlot<T> {
    inner: Mutex<Inner<T>>,
    ready: Condvar,
}

impl<T> Default for LatestSlot<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T> LatestSlot<T> {
    pub fn new() -> Self {
        LatestSlot {
            inner: Mutex::new(Inner {
                item: None,
                closed: false,
                counters: SlotCounters::default(),
            }),
            ready: Condvar::new(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner<T>> {
        // A panic elsewhere while holding the lock leaves plain data behind: keep going.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Puts `item`, returning the item it replaced (counted as dropped). After close the
    /// item is refused and returned.
    pub fn put(&self, item: T) -> Option<T> {
        let mut inner = self.lock();
        if inner.closed {
            return Some(item);
        }
        inner.counters.put += 1;
        let old = inner.item.replace(item);
        if old.is_some() {
            inner.counters.dropped += 1;
        }
        drop(inner);
        self.ready.notify_one();
        old
    }

    /// Takes the item, waiting up to `timeout` for one. `None` on timeout, or when the
    /// slot is closed and empty.
    pub fn take_timeout(&self, timeout: Duration) -> Option<T> {
        let inner = self.lock();
        let (mut inner, _) = self
            .ready
            .wait_timeout_while(inner, timeout, |i| i.item.is_none() && !i.closed)
            .unwrap_or_else(|p| p.into_inner());
        let item = inner.item.take();
        if item.is_some() {
            inner.counters.taken += 1;
        }
        item
    }

    /// Takes the item if there is one, without waiting.
    pub fn try_take(&self) -> Option<T> {
        let mut inner = self.lock();
        let item = inner.item.take();
        if item.is_some() {
            inner.counters.taken += 1;
        }
        item
    }

    /// Refuses further items and wakes the taker.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    pub fn counters(&self) -> SlotCounters {
        self.lock().counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn newest_wins_and_drops_are_counted() {
        let slot = LatestSlot::new();
        assert_eq!(slot.put(1), None);
        assert_eq!(slot.put(2), Some(1));
        assert_eq!(slot.put(3), Some(2));
        assert_eq!(slot.take_timeout(Duration::from_millis(1)), Some(3));
        assert_eq!(slot.take_timeout(Duration::from_millis(1)), None);
        assert_eq!(
            slot.counters(),
            SlotCounters {
                put: 3,
                taken: 1,
                dropped: 2
            }
        );
    }

    #[test]
    fn a_fast_producer_and_slow_consumer_stay_bounded() {
        let slot = Arc::new(LatestSlot::new());
        let producer = {
            let slot = slot.clone();
            std::thread::spawn(move || {
                for i in 0..10_000u32 {
                    slot.put(vec![i; 64]);
                }
                slot.close();
            })
        };
        let mut taken = Vec::new();
        while let Some(v) = slot.take_timeout(Duration::from_secs(5)) {
            taken.push(v[0]);
            std::thread::sleep(Duration::from_micros(200));
        }
        producer.join().unwrap();
        let c = slot.counters();
        assert_eq!(c.put, 10_000);
        assert_eq!(c.taken + c.dropped, 10_000);
        assert!(c.dropped > 0);
        assert!(taken.windows(2).all(|w| w[0] < w[1]), "order kept");
        assert_eq!(slot.put(vec![]), Some(vec![]), "closed slot refuses");
    }

    #[test]
    fn two_slots_in_a_row_count_as_one() {
        let (first, second) = (LatestSlot::new(), LatestSlot::new());
        for i in 0..5 {
            first.put(i);
            if i % 2 == 0 {
                second.put(first.try_take().unwrap());
            }
        }
        second.take_timeout(Duration::from_millis(1));
        // Put 5; 1 and 3 replaced in the first, 0 and 2 in the second; 4 taken.
        let c = first.counters().then(second.counters());
        assert_eq!((c.put, c.taken, c.dropped), (5, 1, 4));
        assert_eq!(c.put, c.taken + c.dropped);
    }

    #[test]
    fn close_wakes_a_waiting_taker() {
        let slot: Arc<LatestSlot<u8>> = Arc::new(LatestSlot::new());
        let s = slot.clone();
        let waiter = std::thread::spawn(move || s.take_timeout(Duration::from_secs(30)));
        std::thread::sleep(Duration::from_millis(20));
        slot.close();
        assert_eq!(waiter.join().unwrap(), None);
    }
}
