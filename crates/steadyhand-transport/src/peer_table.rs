//! [`PeerTable`]: the bounded table of a many-peer server ([`crate::UdpServer`],
//! `ZenohServer`) that names each new source with a peer id (ids are never reused, so a new
//! source can never inherit what an old one held). When the table is full, a new source takes
//! the place of the one heard from longest ago if that one has been silent for
//! [`FORGET_AFTER`], and is refused otherwise: a flood of made-up sources neither grows the
//! table nor holds it for longer than that, and never pushes out a peer that is talking.

use std::time::{Duration, Instant};

/// How long a source must have been silent before a new one may take its place in a full
/// table.
pub const FORGET_AFTER: Duration = Duration::from_secs(2);

/// One named source: its key (an address, a name), its id and what the server keeps for it.
#[derive(Debug)]
struct Entry<K, V> {
    key: K,
    id: u64,
    value: V,
    last_heard: Instant,
}

/// See the module docs.
#[derive(Debug)]
pub(crate) struct PeerTable<K, V> {
    entries: Vec<Entry<K, V>>,
    next_id: u64,
    max: usize,
}

impl<K: PartialEq, V> PeerTable<K, V> {
    /// A table of at most `max` sources.
    pub(crate) fn new(max: usize) -> Self {
        Self { entries: Vec::with_capacity(max.min(1024)), next_id: 0, max }
    }

    /// The id of `key` if it is in the table, now heard from.
    pub(crate) fn heard(&mut self, key: &K, now: Instant) -> Option<u64> {
        let e = self.entries.iter_mut().find(|e| e.key == *key)?;
        e.last_heard = now;
        Some(e.id)
    }

    /// Whether a new source may be named at `now` (room, or a slot silent for
    /// [`FORGET_AFTER`]).
    pub(crate) fn has_room(&self, now: Instant) -> bool {
        self.entries.len() < self.max
            || self.oldest().is_some_and(|(_, e)| now.duration_since(e.last_heard) >= FORGET_AFTER)
    }

    /// Names `key` with a new id, in a free slot or the oldest silent one; `None` when
    /// [`PeerTable::has_room`] says no.
    pub(crate) fn insert(&mut self, key: K, value: V, now: Instant) -> Option<u64> {
        if !self.has_room(now) {
            return None;
        }
        let entry = Entry { key, id: self.next_id, value, last_heard: now };
        if self.entries.len() < self.max {
            self.entries.push(entry);
        } else {
            let (oldest, _) = self.oldest()?;
            self.entries[oldest] = entry;
        }
        self.next_id += 1;
        Some(self.next_id - 1)
    }

    /// The key and value of peer `id`, while it is in the table.
    pub(crate) fn get(&self, id: u64) -> Option<(&K, &V)> {
        self.entries.iter().find(|e| e.id == id).map(|e| (&e.key, &e.value))
    }

    fn oldest(&self) -> Option<(usize, &Entry<K, V>)> {
        self.entries.iter().enumerate().min_by_key(|(_, e)| e.last_heard)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_never_reused_and_a_talking_peer_is_never_pushed_out() {
        let t0 = Instant::now();
        let mut table = PeerTable::<&str, ()>::new(2);
        assert_eq!(table.insert("a", (), t0), Some(0));
        assert_eq!(table.insert("b", (), t0), Some(1));
        assert_eq!(table.heard(&"a", t0), Some(0));
        assert!(!table.has_room(t0 + Duration::from_secs(1)));
        assert_eq!(table.insert("c", (), t0 + Duration::from_secs(1)), None);
        // "a" keeps talking; "b" falls silent and gives its place, under a new id.
        let later = t0 + FORGET_AFTER + Duration::from_millis(1);
        table.heard(&"a", later);
        assert_eq!(table.insert("c", (), later), Some(2));
        assert!(table.get(1).is_none());
        assert_eq!(table.get(0).map(|(k, _)| *k), Some("a"));
        assert_eq!(table.get(2).map(|(k, _)| *k), Some("c"));
    }
}
