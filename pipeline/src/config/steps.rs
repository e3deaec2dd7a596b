//! `[steps]`: the step classifier (issue 6), as used by `altifuse steps`
//! and `altifuse replay --events`.

use serde::{Deserialize, Serialize};

use super::{non_negative, positive, Invalid};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StepsConfig {
    /// Floor height, m: when set, transits are also counted in floors.
    /// Unset (the default): transits only.
    pub floor_height_m: Option<f64>,
    /// Two flights of stairs the same way with a landing pause shorter than
    /// this between them (and nothing else on the landing) are one transit,
    /// reported this long after the arrival; 0 = every flight its own, s.
    pub landing_max_s: f64,
}

/// The smallest floor height the classifier takes: half a floor is its
/// smallest transit, and a change under its plateau band (0.4 m, the range a
/// floor's height may wander in) cannot be told from the wander.
pub const MIN_FLOOR_HEIGHT_M: f64 = 0.8;

impl Default for StepsConfig {
    fn default() -> Self {
        Self {
            floor_height_m: None,
            landing_max_s: 8.0,
        }
    }
}

impl StepsConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if let Some(h) = self.floor_height_m {
            positive("steps.floor_height_m", h)?;
            if h < MIN_FLOOR_HEIGHT_M {
                return Err(Invalid::new(
                    "steps.floor_height_m",
                    format!(
                        "must be at least {MIN_FLOOR_HEIGHT_M} m, got {h}: half a floor is the \
                         smallest transit, and a change under 0.4 m is a floor's own wander"
                    ),
                ));
            }
        }
        non_negative("steps.landing_max_s", self.landing_max_s)
    }
}

#[cfg(test)]
mod tests {
    use crate::config::Config;

    #[test]
    fn floor_height_is_optional_and_checked() {
        let c = Config::from_toml("[steps]\n", None).unwrap();
        assert_eq!(c.steps.floor_height_m, None);
        let c = Config::from_toml("[steps]\nfloor_height_m = 3.5\n", None).unwrap();
        assert_eq!(c.steps.floor_height_m, Some(3.5));
        let e = Config::from_toml("[steps]\nfloor_height_m = -1\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("steps.floor_height_m"), "{e}");
        let e = Config::from_toml("[steps]\nfloor_height_m = 0.5\n", None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("steps.floor_height_m") && e.contains("0.8"),
            "{e}"
        );
        let c = Config::from_toml("[steps]\nfloor_height_m = 0.8\n", None).unwrap();
        assert_eq!(c.steps.floor_height_m, Some(0.8));
        let e = Config::from_toml("[steps]\nlanding_max_s = -1\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("steps.landing_max_s"), "{e}");
        let c = Config::from_toml("[steps]\nlanding_max_s = 0\n", None).unwrap();
        assert_eq!(c.steps.landing_max_s, 0.0);
        let e = Config::from_toml("[steps]\nfloors = 1\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("floors"), "{e}");
    }
}
