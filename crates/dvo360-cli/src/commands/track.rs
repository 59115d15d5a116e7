//! `dvo360 track`: equirectangular frames in, a camera pose for every frame out.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use dvo360_app::loop_store::LoopStore;
use dvo360_app::outputs::{Ending, Outputs, Tracked, ate_percent, open_source, path_length, track_source};
use dvo360_app::{AnyTracker, BaChoice, Backend, Run as RunInfo, RunStats};
use dvo360_core::eval::Evaluation;
use dvo360_core::track::{HealthState, PoseSource, SegmentEvent, TrackConfig, TrackResult};
use dvo360_core::trajectory::Trajectory;
use dvo360_io::{FrameSource, Size, SourceOptions, WorkingSize};
use dvo360_onnx::ExecutionProvider;

/// Exit code when the run was interrupted (Ctrl-C); the trajectory so far is written.
pub const EXIT_INTERRUPTED: u8 = 130;
/// Exit code when a frame could not be read or tracked mid-run; the trajectory so far is written.
pub const EXIT_PARTIAL: u8 = 3;
/// Exit code when every frame was tracked but the trajectory falls into segments that could not be joined;
/// each is written as a trajectory of its own next to `--out`.
pub const EXIT_SEGMENTS: u8 = 5;

/// Arguments of `dvo360 track`.
#[derive(Args, Debug)]
pub struct TrackArgs {
    /// A video file, a folder of images, or a `.txt` list of images.
    input: PathBuf,
    #[command(flatten)]
    setup: TrackerArgs,
    /// Resize frames to WIDTHxHEIGHT before cropping to multiples of 16 [default: videos halved, images kept,
    /// both shrunk to fit --max-size].
    #[arg(long, value_name = "WxH")]
    size: Option<Size>,
    /// Largest working size when --size is not given: larger inputs are shrunk (area filter) to fit; `none`
    /// keeps the reference's size (videos halved, images kept).
    #[arg(long, value_name = "WxH|none", default_value = "1024x512", value_parser = parse_max_size)]
    max_size: MaxSize,
    /// Accept frames that are not 2:1.
    #[arg(long)]
    allow_aspect: bool,
    /// Convert grayscale and 16-bit images to 8-bit RGB instead of rejecting them.
    #[arg(long)]
    convert_images: bool,
    /// Frame rate for inputs without timestamps.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Trajectory output, TUM format (`timestamp tx ty tz qx qy qz qw`, world_from_cam).
    #[arg(long, default_value = "trajectory.tum", value_name = "FILE")]
    out: PathBuf,
    /// Also write the trajectory as KITTI 3x4 matrices.
    #[arg(long, value_name = "FILE")]
    kitti: Option<PathBuf>,
    /// Write the patch points (world frame, coloured) as a binary PLY.
    #[arg(long, value_name = "FILE")]
    ply: Option<PathBuf>,
    /// Write a plot of the trajectory (top view and x/y/z over time) as PNG.
    #[arg(long, value_name = "FILE.png")]
    plot: Option<PathBuf>,
    /// Ground truth (TUM, or EuRoC CSV): print ATE/RPE and overlay it on the plot.
    #[arg(long, value_name = "FILE")]
    gt: Option<PathBuf>,
    /// Write run statistics (configuration, timings, counters, tracking health, evaluation) as JSON.
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
    /// Write a CSV table with a row per frame: timestamp, tracking state, pose source, cause, registration
    /// and image statistics.
    #[arg(long, value_name = "FILE.csv")]
    frames_csv: Option<PathBuf>,
    /// Worker threads for the tracker and onnxruntime (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Frames decoded ahead by a reader thread while the current one is tracked (0: read each frame when it
    /// is needed). The trajectory is the same either way.
    #[arg(long, default_value_t = dvo360_app::outputs::DEFAULT_READ_AHEAD, value_name = "FRAMES")]
    read_ahead: usize,
    /// Encode each frame on a thread of its own (the model loaded a second time, with half the threads) while
    /// the frame before it is tracked. The trajectory is the same, bit for bit; `encoder` in `--stats` is then
    /// only the check of the maps handed over. On 2 cores it is slower with das128 (the two threads share the
    /// cores) and gains up to 11 % with the classic model (benches/README.md); it is meant for more cores.
    #[arg(long)]
    encode_ahead: bool,
    /// No progress display.
    #[arg(long)]
    quiet: bool,
}

