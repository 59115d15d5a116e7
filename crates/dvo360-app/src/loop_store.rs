//! Where loop closure keeps the features of the keyframes it remembers ([`dvo360_core::track::FeatureStore`]):
//! in memory, or in a file on disk so that the resident memory of a long run stays flat.
//!
//! The file is created in the folder given (the system's temporary folder by default) and removed from it at
//! once: it has no name while the run uses it, and its space is returned when the run ends, however it
//! ends. Its size is bounded as the memory's would be (`loop_memory_mb`); blocks of forgotten keyframes are
//! reused.

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{Context, Result};
use dvo360_core::track::{FeatureStore, Loops};

use crate::AnyTracker;

/// Where remembered features go.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LoopStore {
    /// In the tracker's memory.
    Memory,
    /// In an unnamed file in this folder.
    Folder(PathBuf),
}

impl Default for LoopStore {
    /// An unnamed file in the system's temporary folder.
    fn default() -> Self {
        Self::Folder(std::env::temp_dir())
    }
}

impl std::str::FromStr for LoopStore {
    type Err = std::convert::Infallible;

    /// `memory`, or a folder.
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Ok(if s == "memory" {
            Self::Memory
        } else {
            Self::Folder(PathBuf::from(s))
        })
    }
}

impl LoopStore {
    /// Gives `tracker` this store when it closes loops; a folder that cannot hold the file is an error that
    /// names it (`what` names the option that chose it).
    pub fn apply(&self, tracker: &mut AnyTracker, what: &str) -> Result<()> {
        let Self::Folder(folder) = self else {
            return Ok(());
        };
        if tracker.config().loops == Loops::Off {
            return Ok(());
        }
        let store = FileFeatureStore::create_in(folder).with_context(|| {
            format!(
                "{what} {}: cannot keep loop closure's features there (expected a writable folder, or \
                 `memory`)",
                folder.display()
            )
        })?;
        tracker.store_loop_features(Box::new(store));
        Ok(())
    }

    /// [`LoopStore::apply`] of `chosen`, or where nothing was chosen of the default (the temporary folder);
    /// the default falling through (a temporary folder that cannot be written) leaves the features in memory
    /// after `warn` was given the reason.
    pub fn apply_chosen(
        chosen: Option<&Self>,
        tracker: &mut AnyTracker,
        what: &str,
        warn: impl FnOnce(&str),
    ) -> Result<()> {
        match chosen {
            Some(store) => store.apply(tracker, what),
            None => {
                if let Err(e) = Self::default().apply(tracker, what) {
                    warn(&format!("{e:#}; keeping them in memory"));
                }
                Ok(())
            }
        }
    }
}

/// A [`FeatureStore`] in an unnamed file: blocks written where a forgotten block of at least their size was
/// (the smallest such), else at the end.
#[derive(Debug)]
pub struct FileFeatureStore {
    file: File,
    folder: PathBuf,
    /// The file's path while it still has one (where the system cannot remove an open file); removed on drop.
    named: Option<PathBuf>,
    /// `key → (offset, length)`.
    blocks: HashMap<u64, (u64, usize)>,
    /// Space of forgotten blocks, `(offset, length)`.
    free: Vec<(u64, usize)>,
    end: u64,
    next: u64,
}

/// Files created by this process, for unique names.
static CREATED: AtomicU64 = AtomicU64::new(0);

impl FileFeatureStore {
    /// A new empty store in `folder`.
    pub fn create_in(folder: &Path) -> io::Result<Self> {
        let n = CREATED.fetch_add(1, Ordering::Relaxed);
        let path = folder.join(format!(".dvo360-loop-features-{}-{n}", std::process::id()));
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)?;
        // Where an open file can be removed (Unix), it lives on without a name until it is closed.
        let named = std::fs::remove_file(&path).is_err().then_some(path);
        Ok(Self {
            file,
            folder: folder.to_path_buf(),
            named,
            blocks: HashMap::new(),
            free: Vec::new(),
            end: 0,
            next: 0,
        })
    }

    /// Bytes the blocks held now take.
    #[must_use]
    pub fn bytes(&self) -> usize {
        self.blocks.values().map(|&(_, len)| len).sum()
    }

    /// The file's length: what the blocks take, and the space of forgotten ones not yet reused.
    #[must_use]
    pub fn file_bytes(&self) -> u64 {
        self.end
    }

    /// Where a block of `len` bytes goes: the smallest free space that holds it (the rest stays free), else
    /// the end.
    fn place(&mut self, len: usize) -> u64 {
        let best = (0..self.free.len())
            .filter(|&i| self.free[i].1 >= len)
            .min_by_key(|&i| self.free[i].1);
        match best {
            Some(i) => {
                let (offset, room) = self.free.swap_remove(i);
                if room > len {
                    self.free.push((offset + len as u64, room - len));
                }
                offset
            }
            None => {
                let offset = self.end;
                self.end += len as u64;
                offset
            }
        }
    }
}

