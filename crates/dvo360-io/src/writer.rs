//! Writing RGB frames to a video file (MP4 by its extension), for synthetic sequences and tests.
//!
//! H.264 through libx264 (CRF 18, `veryfast`) when this FFmpeg has it, else MPEG-4 part 2 at a fixed high
//! quality; always yuv420p, so width and height must be even. MP4 output puts its index first
//! (`faststart`), which is also what lets a cut-short copy still be opened and read up to the cut.

use std::path::{Path, PathBuf};

use ff::format::Pixel;
use ff::software::scaling;
use ffmpeg_next as ff;

use crate::{Error, Frame, Result};

/// FFmpeg's factor from quantiser to lambda (`FF_QP2LAMBDA`).
const FF_QP2LAMBDA: i32 = 118;

/// The codec of a written video.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum VideoCodec {
    /// H.264 when available, else MPEG-4 part 2.
    #[default]
    Auto,
    /// H.264 through libx264.
    H264,
    /// MPEG-4 part 2 (FFmpeg's native encoder, always built).
    Mpeg4,
}

impl VideoCodec {
    /// The name FFmpeg gives the encoder.
    pub const fn encoder_name(self) -> &'static str {
        match self {
            Self::Auto | Self::H264 => "libx264",
            Self::Mpeg4 => "mpeg4",
        }
    }

    /// Whether this FFmpeg can encode it.
    pub fn is_available(self) -> bool {
        crate::ffmpeg::init();
        match self {
            Self::Auto => true,
            Self::H264 | Self::Mpeg4 => ff::encoder::find_by_name(self.encoder_name()).is_some(),
        }
    }
}

/// Encodes RGB frames (HWC, `height × width × 3` bytes) to a video file. Call [`VideoWriter::finish`]:
/// a writer dropped without it leaves an unplayable file. Not `Send`, like [`crate::VideoSource`].
pub struct VideoWriter {
    path: PathBuf,
    output: ff::format::context::Output,
    encoder: ff::encoder::Video,
    scaler: scaling::Context,
    rgb: ff::frame::Video,
    yuv: ff::frame::Video,
    width: usize,
    height: usize,
    encoder_time_base: ff::Rational,
    stream_time_base: ff::Rational,
    stream: usize,
    codec: VideoCodec,
    written: usize,
}

impl std::fmt::Debug for VideoWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoWriter")
            .field("path", &self.path)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("codec", &self.codec)
            .field("written", &self.written)
            .finish_non_exhaustive()
    }
}

impl VideoWriter {
    /// Creates `path` (its extension picks the container) for `width × height` frames at `fps`, with the
    /// best available codec.
    pub fn create(path: &Path, width: usize, height: usize, fps: f64) -> Result<Self> {
        Self::create_with(path, width, height, fps, VideoCodec::Auto)
    }

    /// Like [`VideoWriter::create`] with a chosen codec.
    pub fn create_with(
        path: &Path,
        width: usize,
        height: usize,
        fps: f64,
        codec: VideoCodec,
    ) -> Result<Self> {
        crate::ffmpeg::init();
        let (w, h) = match (u32::try_from(width), u32::try_from(height)) {
            (Ok(w), Ok(h)) if w >= 2 && h >= 2 && w % 2 == 0 && h % 2 == 0 => (w, h),
            _ => {
                return Err(Error::InvalidOption {
                    option: "video size",
                    value: format!("{width}x{height}"),
                    expected: "an even width and height of at least 2 (yuv420p)",
                });
            }
        };
        if !(fps.is_finite() && fps > 0.0) {
            return Err(Error::InvalidOption {
                option: "fps",
                value: fps.to_string(),
                expected: "a finite frame rate above 0",
            });
        }
        let codec = match codec {
            VideoCodec::Auto if VideoCodec::H264.is_available() => VideoCodec::H264,
            VideoCodec::Auto => VideoCodec::Mpeg4,
            chosen => chosen,
        };
        let Some(encoder_codec) = ff::encoder::find_by_name(codec.encoder_name()) else {
            return Err(Error::NoEncoder {
                path: path.to_path_buf(),
                codec: codec.encoder_name(),
            });
        };
        let create_error = |source| Error::Encode {
            path: path.to_path_buf(),
            stage: "create",
            source,
        };

        let mut output = ff::format::output(path).map_err(|source| match source {
            // FFmpeg's answer when no muxer claims the file name.
            ff::Error::Other { errno } if errno == ff::error::EINVAL => Error::NoMuxer {
                path: path.to_path_buf(),
            },
            source => create_error(source),
        })?;
        let global_header = output.format().flags().contains(ff::format::Flags::GLOBAL_HEADER);
        let rate = ff::Rational::from(fps);
        let encoder_time_base = rate.invert();

        let mut flags = ff::codec::Flags::empty();
        if global_header {
            flags |= ff::codec::Flags::GLOBAL_HEADER;
        }
        if codec == VideoCodec::Mpeg4 {
            flags |= ff::codec::Flags::QSCALE;
        }
        let mut context = ff::codec::context::Context::new_with_codec(encoder_codec);
        context.set_flags(flags);
        let mut settings = context.encoder().video().map_err(create_error)?;
        settings.set_width(w);
        settings.set_height(h);
        settings.set_format(Pixel::YUV420P);
        settings.set_time_base(encoder_time_base);
        settings.set_frame_rate(Some(rate));
        let mut options = ff::Dictionary::new();
        match codec {
            VideoCodec::Mpeg4 => {
                // Quantiser 2 (in FFmpeg's lambda units): near-lossless, so round trips stay close.
                settings.set_global_quality(2 * FF_QP2LAMBDA);
            }
            _ => {
                options.set("preset", "veryfast");
                options.set("crf", "18");
            }
        }
        let encoder = settings
            .open_as_with(encoder_codec, options)
            .map_err(create_error)?;

        let mut stream = output.add_stream(encoder_codec).map_err(create_error)?;
        stream.set_time_base(encoder_time_base);
        stream.set_rate(rate);
        stream.set_avg_frame_rate(rate);
        stream.set_parameters(&encoder);
        let stream_index = stream.index();

        let mut header = ff::Dictionary::new();
        header.set("movflags", "+faststart");
        output.write_header_with(header).map_err(create_error)?;
        let stream_time_base = output
            .stream(stream_index)
            .map_or(encoder_time_base, |s| s.time_base());

        let scaler = scaling::Context::get(
            Pixel::RGB24,
            w,
            h,
            Pixel::YUV420P,
            w,
            h,
            scaling::Flags::BILINEAR | scaling::Flags::ACCURATE_RND,
        )
        .map_err(create_error)?;
        Ok(Self {
            path: path.to_path_buf(),
            output,
            encoder,
            scaler,
            rgb: ff::frame::Video::new(Pixel::RGB24, w, h),
            yuv: ff::frame::Video::new(Pixel::YUV420P, w, h),
            width,
            height,
            encoder_time_base,
            stream_time_base,
            stream: stream_index,
            codec,
            written: 0,
        })
    }

