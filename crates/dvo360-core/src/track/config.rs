//! Settings of the run-time loop: the reference's presets and every knob by name.

use super::correlation::Kernel;
use crate::ba::ResidualMode;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// How the patch centres of a new frame are chosen (docs/pipeline.md §4.2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PatchSelection {
    /// `3M` random candidates, keep the `M` with the largest mean matching-feature gradient (360DVO's default).
    #[default]
    FeatureGradient,
    /// `3M` random candidates, keep the `M` with the largest 4×4-pooled image gradient (DPVO's variant).
    ImageGradient,
    /// `M` uniformly random centres.
    Random,
}

/// Where on the frame the patch centres' candidates are drawn (docs/pipeline.md §4.2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PatchDensity {
    /// The reference: uniformly over the rows and columns of the equirectangular grid, so that per solid
    /// angle the poles get far more than the horizon (a row near a pole covers a sliver of the sphere).
    #[default]
    Grid,
    /// Uniformly over the sphere between ±[`SPHERE_LATITUDE_DEG`] latitude: the row follows the arcsine of a
    /// uniform draw, so each solid angle gets its share and the stretched rows near the poles (the sky, the
    /// ground under the camera, a holder or a vehicle) get none.
    Sphere,
}

/// Latitude limit of [`PatchDensity::Sphere`], degrees.
pub const SPHERE_LATITUDE_DEG: f64 = 75.0;

/// What the correlation does at the ±π seam.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CorrelationMode {
    /// The reference: taps outside the map read zero, also across the seam.
    Reference,
    /// Columns wrap around, so a window straddling ±π reads both sides.
    #[default]
    SeamAware,
}

/// How the pose of a new frame is predicted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionModel {
    /// `T_n = exp(damping · log(T_{n−1} T_{n−2}⁻¹)) T_{n−1}`.
    #[default]
    DampedLinear,
    /// `T_n = T_{n−1}`.
    Constant,
}

/// How many frames' features are kept, and so which frames an edge may read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureBuffer {
    /// Exactly enough slots that every live edge reads its own target frame:
    /// `removal_window + patch_lifetime` slots.
    #[default]
    Exact,
    /// The reference's 32-slot ring, under which a few old edges read another frame's features (docs/pipeline.md §7.5).
    Reference,
}

/// How frames rejected by the motion probe (before initialisation) are posed in the output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RejectedFrames {
    /// Between the accepted frames around them, by timestamp: the centre on the line between theirs, the
    /// orientation on the shortest arc.
    #[default]
    Interpolate,
    /// The reference: the pose of the frame before (identity link).
    Chain,
}

/// What the two flow thresholds (`keyframe_threshold`, `motion_probe_threshold`) are measured in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowThresholds {
    /// Feature pixels at the reference's training size, 1024×512 ([`REFERENCE_FEATURE_WIDTH`] feature columns),
    /// scaled down to a narrower input's feature width, so the thresholds span the same angles as at 1024×512.
    /// From 1024×512 up they are the reference's feature pixels: scaled up, the probe threshold would exceed
    /// what one update can measure (the window reaches 3 feature pixels at level 0).
    #[default]
    Scaled,
    /// The reference: feature pixels at whatever size the input has, so a smaller input keeps fewer keyframes.
    Reference,
}

/// The number format of the feature maps kept for correlation (docs/pipeline.md §5.2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeaturePrecision {
    /// `f32`, as the encoder returns them: the exact path.
    F32,
    /// bfloat16 (8 significant bits), half the memory; the patch features stay `f32` and the dot products
    /// accumulate in `f32`.
    #[default]
    Bf16,
    /// [`FeaturePrecision::Bf16`] maps, and where the CPU has AVX-512 BF16 the patch features rounded to
    /// bfloat16 as they are correlated, for the hardware's bfloat16 dot products (docs/pipeline.md §5.2):
    /// faster at 128 channels, each product off by up to 2⁻⁷ of its magnitude instead of 2⁻⁸. Elsewhere the
    /// same as `bf16`.
    Bf16Dot,
}

