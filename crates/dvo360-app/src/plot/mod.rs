//! PNG plots of a trajectory: a top view (x–z plane) and x, y, z over time, with an optional reference.
//!
//! The world y axis points down and the ground plane is y = const, so the top view looks along y: x to the
//! right, z up on the image, both at the same scale. Everything is drawn on a plain RGB canvas without
//! anti-aliasing; text uses the 5×7 bitmap font of `font.rs`, so no font file is needed.
//!
//! Why not `plotters` (0.3.7, `default-features = false` with `bitmap_backend`, `line_series` and `ab_glyph`):
//! its tree is lean (8 crates: plotters, plotters-backend, plotters-bitmap, ab_glyph, ab_glyph_rasterizer,
//! owned_ttf_parser, ttf-parser, plus num-traits and once_cell that the workspace already has), but it cannot
//! keep this look: `ab_glyph` draws anti-aliased outline text from a TTF file that would have to be embedded
//! (the repository ships none; a small sans font adds 100–300 kB to the binary), its chart layout (label
//! areas, tick placement, legend box) differs from the panels here, and the PNG would still be written by
//! `image` (its own encoder needs plotters' `image` feature). Adopting it would change how every plot looks,
//! which is what this renderer is kept for.

mod canvas;
mod font;

use std::path::Path;

use anyhow::{Context, Result, bail};
use dvo360_core::trajectory::Trajectory;
use image::{ImageFormat, Rgb, RgbImage};

use canvas::Canvas;
use font::GLYPH_WIDTH;

/// Width of the plot in pixels.
const WIDTH: u32 = 1600;
/// Height of the plot in pixels.
const HEIGHT: u32 = 900;

const BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);
const GRID: Rgb<u8> = Rgb([226, 226, 226]);
const AXIS: Rgb<u8> = Rgb([96, 96, 96]);
const TEXT: Rgb<u8> = Rgb([24, 24, 24]);
/// Colour of the estimated trajectory.
const ESTIMATE: Rgb<u8> = Rgb([31, 119, 180]);
/// Colour of the reference trajectory.
const REFERENCE: Rgb<u8> = Rgb([230, 110, 16]);

/// Each font pixel becomes a `TEXT_SCALE`×`TEXT_SCALE` square.
const TEXT_SCALE: i64 = 2;
/// Horizontal distance between characters, pixels: the glyph and one blank font column.
const CHAR_ADVANCE: i64 = (GLYPH_WIDTH as i64 + 1) * TEXT_SCALE;
const LINE_HEIGHT: i64 = 20;
/// Title lines past this many are not drawn, so the panels keep their room.
const MAX_TITLE_LINES: usize = 6;
/// Left edge of the legend (its colour swatches), pixels: room for "reference" at the right.
const LEGEND_LEFT: i64 = WIDTH as i64 - 16 - 9 * CHAR_ADVANCE - 40;
/// Width of the trajectory lines, pixels.
const LINE_WIDTH: i64 = 2;
/// Side of the square drawn for an isolated sample, and of the start marker in the top view, pixels.
const MARKER_SIZE: i64 = 7;
/// Blank space around the data inside each panel, as a fraction of the data's extent.
const MARGIN_FRACTION: f64 = 0.05;
/// Half the range given to an axis whose data has no extent (a single pose, or no motion along it).
const ZERO_EXTENT_HALF_RANGE: f64 = 0.5;
/// Room above each panel's frame for its title, pixels.
const PANEL_TITLE_HEIGHT: i64 = 28;
/// Room below the lowest frames for tick labels and the axis label, pixels.
const BOTTOM_ROOM: i64 = 64;