    /// The codec actually used.
    pub fn codec(&self) -> VideoCodec {
        self.codec
    }

    /// Frames written so far.
    pub fn frames_written(&self) -> usize {
        self.written
    }

    /// Appends a frame of `width × height × 3` RGB bytes; it is shown `1 / fps` after the previous one.
    pub fn write_rgb(&mut self, rgb: &[u8]) -> Result<()> {
        let row = self.width * 3;
        if rgb.len() != row * self.height {
            return Err(Error::FrameSize {
                path: self.path.clone(),
                index: self.written,
                expected: row * self.height,
                found: rgb.len(),
                width: self.width,
                height: self.height,
            });
        }
        let stride = self.rgb.stride(0);
        let data = self.rgb.data_mut(0);
        for (y, line) in rgb.chunks_exact(row).enumerate() {
            if let Some(dst) = data.get_mut(y * stride..y * stride + row) {
                dst.copy_from_slice(line);
            }
        }
        let index = self.written;
        let path = self.path.clone();
        let encode_error = |source| Error::Encode {
            path: path.clone(),
            stage: "encode a frame of",
            source,
        };
        self.scaler.run(&self.rgb, &mut self.yuv).map_err(encode_error)?;
        self.yuv.set_pts(Some(i64::try_from(index).unwrap_or(i64::MAX)));
        self.encoder.send_frame(&self.yuv).map_err(encode_error)?;
        self.drain().map_err(encode_error)?;
        self.written += 1;
        Ok(())
    }

    /// Appends `frame`, which must have the video's size.
    pub fn write(&mut self, frame: &Frame) -> Result<()> {
        if frame.width != self.width || frame.height != self.height {
            return Err(Error::FrameSize {
                path: self.path.clone(),
                index: self.written,
                expected: self.width * self.height * 3,
                found: frame.width * frame.height * 3,
                width: self.width,
                height: self.height,
            });
        }
        self.write_rgb(&frame.rgb)
    }

    /// Flushes the encoder and completes the file.
    pub fn finish(mut self) -> Result<()> {
        let path = self.path.clone();
        let finish_error = |source| Error::Encode {
            path: path.clone(),
            stage: "finish",
            source,
        };
        self.encoder.send_eof().map_err(finish_error)?;
        self.drain().map_err(finish_error)?;
        self.output.write_trailer().map_err(finish_error)
    }

    /// Moves every packet the encoder has ready into the file.
    fn drain(&mut self) -> std::result::Result<(), ff::Error> {
        let mut packet = ff::Packet::empty();
        loop {
            match self.encoder.receive_packet(&mut packet) {
                Ok(()) => {
                    packet.set_stream(self.stream);
                    packet.rescale_ts(self.encoder_time_base, self.stream_time_base);
                    packet.write_interleaved(&mut self.output)?;
                }
                Err(ff::Error::Other { errno }) if errno == ff::error::EAGAIN => return Ok(()),
                Err(ff::Error::Eof) => return Ok(()),
                Err(e) => return Err(e),
            }
        }
    }
}