/// The model, configuration and backend flags of `dvo360 track` and `dvo360 batch`.
#[derive(Args, Debug)]
pub struct TrackerArgs {
    /// Model folder (model.json, encoder.onnx, update.onnx), or the name of a model shipped in models/
    /// (classic, das128, lite64) [default: das128, the most accurate one shipped].
    #[arg(long, value_name = "DIR|NAME")]
    pub model: Option<PathBuf>,
    /// Configuration: a preset (default, fast) or a TOML file of `field = value` lines, which may start from
    /// a preset with `preset = "fast"`.
    #[arg(long, default_value = dvo360_app::DEFAULT_CONFIG, value_name = "PRESET|FILE")]
    pub config: String,
    /// Override one configuration field, e.g. `--set patches_per_frame=64`; repeatable, applied last.
    #[arg(long = "set", value_name = "FIELD=VALUE")]
    pub overrides: Vec<String>,
    /// Close loops (the default): a keyframe that passes a place seen long before is registered against it
    /// and a pose graph corrects the whole trajectory (the same as `--set loops=on`).
    #[arg(long, overrides_with = "no_loops")]
    pub loops: bool,
    /// Odometry only, as the reference: no loop closure (the same as `--set loops=off`).
    #[arg(long, overrides_with = "loops")]
    pub no_loops: bool,
    /// Where loop closure keeps the features of the keyframes it remembers: a folder, for a file that has no
    /// name there and is gone when the run ends (the resident memory of a long run stays flat), or `memory`.
    /// Its size is bounded by `loop_memory_mb` either way; the trajectory is the same. [default: the
    /// system's temporary folder]
    #[arg(long, value_name = "DIR|memory")]
    pub loop_store: Option<LoopStore>,
    /// Bundle-adjustment assembly: the CPU, the GPU (any adapter, CPU adapters included), or the GPU when a
    /// hardware adapter exists.
    #[arg(long, value_enum, default_value_t = BaBackend::Auto)]
    pub ba: BaBackend,
    /// Where the networks run.
    #[arg(long, default_value = "auto", value_name = "auto|cpu|cuda")]
    pub provider: ExecutionProvider,
}

impl TrackerArgs {
    /// The `--set` overrides, with `loops=on` or `loops=off` first when `--loops` or `--no-loops` was given
    /// (the last of the two wins, and a later `--set` wins over both).
    #[must_use]
    pub fn overrides(&self) -> Vec<String> {
        let flag = match (self.loops, self.no_loops) {
            (true, _) => Some("loops=on"),
            (_, true) => Some("loops=off"),
            _ => None,
        };
        let mut overrides: Vec<String> = flag.map(str::to_owned).into_iter().collect();
        overrides.extend(self.overrides.iter().cloned());
        overrides
    }

    /// The model folder `--model` names (a folder or a shipped model's name), or the default model's, found
    /// from `roots`.
    ///
    /// # Errors
    /// No default model was found, or `--model` is a bare name of no folder and no shipped model.
    pub fn model_dir(&self, roots: &[PathBuf]) -> Result<PathBuf> {
        dvo360_app::models::model_dir(self.model.as_deref(), roots).with_context(|| match self.model {
            Some(_) => "finding the model (--model DIR|NAME)",
            None => "finding the default model (pass --model DIR|NAME)",
        })
    }

    /// The bundle-adjustment backend `--ba` asks for; a fall-back to the CPU is said on stderr.
    ///
    /// # Errors
    /// `--ba gpu` and no GPU adapter could be created.
    pub fn backend(&self) -> Result<Backend> {
        Backend::select(self.ba.into(), |message| eprintln!("dvo360: {message}")).with_context(|| {
            format!(
                "--ba {}: no GPU adapter could be created",
                BaChoice::from(self.ba)
            )
        })
    }
}

