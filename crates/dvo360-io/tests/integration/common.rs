//! Procedural frames, temporary folders and comparisons shared by the tests.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use dvo360_io::{Frame, VideoWriter};

/// Width and height of the generated equirectangular frames.
pub const W: usize = 256;
pub const H: usize = 128;

/// A folder under the system's temporary directory, removed when dropped.
pub struct TempDir(PathBuf);

impl TempDir {
    pub fn new(label: &str) -> Self {
        static COUNT: AtomicUsize = AtomicUsize::new(0);
        let n = COUNT.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("dvo360-io-{}-{label}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    pub fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Frame `n` of a smooth moving pattern, with `n` written in binary as 16×16 black or white blocks along
/// the top-left of the image so that a decoded frame can be identified.
pub fn pattern(n: usize, width: usize, height: usize) -> Vec<u8> {
    let tri = |v: usize| {
        let v = v % 512;
        (if v < 256 { v } else { 511 - v }) as u8
    };
    let mut rgb = Vec::with_capacity(width * height * 3);
    for y in 0..height {
        for x in 0..width {
            let block = x / 16;
            if y < 16 && block < 10 {
                let on = (n >> block) & 1 == 1;
                let v = if on { 235 } else { 20 };
                rgb.extend_from_slice(&[v, v, v]);
            } else {
                rgb.extend_from_slice(&[tri(2 * x + 5 * n), tri(3 * y + 64), tri(x + y + 128 + 3 * n)]);
            }
        }
    }
    rgb
}

/// The frame number written by [`pattern`] into `rgb`.
pub fn read_code(rgb: &[u8], width: usize) -> usize {
    (0..10)
        .filter(|&block| {
            let at = (8 * width + block * 16 + 8) * 3;
            rgb[at] > 128
        })
        .map(|block| 1 << block)
        .sum()
}

pub fn mean_abs_error(a: &[u8], b: &[u8]) -> f64 {
    assert_eq!(a.len(), b.len());
    let total: u64 = a.iter().zip(b).map(|(&x, &y)| u64::from(x.abs_diff(y))).sum();
    total as f64 / a.len() as f64
}

/// Writes `count` pattern frames as a video at `fps`.
pub fn write_video(path: &Path, count: usize, width: usize, height: usize, fps: f64) {
    let mut writer = VideoWriter::create(path, width, height, fps).unwrap();
    for n in 0..count {
        writer.write_rgb(&pattern(n, width, height)).unwrap();
    }
    writer.finish().unwrap();
}

/// Writes pattern frame `n` as a PNG.
pub fn write_png(path: &Path, n: usize, width: usize, height: usize) {
    image::RgbImage::from_raw(width as u32, height as u32, pattern(n, width, height))
        .unwrap()
        .save(path)
        .unwrap();
}

/// Collects every frame, failing on the first error.
pub fn collect(source: impl Iterator<Item = dvo360_io::Result<Frame>>) -> Vec<Frame> {
    source.map(|f| f.unwrap()).collect()
}
