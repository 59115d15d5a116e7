//! `dvo360 synth`: a synthetic 360° sequence with ground truth — PNG frames, inverse-range maps, poses,
//! and optionally the same frames as a video.

use std::fs::{self, File};
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use dvo360_app::synth::{EffectSwitches, SynthOptions};
use dvo360_core::trajectory::{Trajectory, tum};
use dvo360_io::{VideoCodec, VideoWriter};
use dvo360_synth::faults::{Fault, Injector};
use dvo360_synth::render::{
    Frame, Motion, MotionKind, ProceduralMotion, Renderer, SampledMotion, Scene, SceneKind,
};
use serde::Serialize;

/// Frames rendered when neither `--frames` nor a motion file says how many.
const DEFAULT_FRAMES: usize = 150;

/// Arguments of `dvo360 synth`.
#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Output folder: frames/NNNNNN.png, inverse_range/NNNNNN.npy, groundtruth.tum, settings.json.
    out: PathBuf,
    /// Scene: room, corridor, hall (indoor), street, driving (city driving), forest, field (open
    /// outdoor) or random (a random procedural world).
    #[arg(long, default_value = "room")]
    scene: String,
    /// Motion: easy, hard, handheld, helmet, drone, car, spin, stopgo, loop, or a TUM file of world_from_cam
    /// poses in the scene's frame (y down, ground at y = 0), interpolated at the frame times from its first
    /// timestamp on.
    #[arg(long, default_value = "easy")]
    motion: String,
    /// Number of frames [default: 150, or as many as the motion file spans at --fps].
    #[arg(long)]
    frames: Option<usize>,
    /// Image size WxH: width twice the height, both multiples of 16.
    #[arg(long, default_value = "512x256")]
    size: String,
    /// Seed of the scene, the motion and the exposure drift.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Let the exposure gain drift smoothly from frame to frame.
    #[arg(long, conflicts_with = "auto_exposure")]
    exposure: bool,
    /// Auto-exposure swings: the gain hunts over about 0.4–2.5 within 0.4–2 s.
    #[arg(long)]
    auto_exposure: bool,
    /// Motion blur: average sub-frame poses over half the frame interval.
    #[arg(long)]
    blur: bool,
    /// Sensor noise: the read noise's standard deviation in 8-bit levels (plus shot noise).
    #[arg(long, value_name = "LEVELS")]
    noise: Option<f64>,
    /// Vignetting: brightness falls by this fraction towards each lens's edge (0–1).
    #[arg(long, value_name = "FRACTION")]
    vignetting: Option<f64>,
    /// A visible stitching seam between the two lenses (at longitudes ±90°).
    #[arg(long)]
    seam: bool,
    /// The camera's holder at the nadir, a blob of this angular radius in degrees.
    #[arg(long, value_name = "DEGREES", num_args = 0..=1, default_missing_value = "25")]
    nadir: Option<f64>,
    /// Compress every frame as JPEG at this quality (1–100) before it is written.
    #[arg(long, value_name = "QUALITY", value_parser = clap::value_parser!(u8).range(1..=100))]
    jpeg: Option<u8>,
    /// A consumer camera on a holder: noise, vignetting, seam, nadir blob, auto-exposure, JPEG at 85 (each
    /// can still be set on its own).
    #[arg(long)]
    camera_effects: bool,
    /// Seconds the camera stands still at the start (procedural motions).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    static_start: f64,
    /// Frames per second; frame i is at time i / fps.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Also encode the frames as a video at --fps (H.264 when this FFmpeg has it, else MPEG-4 part 2).
    #[arg(long, value_name = "OUT.mp4")]
    video: Option<PathBuf>,
    /// Inject a fault into rendered frames START.. START+FRAMES-1: black, saturated, drop (left out), spin
    /// (180° over FRAMES frames), noise, frozen (the frame before repeated), cover (a textured card over the
    /// lens); repeatable. The frames touched are listed in faults.json, numbered as written.
    #[arg(long = "fault", value_name = "KIND:START:FRAMES")]
    faults: Vec<Fault>,
}

/// Where the camera's poses come from.
enum Source {
    Procedural(Box<ProceduralMotion>),
    File { path: PathBuf, motion: SampledMotion },
}

impl Source {
    fn motion(&self) -> &dyn Motion {
        match self {
            Self::Procedural(m) => m.as_ref(),
            Self::File { motion, .. } => motion,
        }
    }

    fn describe(&self) -> String {
        match self {
            Self::Procedural(m) => m.kind().name().to_owned(),
            Self::File { path, .. } => path.display().to_string(),
        }
    }
}