/// Where the bundle adjustment's normal equations are assembled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BaBackend {
    /// A hardware GPU if one exists, else the CPU.
    Auto,
    /// The CPU (faer).
    Cpu,
    /// The GPU through wgpu; any adapter, CPU adapters such as lavapipe included.
    Gpu,
}

impl From<BaBackend> for BaChoice {
    fn from(choice: BaBackend) -> Self {
        match choice {
            BaBackend::Auto => Self::Auto,
            BaBackend::Cpu => Self::Cpu,
            BaBackend::Gpu => Self::Gpu,
        }
    }
}

/// `--max-size`: a size, or none.
#[derive(Clone, Copy, Debug)]
pub struct MaxSize(pub Option<Size>);

pub fn parse_max_size(text: &str) -> std::result::Result<MaxSize, String> {
    if text.eq_ignore_ascii_case("none") {
        return Ok(MaxSize(None));
    }
    text.parse::<Size>()
        .map(|s| MaxSize(Some(s)))
        .map_err(|e| e.to_string())
}

/// Tracks the input and writes the outputs.
pub fn run(args: &TrackArgs) -> Result<ExitCode> {
    let config = load_config(&args.setup.config, &args.setup.overrides())?;
    args.outputs().check()?;
    let roots = dvo360_onnx::locate::search_roots();
    let model_dir = args.setup.model_dir(&roots)?;
    if args.threads > 0 {
        // The global pool may already exist only if something else built it; then its size stands.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(args.threads)
            .build_global();
    }
    let networks =
        dvo360_app::models::load_networks(&model_dir, args.setup.provider, args.threads, &config, &roots)
            .with_context(|| format!("loading the model in {}", model_dir.display()))?;
    let reference = args.gt.as_deref().map(crate::commands::eval::load).transpose()?;
    let options = SourceOptions {
        size: WorkingSize::choose(args.size, args.max_size.0),
        allow_aspect: args.allow_aspect,
        fps: args.fps,
        convert_images: args.convert_images,
        ..SourceOptions::default()
    };
    let source = open_source(&args.input, &options, args.read_ahead)?;
    let encoder = if args.encode_ahead {
        let loaded = dvo360_app::models::load_encoder_ahead(&networks, &model_dir, args.threads, &roots);
        Some(loaded.with_context(|| {
            format!(
                "loading the encoder of {} for --encode-ahead",
                model_dir.display()
            )
        })?)
    } else {
        None
    };

    let run = Run {
        args,
        model_dir: &model_dir,
        reference: reference.as_ref(),
    };
    let backend = args.setup.backend()?;
    let mut tracker = AnyTracker::new(config, networks, &backend)?;
    LoopStore::apply_chosen(
        args.setup.loop_store.as_ref(),
        &mut tracker,
        "--loop-store",
        |m| {
            eprintln!("dvo360: {m}");
        },
    )?;
    run.track(tracker, source, encoder)
}

/// Reads `--config` (a preset name or a TOML file) and applies the `--set` overrides.
pub fn load_config(config: &str, overrides: &[String]) -> Result<TrackConfig> {
    dvo360_app::batch::load_config(config, overrides)
}

impl TrackArgs {
    /// The outputs the flags name.
    fn outputs(&self) -> Outputs {
        Outputs {
            trajectory: self.out.clone(),
            kitti: self.kitti.clone(),
            ply: self.ply.clone(),
            plot: self.plot.clone(),
            stats: self.stats.clone(),
            frames_csv: self.frames_csv.clone(),
        }
    }
}

struct Run<'a> {
    args: &'a TrackArgs,
    model_dir: &'a Path,
    reference: Option<&'a Trajectory>,
}