/// Writes a PNG plot of `estimate`, and of `reference` when given, to `path`.
///
/// `reference` must already be expressed in the estimate's frame (aligned by the caller). The title lines
/// are drawn at the top left (at most six); characters the built-in font lacks are drawn as `?`. Samples with
/// a non-finite timestamp or coordinate are skipped, and a line is not drawn across them. A trajectory that is
/// empty or has no finite sample is an error; a single pose or one without motion still gives a plot.
pub fn write_plot(
    path: &Path,
    estimate: &Trajectory,
    reference: Option<&Trajectory>,
    title_lines: &[String],
) -> Result<()> {
    let (image, _) = render(estimate, reference, title_lines)
        .with_context(|| format!("cannot plot {}", path.display()))?;
    image
        .save_with_format(path, ImageFormat::Png)
        .with_context(|| format!("cannot write the plot {}", path.display()))
}

/// The samples of one trajectory: time in seconds and position in metres, non-finite values kept as they are.
struct Series {
    samples: Vec<(f64, [f64; 3])>,
    name: &'static str,
    colour: Rgb<u8>,
}

impl Series {
    fn try_new(trajectory: &Trajectory, what: &'static str, colour: Rgb<u8>) -> Result<Self> {
        if trajectory.poses.is_empty() {
            bail!("the {what} trajectory is empty");
        }
        if trajectory.timestamps.len() != trajectory.poses.len() {
            bail!(
                "the {what} trajectory has {} timestamps for {} poses",
                trajectory.timestamps.len(),
                trajectory.poses.len()
            );
        }
        let samples: Vec<(f64, [f64; 3])> = trajectory
            .timestamps
            .iter()
            .zip(&trajectory.poses)
            .map(|(&t, pose)| (t, [pose.translation.x, pose.translation.y, pose.translation.z]))
            .collect();
        if !samples
            .iter()
            .any(|(t, p)| t.is_finite() && p.iter().all(|c| c.is_finite()))
        {
            bail!("the {what} trajectory has no sample with a finite time and position");
        }
        Ok(Self {
            samples,
            name: what,
            colour,
        })
    }
}

/// A closed interval of data values.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Range {
    lo: f64,
    hi: f64,
}

impl Range {
    const EMPTY: Self = Self {
        lo: f64::INFINITY,
        hi: f64::NEG_INFINITY,
    };

    fn include(&mut self, value: f64) {
        if value.is_finite() {
            self.lo = self.lo.min(value);
            self.hi = self.hi.max(value);
        }
    }

    fn span(self) -> f64 {
        self.hi - self.lo
    }

    fn centre(self) -> f64 {
        0.5 * (self.lo + self.hi)
    }

    /// The range with room around the data; a range without extent (or without data) is widened so it
    /// can still be drawn.
    fn padded(self) -> Self {
        if self.lo > self.hi {
            return Self {
                lo: -ZERO_EXTENT_HALF_RANGE,
                hi: ZERO_EXTENT_HALF_RANGE,
            };
        }
        // Below this the extent is rounding noise of the values, not motion.
        let tiny = 1e-9 * self.lo.abs().max(self.hi.abs()).max(1.0);
        if self.span() <= tiny {
            let c = self.centre();
            return Self {
                lo: c - ZERO_EXTENT_HALF_RANGE,
                hi: c + ZERO_EXTENT_HALF_RANGE,
            };
        }
        let margin = MARGIN_FRACTION * self.span();
        Self {
            lo: self.lo - margin,
            hi: self.hi + margin,
        }
    }

    /// The range with the same centre and the given span.
    fn with_span(self, span: f64) -> Self {
        let c = self.centre();
        Self {
            lo: c - 0.5 * span,
            hi: c + 0.5 * span,
        }
    }
}

/// A panel's frame on the image (pixels, y down) and the data ranges it shows.
#[derive(Clone, Copy, Debug)]
struct Axes {
    left: f64,
    top: f64,
    right: f64,
    bottom: f64,
    x: Range,
    y: Range,
}

impl Axes {
    /// Pixel position of the data point `(x, y)`; data y grows upwards on the image.
    fn project(&self, x: f64, y: f64) -> (f64, f64) {
        let u = self.left + (x - self.x.lo) / self.x.span() * (self.right - self.left);
        let v = self.bottom - (y - self.y.lo) / self.y.span() * (self.bottom - self.top);
        (u, v)
    }
}

