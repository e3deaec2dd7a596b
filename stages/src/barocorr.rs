//! Barometer correction (paper eq. 5), reference-barometer drift removed.

use altifuse_pipeline::config::BarometerConfig;
use altifuse_pipeline::wire::{BaroHeight, BaroSample, BARO_REFERENCE};

use crate::Stage;

/// eq. 5: h = 44330 · (1 − (P / P0)^(1/5.255)).
pub fn pressure_to_height_m(pressure_pa: f64, p0_pa: f64) -> f64 {
    44330.0 * (1.0 - (pressure_pa / p0_pa).powf(1.0 / 5.255))
}

#[derive(Debug, Clone)]
pub struct BaroCorrect {
    cfg: BarometerConfig,
    ref_first_m: Option<f64>,
    ref_last_m: f64,
}

impl BaroCorrect {
    pub fn new(cfg: &BarometerConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            ref_first_m: None,
            ref_last_m: 0.0,
        }
    }
}

impl Stage for BaroCorrect {
    type Input = BaroSample;
    type Output = BaroHeight;

    fn process(&mut self, s: &BaroSample, out: &mut BaroHeight) -> bool {
        let valid = s.pressure_pa.is_finite()
            && s.pressure_pa >= self.cfg.min_pa
            && s.pressure_pa <= self.cfg.max_pa;
        let h = pressure_to_height_m(s.pressure_pa, self.cfg.sea_level_pa);
        if s.source == BARO_REFERENCE {
            if valid && self.cfg.use_reference {
                self.ref_first_m.get_or_insert(h);
                self.ref_last_m = h;
            }
            return false;
        }
        let drift = self.ref_first_m.map_or(0.0, |f| self.ref_last_m - f);
        *out = BaroHeight {
            header: s.header,
            height_m: h - drift,
            raw_height_m: h,
            reference_drift_m: drift,
            referenced: self.ref_first_m.is_some() as u32,
            valid: valid as u32,
        };
        true
    }
}
