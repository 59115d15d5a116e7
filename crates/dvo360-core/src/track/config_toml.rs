//! A [`TrackConfig`] from the text of a TOML file of `field = value` lines.

use super::config::TrackConfig;
use crate::{Error, Result};

impl TrackConfig {
    /// Reads a configuration from the text of a TOML file named `input` (used in error messages): an optional
    /// `preset = "name"` to start from (else the default), then `field = value` for any of
    /// [`super::FIELDS`], with numbers, booleans or names in quotes. The caller reads the file.
    pub fn from_toml(text: &str, input: &str) -> Result<Self> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| Error::ConfigSyntax {
            input: input.to_owned(),
            message: e.message().to_owned(),
        })?;
        let mut out = match table.get("preset") {
            Some(toml::Value::String(name)) => Self::preset(name)?,
            Some(other) => {
                return Err(Error::InvalidConfig {
                    field: "preset".to_owned(),
                    value: format!("{other:?}"),
                    expected: "a preset name in quotes",
                });
            }
            None => Self::default(),
        };
        for (key, value) in table.iter().filter(|(k, _)| k.as_str() != "preset") {
            let text = match value {
                toml::Value::String(s) => s.clone(),
                toml::Value::Integer(i) => i.to_string(),
                toml::Value::Float(f) => f.to_string(),
                toml::Value::Boolean(b) => b.to_string(),
                other => {
                    return Err(Error::InvalidConfig {
                        field: key.clone(),
                        value: format!("{other:?}"),
                        expected: "a number, a boolean or a name",
                    });
                }
            };
            out.set(key, &text)?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn bad_files_name_what_is_wrong() {
        let message = |text: &str| TrackConfig::from_toml(text, "bad.toml").unwrap_err().to_string();
        assert!(message("patches_per_frame = ").contains("bad.toml"));
        assert!(message("preset = 3").contains("preset"));
        assert!(message("preset = \"slow\"").contains("slow"));
        assert!(message("patch_lifetime = \"long\"").contains("patch_lifetime"));
        assert!(message("patch_lifetime = [1, 2]").contains("patch_lifetime"));
        assert!(message("colour = \"red\"").contains("colour"));
    }
}
