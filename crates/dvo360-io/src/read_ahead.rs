//! A frame source decoded ahead on a thread of its own: while the caller works on one frame, the next ones
//! (at most `depth`) are read, decoded and resized.
//!
//! The source is opened on the reader thread (FFmpeg's scaler state may not move between threads), so
//! [`ReadAhead::open`] waits for the opening and reports its error as [`open`](crate::open) does. The frames
//! and their order are those of the source itself.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use crate::{Error, Frame, FrameSource, Result, SourceOptions};

/// Frames of an input, decoded up to `depth` frames ahead by a reader thread.
#[derive(Debug)]
pub struct ReadAhead {
    path: PathBuf,
    hint: Option<usize>,
    /// The queue, `None` once the source ended (or failed).
    frames: Option<Receiver<Result<Option<Frame>>>>,
    reader: Option<JoinHandle<()>>,
    delivered: usize,
}

impl ReadAhead {
    /// Opens `path` as [`open`](crate::open) does, on a reader thread that keeps up to `depth` (at least 1)
    /// frames decoded ahead.
    ///
    /// # Errors
    /// Those of [`open`](crate::open); a reader thread that cannot be started is an I/O error.
    pub fn open(path: &Path, options: &SourceOptions, depth: usize) -> Result<Self> {
        let (opened_tx, opened_rx) = sync_channel::<Result<Option<usize>>>(1);
        let (frames_tx, frames_rx) = sync_channel(depth.max(1));
        let owned_path = path.to_path_buf();
        let options = options.clone();
        let reader = std::thread::Builder::new()
            .name("dvo360-read-ahead".to_owned())
            .spawn(move || read(&owned_path, &options, &opened_tx, &frames_tx))
            .map_err(|error| Error::Read {
                path: path.to_path_buf(),
                source: error,
            })?;
        let hint = match opened_rx.recv() {
            Ok(Ok(hint)) => hint,
            Ok(Err(error)) => {
                let _ = reader.join();
                return Err(error);
            }
            Err(_) => {
                let _ = reader.join();
                return Err(reader_gone(path));
            }
        };
        Ok(Self {
            path: path.to_path_buf(),
            hint,
            frames: Some(frames_rx),
            reader: Some(reader),
            delivered: 0,
        })
    }
}

/// The reader thread: opens the source, says how it went, then queues frames until the end, an error, or
/// the consumer is gone.
fn read(
    path: &Path,
    options: &SourceOptions,
    opened: &SyncSender<Result<Option<usize>>>,
    frames: &SyncSender<Result<Option<Frame>>>,
) {
    let mut source = match crate::open(path, options) {
        Ok(source) => source,
        Err(error) => {
            let _ = opened.send(Err(error));
            return;
        }
    };
    if opened.send(Ok(source.remaining_hint())).is_err() {
        return;
    }
    loop {
        let next = source.next_frame();
        let last = !matches!(next, Ok(Some(_)));
        // A closed queue means the consumer is gone: nothing more is wanted.
        if frames.send(next).is_err() || last {
            return;
        }
    }
}

fn reader_gone(path: &Path) -> Error {
    Error::Read {
        path: path.to_path_buf(),
        source: std::io::Error::other("the frame reader thread stopped unexpectedly"),
    }
}

impl FrameSource for ReadAhead {
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        let Some(frames) = &self.frames else {
            return Ok(None);
        };
        let next = frames.recv().unwrap_or_else(|_| Err(reader_gone(&self.path)));
        match &next {
            Ok(Some(_)) => self.delivered += 1,
            _ => {
                self.frames = None;
                if let Some(reader) = self.reader.take() {
                    let _ = reader.join();
                }
            }
        }
        next
    }

    fn path(&self) -> &Path {
        &self.path
    }

    fn remaining_hint(&self) -> Option<usize> {
        self.hint.map(|n| n.saturating_sub(self.delivered))
    }
}

impl Drop for ReadAhead {
    fn drop(&mut self) {
        // Closing the queue stops the reader at its next frame.
        self.frames = None;
        if let Some(reader) = self.reader.take() {
            let _ = reader.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Size, WorkingSize};

    fn folder(label: &str, frames: usize) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dvo360-io-read-ahead-{}-{label}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for i in 0..frames {
            let image = image::RgbImage::from_fn(64, 32, |x, y| {
                image::Rgb([(x * 4) as u8, (y * 8) as u8, (i * 20) as u8])
            });
            image.save(dir.join(format!("{i:03}.png"))).unwrap();
        }
        dir
    }

    #[test]
    fn the_same_frames_in_the_same_order_as_the_source() {
        let dir = folder("same", 7);
        let options = SourceOptions {
            size: WorkingSize::Exact(Size::new(32, 16)),
            ..SourceOptions::default()
        };
        let mut serial = crate::open(&dir, &options).unwrap();
        for depth in [1, 3, 10] {
            let mut ahead = ReadAhead::open(&dir, &options, depth).unwrap();
            assert_eq!(ahead.remaining_hint(), Some(7));
            let mut count = 0;
            while let Some(frame) = ahead.next_frame().unwrap() {
                count += 1;
                assert_eq!(ahead.remaining_hint(), Some(7 - count));
                if depth == 1 {
                    let expected = serial.next_frame().unwrap().unwrap();
                    assert_eq!(
                        (frame.index, frame.timestamp_secs),
                        (expected.index, expected.timestamp_secs)
                    );
                    assert_eq!(frame.rgb, expected.rgb);
                }
            }
            assert_eq!(count, 7);
            assert!(ahead.next_frame().unwrap().is_none(), "exhausted stays exhausted");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn opening_errors_come_back_and_an_early_drop_stops_the_reader() {
        let missing = std::env::temp_dir().join("dvo360-io-read-ahead-missing");
        let error = ReadAhead::open(&missing, &SourceOptions::default(), 2).unwrap_err();
        assert!(matches!(error, Error::NotFound { .. }), "{error}");
        let dir = folder("drop", 5);
        let mut ahead = ReadAhead::open(&dir, &SourceOptions::default(), 1).unwrap();
        assert!(ahead.next_frame().unwrap().is_some());
        drop(ahead); // joins the reader, which is blocked on the full queue
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
