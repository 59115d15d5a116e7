//! `dvo360 frames`: what a frame source delivers for an input, without tracking it.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;
use dvo360_io::{FrameSource, InputKind, Size, SourceOptions, WorkingSize};

/// Arguments of `dvo360 frames`.
#[derive(Args, Debug)]
pub struct FramesArgs {
    /// A video file, a folder of images, or a `.txt` list of images.
    input: PathBuf,
    /// Resize to exactly WIDTHxHEIGHT before cropping to multiples of 16.
    #[arg(long, value_name = "WxH")]
    size: Option<Size>,
    /// Scale both sides by this factor before cropping (videos default to 0.5, like the reference).
    #[arg(long, conflicts_with = "size")]
    scale: Option<f64>,
    /// Accept frames that are not 2:1 after resizing and cropping.
    #[arg(long)]
    allow_aspect: bool,
    /// Frames dropped at the start.
    #[arg(long, default_value_t = 0)]
    skip: usize,
    /// Keep every N-th frame after the skipped ones.
    #[arg(long, default_value_t = 1)]
    stride: usize,
    /// Frame rate for inputs without timestamps (image folders, lists without times).
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
}

/// Decodes every frame and prints the count, the size and the first and last timestamps.
pub fn run(args: &FramesArgs) -> Result<ExitCode> {
    let size = match (args.size, args.scale) {
        (Some(size), _) => WorkingSize::Exact(size),
        (None, Some(scale)) => WorkingSize::Scale(scale),
        (None, None) => WorkingSize::Reference,
    };
    let options = SourceOptions {
        size,
        allow_aspect: args.allow_aspect,
        skip: args.skip,
        stride: args.stride,
        fps: args.fps,
        convert_images: false,
    };
    let mut source = dvo360_io::open(&args.input, &options)?;
    let kind = match source.kind() {
        InputKind::ImageFolder => "image folder",
        InputKind::ImageList => "image list",
        _ => "video",
    };
    let mut count = 0usize;
    let mut delivered: Option<Size> = None;
    let (mut first, mut last) = (f64::NAN, f64::NAN);
    // Frames are dropped as soon as they are counted, so memory stays flat for long videos.
    while let Some(frame) = source.next_frame()? {
        if count == 0 {
            first = frame.timestamp_secs;
            delivered = Some(Size::new(frame.width, frame.height));
        }
        last = frame.timestamp_secs;
        count += 1;
    }
    println!("input: {} ({kind})", args.input.display());
    println!("frames: {count}");
    if let Some(size) = delivered {
        println!("size: {size}");
    }
    println!("first: {first:.6} s");
    println!("last: {last:.6} s");
    Ok(ExitCode::SUCCESS)
}