/// Where everything goes: the top view and the x, y, z panels, and the time origin of the latter.
#[derive(Clone, Copy, Debug)]
struct Layout {
    top_view: Axes,
    over_time: [Axes; 3],
    time_origin: f64,
}

impl Layout {
    fn new(series: &[Series], header_height: i64) -> Self {
        let mut xz = [Range::EMPTY; 2];
        let mut components = [Range::EMPTY; 3];
        let mut time = Range::EMPTY;
        for (t, p) in series.iter().flat_map(|s| &s.samples) {
            if p[0].is_finite() && p[2].is_finite() {
                xz[0].include(p[0]);
                xz[1].include(p[2]);
            }
            if t.is_finite() {
                time.include(*t);
                for (range, &c) in components.iter_mut().zip(p) {
                    range.include(c);
                }
            }
        }
        // The series were checked to have a finite sample, so the time range is not empty.
        let time_origin = if time.lo.is_finite() { time.lo } else { 0.0 };
        let time_relative = Range {
            lo: time.lo - time_origin,
            hi: time.hi - time_origin,
        }
        .padded();

        let top = (header_height + PANEL_TITLE_HEIGHT) as f64;
        let bottom = (i64::from(HEIGHT) - BOTTOM_ROOM) as f64;
        let (left, right) = (100.0, 780.0);
        let (x_range, z_range) = (xz[0].padded(), xz[1].padded());
        // Equal scale: the axis with the smaller pixels-per-metre sets the scale, the other is widened.
        let metres_per_pixel = (x_range.span() / (right - left)).max(z_range.span() / (bottom - top));
        let top_view = Axes {
            left,
            top,
            right,
            bottom,
            x: x_range.with_span(metres_per_pixel * (right - left)),
            y: z_range.with_span(metres_per_pixel * (bottom - top)),
        };

        let panel_height = (bottom - header_height as f64) / 3.0 - PANEL_TITLE_HEIGHT as f64;
        let over_time = std::array::from_fn(|i| {
            let panel_top =
                header_height as f64 + (i + 1) as f64 * PANEL_TITLE_HEIGHT as f64 + i as f64 * panel_height;
            Axes {
                left: 920.0,
                top: panel_top,
                right: 1570.0,
                bottom: panel_top + panel_height,
                x: time_relative,
                y: components[i].padded(),
            }
        });
        Self {
            top_view,
            over_time,
            time_origin,
        }
    }
}

