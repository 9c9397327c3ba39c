//! Configuration: `config/default.toml` (compiled in) layered with an optional user file, then
//! validated into typed [`Settings`]. Command-line flags override the result in `main`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// The defaults, exactly as shipped in `config/default.toml`.
pub const DEFAULT_TOML: &str = include_str!("../../config/default.toml");

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The TOML is malformed or has unknown or mistyped keys.
    #[error("invalid configuration in {origin}: {message}")]
    Parse {
        /// Where the text came from.
        origin: String,
        /// What the parser said.
        message: String,
    },
    /// A value is out of its documented range.
    #[error("invalid configuration value `{key}`: {message}")]
    Invalid {
        /// Dotted key.
        key: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// Raw configuration as it appears in TOML.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[server]`.
    pub server: ServerConfig,
}

/// `[server]` section.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// Listen address.
    pub bind: String,
    /// Recordings folder.
    pub recordings: PathBuf,
    /// Operator token (empty: environment or generated).
    pub token: String,
}

/// Validated settings the rest of the server sees.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Listen address.
    pub bind: SocketAddr,
    /// Recordings folder.
    pub recordings: PathBuf,
    /// Operator token from the file, if set.
    pub token: Option<String>,
}

fn merge(base: &mut toml::Value, overlay: toml::Value) {
    match (base, overlay) {
        (toml::Value::Table(base), toml::Value::Table(overlay)) => {
            for (key, value) in overlay {
                match base.get_mut(&key) {
                    Some(existing) => merge(existing, value),
                    None => {
                        base.insert(key, value);
                    }
                }
            }
        }
        (base, overlay) => *base = overlay,
    }
}

fn parse_value(text: &str, origin: &str) -> Result<toml::Value, ConfigError> {
    text.parse::<toml::Table>()
        .map(toml::Value::Table)
        .map_err(|e| ConfigError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })
}

impl Config {
    /// Parses the defaults layered with `overlay_toml` (the text of a user file).
    ///
    /// # Errors
    /// [`ConfigError::Parse`] for malformed TOML or unknown keys.
    pub fn from_layers(overlay_toml: Option<(&str, &str)>) -> Result<Self, ConfigError> {
        let mut value = parse_value(DEFAULT_TOML, "config/default.toml")?;
        let mut origin = "config/default.toml".to_owned();
        if let Some((text, name)) = overlay_toml {
            merge(&mut value, parse_value(text, name)?);
            origin = name.to_owned();
        }
        value
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse {
                origin,
                message: e.to_string(),
            })
    }

    /// Loads the defaults, layered with the file at `path` if given.
    ///
    /// # Errors
    /// [`ConfigError`] if the file cannot be read or parsed.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            None => Self::from_layers(None),
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
                    path: path.to_owned(),
                    source,
                })?;
                Self::from_layers(Some((&text, &path.display().to_string())))
            }
        }
    }

    /// Validates into [`Settings`].
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad key.
    pub fn validate(&self) -> Result<Settings, ConfigError> {
        let bind = self
            .server
            .bind
            .parse::<SocketAddr>()
            .map_err(|e| ConfigError::Invalid {
                key: "server.bind",
                message: format!("`{}` is not an address:port ({e})", self.server.bind),
            })?;
        let token = Some(self.server.token.trim().to_owned()).filter(|t| !t.is_empty());
        Ok(Settings {
            bind,
            recordings: self.server.recordings.clone(),
            token,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_parse_and_validate() {
        let settings = Config::from_layers(None).unwrap().validate().unwrap();
        assert_eq!(settings.bind.to_string(), "127.0.0.1:8080");
        assert_eq!(settings.token, None);
    }

    #[test]
    fn an_overlay_changes_only_the_keys_it_names() {
        let cfg = Config::from_layers(Some(("[server]\nbind = \"127.0.0.1:9000\"\n", "user.toml")))
            .unwrap();
        assert_eq!(cfg.server.bind, "127.0.0.1:9000");
        assert_eq!(cfg.server.recordings, PathBuf::from("recordings"));
    }

    #[test]
    fn unknown_keys_are_rejected_with_the_file_name() {
        let err = Config::from_layers(Some(("[server]\nbnd = \"x\"\n", "user.toml"))).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("user.toml") && msg.contains("bnd"), "{msg}");
    }

    #[test]
    fn a_bad_address_names_the_key() {
        let cfg = Config::from_layers(Some(("[server]\nbind = \"nowhere\"\n", "u.toml"))).unwrap();
        let msg = cfg.validate().unwrap_err().to_string();
        assert!(msg.contains("server.bind"), "{msg}");
    }
}