impl FeatureStore for FileFeatureStore {
    fn put(&mut self, bytes: &[u8]) -> io::Result<u64> {
        let offset = self.place(bytes.len());
        let written = (&self.file)
            .seek(SeekFrom::Start(offset))
            .and_then(|_| (&self.file).write_all(bytes));
        if let Err(e) = written {
            self.free.push((offset, bytes.len()));
            return Err(e);
        }
        let key = self.next;
        self.next += 1;
        self.blocks.insert(key, (offset, bytes.len()));
        Ok(key)
    }

    fn get(&self, key: u64, out: &mut Vec<u8>) -> io::Result<()> {
        let &(offset, len) = self
            .blocks
            .get(&key)
            .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, format!("no block {key} in the store")))?;
        out.resize(len, 0);
        (&self.file).seek(SeekFrom::Start(offset))?;
        (&self.file).read_exact(out)
    }

    fn remove(&mut self, key: u64) {
        if let Some(block) = self.blocks.remove(&key) {
            self.free.push(block);
        }
    }

    fn describe(&self) -> String {
        format!("a file in {}", self.folder.display())
    }
}

impl Drop for FileFeatureStore {
    fn drop(&mut self) {
        if let Some(path) = self.named.take() {
            let _ = std::fs::remove_file(path);
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    fn folder(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dvo360-loop-store-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn blocks_come_back_as_written_and_forgotten_space_is_reused() {
        let dir = folder("reuse");
        let mut store = FileFeatureStore::create_in(&dir).unwrap();
        // The file has no name in the folder.
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        let block = |seed: u8, len: usize| {
            (0..len)
                .map(|i| (i as u8).wrapping_mul(31) ^ seed)
                .collect::<Vec<_>>()
        };
        let keys: Vec<u64> = (0..4).map(|k| store.put(&block(k, 1000)).unwrap()).collect();
        assert_eq!((store.bytes(), store.file_bytes()), (4000, 4000));
        let mut out = Vec::new();
        for (k, &key) in keys.iter().enumerate() {
            store.get(key, &mut out).unwrap();
            assert_eq!(out, block(k as u8, 1000));
        }
        // Forgotten blocks make room for later ones: the file does not grow.
        store.remove(keys[1]);
        store.remove(keys[2]);
        let small = store.put(&block(9, 600)).unwrap();
        let same = store.put(&block(8, 1000)).unwrap();
        assert_eq!(store.file_bytes(), 4000);
        assert_eq!(store.bytes(), 3600);
        // Nothing written over its neighbours.
        for (key, expected) in [
            (keys[0], block(0, 1000)),
            (keys[3], block(3, 1000)),
            (small, block(9, 600)),
            (same, block(8, 1000)),
        ] {
            store.get(key, &mut out).unwrap();
            assert_eq!(out, expected);
        }
        // One larger than any free space goes at the end.
        let large = store.put(&block(7, 2000)).unwrap();
        assert_eq!(store.file_bytes(), 6000);
        store.get(large, &mut out).unwrap();
        assert_eq!(out, block(7, 2000));
        // A key it does not hold is an error that says so.
        store.remove(large);
        let e = store.get(large, &mut out).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::NotFound);
        assert!(store.describe().contains(&dir.display().to_string()));
        drop(store);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_folder_that_cannot_hold_the_file_is_an_error() {
        let missing = std::env::temp_dir().join(format!("dvo360-no-such-folder-{}", std::process::id()));
        assert!(FileFeatureStore::create_in(&missing).is_err());
        assert_eq!("memory".parse::<LoopStore>().unwrap(), LoopStore::Memory);
        assert_eq!("/x".parse::<LoopStore>().unwrap(), LoopStore::Folder("/x".into()));
        assert_eq!(LoopStore::default(), LoopStore::Folder(std::env::temp_dir()));
    }
}
