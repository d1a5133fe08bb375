//! A cache of encoded files (PNGs, GLBs) bounded by the bytes it holds as well as by its
//! number of entries; the least recently used entry goes first.

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::Arc;

pub struct BytesCache<K> {
    /// Each entry with the tick of its last use.
    entries: HashMap<K, (Arc<Vec<u8>>, u64)>,
    bytes: usize,
    max_bytes: usize,
    max_entries: usize,
    tick: u64,
}

impl<K: Hash + Eq + Clone> BytesCache<K> {
    pub fn new(max_bytes: usize, max_entries: usize) -> Self {
        BytesCache { entries: HashMap::new(), bytes: 0, max_bytes, max_entries, tick: 0 }
    }

    pub fn get(&mut self, key: &K) -> Option<Arc<Vec<u8>>> {
        self.tick += 1;
        let tick = self.tick;
        self.entries.get_mut(key).map(|(value, used)| {
            *used = tick;
            value.clone()
        })
    }

    /// Keeps `value` unless it alone is larger than the cache, evicting the least recently used
    /// entries until it fits.
    pub fn insert(&mut self, key: K, value: Arc<Vec<u8>>) {
        if value.len() > self.max_bytes || self.max_entries == 0 {
            return;
        }
        self.remove(&key);
        while self.bytes + value.len() > self.max_bytes || self.entries.len() >= self.max_entries {
            let Some(oldest) = self.entries.iter().min_by_key(|(_, (_, used))| *used).map(|(k, _)| k.clone()) else {
                break;
            };
            self.remove(&oldest);
        }
        self.tick += 1;
        self.bytes += value.len();
        self.entries.insert(key, (value, self.tick));
    }

    /// Drops every entry whose key fails `keep`.
    pub fn retain(&mut self, mut keep: impl FnMut(&K) -> bool) {
        let bytes = &mut self.bytes;
        self.entries.retain(|key, (value, _)| {
            let kept = keep(key);
            if !kept {
                *bytes -= value.len();
            }
            kept
        });
    }

    fn remove(&mut self, key: &K) {
        if let Some((value, _)) = self.entries.remove(key) {
            self.bytes -= value.len();
        }
    }

    /// Bytes held, never more than the bound it was made with.
    pub fn bytes(&self) -> usize {
        self.bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(n: usize) -> Arc<Vec<u8>> {
        Arc::new(vec![0; n])
    }

    #[test]
    fn the_least_recently_used_entries_go_until_a_new_one_fits() {
        let mut cache = BytesCache::new(100, 10);
        cache.insert(1, bytes(40));
        cache.insert(2, bytes(40));
        assert!(cache.get(&1).is_some());
        cache.insert(3, bytes(40));
        assert!(cache.get(&2).is_none(), "2 was the least recently used");
        assert!(cache.get(&1).is_some() && cache.get(&3).is_some());
        assert_eq!(cache.bytes(), 80);
        cache.insert(4, bytes(101));
        assert!(cache.get(&4).is_none(), "larger than the whole cache: not kept");
        cache.insert(1, bytes(10));
        assert_eq!(cache.bytes(), 50, "a replaced entry's bytes are given back");
        cache.retain(|&k| k != 3);
        assert_eq!(cache.bytes(), 10);
    }

    #[test]
    fn entries_are_bounded_too() {
        let mut cache = BytesCache::new(1000, 2);
        for k in 0..5 {
            cache.insert(k, bytes(1));
        }
        assert_eq!(cache.bytes(), 2);
        assert!(cache.get(&4).is_some() && cache.get(&3).is_some());
    }
}
