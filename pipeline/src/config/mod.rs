//! Typed configuration (`config.toml`), with defaults and validation.
//!
//! Search order when no file is named: `$ALTIFUSE_CONFIG`, then
//! `./config.toml`, then the built-in defaults (identical to the
//! repository's `config.toml`). Unknown keys are errors; so is a rate of 0,
//! a sea-level pressure outside 30 000–120 000 Pa (in hPa, say), and a noise
//! or std beyond its bound (no accepted value may make an estimate that is
//! not finite: `stages/tests/config_bounds.rs`); every such error names the key.

mod estimator;
mod filter;
mod iio;
mod runtime;
mod source;
mod steps;
mod xsens;

pub use estimator::*;
pub use filter::*;
pub use iio::*;
pub use runtime::*;
pub use source::*;
pub use steps::*;
pub use xsens::*;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub source: SourceConfig,
    pub calibration: CalibrationConfig,
    pub orientation: OrientationConfig,
    pub barometer: BarometerConfig,
    pub filter: FilterConfig,
    pub ipc: IpcConfig,
    pub daemon: DaemonConfig,
    pub stages: StagesConfig,
    pub steps: StepsConfig,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("config file {}: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    #[error("config{}: `{key}` {problem}", at(path))]
    Invalid {
        path: Option<PathBuf>,
        key: String,
        problem: String,
    },
}

fn at(path: &Option<PathBuf>) -> String {
    match path {
        Some(p) => format!(" file {}", p.display()),
        None => String::new(),
    }
}

/// A validation failure before the file name is known.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub key: String,
    pub problem: String,
}

impl Invalid {
    pub fn new(key: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            problem: problem.into(),
        }
    }
}

/// `v` for a message: as Rust writes it, but in exponent form when that
/// would be long (`1e308`, not 309 digits).
pub fn shown(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e9).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Checks that `v` is finite and > 0, naming `key` otherwise.
pub fn positive(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!("must be a positive number, got {}", shown(v)),
        ))
    }
}

/// Checks that `v` is finite and >= 0.
pub fn non_negative(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!("must be a number >= 0, got {}", shown(v)),
        ))
    }
}

/// Checks that `v` is at most `max` (`unit` follows it in the message). The
/// noise and std keys have one, beside their lower bound: generous for any
/// sensor, and small enough that no accepted value overflows the filter's
/// variances (`filter.baro_noise_m = 1e200` wrote NaN stds).
pub fn at_most(key: &str, v: f64, max: f64, unit: &str) -> Result<(), Invalid> {
    if v <= max {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!("must be at most {max}{unit}, got {}", shown(v)),
        ))
    }
}