impl Run<'_> {
    fn track(
        &self,
        tracker: AnyTracker,
        mut source: Box<dyn FrameSource>,
        encoder: Option<dvo360_onnx::OnnxNetworks>,
    ) -> Result<ExitCode> {
        let interrupted = Arc::new(AtomicBool::new(false));
        {
            let flag = Arc::clone(&interrupted);
            // A second handler cannot be installed (only in tests that call run twice); tracking goes on.
            let _ = ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::SeqCst));
        }
        let mut progress = Progress::new(
            !self.args.quiet && std::io::stderr().is_terminal(),
            source.remaining_hint(),
        );
        let started = Instant::now();
        let input = self.args.input.display().to_string();
        let Tracked {
            tracker,
            ending,
            read: read_time,
        } = track_source(
            tracker,
            source.as_mut(),
            encoder,
            &input,
            &interrupted,
            |tracker, frame, transition| {
                if tracker.frames() == 1 && !self.args.quiet {
                    progress.line(&format!(
                        "dvo360: working size {}x{} ({})",
                        frame.width,
                        frame.height,
                        self.size_origin()
                    ));
                }
                if let Some(transition) = transition {
                    let line = dvo360_app::health::transition_message(&transition, frame.timestamp_secs);
                    progress.line(&format!("dvo360: {line}"));
                }
                if let Some(event) = tracker.segment_event() {
                    let at = format!(
                        "frame {} (t = {:.3} s)",
                        tracker.frames() - 1,
                        frame.timestamp_secs
                    );
                    progress.line(&match event {
                        SegmentEvent::Started { segment } => format!(
                            "dvo360: {at}: the map could not be recovered; segment {segment} starts on a fresh map"
                        ),
                        SegmentEvent::Joined { segment, to, scale } => format!(
                            "dvo360: {at}: segment {segment} registered against segment {to} and was joined to it (scale x{scale:.3})"
                        ),
                    });
                }
                progress.tick(tracker.frames());
            },
        );
        progress.finish();
        let frames = tracker.frames();
        if frames == 0 {
            return match ending {
                Ending::Failed(error) => Err(error),
                _ => bail!("{}: no frames", self.args.input.display()),
            };
        }
        let config = tracker.config().clone();
        let backend = tracker.backend();
        let graphs = tracker.graphs();
        let store = tracker.loop_feature_store();
        let result: TrackResult = match &ending {
            Ending::Complete => tracker.finish()?,
            // Partial: the poses so far without the final iterations.
            _ => tracker.partial_result()?,
        };
        if let Some(line) = dvo360_app::health::open_span_message(&result.health) {
            eprintln!("dvo360: {line}");
        }
        for line in dvo360_app::health::jump_messages(&result.health, &result.trajectory.timestamps) {
            eprintln!("dvo360: {line}");
        }
        let wall = started.elapsed();
        let info = RunInfo {
            input: Some(&self.args.input),
            model: self.model_dir,
            backend,
            graphs,
            wall,
            read: Some(read_time),
            loop_store: store.as_deref(),
        };
        let evaluation = self.write_outputs(&RunStats::new(&info, &config, &result), &result)?;
        if let (Some(e), Some(reference)) = (evaluation.as_ref(), self.reference)
            && let Some(warning) =
                dvo360_app::outputs::partial_pairing_warning(reference, &result.trajectory, e)
        {
            eprintln!("dvo360: warning: {warning}");
        }
        self.report(&result, wall, evaluation.as_ref());
        let pieces = result.pieces().len();
        Ok(match ending {
            Ending::Complete if pieces > 1 => {
                eprintln!(
                    "dvo360: trajectory has {pieces} segments that could not be joined: {} holds every frame, \
                     {} and the others each one segment",
                    self.args.out.display(),
                    dvo360_app::outputs::segment_path(&self.args.out, 1).display()
                );
                ExitCode::from(EXIT_SEGMENTS)
            }
            Ending::Complete => ExitCode::SUCCESS,
            Ending::Interrupted => {
                eprintln!(
                    "dvo360: interrupted after {frames} frames; the trajectory so far is in {}",
                    self.args.out.display()
                );
                ExitCode::from(EXIT_INTERRUPTED)
            }
            Ending::Failed(error) => {
                eprintln!(
                    "dvo360: error: {error:#}\ndvo360: stopped after {frames} frames; the trajectory so far is in {}",
                    self.args.out.display()
                );
                ExitCode::from(EXIT_PARTIAL)
            }
        })
    }

    /// Where the working size comes from, for the line that states it.
    fn size_origin(&self) -> String {
        match (self.args.size, self.args.max_size.0) {
            (Some(_), _) => "--size".to_owned(),
            (None, Some(max)) => {
                format!("the input's, videos halved, at most {max}: --size WxH or --max-size WxH|none")
            }
            (None, None) => "the input's, videos halved: --size WxH to change".to_owned(),
        }
    }

    fn write_outputs(&self, stats: &RunStats, result: &TrackResult) -> Result<Option<Evaluation>> {
        let input = self.args.input.display().to_string();
        self.args
            .outputs()
            .write(&input, stats, result, self.reference)?
            .into_result()
    }

    fn report(&self, result: &TrackResult, wall: Duration, evaluation: Option<&Evaluation>) {
        let s = &result.stats;
        println!(
            "tracked {} frames in {:.1} s ({:.1} frames/s): {} keyframes, {} culled, {} low-confidence frames",
            s.frames,
            wall.as_secs_f64(),
            s.frames as f64 / wall.as_secs_f64().max(1e-9),
            s.keyframes_accepted,
            s.keyframes_culled,
            s.low_confidence_frames
        );
        let h = &result.health;
        println!(
            "health: {} tracking, {} degraded, {} lost frames ({} skipped as unusable, {} withdrawn); {} poses interpolated, {} extrapolated",
            h.count(HealthState::Tracking),
            h.count(HealthState::Degraded),
            h.count(HealthState::Lost),
            s.frames_skipped,
            s.frames_withdrawn,
            h.posed_by(PoseSource::Interpolated),
            h.posed_by(PoseSource::Extrapolated)
        );
        println!("trajectory: {}", self.args.out.display());
        if let (Some(e), Some(reference)) = (evaluation, self.reference) {
            let length = path_length(reference);
            println!(
                "ATE (Sim3) rmse {:.4} m ({:.2} % of the {:.2} m path), RPE {:.4} m/frame, {:.3} deg/frame, coverage {:.1} %",
                e.ate.rmse,
                ate_percent(e, length),
                length,
                e.rpe_translation.rmse,
                e.rpe_rotation_deg.rmse,
                100.0 * e.coverage
            );
        }
    }
}

