//! `[steps]`: the step classifier (issue 6), as used by `altifuse steps`
//! and `altifuse replay --events`.

use serde::{Deserialize, Serialize};

use super::{positive, Invalid};

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StepsConfig {
    /// Floor height, m: when set, transits are also counted in floors.
    /// Unset (the default): transits only.
    pub floor_height_m: Option<f64>,
}

impl StepsConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if let Some(h) = self.floor_height_m {
            positive("steps.floor_height_m", h)?;
        }
        Ok(())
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
        let e = Config::from_toml("[steps]\nfloors = 1\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("floors"), "{e}");
    }
}