/// Renders the sequence and writes it to the output folder.
pub fn run(args: &SynthArgs) -> Result<ExitCode> {
    let (width, height) = parse_size(&args.size)?;
    if !(args.fps.is_finite() && args.fps > 0.0) {
        bail!("--fps must be a positive number, got {}", args.fps);
    }
    let kind: SceneKind = args.scene.parse()?;
    if !(args.static_start.is_finite() && args.static_start >= 0.0) {
        bail!(
            "--static-start must be a number of seconds ≥ 0, got {}",
            args.static_start
        );
    }
    let options = synth_options(args, kind, (width, height));
    let renderer = options.renderer()?;
    let scene = options.build_scene();
    let source = load_motion(&args.motion, &scene, &options)?;
    let frames = frame_count(args.frames, &source, args.fps)?;

    let frames_dir = args.out.join("frames");
    let range_dir = args.out.join("inverse_range");
    for dir in [&frames_dir, &range_dir] {
        fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    if let Some(parent) = args.video.as_deref().and_then(Path::parent)
        && !parent.as_os_str().is_empty()
    {
        fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let started = Instant::now();
    let mut timestamps = Vec::with_capacity(frames);
    let mut poses = Vec::with_capacity(frames);
    let mut faulted = Vec::new();
    // Encoding and writing one frame overlaps with rendering the next.
    let (sender, receiver) = mpsc::sync_channel::<(usize, Frame)>(2);
    let codec = std::thread::scope(|scope| -> Result<Option<VideoCodec>> {
        let writer = scope.spawn(|| -> Result<Option<VideoCodec>> {
            // The encoder is not `Send`: it lives on this thread from creation to the end of the file.
            let mut video = match &args.video {
                Some(path) => Some(VideoWriter::create(path, width, height, args.fps)?),
                None => None,
            };
            for (index, frame) in receiver {
                write_frame(&frames_dir, &range_dir, index, &frame)?;
                if let Some(video) = video.as_mut() {
                    video.write_rgb(&frame.rgb)?;
                }
            }
            video
                .map(|video| {
                    let codec = video.codec();
                    video.finish().map(|()| codec)
                })
                .transpose()
                .map_err(anyhow::Error::from)
        });
        let mut injector = Injector::new(args.faults.clone(), args.seed);
        for rendered in 0..frames {
            let frame = renderer.render_frame(&scene, source.motion(), rendered);
            // A dropped frame is not written; the frames after it are numbered on.
            let Some(mut frame) = injector.apply(rendered, frame) else {
                continue;
            };
            // The camera compresses what it sees, faults included.
            options.compress(&mut frame).map_err(anyhow::Error::msg)?;
            let index = timestamps.len();
            if args.faults.iter().any(|f| f.touches(rendered)) {
                faulted.push(index);
            }
            timestamps.push(frame.time);
            poses.push(frame.world_from_cam);
            if sender.send((index, frame)).is_err() {
                break;
            }
        }
        drop(sender);
        writer
            .join()
            .map_err(|_| anyhow::anyhow!("the frame writer stopped unexpectedly"))?
    })?;
    let rendered = frames;
    let frames = timestamps.len();
    if !args.faults.is_empty() {
        write_faults(&args.out, &args.faults, &faulted, rendered, frames)?;
    }
    let trajectory = Trajectory::new(timestamps, poses)?;
    let gt_path = args.out.join("groundtruth.tum");
    let mut gt = BufWriter::new(
        File::create(&gt_path).with_context(|| format!("cannot create {}", gt_path.display()))?,
    );
    tum::write(&trajectory, &mut gt)
        .and_then(|()| gt.flush())
        .with_context(|| format!("cannot write {}", gt_path.display()))?;
    let settings_path = args.out.join("settings.json");
    fs::write(
        &settings_path,
        settings_json(&renderer, &options, &source, frames, args.video.as_deref())?,
    )
    .with_context(|| format!("cannot write {}", settings_path.display()))?;
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "wrote {frames} frames of {width}x{height} ({kind}, {}) to {} in {seconds:.1} s ({:.1} frames/s)",
        source.describe(),
        args.out.display(),
        frames as f64 / seconds.max(1e-9)
    );
    if let (Some(path), Some(codec)) = (&args.video, codec) {
        println!("wrote the video {} ({})", path.display(), codec.encoder_name());
    }
    Ok(ExitCode::SUCCESS)
}

/// `faults.json`: the faults injected, and the written frames they touched (a drop touches the frame after
/// the jump).
fn write_faults(
    out: &Path,
    faults: &[Fault],
    faulted: &[usize],
    rendered: usize,
    written: usize,
) -> Result<()> {
    #[derive(Serialize)]
    struct Faults {
        faults: Vec<String>,
        rendered_frames: usize,
        written_frames: usize,
        faulted_frames: Vec<usize>,
    }
    let mut faulted = faulted.to_vec();
    for fault in faults
        .iter()
        .filter(|f| f.kind == dvo360_synth::faults::FaultKind::Drop)
    {
        // The frames before the drop are numbered as rendered.
        let dropped_before: usize = faults
            .iter()
            .filter(|d| d.kind == dvo360_synth::faults::FaultKind::Drop && d.start < fault.start)
            .map(|d| d.frames)
            .sum();
        let after = fault.start.saturating_sub(dropped_before);
        if after < written {
            faulted.push(after);
        }
    }
    faulted.sort_unstable();
    faulted.dedup();
    let faults = Faults {
        faults: faults.iter().map(Fault::to_string).collect(),
        rendered_frames: rendered,
        written_frames: written,
        faulted_frames: faulted,
    };
    let path = out.join("faults.json");
    let text = serde_json::to_string_pretty(&faults).context("cannot write faults.json")?;
    fs::write(&path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}

/// `WxH` with width twice the height, both positive multiples of 16.
fn parse_size(text: &str) -> Result<(usize, usize)> {
    let parsed = text
        .split_once(['x', 'X'])
        .and_then(|(w, h)| Some((w.trim().parse::<usize>().ok()?, h.trim().parse::<usize>().ok()?)));
    let Some((w, h)) = parsed else {
        bail!("--size {text:?}: expected WxH, for example 512x256");
    };
    if w == 0 || h == 0 || w % 16 != 0 || h % 16 != 0 {
        bail!("--size {text}: width and height must be positive multiples of 16");
    }
    if w != 2 * h {
        bail!("--size {text}: an equirectangular image is 2:1, the width must be twice the height");
    }
    Ok((w, h))
}

/// The rendering options the arguments name (`--camera-effects` fills in what is not set on its own).
fn synth_options(args: &SynthArgs, scene: SceneKind, size: (usize, usize)) -> SynthOptions {
    let switches = EffectSwitches {
        exposure: args.exposure,
        auto_exposure: args.auto_exposure,
        noise: args.noise,
        vignetting: args.vignetting,
        seam: args.seam,
        nadir: args.nadir,
        jpeg: args.jpeg,
        camera_effects: args.camera_effects,
    };
    SynthOptions {
        scene,
        // A motion file gives its own poses; the procedural kind is then unused.
        motion: args.motion.parse().unwrap_or(MotionKind::Easy),
        size,
        fps: args.fps,
        seed: args.seed,
        exposure: switches.exposure(),
        blur: args.blur,
        effects: switches.effects(),
        jpeg: switches.jpeg(),
        static_start: args.static_start,
    }
}

fn load_motion(text: &str, scene: &Scene, options: &SynthOptions) -> Result<Source> {
    if text.parse::<MotionKind>().is_ok() {
        return Ok(Source::Procedural(Box::new(options.build_motion(scene))));
    }
    let path = PathBuf::from(text);
    let file = File::open(&path).with_context(|| {
        format!(
            "--motion {text:?} is neither a motion name ({}) nor a readable TUM file",
            MotionKind::NAMES
        )
    })?;
    let trajectory = tum::read(BufReader::new(file), text)?;
    let Some(&start) = trajectory.timestamps.first() else {
        bail!("motion file {text} holds no poses");
    };
    let times = trajectory.timestamps.iter().map(|t| t - start).collect();
    let motion =
        SampledMotion::new(times, trajectory.poses).with_context(|| format!("motion file {text}"))?;
    Ok(Source::File { path, motion })
}

fn frame_count(requested: Option<usize>, source: &Source, fps: f64) -> Result<usize> {
    let available = match source {
        Source::Procedural(_) => None,
        // A small tolerance keeps a last timestamp written as k / fps from losing its frame to rounding.
        Source::File { motion, .. } => Some((motion.end_time() * fps + 1e-6).floor() as usize + 1),
    };
    let frames = match (requested, available) {
        (Some(0), _) => bail!("--frames must be at least 1"),
        (Some(n), Some(max)) if n > max => bail!(
            "--frames {n}: the motion file spans {:.3} s, which holds at most {max} frames at {fps} fps",
            (max - 1) as f64 / fps
        ),
        (Some(n), _) => n,
        (None, Some(max)) => max,
        (None, None) => DEFAULT_FRAMES,
    };
    Ok(frames)
}

fn write_frame(frames_dir: &Path, range_dir: &Path, index: usize, frame: &Frame) -> Result<()> {
    let png = frames_dir.join(format!("{index:06}.png"));
    image::save_buffer_with_format(
        &png,
        &frame.rgb,
        frame.width as u32,
        frame.height as u32,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    )
    .with_context(|| format!("cannot write {}", png.display()))?;
    let npy = range_dir.join(format!("{index:06}.npy"));
    fs::write(&npy, npy_f32(&frame.inverse_range, frame.height, frame.width))
        .with_context(|| format!("cannot write {}", npy.display()))?;
    Ok(())
}

/// A `.npy` (format 1.0) file of a little-endian `float32` array of shape `(rows, columns)`.
fn npy_f32(values: &[f32], rows: usize, columns: usize) -> Vec<u8> {
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {columns}), }}");
    // The magic, version and length take 10 bytes; the header is padded so the data starts 64-aligned.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 4 * values.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// `settings.json`: how the sequence was made and what its files mean.
