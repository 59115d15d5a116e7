//! One decoded frame.

/// A frame as delivered to the tracker: 8-bit RGB, row-major, interleaved (HWC). The reference network
/// consumes BGR; swapping channels is the consumer's business.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Position of the frame in the input, counting every frame of the input (so with `skip = 2,
    /// stride = 3` the indices are 2, 5, 8, …). For videos it is the number of frame periods since the
    /// first frame, so frames lost to damage leave a gap.
    pub index: usize,
    /// Time of the frame in seconds: the video's presentation time, the list's timestamp, or
    /// `index / fps`.
    pub timestamp_secs: f64,
    /// Width in pixels, a multiple of 16.
    pub width: usize,
    /// Height in pixels, a multiple of 16.
    pub height: usize,
    /// `height × width × 3` bytes, RGB.
    pub rgb: Vec<u8>,
}

impl Frame {
    /// The RGB triple at column `x`, row `y`, or `None` outside the frame.
    pub fn pixel(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let at = (y * self.width + x) * 3;
        self.rgb.get(at..at + 3).map(|p| [p[0], p[1], p[2]])
    }
}
