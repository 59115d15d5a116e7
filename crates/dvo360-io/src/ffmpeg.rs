//! One-time FFmpeg set-up shared by the reader and the writer.

use std::sync::Once;

/// Initialises FFmpeg once per process and quiets its log to fatal messages: every failure it would report
/// reaches the caller as an [`crate::Error`] that names the file, and encoder statistics would clutter a
/// terminal.
pub(crate) fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        // Registration cannot fail on FFmpeg 5 and later; on older versions a failure surfaces at open.
        let _ = ffmpeg_next::init();
        ffmpeg_next::log::set_level(ffmpeg_next::log::Level::Fatal);
    });
}