#[derive(Serialize)]
struct Settings {
    dvo360: &'static str,
    scene: String,
    motion: MotionSource,
    seed: u64,
    frames: usize,
    fps: f64,
    width: usize,
    height: usize,
    intrinsics: IntrinsicsJson,
    supersampling: String,
    family: &'static str,
    exposure: Option<ExposureJson>,
    motion_blur: Option<BlurJson>,
    effects: EffectsJson,
    jpeg_quality: Option<u8>,
    static_start_s: f64,
    video: Option<String>,
    pixel_centres: &'static str,
    world_frame: &'static str,
    poses: &'static str,
    inverse_range: &'static str,
}

/// `{"kind": name}` for a procedural motion, `{"file": path}` for a trajectory file.
#[derive(Serialize)]
#[serde(rename_all = "lowercase")]
enum MotionSource {
    Kind(&'static str),
    File(String),
}

#[derive(Serialize)]
struct IntrinsicsJson {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

#[derive(Serialize)]
struct ExposureJson {
    max_log_gain: f64,
    min_period: f64,
    max_period: f64,
}

/// The camera effects, each `null` when off.
#[derive(Serialize)]
struct EffectsJson {
    noise: Option<NoiseJson>,
    vignetting: Option<f64>,
    seam: Option<SeamJson>,
    nadir: Option<NadirJson>,
}

#[derive(Serialize)]
struct NoiseJson {
    read: f64,
    shot: f64,
}

#[derive(Serialize)]
struct SeamJson {
    mismatch: f64,
    band_deg: f64,
    shift_px: usize,
}

#[derive(Serialize)]
struct NadirJson {
    radius_deg: f64,
    range: f64,
}

#[derive(Serialize)]
struct BlurJson {
    samples: usize,
    shutter: f64,
}

fn settings_json(
    renderer: &Renderer,
    options: &SynthOptions,
    source: &Source,
    frames: usize,
    video: Option<&Path>,
) -> Result<String> {
    let s = renderer.settings();
    let k = renderer.intrinsics();
    let e = s.effects;
    let seed = options.seed;
    let settings = Settings {
        dvo360: env!("CARGO_PKG_VERSION"),
        scene: options.scene.to_string(),
        family: options.scene.family(),
        motion: match source {
            Source::Procedural(m) => MotionSource::Kind(m.kind().name()),
            Source::File { path, .. } => MotionSource::File(path.display().to_string()),
        },
        seed,
        frames,
        fps: s.fps,
        width: s.width,
        height: s.height,
        intrinsics: IntrinsicsJson {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        },
        supersampling: format!("{:?}", s.supersampling),
        exposure: s.exposure.map(|e| ExposureJson {
            max_log_gain: e.max_log_gain,
            min_period: e.min_period,
            max_period: e.max_period,
        }),
        motion_blur: s.motion_blur.map(|b| BlurJson {
            samples: b.samples,
            shutter: b.shutter,
        }),
        effects: EffectsJson {
            noise: e.noise.map(|n| NoiseJson {
                read: n.read,
                shot: n.shot,
            }),
            vignetting: e.vignetting,
            seam: e.seam.map(|m| SeamJson {
                mismatch: m.mismatch,
                band_deg: m.band_deg,
                shift_px: m.shift_px,
            }),
            nadir: e.nadir.map(|n| NadirJson {
                radius_deg: n.radius_deg,
                range: n.range,
            }),
        },
        jpeg_quality: options.jpeg,
        static_start_s: options.static_start,
        video: video.map(|p| p.display().to_string()),
        pixel_centres: "pixel (x, y) samples the bearing of image coordinate (x + 0.5, y + 0.5)",
        world_frame: "x right, y down, z forward; ground plane y = 0",
        poses: "groundtruth.tum: world_from_cam, timestamp tx ty tz qx qy qz qw, timestamp = index / fps",
        inverse_range: "inverse_range/NNNNNN.npy: float32 (height, width), 1/range in 1/m, 0 for sky; the holder \
                        at the nadir (effects.nadir) moves with the camera",
    };
    let mut text = serde_json::to_string_pretty(&settings).context("cannot write settings.json")?;
    text.push('\n');
    Ok(text)
}
