//! Video files, decoded by FFmpeg one frame at a time.
//!
//! Timestamps are the frame's presentation time (FFmpeg's best-effort timestamp × the stream's time base,
//! as the container states it, so a stream that starts late starts late); frames without one get
//! `index / rate`, with the stream's average frame rate, else its nominal rate, else the options' `fps`.
//!
//! A frame's index is its distance from the first frame in frame periods (timestamp × rate, rounded), or
//! the count of frames decoded before it when it has no timestamp.
//!
//! Damage: when the demuxer reports a cut-short or damaged packet, the packet is dropped, every frame the
//! decoder can still complete is delivered (a frame that needed the lost packet is missing, leaving a gap
//! in the indices), and then the source yields [`Error::Truncated`] once and ends. A file cut so short
//! that its header or index is gone (an MP4 whose `moov` box sat at the end) cannot be opened at all:
//! [`Error::NotVideo`] or [`Error::NoVideoStream`]. A container whose video track has no sample at all
//! shows no video stream to FFmpeg (MP4: [`Error::NoVideoStream`]) or ends before a frame (Matroska:
//! [`Error::NoFrames`] at open); a stream that decodes to no frame yields [`Error::NoFrames`] when the
//! first frame is asked for.
//! Pixels are converted with FFmpeg's default (BT.601) YUV matrix unless the format says otherwise.

use std::path::{Path, PathBuf};

use ff::format::Pixel;
use ff::software::scaling;
use ffmpeg_next as ff;

use crate::shape::{Origin, Shaper};
use crate::{Error, Frame, FrameSource, Result, Size, SourceOptions};

/// Where the decoder is in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Packets remain to be read.
    Reading,
    /// The demuxer is done (or damaged); the decoder is being emptied.
    Draining,
    /// Everything has been delivered.
    Done,
}

/// Why reading stopped before the end of the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stop {
    Truncated,
    Decode(ff::Error),
}

/// Frames of a video file, decoded when asked for.
///
/// Not `Send`: FFmpeg-next does not mark its scaler context so. Open the source on the thread that reads
/// it and send the [`Frame`]s, which are plain data.
pub struct VideoSource {
    path: PathBuf,
    input: ff::format::context::Input,
    stream: usize,
    time_base: ff::Rational,
    rate: f64,
    decoder: ff::decoder::Video,
    decoded: ff::frame::Video,
    converter: Option<Converter>,
    shaper: Shaper,
    options: SourceOptions,
    phase: Phase,
    stop: Option<Stop>,
    decoded_frames: usize,
    next_index: usize,
    first_time: Option<f64>,
    delivered: usize,
    declared_frames: Option<usize>,
}

impl std::fmt::Debug for VideoSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoSource")
            .field("path", &self.path)
            .field("stream", &self.stream)
            .field("decoded_frames", &self.decoded_frames)
            .field("delivered", &self.delivered)
            .finish_non_exhaustive()
    }
}

/// Pixel-format conversion to RGB24 at the decoded size.
struct Converter {
    scaler: scaling::Context,
    format: Pixel,
    size: Size,
    rgb: ff::frame::Video,
}

impl VideoSource {
    /// Opens the best video stream of the file at `path`.
    pub fn open(path: &Path, options: &SourceOptions) -> Result<Self> {
        options.validate()?;
        crate::ffmpeg::init();
        if !path.exists() {
            return Err(Error::NotFound {
                path: path.to_path_buf(),
            });
        }
        let not_video = |source| Error::NotVideo {
            path: path.to_path_buf(),
            source,
        };
        let input = ff::format::input(path).map_err(|source| match source {
            // The container parsed but the file ended before FFmpeg found a frame to learn the stream from.
            ff::Error::Eof => Error::NoFrames {
                path: path.to_path_buf(),
                skip: options.skip,
            },
            source => not_video(source),
        })?;
        let Some(stream) = input.streams().best(ff::media::Type::Video) else {
            return Err(Error::NoVideoStream {
                path: path.to_path_buf(),
            });
        };
        let index = stream.index();
        let time_base = stream.time_base();
        let rate = [stream.avg_frame_rate(), stream.rate()]
            .into_iter()
            .map(f64::from)
            .find(|r| r.is_finite() && *r > 0.0)
            .unwrap_or(options.fps);
        let declared_frames = usize::try_from(stream.frames()).ok().filter(|&n| n > 0);
        let mut context =
            ff::codec::context::Context::from_parameters(stream.parameters()).map_err(not_video)?;
        context.set_threading(ff::threading::Config::kind(ff::threading::Type::Frame));
        let decoder = context.decoder().video().map_err(|_| Error::NoVideoStream {
            path: path.to_path_buf(),
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            input,
            stream: index,
            time_base,
            rate,
            decoder,
            decoded: ff::frame::Video::empty(),
            converter: None,
            shaper: Shaper::new(options, Origin::Video),
            options: options.clone(),
            phase: Phase::Reading,
            stop: None,
            decoded_frames: 0,
            next_index: 0,
            first_time: None,
            delivered: 0,
            declared_frames,
        })
    }

    /// The number of frames the container declares, when it declares one (MP4 does; it can be wrong).
    pub fn declared_frames(&self) -> Option<usize> {
        self.declared_frames
    }

    /// The stream's frame rate as used for frames without a timestamp.
    pub fn frame_rate(&self) -> f64 {
        self.rate
    }

    /// The position in the input of a frame shown at `time`: its distance from the first frame in frame
    /// periods, so frames lost to damage leave a gap, kept increasing for irregular timestamps.
    fn index_of(&mut self, time: Option<f64>) -> usize {
        let Some(time) = time else {
            return self.next_index;
        };
        let origin = *self.first_time.get_or_insert(time);
        let periods = ((time - origin) * self.rate).round().max(0.0) as usize;
        periods.max(self.next_index)
    }

