//! A [`TrackConfig`] from the text of a TOML file of `field = value` lines.

use super::config::TrackConfig;
use super::config_serde::Input;
use crate::{Error, Result};

impl TrackConfig {
    /// Reads a configuration from the text of a TOML file named `input` (used in error messages): an optional
    /// `preset = "name"` to start from (else the default), then `field = value` for any of the fields
    /// [`TrackConfig::fields`] names, with numbers, or names (or numbers) in quotes. The result is checked with
    /// [`TrackConfig::validate`]. The caller reads the file.
    pub fn from_toml(text: &str, input: &str) -> Result<Self> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| Error::ConfigSyntax {
            input: input.to_owned(),
            message: e.message().to_owned(),
        })?;
        let base = match table.get("preset") {
            Some(toml::Value::String(name)) => Self::preset(name)?,
            Some(other) => {
                return Err(Error::InvalidConfig {
                    field: "preset".to_owned(),
                    value: format!("{other:?}"),
                    expected: "a preset name in quotes".into(),
                });
            }
            None => Self::default(),
        };
        base.with(
            table
                .iter()
                .filter(|(key, _)| key.as_str() != "preset")
                .map(|(key, value)| (key.as_str(), Input::Toml(value))),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ba::ResidualMode;
    use crate::track::{FeatureBuffer, FlowThresholds, PatchSelection, RejectedFrames};

    #[test]
    fn a_file_starts_from_its_preset_and_sets_its_fields() {
        let config =
            TrackConfig::from_toml("preset = \"fast\"\npatches_per_frame = 32\nseed = 3\n", "c.toml")
                .unwrap();
        let mut expected = TrackConfig::preset("fast").unwrap();
        expected.patches_per_frame = 32;
        expected.seed = 3;
        assert_eq!(config, expected);
        assert_eq!(
            TrackConfig::from_toml("", "empty.toml").unwrap(),
            TrackConfig::default()
        );
    }

    #[test]
    fn every_field_round_trips_through_a_file() {
        let mut c = TrackConfig::preset("fast").unwrap();
        c.keyframe_threshold = 12.25;
        c.motion_damping = 0.3;
        c.patch_selection = PatchSelection::Random;
        c.residual_mode = ResidualMode::Reference;
        c.feature_buffer = FeatureBuffer::Reference;
        c.rejected_frames = RejectedFrames::Chain;
        c.flow_thresholds = FlowThresholds::Reference;
        c.seed = 7;
        // Counts and reals as TOML numbers, choices as TOML strings.
        let text: String = c
            .fields()
            .into_iter()
            .map(|(k, v)| match v.parse::<f64>() {
                Ok(_) => format!("{k} = {v}\n"),
                Err(_) => format!("{k} = \"{v}\"\n"),
            })
            .collect();
        assert!(text.contains("motion_damping = 0.3\n") && text.contains("feature_buffer = \"reference\""));
        assert_eq!(TrackConfig::from_toml(&text, "all.toml").unwrap(), c);
    }

    #[test]
    fn numbers_and_names_take_the_forms_of_before() {
        let read = |text: &str| TrackConfig::from_toml(text, "c.toml").unwrap();
        assert_eq!(read("patches_per_frame = \" 32 \"").patches_per_frame, 32);
        assert_eq!(read("patches_per_frame = 32.0").patches_per_frame, 32);
        assert_eq!(read("keyframe_threshold = 12").keyframe_threshold, 12.0);
        assert_eq!(read("keyframe_threshold = \"1e1\"").keyframe_threshold, 10.0);
        assert_eq!(read("seed = \"18446744073709551615\"").seed, u64::MAX);
        assert_eq!(
            read("patch_selection = \"Image_Gradient\"").patch_selection,
            PatchSelection::ImageGradient
        );
        // Checked once, at the end: a later field may make an earlier one valid.
        assert_eq!(
            read("init_keyframes = 30\nremoval_window = 40").init_keyframes,
            30
        );
    }

    #[test]
    fn bad_files_name_what_is_wrong() {
        let message = |text: &str| TrackConfig::from_toml(text, "bad.toml").unwrap_err().to_string();
        assert!(message("patches_per_frame = ").contains("bad.toml"));
        assert!(message("preset = 3").contains("preset"));
        assert!(message("preset = \"slow\"").contains("slow"));
        assert!(message("patch_lifetime = \"long\"").contains("patch_lifetime"));
        assert!(message("patch_lifetime = [1, 2]").contains("patch_lifetime"));
        assert!(message("colour = \"red\"").contains("colour"));
        for (text, expected) in [
            (
                "patch_lifetime = 2.5",
                "patch_lifetime = \"2.5\": expected a non-negative integer",
            ),
            ("seed = -1", "seed = \"-1\": expected a non-negative integer"),
            (
                "motion_damping = true",
                "motion_damping = \"true\": expected a number",
            ),
            (
                "feature_buffer = 3",
                "feature_buffer = \"3\": expected exact or reference",
            ),
            (
                "colour = 1",
                "unknown configuration field \"colour\": expected one of patches_per_frame, patch_lifetime,",
            ),
        ] {
            let e = message(text);
            assert!(e.contains(expected), "{e}");
        }
    }
}