/// Which of a model's graphs runs, for the encoder (`encoder_precision`, docs/pipeline.md §3.3) and the update
/// operator (`update_precision`, §6.5). The choice is the loader's (the tracking loop is the same either way);
/// it is part of the configuration so that presets, `--set` and the run statistics carry it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraphPrecision {
    /// The 8-bit graph on the CPU where the model folder has one (`graphs.encoder_int8` or `graphs.update_int8`
    /// in `model.json`), otherwise, and on CUDA, the float32 graph.
    #[default]
    Auto,
    /// The float32 graph, the one the model was exported as.
    F32,
    /// The 8-bit graph (written by `python -m export.quantize`); an error for a model without one.
    Int8,
}

/// What happens to a frame that its pixels show cannot be tracked: black, saturated or without texture
/// (docs/pipeline.md §7.10).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnusableFrames {
    /// Not encoded, not a keyframe, no patches in the bundle adjustment; posed between the frames around it.
    #[default]
    Skip,
    /// The reference: tracked like any other frame.
    Track,
}

/// What the tracker does after a frame registers poorly (docs/pipeline.md §7.11).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Recovery {
    /// A poorly registered new keyframe is withdrawn from the map (its pose interpolated) while the map
    /// before it registered well, and a prediction whose heading disagrees with the image's circular
    /// alignment to the newest keyframe is turned to the measured heading.
    #[default]
    On,
    /// The reference: every tracked frame stays a keyframe, predicted by the motion model alone.
    Off,
}

/// Loop closure (docs/pipeline.md §7.13).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Loops {
    /// Odometry only, as the reference.
    Off,
    /// Keyframes that pass a place seen long before are registered against it, and a Sim(3) pose graph over
    /// every keyframe corrects the map (the default of both presets).
    #[default]
    On,
}

/// Feature columns of the reference's training size (1024×512): where both [`FlowThresholds`] agree.
pub const REFERENCE_FEATURE_WIDTH: usize = 256;

/// Every setting of the tracker. [`TrackConfig::preset`] gives the named presets; [`TrackConfig::set`] overrides
/// one field by name from text, which is how flags and configuration files reach it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackConfig {
    /// Patches per frame `M`.
    pub patches_per_frame: usize,
    /// Patch lifetime `r`: a new keyframe is linked to this many previous keyframes.
    pub patch_lifetime: usize,
    /// The newest this many keyframes are optimised; older ones are fixed.
    pub optimization_window: usize,
    /// Edges whose source keyframe is older than this many keyframes are dropped.
    pub removal_window: usize,
    /// Culling looks at the keyframe this many places before the newest.
    pub keyframe_index: usize,
    /// A keyframe is culled when the mean flow around it is below this (feature pixels, in the units of
    /// `flow_thresholds`).
    pub keyframe_threshold: f64,
    /// When above 0, a keyframe whose flow is below `keyframe_threshold` is culled only while the last update
    /// matched the edges between its two neighbours (both ways) with at least this fraction of the mean
    /// confidence of those between it and its newer neighbour (docs/pipeline.md §7.6). The flow is computed
    /// from the estimate, which under fast motion loses scale exactly where the update cannot match across the
    /// gap; 0.7 keeps such gaps from widening (better on the broad validation set, not yet the default: it
    /// changes how the frames right after a skipped fault register). 0 (the default) culls on the flow alone,
    /// as the reference does.
    pub keyframe_match_ratio: f64,
    /// Pose prediction.
    pub motion_model: MotionModel,
    /// Damping of [`MotionModel::DampedLinear`].
    pub motion_damping: f64,
    /// Patch centre choice.
    pub patch_selection: PatchSelection,
    /// Where the patch centres' candidates are drawn.
    pub patch_density: PatchDensity,
    /// Before initialisation a frame is a keyframe only if the median probe flow reaches this (feature pixels, in
    /// the units of `flow_thresholds`).
    pub motion_probe_threshold: f64,
    /// Keyframes gathered before the initial optimisation.
    pub init_keyframes: usize,
    /// Update iterations of the initial optimisation.
    pub init_iterations: usize,
    /// Update iterations run at the end of the stream.
    pub final_iterations: usize,
    /// Update iterations after each new keyframe once initialised (the reference runs one).
    pub frame_iterations: usize,
    /// Gauss–Newton iterations per bundle-adjustment call.
    pub ba_iterations: usize,
    /// Residual seam handling in the bundle adjustment.
    pub residual_mode: ResidualMode,
    /// Correlation seam handling.
    pub correlation_mode: CorrelationMode,
    /// Feature buffer sizing.
    pub feature_buffer: FeatureBuffer,
    /// Posing of probe-rejected frames.
    pub rejected_frames: RejectedFrames,
    /// Units of `keyframe_threshold` and `motion_probe_threshold`.
    pub flow_thresholds: FlowThresholds,
    /// Seed of patch selection and initial depths.
    pub seed: u64,
    /// Number format of the stored feature pyramids the correlation reads.
    pub feature_precision: FeaturePrecision,
    /// The encoder graph the networks run.
    pub encoder_precision: GraphPrecision,
    /// The update operator's graph the networks run (`f32` by default: `auto` or `int8` take a model's 8-bit
    /// update).
    pub update_precision: GraphPrecision,
    /// The initial and the final iterations stop early once an update's mean correction `|delta|` (feature
    /// pixels, over both axes of every edge) is below this; 0 always runs them all.
    pub early_exit_delta: f64,
    /// Frames that cannot be tracked (black, saturated, without texture).
    pub unusable_frames: UnusableFrames,
    /// Withdrawal of poorly registered keyframes and heading re-alignment of the prediction.
    pub recovery: Recovery,
    /// Loop closure.
    pub loops: Loops,
    /// Megabytes (MiB) the loop closure's memory of remembered keyframes may hold (their features, about
    /// 0.9 MB a keyframe at 256×128, 3 MB at 512×256, 31 MB at 1920×960); when full, every second keyframe is
    /// forgotten. Resident memory over a long run grows by at most this much.
    pub loop_memory_mb: usize,
}