/// A one-line progress display on a terminal.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
}

impl Progress {
    fn new(enabled: bool, total: Option<usize>) -> Self {
        let bar = enabled.then(|| {
            let bar = match total {
                Some(n) => indicatif::ProgressBar::new(n as u64),
                None => indicatif::ProgressBar::new_spinner(),
            };
            let style = indicatif::ProgressStyle::with_template(
                "{spinner} {pos}/{len} frames [{elapsed_precise}<{eta_precise}] {per_sec}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
            bar.set_style(style);
            bar
        });
        Self { bar }
    }

    /// Prints `line` on stderr above the progress display.
    fn line(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.suspend(|| eprintln!("{line}")),
            None => eprintln!("{line}"),
        }
    }

    fn tick(&mut self, frames: usize) {
        if let Some(bar) = &self.bar {
            bar.set_position(frames as u64);
        }
    }

    fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::TrackerArgs;

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        setup: TrackerArgs,
    }

    fn overrides(args: &[&str]) -> Vec<String> {
        let parsed = Wrapper::try_parse_from(std::iter::once("track").chain(args.iter().copied()));
        parsed.map(|w| w.setup.overrides()).unwrap_or_default()
    }

    #[test]
    fn the_last_loop_flag_wins_and_a_later_set_wins_over_it() {
        assert!(overrides(&[]).is_empty());
        assert_eq!(overrides(&["--loops"]), ["loops=on"]);
        assert_eq!(overrides(&["--no-loops"]), ["loops=off"]);
        assert_eq!(overrides(&["--loops", "--no-loops"]), ["loops=off"]);
        assert_eq!(overrides(&["--no-loops", "--loops"]), ["loops=on"]);
        assert_eq!(
            overrides(&["--no-loops", "--set", "loops=on"]),
            ["loops=off", "loops=on"]
        );
    }
}