    /// Reads packets until the decoder has a frame or the input is exhausted.
    fn feed(&mut self) {
        loop {
            // A fresh packet each time: reading into a used one would leak its buffer.
            let mut packet = ff::Packet::empty();
            match packet.read(&mut self.input) {
                Ok(()) if packet.stream() != self.stream => continue,
                Ok(()) if packet.is_corrupt() => {
                    self.stop = Some(Stop::Truncated);
                }
                Ok(()) => match self.decoder.send_packet(&packet) {
                    Ok(()) => return,
                    // Damaged data inside a packet is the decoder's to conceal; the stream goes on.
                    Err(ff::Error::InvalidData) => continue,
                    Err(e) => self.stop = Some(Stop::Decode(e)),
                },
                Err(ff::Error::Eof) => {}
                Err(ff::Error::InvalidData | ff::Error::Other { .. }) => {
                    self.stop = Some(Stop::Truncated);
                }
                Err(e) => self.stop = Some(Stop::Decode(e)),
            }
            // End of input, damage or failure: let the decoder hand out what it holds. Should even that
            // fail, the next receive reports the stored stop.
            self.phase = Phase::Draining;
            if let Err(e) = self.decoder.send_eof() {
                self.stop.get_or_insert(Stop::Decode(e));
            }
            return;
        }
    }

    /// The error (or end) reported once the decoder is empty.
    fn finish(&mut self) -> Result<Option<Frame>> {
        self.phase = Phase::Done;
        let path = self.path.clone();
        match self.stop.take() {
            Some(Stop::Truncated) => Err(Error::Truncated {
                path,
                frames: self.decoded_frames,
            }),
            Some(Stop::Decode(source)) => Err(Error::Decode {
                path,
                frames: self.decoded_frames,
                source,
            }),
            None if self.delivered == 0 => Err(Error::NoFrames {
                path,
                skip: self.options.skip,
            }),
            None => Ok(None),
        }
    }

    /// Converts the frame in `self.decoded` to packed RGB at its decoded size.
    fn decoded_rgb(&mut self) -> Result<(Vec<u8>, Size)> {
        let format = self.decoded.format();
        let size = Size::new(self.decoded.width() as usize, self.decoded.height() as usize);
        let decode_error = |source| Error::Decode {
            path: self.path.clone(),
            frames: self.decoded_frames,
            source,
        };
        let reuse = self
            .converter
            .as_ref()
            .is_some_and(|c| c.format == format && c.size == size);
        if !reuse {
            let scaler = scaling::Context::get(
                format,
                self.decoded.width(),
                self.decoded.height(),
                Pixel::RGB24,
                self.decoded.width(),
                self.decoded.height(),
                scaling::Flags::BILINEAR | scaling::Flags::ACCURATE_RND,
            )
            .map_err(decode_error)?;
            self.converter = Some(Converter {
                scaler,
                format,
                size,
                rgb: ff::frame::Video::empty(),
            });
        }
        let Some(converter) = self.converter.as_mut() else {
            return Err(decode_error(ff::Error::Bug));
        };
        converter
            .scaler
            .run(&self.decoded, &mut converter.rgb)
            .map_err(decode_error)?;
        let stride = converter.rgb.stride(0);
        let data = converter.rgb.data(0);
        let row = size.width * 3;
        let mut rgb = Vec::with_capacity(row * size.height);
        for y in 0..size.height {
            let Some(line) = data.get(y * stride..y * stride + row) else {
                return Err(decode_error(ff::Error::BufferTooSmall));
            };
            rgb.extend_from_slice(line);
        }
        Ok((rgb, size))
    }
}

impl FrameSource for VideoSource {
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        loop {
            if self.phase == Phase::Done {
                return Ok(None);
            }
            match self.decoder.receive_frame(&mut self.decoded) {
                Ok(()) => {
                    self.decoded_frames += 1;
                    let time = self
                        .decoded
                        .timestamp()
                        .map(|pts| pts as f64 * f64::from(self.time_base));
                    let index = self.index_of(time);
                    self.next_index = index + 1;
                    if !self.options.selects(index) {
                        continue;
                    }
                    let timestamp_secs = time.unwrap_or(index as f64 / self.rate);
                    let shaped = self
                        .decoded_rgb()
                        .and_then(|(rgb, native)| self.shaper.shape(&self.path, index, rgb, native));
                    let (rgb, size) = match shaped {
                        Ok(shaped) => shaped,
                        Err(err) => {
                            self.phase = Phase::Done;
                            return Err(err);
                        }
                    };
                    self.delivered += 1;
                    return Ok(Some(Frame {
                        index,
                        timestamp_secs,
                        width: size.width,
                        height: size.height,
                        rgb,
                    }));
                }
                Err(ff::Error::Other { errno }) if errno == ff::error::EAGAIN => {
                    if self.phase == Phase::Reading {
                        self.feed();
                    } else {
                        return self.finish();
                    }
                }
                Err(ff::Error::Eof) => return self.finish(),
                Err(e) => {
                    self.stop.get_or_insert(Stop::Decode(e));
                    return self.finish();
                }
            }
        }
    }

    fn path(&self) -> &Path {
        &self.path
    }

    fn remaining_hint(&self) -> Option<usize> {
        if self.phase == Phase::Done {
            return Some(0);
        }
        let total = self.declared_frames?;
        let first = self.next_index.max(self.options.skip);
        let left = total.saturating_sub(first);
        Some(left.div_ceil(self.options.stride))
    }
}

impl Iterator for VideoSource {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_frame().transpose()
    }
}