/// The preset names [`TrackConfig::preset`] accepts.
pub const PRESETS: &str = "default, fast";

impl Default for TrackConfig {
    fn default() -> Self {
        Self {
            patches_per_frame: 96,
            patch_lifetime: 13,
            optimization_window: 10,
            removal_window: 22,
            keyframe_index: 4,
            keyframe_threshold: 15.0,
            keyframe_match_ratio: 0.0,
            motion_model: MotionModel::DampedLinear,
            motion_damping: 0.5,
            patch_selection: PatchSelection::FeatureGradient,
            patch_density: PatchDensity::Grid,
            motion_probe_threshold: 2.0,
            init_keyframes: 8,
            init_iterations: 12,
            final_iterations: 12,
            frame_iterations: 1,
            ba_iterations: 2,
            residual_mode: ResidualMode::SeamAware,
            correlation_mode: CorrelationMode::SeamAware,
            feature_buffer: FeatureBuffer::Exact,
            rejected_frames: RejectedFrames::Interpolate,
            flow_thresholds: FlowThresholds::Scaled,
            seed: 0,
            feature_precision: FeaturePrecision::Bf16,
            encoder_precision: GraphPrecision::Auto,
            // The 8-bit update is 10–20 % faster at 512×256 `default` but cost a success on the broad set
            // (docs/pipeline.md §6.5), so it is asked for, not picked.
            update_precision: GraphPrecision::F32,
            early_exit_delta: 0.0,
            unusable_frames: UnusableFrames::Skip,
            recovery: Recovery::On,
            loops: Loops::On,
            loop_memory_mb: super::loops::LOOP_MEMORY_BYTES >> 20,
        }
    }
}