impl Config {
    /// Parses TOML text; `path` is only for messages.
    pub fn from_toml(text: &str, path: Option<&Path>) -> Result<Self, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path
                .map(Path::to_path_buf)
                .unwrap_or_else(|| "<inline>".into()),
            message: e.to_string().trim_end().to_string(),
        })?;
        cfg.validate().map_err(|i| ConfigError::Invalid {
            path: path.map(Path::to_path_buf),
            key: i.key,
            problem: i.problem,
        })?;
        Ok(cfg)
    }

    /// Loads `path`, or searches when it is `None` (see the module docs).
    pub fn load(path: Option<&Path>) -> Result<(Self, Option<PathBuf>), ConfigError> {
        let chosen = match path {
            Some(p) => Some(p.to_path_buf()),
            None => match std::env::var_os("ALTIFUSE_CONFIG") {
                Some(p) if !p.is_empty() => Some(PathBuf::from(p)),
                _ => {
                    let local = PathBuf::from("config.toml");
                    local.is_file().then_some(local)
                }
            },
        };
        match chosen {
            None => Ok((Config::default(), None)),
            Some(p) => {
                let bytes = std::fs::read(&p).map_err(|source| ConfigError::Read {
                    path: p.clone(),
                    source,
                })?;
                let text = String::from_utf8(bytes).map_err(|e| {
                    // where, so that the one bad byte can be found and fixed
                    let at = e.utf8_error().valid_up_to();
                    let before = &e.as_bytes()[..at];
                    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
                    let col = at - before.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1) + 1;
                    ConfigError::Parse {
                        path: p.clone(),
                        message: format!(
                            "not UTF-8 at byte offset {at} (line {line}, column {col}): a TOML file is UTF-8 text (saved in another encoding?)"
                        ),
                    }
                })?;
                Ok((Self::from_toml(&text, Some(&p))?, Some(p)))
            }
        }
    }

    pub fn validate(&self) -> Result<(), Invalid> {
        self.source.validate()?;
        self.calibration.validate()?;
        self.orientation.validate()?;
        self.barometer.validate()?;
        self.filter.validate()?;
        self.ipc.validate()?;
        self.daemon.validate()?;
        self.stages.validate()?;
        self.steps.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repository_config_toml_is_the_default() {
        let text = include_str!("../../../config.toml");
        let cfg = Config::from_toml(text, Some(Path::new("config.toml"))).unwrap();
        assert_eq!(cfg, Config::default());
    }

    /// A config saved in Latin-1 said only "stream did not contain valid
    /// UTF-8", without where.
    #[test]
    fn a_config_that_is_not_utf8_names_the_byte() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("latin1.toml");
        // byte 20, line 2, column 12: the é of "café" in Latin-1
        std::fs::write(&p, b"[source]\nkind = \"caf\xe9\"\n").unwrap();
        let e = Config::load(Some(&p)).unwrap_err().to_string();
        assert!(e.contains("latin1.toml"), "{e}");
        assert!(
            e.contains("byte offset 20") && e.contains("line 2, column 12"),
            "{e}"
        );
    }

    #[test]
    fn unknown_key_is_named() {
        let e = Config::from_toml("[filter]\nmode = \"paper\"\nbogus_key = 1\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("bogus_key"), "{e}");
    }

    #[test]
    fn zero_rate_is_named() {
        let e = Config::from_toml("[source]\nimu_rate_hz = 0\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("source.imu_rate_hz"), "{e}");
    }

    #[test]
    fn a_barometer_delay_out_of_range_is_named() {
        for bad in ["-1.0", "10.5", "nan"] {
            let e = Config::from_toml(&format!("[filter]\nbaro_delay_s = {bad}\n"), None)
                .unwrap_err()
                .to_string();
            assert!(e.contains("filter.baro_delay_s"), "{bad}: {e}");
        }
        let ok = Config::from_toml("[filter]\nbaro_delay_s = 3.0\n", None).unwrap();
        assert_eq!(ok.filter.baro_delay_s, 3.0);
    }

    #[test]
    fn a_sea_level_pressure_in_hpa_is_named_with_a_hint() {
        let e = Config::from_toml("[barometer]\nsea_level_pa = 1013.25\n", None)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "config: `barometer.sea_level_pa` must be within [30000, 120000] Pa, got 1013.25 \
             (that looks like hPa: 1013.25 hPa is 101325 Pa)"
        );
        for bad in ["0.0", "-101325.0", "1e9", "nan", "29999.0", "120001.0"] {
            let e = Config::from_toml(&format!("[barometer]\nsea_level_pa = {bad}\n"), None)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("barometer.sea_level_pa") && !e.contains("hPa:"),
                "{bad}: {e}"
            );
        }
        for ok in ["30000.0", "101325", "120000.0"] {
            Config::from_toml(&format!("[barometer]\nsea_level_pa = {ok}\n"), None).unwrap();
        }
    }

    #[test]
    fn a_noise_too_large_to_compute_with_is_named() {
        let e = Config::from_toml("[filter]\nbaro_noise_m = 1e200\n", None)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "config: `filter.baro_noise_m` must be at most 100 m, got 1e200"
        );
        let ok = Config::from_toml("[filter]\nbaro_noise_m = 100.0\n", None).unwrap();
        assert_eq!(ok.filter.baro_noise_m, 100.0);
    }

    #[test]
    fn long_numbers_are_shown_short() {
        for (v, want) in [
            (1e308, "1e308"),
            (-1e200, "-1e200"),
            (2e7, "20000000"),
            (1013.25, "1013.25"),
            (0.0, "0"),
            (1e-9, "1e-9"),
            (f64::NAN, "NaN"),
            (f64::INFINITY, "inf"),
        ] {
            assert_eq!(shown(v), want);
        }
    }

    #[test]
    fn missing_file_is_named() {
        let e = Config::load(Some(Path::new("/no/such/altifuse.toml")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/no/such/altifuse.toml"), "{e}");
    }
}