/// Draws the plot; also returns the layout, so tests can project data points.
fn render(
    estimate: &Trajectory,
    reference: Option<&Trajectory>,
    title_lines: &[String],
) -> Result<(RgbImage, Layout)> {
    let mut series = Vec::with_capacity(2);
    // The reference goes first, so the estimate is drawn on top of it.
    if let Some(reference) = reference {
        series.push(Series::try_new(reference, "reference", REFERENCE)?);
    }
    series.push(Series::try_new(estimate, "estimate", ESTIMATE)?);

    let shown_titles = &title_lines[..title_lines.len().min(MAX_TITLE_LINES)];
    let header_rows = shown_titles.len().max(series.len()) as i64;
    let header_height = 16 + header_rows * LINE_HEIGHT;
    let layout = Layout::new(&series, header_height);

    let mut canvas = Canvas(RgbImage::from_pixel(WIDTH, HEIGHT, BACKGROUND));
    canvas.draw_axes(&layout.top_view, true);
    canvas.text(
        layout.top_view.left as i64,
        layout.top_view.top as i64 - PANEL_TITLE_HEIGHT + 6,
        "top view: z [m] up, x [m] right",
        TEXT,
    );
    canvas.centred_text(
        layout.top_view,
        layout.top_view.bottom as i64 + LINE_HEIGHT + 12,
        "x [m]",
    );
    let names = ["x [m]", "y [m] (down)", "z [m]"];
    for (i, (axes, name)) in layout.over_time.iter().zip(names).enumerate() {
        let last = i == layout.over_time.len() - 1;
        canvas.draw_axes(axes, last);
        canvas.text(
            axes.left as i64,
            axes.top as i64 - PANEL_TITLE_HEIGHT + 6,
            name,
            TEXT,
        );
        if last {
            canvas.centred_text(*axes, axes.bottom as i64 + LINE_HEIGHT + 12, "t [s]");
        }
    }

    for s in &series {
        let top_view: Vec<Option<(f64, f64)>> = s
            .samples
            .iter()
            .map(|(_, p)| (p[0].is_finite() && p[2].is_finite()).then(|| layout.top_view.project(p[0], p[2])))
            .collect();
        canvas.polyline(&top_view, s.colour);
        if let Some(&(u, v)) = top_view.iter().flatten().next() {
            canvas.square(u.round() as i64, v.round() as i64, MARKER_SIZE, s.colour);
        }
        for (component, axes) in layout.over_time.iter().enumerate() {
            let points: Vec<Option<(f64, f64)>> = s
                .samples
                .iter()
                .map(|(t, p)| {
                    (t.is_finite() && p[component].is_finite())
                        .then(|| axes.project(t - layout.time_origin, p[component]))
                })
                .collect();
            canvas.polyline(&points, s.colour);
        }
    }

    // Long lines are cut where the legend begins.
    let max_chars = usize::try_from((LEGEND_LEFT - 16 - 24) / CHAR_ADVANCE).unwrap_or(0);
    for (row, line) in shown_titles.iter().enumerate() {
        let line: String = line.chars().take(max_chars).collect();
        canvas.text(16, 12 + row as i64 * LINE_HEIGHT, &line, TEXT);
    }
    // Legend at the top right: a short line in the series' colour, then its name; estimate first.
    for (row, s) in series.iter().rev().enumerate() {
        let y = 12 + row as i64 * LINE_HEIGHT;
        canvas.fill_rect(LEGEND_LEFT, y + 6, 30, 3, s.colour);
        canvas.text(LEGEND_LEFT + 40, y, s.name, TEXT);
    }
    Ok((canvas.0, layout))
}

/// Tick values at a round step (1, 2 or 5 times a power of ten) giving about six ticks, and the step.
fn ticks(range: Range) -> (Vec<f64>, f64) {
    const TARGET_TICKS: f64 = 6.0;
    let raw = range.span() / TARGET_TICKS;
    if !raw.is_finite() || raw <= 0.0 {
        return (Vec::new(), 1.0);
    }
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = magnitude
        * match raw / magnitude {
            n if n < 1.5 => 1.0,
            n if n < 3.0 => 2.0,
            n if n < 7.0 => 5.0,
            _ => 10.0,
        };
    let first = (range.lo / step).ceil() as i64;
    let last = (range.hi / step).floor() as i64;
    let values = (first..=last).take(64).map(|k| k as f64 * step).collect();
    (values, step)
}

/// A tick value with as many decimals as the step needs; never `-0`.
fn tick_label(value: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).clamp(0.0, 9.0) as usize;
    let value = if value.abs() < 1e-6 * step { 0.0 } else { value };
    format!("{value:.decimals$}")
}

#[cfg(test)]
mod tests {
    use dvo360_core::lie::Se3;

    use super::font::{FONT, glyph};
    use super::*;

    fn trajectory(positions: &[[f64; 3]]) -> Trajectory {
        Trajectory {
            timestamps: (0..positions.len()).map(|i| 10.0 + 0.1 * i as f64).collect(),
            poses: positions
                .iter()
                .map(|p| Se3::from_array([p[0], p[1], p[2], 0.0, 0.0, 0.0, 1.0]))
                .collect(),
        }
    }