impl TrackConfig {
    /// A named preset: `default` (360DVO's `360.yaml`: M 96, r 13, windows 10/22) or `fast` (DPVO's `fast.yaml`
    /// sizes with 360DVO's feature-gradient patch selection: M 48, r 11, windows 7/16).
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "default" => Ok(Self::default()),
            "fast" => Ok(Self {
                patches_per_frame: 48,
                patch_lifetime: 11,
                optimization_window: 7,
                removal_window: 16,
                ..Self::default()
            }),
            _ => Err(Error::UnknownName {
                what: "configuration preset",
                name: name.to_owned(),
                expected: PRESETS,
            }),
        }
    }

    /// Checks the ranges the loop relies on.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, value: String, expected: &'static str| {
            Err(Error::InvalidConfig {
                field: field.to_owned(),
                value,
                expected: expected.into(),
            })
        };
        if self.patches_per_frame == 0 || self.patches_per_frame > 4096 {
            return bad(
                "patches_per_frame",
                self.patches_per_frame.to_string(),
                "1 to 4096",
            );
        }
        if self.patch_lifetime < 2 {
            return bad("patch_lifetime", self.patch_lifetime.to_string(), "at least 2");
        }
        if self.optimization_window < 2 {
            return bad(
                "optimization_window",
                self.optimization_window.to_string(),
                "at least 2",
            );
        }
        if self.keyframe_index < 2 {
            return bad("keyframe_index", self.keyframe_index.to_string(), "at least 2");
        }
        if self.removal_window < self.keyframe_index + 2 {
            return bad(
                "removal_window",
                self.removal_window.to_string(),
                "at least keyframe_index + 2",
            );
        }
        if self.init_keyframes < 2 || self.init_keyframes > self.removal_window {
            return bad(
                "init_keyframes",
                self.init_keyframes.to_string(),
                "2 to removal_window",
            );
        }
        if !(self.keyframe_threshold.is_finite() && self.keyframe_threshold >= 0.0) {
            return bad(
                "keyframe_threshold",
                self.keyframe_threshold.to_string(),
                "a finite number ≥ 0",
            );
        }
        if !(self.keyframe_match_ratio.is_finite() && (0.0..=1.0).contains(&self.keyframe_match_ratio)) {
            return bad(
                "keyframe_match_ratio",
                self.keyframe_match_ratio.to_string(),
                "a number in [0, 1]",
            );
        }
        if !(self.motion_damping.is_finite() && (0.0..=1.0).contains(&self.motion_damping)) {
            return bad(
                "motion_damping",
                self.motion_damping.to_string(),
                "a number in [0, 1]",
            );
        }
        if !(self.motion_probe_threshold.is_finite() && self.motion_probe_threshold >= 0.0) {
            return bad(
                "motion_probe_threshold",
                self.motion_probe_threshold.to_string(),
                "a finite number ≥ 0",
            );
        }
        if !(self.early_exit_delta.is_finite() && self.early_exit_delta >= 0.0) {
            return bad(
                "early_exit_delta",
                self.early_exit_delta.to_string(),
                "a finite number ≥ 0",
            );
        }
        if self.frame_iterations == 0 || self.frame_iterations > 16 {
            return bad("frame_iterations", self.frame_iterations.to_string(), "1 to 16");
        }
        if self.loop_memory_mb == 0 || self.loop_memory_mb > 1 << 20 {
            return bad(
                "loop_memory_mb",
                self.loop_memory_mb.to_string(),
                "1 to 1048576 (MiB)",
            );
        }
        Ok(())
    }

    /// The factor the flow thresholds are multiplied by for a feature map `feature_width` columns wide.
    #[must_use]
    pub fn flow_threshold_scale(&self, feature_width: usize) -> f64 {
        match self.flow_thresholds {
            FlowThresholds::Scaled => (feature_width as f64 / REFERENCE_FEATURE_WIDTH as f64).min(1.0),
            FlowThresholds::Reference => 1.0,
        }
    }

    /// Slots of the feature buffer.
    #[must_use]
    pub fn feature_slots(&self) -> usize {
        match self.feature_buffer {
            FeatureBuffer::Exact => self.removal_window + self.patch_lifetime,
            FeatureBuffer::Reference => 32,
        }
    }

    /// The correlation kernel `feature_precision` asks for: the fastest, with AVX-512's bfloat16 dot products
    /// where the CPU has them, only with [`FeaturePrecision::Bf16Dot`].
    #[must_use]
    pub fn correlation_kernel(&self) -> Kernel {
        match self.feature_precision {
            FeaturePrecision::Bf16Dot => Kernel::Native,
            FeaturePrecision::F32 | FeaturePrecision::Bf16 => Kernel::NativeWidening,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_match_the_reference_tables() {
        let d = TrackConfig::preset("default").unwrap();
        assert_eq!(
            (
                d.patches_per_frame,
                d.patch_lifetime,
                d.optimization_window,
                d.removal_window
            ),
            (96, 13, 10, 22)
        );
        assert_eq!(d.keyframe_threshold, 15.0);
        let f = TrackConfig::preset("fast").unwrap();
        assert_eq!(
            (
                f.patches_per_frame,
                f.patch_lifetime,
                f.optimization_window,
                f.removal_window
            ),
            (48, 11, 7, 16)
        );
        assert!(TrackConfig::preset("slow").is_err());
        assert_eq!(d.feature_slots(), 35);
    }

    #[test]
    fn fields_round_trip_through_set() {
        let mut c = TrackConfig::preset("fast").unwrap();
        c.patch_selection = PatchSelection::Random;
        c.patch_density = PatchDensity::Sphere;
        c.residual_mode = ResidualMode::Reference;
        c.feature_buffer = FeatureBuffer::Reference;
        c.rejected_frames = RejectedFrames::Chain;
        c.flow_thresholds = FlowThresholds::Reference;
        c.feature_precision = FeaturePrecision::F32;
        c.encoder_precision = GraphPrecision::Int8;
        c.update_precision = GraphPrecision::Auto;
        c.early_exit_delta = 0.125;
        c.unusable_frames = UnusableFrames::Track;
        c.recovery = Recovery::Off;
        c.loops = Loops::Off;
        c.loop_memory_mb = 48;
        c.frame_iterations = 3;
        c.keyframe_match_ratio = 0.7;
        let mut d = TrackConfig::default();
        for (k, v) in c.fields() {
            d.set(k, &v).unwrap();
        }
        assert_eq!(c, d);
        let names: Vec<_> = c.fields().into_iter().map(|(k, _)| k).collect();
        assert_eq!(names.len(), 31);
        assert_eq!(
            names[..3],
            ["patches_per_frame", "patch_lifetime", "optimization_window"]
        );
        assert_eq!(names.last(), Some(&"loop_memory_mb"));
    }

    #[test]
    fn fields_write_the_text_of_before() {
        let c = TrackConfig {
            seed: u64::MAX,
            ..TrackConfig::default()
        };
        let text = c.fields();
        let value = |name: &str| text.iter().find(|(k, _)| *k == name).map(|(_, v)| v.as_str());
        assert_eq!(value("patches_per_frame"), Some("96"));
        assert_eq!(value("keyframe_threshold"), Some("15"));
        assert_eq!(value("motion_damping"), Some("0.5"));
        assert_eq!(value("motion_model"), Some("damped_linear"));
        assert_eq!(value("residual_mode"), Some("seam_aware"));
        assert_eq!(value("seed"), Some("18446744073709551615"));
    }

    #[test]
    fn every_choice_reads_back_its_own_name_in_any_case() {
        let choices: [(&str, &[&str], &str); 14] = [
            (
                "motion_model",
                &["damped_linear", "constant"],
                "damped_linear or constant",
            ),
            (
                "patch_selection",
                &["feature_gradient", "image_gradient", "random"],
                "feature_gradient, image_gradient or random",
            ),
            (
                "residual_mode",
                &["reference", "seam_aware"],
                "reference or seam_aware",
            ),
            (
                "correlation_mode",
                &["reference", "seam_aware"],
                "reference or seam_aware",
            ),
            ("feature_buffer", &["exact", "reference"], "exact or reference"),
            (
                "rejected_frames",
                &["interpolate", "chain"],
                "interpolate or chain",
            ),
            ("flow_thresholds", &["scaled", "reference"], "scaled or reference"),
            (
                "feature_precision",
                &["f32", "bf16", "bf16_dot"],
                "f32, bf16 or bf16_dot",
            ),
            ("encoder_precision", &["auto", "f32", "int8"], "auto, f32 or int8"),
            ("update_precision", &["auto", "f32", "int8"], "auto, f32 or int8"),
            ("unusable_frames", &["skip", "track"], "skip or track"),
            ("recovery", &["on", "off"], "on or off"),
            ("loops", &["off", "on"], "off or on"),
            ("patch_density", &["grid", "sphere"], "grid or sphere"),
        ];
        for (field, names, expected) in choices {
            let mut seen = Vec::new();
            for name in names {
                let mut c = TrackConfig::default();
                c.set(field, &format!(" {} ", name.to_uppercase())).unwrap();
                let written = c.fields().into_iter().find(|(k, _)| *k == field).unwrap().1;
                assert_eq!(&written, name);
                assert!(!seen.contains(&c), "{field} = {name} is not a value of its own");
                seen.push(c);
            }
            let e = TrackConfig::default()
                .set(field, "none_of_them")
                .unwrap_err()
                .to_string();
            assert_eq!(
                e,
                format!("configuration field {field} = \"none_of_them\": expected {expected}")
            );
        }
    }

    #[test]
    fn flow_thresholds_scale_with_the_feature_width() {
        let mut c = TrackConfig::default();
        // 512x256 input: 128 feature columns, half the reference's, so half the feature pixels.
        assert_eq!(c.flow_threshold_scale(128), 0.5);
        assert_eq!(c.flow_threshold_scale(64), 0.25);
        // Both units agree from the reference's training size up (1920x960: 480 columns).
        assert_eq!(c.flow_threshold_scale(480), 1.0);
        assert_eq!(c.flow_threshold_scale(REFERENCE_FEATURE_WIDTH), 1.0);
        c.set("flow_thresholds", "reference").unwrap();
        assert_eq!(c.flow_threshold_scale(128), 1.0);
        assert_eq!(c.flow_threshold_scale(480), 1.0);
        let e = c.set("flow_thresholds", "degrees").unwrap_err().to_string();
        assert!(
            e.contains("flow_thresholds") && e.contains("scaled or reference"),
            "{e}"
        );
    }

    #[test]
    fn bad_values_name_the_field() {
        let mut c = TrackConfig::default();
        let e = c.set("patches_per_frame", "many").unwrap_err().to_string();
        assert!(e.contains("patches_per_frame") && e.contains("many"), "{e}");
        let e = c.set("patch_selection", "best").unwrap_err().to_string();
        assert!(e.contains("feature_gradient"), "{e}");
        let e = c.set("colour", "red").unwrap_err().to_string();
        assert_eq!(
            e,
            "unknown configuration field \"colour\": expected one of patches_per_frame, patch_lifetime, \
             optimization_window, removal_window, keyframe_index, keyframe_threshold, keyframe_match_ratio, \
             motion_model, motion_damping, patch_selection, patch_density, motion_probe_threshold, init_keyframes, init_iterations, \
             final_iterations, frame_iterations, ba_iterations, residual_mode, correlation_mode, feature_buffer, \
             rejected_frames, flow_thresholds, seed, feature_precision, encoder_precision, update_precision, \
             early_exit_delta, unusable_frames, recovery, loops, loop_memory_mb"
        );
        assert!(c.set("patches_per_frame", "0").is_err());
        let e = c.set("seed", "-1").unwrap_err().to_string();
        assert_eq!(
            e,
            "configuration field seed = \"-1\": expected a non-negative integer"
        );
        let e = c.set("motion_damping", "half").unwrap_err().to_string();
        assert_eq!(
            e,
            "configuration field motion_damping = \"half\": expected a number"
        );
        for bad in ["1.5", "-0.1", "NaN"] {
            let e = c.set("keyframe_match_ratio", bad).unwrap_err().to_string();
            assert!(e.contains("keyframe_match_ratio") && e.contains("[0, 1]"), "{e}");
        }
        let e = c.set("motion_damping", "2").unwrap_err().to_string();
        assert_eq!(
            e,
            "configuration field motion_damping = \"2\": expected a number in [0, 1]"
        );
        assert_eq!(
            c,
            TrackConfig::default(),
            "a failed set leaves the configuration as it was"
        );
        for bad in ["-0.1", "inf", "NaN"] {
            let e = c.set("early_exit_delta", bad).unwrap_err().to_string();
            assert!(
                e.contains("early_exit_delta") && e.contains("finite number"),
                "{e}"
            );
        }
        for bad in ["0", "17", "-1", "1.5"] {
            let e = c.set("frame_iterations", bad).unwrap_err().to_string();
            assert!(e.contains("frame_iterations"), "{e}");
        }
        for bad in ["0", "-1", "1.5", "2000000"] {
            let e = c.set("loop_memory_mb", bad).unwrap_err().to_string();
            assert!(e.contains("loop_memory_mb"), "{e}");
        }
        c.set("loop_memory_mb", "64").unwrap();
        assert_eq!(c.loop_memory_mb, 64);
        c.loop_memory_mb = TrackConfig::default().loop_memory_mb;
        c.set("keyframe_threshold", " 1e1 ").unwrap();
        c.set("seed", "+5").unwrap();
        assert_eq!((c.keyframe_threshold, c.seed), (10.0, 5));
    }
}
