//! A tracker configuration from a preset name or a TOML file, the same way in every front end.

use std::path::Path;

use dvo360_core::track::TrackConfig;

/// The configuration used when none is named: the preset `default`.
pub const DEFAULT_CONFIG: &str = "default";

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The name ends in `.toml` but no such file exists.
    #[error("configuration file {0} does not exist")]
    Missing(String),
    /// The file exists but could not be read. (The message includes the cause, which is therefore no
    /// `source`: a caller printing the chain would repeat it.)
    #[error("reading the configuration {path}: {error}")]
    Read {
        /// The file.
        path: String,
        /// What went wrong.
        error: std::io::Error,
    },
    /// The file's text is not a valid configuration.
    #[error("{path}: {error}")]
    File {
        /// The file.
        path: String,
        /// What is wrong in it.
        error: dvo360_core::Error,
    },
    /// The name is no preset.
    #[error(transparent)]
    Preset(dvo360_core::Error),
}

/// Loads `config`: a TOML file if one exists at that path, else a preset name (a name ending in `.toml` must
/// be an existing file).
pub fn load_config(config: &Path) -> Result<TrackConfig, ConfigError> {
    let name = config.display().to_string();
    if config.is_file() {
        let text = std::fs::read_to_string(config).map_err(|error| ConfigError::Read {
            path: name.clone(),
            error,
        })?;
        TrackConfig::from_toml(&text, &name).map_err(|error| ConfigError::File { path: name, error })
    } else if config.extension().is_some_and(|e| e == "toml") {
        Err(ConfigError::Missing(name))
    } else {
        TrackConfig::preset(&name).map_err(ConfigError::Preset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_the_preset_named_default() {
        assert_eq!(
            load_config(Path::new(DEFAULT_CONFIG)).unwrap(),
            TrackConfig::preset("default").unwrap()
        );
        assert_eq!(TrackConfig::default(), TrackConfig::preset("default").unwrap());
    }

    #[test]
    fn files_presets_and_their_errors() {
        let dir = std::env::temp_dir().join(format!("dvo360-app-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("c.toml");
        std::fs::write(&file, "preset = \"fast\"\nseed = 3\n").unwrap();
        let config = load_config(&file).unwrap();
        assert_eq!((config.patches_per_frame, config.seed), (48, 3));
        std::fs::write(&file, "seed = \"many\"\n").unwrap();
        let e = load_config(&file).unwrap_err().to_string();
        assert!(e.contains("c.toml") && e.contains("seed"), "{e}");
        let e = load_config(&dir.join("missing.toml")).unwrap_err();
        assert!(matches!(e, ConfigError::Missing(_)), "{e}");
        let e = load_config(Path::new("slow")).unwrap_err().to_string();
        assert!(e.contains("slow") && e.contains("default, fast"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