    /// A loop on the ground plane with some height change, 40 poses.
    fn circle(radius: f64, offset: [f64; 3]) -> Trajectory {
        let positions: Vec<[f64; 3]> = (0..40)
            .map(|i| {
                let a = i as f64 / 40.0 * std::f64::consts::TAU;
                [
                    offset[0] + radius * a.cos(),
                    offset[1] + 0.1 * a.sin(),
                    offset[2] + radius * a.sin(),
                ]
            })
            .collect();
        trajectory(&positions)
    }

    fn count(image: &RgbImage, colour: Rgb<u8>) -> usize {
        image.pixels().filter(|&&p| p == colour).count()
    }

    fn pixel_at(image: &RgbImage, (u, v): (f64, f64)) -> Rgb<u8> {
        *image.get_pixel(u.round() as u32, v.round() as u32)
    }

    fn temp_path(label: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("dvo360-app-plot-{}-{label}.png", std::process::id()))
    }

    #[test]
    fn png_decodes_with_the_plot_size() {
        let path = temp_path("size");
        let titles = vec!["ATE 0.031 m (1.2 % of path)".to_owned(), "RPE 0.004 m".to_owned()];
        write_plot(
            &path,
            &circle(2.0, [0.0; 3]),
            Some(&circle(2.1, [0.1, 0.0, 0.0])),
            &titles,
        )
        .unwrap();
        let decoded = image::open(&path).unwrap().to_rgb8();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(decoded.dimensions(), (WIDTH, HEIGHT));
        assert!(count(&decoded, ESTIMATE) > 0);
        assert!(count(&decoded, REFERENCE) > 0);
    }

    #[test]
    fn estimate_is_drawn_at_its_projected_points() {
        let estimate = circle(3.0, [1.0, -1.5, 5.0]);
        let (image, layout) = render(&estimate, None, &[]).unwrap();
        for (&t, pose) in estimate.timestamps.iter().zip(&estimate.poses) {
            let p = pose.translation;
            assert_eq!(pixel_at(&image, layout.top_view.project(p.x, p.z)), ESTIMATE);
            for (axes, c) in layout.over_time.iter().zip([p.x, p.y, p.z]) {
                assert_eq!(
                    pixel_at(&image, axes.project(t - layout.time_origin, c)),
                    ESTIMATE
                );
            }
        }
        // Every projected point lies inside its panel's frame.
        let inside = |axes: &Axes, (u, v): (f64, f64)| {
            u > axes.left && u < axes.right && v > axes.top && v < axes.bottom
        };
        for (&t, pose) in estimate.timestamps.iter().zip(&estimate.poses) {
            let p = pose.translation;
            assert!(inside(&layout.top_view, layout.top_view.project(p.x, p.z)));
            for (axes, c) in layout.over_time.iter().zip([p.x, p.y, p.z]) {
                assert!(inside(axes, axes.project(t - layout.time_origin, c)));
            }
        }
    }

    #[test]
    fn top_view_has_x_right_z_up_at_equal_scale() {
        // A square of side 2 m in the x–z plane, walked from the origin along +x first.
        let square = trajectory(&[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 0.0, 2.0], [0.0, 0.0, 2.0]]);
        let (_, layout) = render(&square, None, &[]).unwrap();
        let axes = layout.top_view;
        let origin = axes.project(0.0, 0.0);
        let along_x = axes.project(2.0, 0.0);
        let along_z = axes.project(0.0, 2.0);
        assert!(along_x.0 > origin.0, "x grows to the right");
        assert!(along_z.1 < origin.1, "z grows upwards on the image");
        let width_px = along_x.0 - origin.0;
        let height_px = origin.1 - along_z.1;
        assert!((width_px - height_px).abs() < 1e-9, "{width_px} vs {height_px}");
        // A flat trajectory (y = const) must not affect the top view; y only shows over time.
        let (_, flat) = render(&trajectory(&[[0.0, 7.0, 0.0], [1.0, 7.0, 3.0]]), None, &[]).unwrap();
        assert!(flat.top_view.project(0.0, 0.0).0 < flat.top_view.project(1.0, 0.0).0);
    }

    #[test]
    fn reference_colour_only_with_a_reference() {
        let estimate = circle(2.0, [0.0; 3]);
        let (without, _) = render(&estimate, None, &[]).unwrap();
        assert_eq!(count(&without, REFERENCE), 0);
        assert!(count(&without, ESTIMATE) > 0);
        let reference = circle(2.0, [0.5, 0.2, -0.4]);
        let (with, layout) = render(&estimate, Some(&reference), &[]).unwrap();
        assert!(count(&with, ESTIMATE) > 0);
        // The reference's own points that the estimate does not cover carry its colour, in every panel.
        let top_view_hits = reference
            .poses
            .iter()
            .filter(|p| {
                pixel_at(&with, layout.top_view.project(p.translation.x, p.translation.z)) == REFERENCE
            })
            .count();
        assert!(top_view_hits > reference.len() / 2, "{top_view_hits}");
        for (component, axes) in layout.over_time.iter().enumerate() {
            let hits = reference
                .timestamps
                .iter()
                .zip(&reference.poses)
                .filter(|(t, p)| {
                    let (u, v) = axes.project(*t - layout.time_origin, p.translation[component]);
                    pixel_at(&with, (u, v)) == REFERENCE
                })
                .count();
            assert!(hits > 0, "panel {component}");
        }
    }

    #[test]
    fn empty_or_unusable_trajectories_are_errors_naming_the_file() {
        let path = temp_path("empty");
        let err = write_plot(&path, &Trajectory::default(), None, &[]).unwrap_err();
        let message = format!("{err:#}");
        assert!(message.contains("estimate trajectory is empty"), "{message}");
        assert!(message.contains(&path.display().to_string()), "{message}");
        assert!(!path.exists());

        let estimate = circle(1.0, [0.0; 3]);
        let err = render(&estimate, Some(&Trajectory::default()), &[]).unwrap_err();
        assert!(err.to_string().contains("reference trajectory is empty"), "{err}");

        let all_nan = trajectory(&[[f64::NAN; 3], [f64::NAN, 0.0, f64::INFINITY]]);
        let err = render(&all_nan, None, &[]).unwrap_err();
        assert!(
            err.to_string()
                .contains("no sample with a finite time and position"),
            "{err}"
        );

        let mut mismatched = circle(1.0, [0.0; 3]);
        mismatched.timestamps.pop();
        let err = render(&mismatched, None, &[]).unwrap_err();
        assert!(err.to_string().contains("39 timestamps for 40 poses"), "{err}");
    }

    #[test]
    fn single_pose_and_zero_extent_still_plot() {
        let single = trajectory(&[[1.0, 2.0, 3.0]]);
        let path = temp_path("single");
        write_plot(&path, &single, Some(&single), &["one pose".to_owned()]).unwrap();
        assert_eq!(
            image::open(&path).unwrap().to_rgb8().dimensions(),
            (WIDTH, HEIGHT)
        );
        std::fs::remove_file(&path).unwrap();

        let (image, layout) = render(&single, None, &[]).unwrap();
        assert_eq!(pixel_at(&image, layout.top_view.project(1.0, 3.0)), ESTIMATE);
        for (axes, c) in layout.over_time.iter().zip([1.0, 2.0, 3.0]) {
            assert!(axes.x.span() > 0.0 && axes.y.span() > 0.0);
            assert_eq!(pixel_at(&image, axes.project(0.0, c)), ESTIMATE);
        }

        let still = trajectory(&[[4.0, 0.0, -2.0]; 5]);
        let (image, layout) = render(&still, None, &[]).unwrap();
        assert!(layout.top_view.x.span() > 0.0 && layout.top_view.y.span() > 0.0);
        assert_eq!(pixel_at(&image, layout.top_view.project(4.0, -2.0)), ESTIMATE);
    }

    #[test]
    fn non_finite_samples_are_skipped() {
        let mut positions: Vec<[f64; 3]> = (0..10).map(|i| [i as f64, 0.0, 0.5 * i as f64]).collect();
        positions[3] = [f64::NAN, 0.0, 1.5];
        positions[6][1] = f64::INFINITY;
        let mut estimate = trajectory(&positions);
        estimate.timestamps[8] = f64::NAN;
        let (image, layout) = render(&estimate, None, &[]).unwrap();
        // The finite values set the ranges; the skipped ones do not stretch them.
        assert!(layout.top_view.x.lo > -1.0 && layout.top_view.x.hi < 10.0);
        assert!(layout.over_time[1].y.span() < 2.0);
        assert_eq!(pixel_at(&image, layout.top_view.project(9.0, 4.5)), ESTIMATE);
        // Sample 6 has a non-finite y only: it still shows in the top view and the x panel.
        assert_eq!(pixel_at(&image, layout.top_view.project(6.0, 3.0)), ESTIMATE);
        let t6 = estimate.timestamps[6] - layout.time_origin;
        assert_eq!(pixel_at(&image, layout.over_time[0].project(t6, 6.0)), ESTIMATE);
    }

    #[test]
    fn titles_and_legend_are_drawn_as_text() {
        let estimate = circle(1.0, [0.0; 3]);
        let header_text = |image: &RgbImage| {
            (0..u32::try_from(LEGEND_LEFT).unwrap())
                .flat_map(|x| (0..40).map(move |y| (x, y)))
                .filter(|&(x, y)| *image.get_pixel(x, y) == TEXT)
                .count()
        };
        let (plain, _) = render(&estimate, None, &[]).unwrap();
        assert_eq!(header_text(&plain), 0);
        let (titled, _) = render(&estimate, None, &["ATE 0.031 m (1.2 % of path)".to_owned()]).unwrap();
        assert!(header_text(&titled) > 100);
        // The legend's estimate swatch sits at the top right.
        assert_eq!(
            *titled.get_pixel(u32::try_from(LEGEND_LEFT).unwrap() + 5, 19),
            ESTIMATE
        );
    }

    #[test]
    fn unwritable_path_is_named_in_the_error() {
        let path = std::env::temp_dir()
            .join("dvo360-app-plot-no-such-dir")
            .join("plot.png");
        let err = write_plot(&path, &circle(1.0, [0.0; 3]), None, &[]).unwrap_err();
        let message = format!("{err:#}");
        assert!(
            message.contains("cannot write the plot") && message.contains("plot.png"),
            "{message}"
        );
    }

    #[test]
    fn ticks_are_round_and_labelled_with_needed_decimals() {
        let (values, step) = ticks(Range { lo: -0.05, hi: 1.05 });
        assert!((step - 0.2).abs() < 1e-12);
        assert_eq!(values.len(), 6);
        let labels: Vec<String> = values.iter().map(|&v| tick_label(v, step)).collect();
        assert_eq!(labels, ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
        let (values, step) = ticks(Range { lo: -130.0, hi: 20.0 });
        assert!((step - 20.0).abs() < 1e-12);
        assert_eq!(tick_label(values[0], step), "-120");
        assert_eq!(tick_label(-1e-17, 0.5), "0.0");
        assert!(ticks(Range { lo: 1.0, hi: 1.0 }).0.is_empty());
    }

    #[test]
    fn font_glyphs_are_well_formed_and_unique() {
        for (i, (c, rows)) in FONT.iter().enumerate() {
            for row in rows {
                assert_eq!(row.len(), GLYPH_WIDTH, "{c:?}");
                assert!(row.bytes().all(|b| b == b'#' || b == b'.'), "{c:?}");
            }
            assert!(FONT[..i].iter().all(|(k, _)| k != c), "{c:?} twice");
            assert_eq!(*c == ' ', rows.iter().all(|r| !r.contains('#')), "{c:?}");
        }
        assert_eq!(FONT[0].0, ' ');
        for c in ' '..='~' {
            assert!(FONT.iter().any(|(k, _)| *k == c), "{c:?} missing");
        }
        assert_eq!(glyph('€'), glyph('?'));
    }
}
