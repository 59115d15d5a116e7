//! Where loop closure keeps the features of the keyframes it remembers (docs/pipeline.md §7.13).
//!
//! Those features are most of what the loop closer holds (about 0.9 MB a keyframe at 256×128, 3 MB at
//! 512×256 in bfloat16) and are read only when a remembered place is verified. Without a store the tracker
//! keeps them in memory, so a long run's resident memory grows with what it remembers, up to
//! `loop_memory_mb`. A [`FeatureStore`] keeps them elsewhere: the CLI's is an unlinked file on disk
//! (`dvo360_app::FileFeatureStore`), so the process's resident memory stays flat. The trajectory is the same
//! bit for bit either way.

use std::collections::HashMap;
use std::io;

/// Blocks of bytes kept by key, outside the tracker's own memory ([`crate::track::Tracker::store_loop_features`]).
///
/// A failed `put` leaves that keyframe's features in memory; a failed `get` leaves its place unverified. Both
/// are counted (`TrackStats::loop_store_failures`), and the run goes on.
pub trait FeatureStore: Send {
    /// Keeps `bytes` and returns the key to read them back with.
    fn put(&mut self, bytes: &[u8]) -> io::Result<u64>;
    /// Reads the bytes kept under `key` into `out`, replacing what it held.
    fn get(&self, key: u64, out: &mut Vec<u8>) -> io::Result<()>;
    /// Forgets `key`; its space may be reused.
    fn remove(&mut self, key: u64);
    /// What the store is, for messages (a path, or "memory").
    fn describe(&self) -> String;
}

/// A [`FeatureStore`] in memory: what the tracker does without a store, behind the trait (tests, and callers
/// that want the store's bookkeeping without a disk).
#[derive(Debug, Default)]
pub struct MemoryFeatureStore {
    blocks: HashMap<u64, Vec<u8>>,
    next: u64,
}

impl MemoryFeatureStore {
    /// Bytes held.
    #[must_use]
    pub fn bytes(&self) -> usize {
        self.blocks.values().map(Vec::len).sum()
    }

    /// Blocks held.
    #[must_use]
    pub fn len(&self) -> usize {
        self.blocks.len()
    }

    /// Whether it holds nothing.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.blocks.is_empty()
    }
}

impl FeatureStore for MemoryFeatureStore {
    fn put(&mut self, bytes: &[u8]) -> io::Result<u64> {
        let key = self.next;
        self.next += 1;
        self.blocks.insert(key, bytes.to_vec());
        Ok(key)
    }

    fn get(&self, key: u64, out: &mut Vec<u8>) -> io::Result<()> {
        let block = self
            .blocks
            .get(&key)
            .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, format!("no block {key} in the store")))?;
        out.clear();
        out.extend_from_slice(block);
        Ok(())
    }

    fn remove(&mut self, key: u64) {
        self.blocks.remove(&key);
    }

    fn describe(&self) -> String {
        "memory".into()
    }
}
