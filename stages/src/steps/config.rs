//! Settings of the step classifier, with defaults and validation.

/// Which signal the step detector looks for the walking pattern in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StepSignal {
    /// The vertical net acceleration (eq. 1): what the issue asks for.
    #[default]
    Vertical,
    /// |y_acc| − g: independent of the orientation estimate (a pedometer's signal).
    Norm,
}

/// Step classifier settings. Times in s, heights in m, accelerations in m/s².
#[derive(Debug, Clone, PartialEq)]
pub struct StepConfig {
    /// Floor height; when set, transits are counted in floors and the minimum
    /// transit rise becomes half of it. `None`: transits only.
    pub floor_height_m: Option<f64>,
    pub step_signal: StepSignal,
    /// Time constant of the two cascaded low-pass stages on the acceleration
    /// (keeps the 1.4–2.5 Hz walking pattern, drops heel-strike spikes).
    pub accel_lowpass_tau_s: f64,
    /// Time constant of the slow mean taken out of the acceleration (bias, lift ramps).
    pub accel_highpass_tau_s: f64,
    /// A step peak must rise above this ...
    pub peak_high_mps2: f64,
    /// ... and the signal must fall below minus this before the next one (hysteresis).
    pub peak_low_mps2: f64,
    /// Shortest and longest time between two steps of one walking bout.
    pub step_interval_min_s: f64,
    pub step_interval_max_s: f64,
    /// Peaks in rhythm needed before a bout counts as walking (squats and
    /// single bumps are not steps).
    pub bout_min_peaks: usize,
    /// A step changing the height by more than this is up/down, otherwise level.
    pub step_rise_min_m: f64,
    /// Error of the fused velocity's integral over one step, m: weighs it
    /// against the fused height's change for the step's rise (see
    /// `detector::Level`).
    pub step_travel_std_m: f64,
    /// Smoothing of the fused height for transit detection.
    pub height_tau_s: f64,
    /// Spacing of the height history the transit detector keeps.
    pub history_dt_s: f64,
    /// The height staying within a range of this for `settle_s` is a plateau
    /// (a floor); once confirmed, it is left when the height is more than
    /// half of this from the plateau's level.
    pub plateau_band_m: f64,
    pub settle_s: f64,
    /// Within this of a plateau's level counts as "at" that level (transit start/end).
    pub near_m: f64,
    /// Smallest height change that is a transit; `None`: 1.5 m, or half the
    /// floor height when that is set.
    pub transit_min_rise_m: Option<f64>,
    /// An excursion that returns (squat, lifting the device) is reported as an
    /// `other` transit when it reaches this far from the level.
    pub other_min_excursion_m: f64,
    /// Stairs need at least this many steps, and at least `stairs_steps_per_m`
    /// steps per metre of rise.
    pub stairs_min_steps: u32,
    pub stairs_steps_per_m: f64,
    /// Elevator: the ride (the middle 80 % of the height change) takes at
    /// least `elevator_cruise_min_s` at a mean vertical speed of at least
    /// `elevator_speed_min_mps` (the cruise), and the acceleration over it is
    /// smooth (RMS below `elevator_accel_rms_max_mps2` after removing its
    /// slow mean). `elevator_speed_min_mps` is also the least peak speed of
    /// an `other` excursion.
    pub elevator_cruise_min_s: f64,
    pub elevator_speed_min_mps: f64,
    pub elevator_accel_rms_max_mps2: f64,
    /// Longest pause on a landing: a walked change of level that goes on the
    /// same way within this of its arrival (the height staying at one level
    /// in between) is one transit with the next (a floor's two flights).
    /// Only pauses longer than `settle_s` matter (shorter ones never settle
    /// into a plateau); a walked transit is published this long after its
    /// arrival when the wearer stays. A landing is crossed in a few seconds
    /// (IPIN T51's mezzanine landings: 4.7–7.0 s from arrival to departure);
    /// walking on between two floors takes longer (the synthetic test's 14
    /// level steps: 8.8 s) and stays two transits. 0: never merge.
    pub landing_max_s: f64,
    /// A time step longer than this resets the step detector (a gap in the data).
    pub gap_s: f64,
    /// When the estimate's height std exceeds this (no barometer: the height
    /// is the accelerometer's double integral), heights are not trusted:
    /// transit detection pauses and restarts on the next plateau, and steps
    /// are reported `level` with an unknown (NaN) rise.
    pub max_height_std_m: f64,
}

impl Default for StepConfig {
    fn default() -> Self {
        Self {
            floor_height_m: None,
            step_signal: StepSignal::Vertical,
            accel_lowpass_tau_s: 0.04,
            accel_highpass_tau_s: 0.5,
            peak_high_mps2: 0.6,
            peak_low_mps2: 0.3,
            step_interval_min_s: 0.3,
            step_interval_max_s: 1.0,
            bout_min_peaks: 4,
            step_rise_min_m: 0.07,
            step_travel_std_m: 0.05,
            height_tau_s: 0.25,
            history_dt_s: 0.1,
            plateau_band_m: 0.4,
            settle_s: 5.0,
            near_m: 0.12,
            transit_min_rise_m: None,
            other_min_excursion_m: 0.3,
            stairs_min_steps: 4,
            stairs_steps_per_m: 2.0,
            elevator_cruise_min_s: 1.5,
            elevator_speed_min_mps: 0.25,
            elevator_accel_rms_max_mps2: 1.0,
            landing_max_s: 8.0,
            gap_s: 0.5,
            max_height_std_m: 0.5,
        }
    }
}

/// A setting out of range; names the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("steps: `{key}` {problem}")]
pub struct StepConfigError {
    pub key: &'static str,
    pub problem: String,
}

/// Most peaks a bout may need (the pending-step buffer is fixed size).
pub const MAX_BOUT_PEAKS: usize = 8;

impl StepConfig {
    /// The minimum transit rise in effect.
    pub fn min_rise_m(&self) -> f64 {
        match (self.transit_min_rise_m, self.floor_height_m) {
            (Some(r), _) => r,
            (None, Some(f)) => 0.5 * f,
            (None, None) => 1.5,
        }
    }

    pub fn validate(&self) -> Result<(), StepConfigError> {
        let positive = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(StepConfigError {
                    key,
                    problem: format!("must be a positive number, got {v}"),
                })
            }
        };
        if let Some(f) = self.floor_height_m {
            positive("floor_height_m", f)?;
        }
        if let Some(r) = self.transit_min_rise_m {
            positive("transit_min_rise_m", r)?;
        }
        positive("accel_lowpass_tau_s", self.accel_lowpass_tau_s)?;
        positive("accel_highpass_tau_s", self.accel_highpass_tau_s)?;
        positive("peak_high_mps2", self.peak_high_mps2)?;
        positive("peak_low_mps2", self.peak_low_mps2)?;
        positive("step_interval_min_s", self.step_interval_min_s)?;
        positive("step_interval_max_s", self.step_interval_max_s)?;
        positive("step_rise_min_m", self.step_rise_min_m)?;
        positive("step_travel_std_m", self.step_travel_std_m)?;
        positive("height_tau_s", self.height_tau_s)?;
        positive("history_dt_s", self.history_dt_s)?;
        positive("plateau_band_m", self.plateau_band_m)?;
        positive("settle_s", self.settle_s)?;
        positive("near_m", self.near_m)?;
        positive("other_min_excursion_m", self.other_min_excursion_m)?;
        positive("stairs_steps_per_m", self.stairs_steps_per_m)?;
        positive("elevator_cruise_min_s", self.elevator_cruise_min_s)?;
        positive("elevator_speed_min_mps", self.elevator_speed_min_mps)?;
        positive(
            "elevator_accel_rms_max_mps2",
            self.elevator_accel_rms_max_mps2,
        )?;
        if !(self.landing_max_s.is_finite() && self.landing_max_s >= 0.0) {
            return Err(StepConfigError {
                key: "landing_max_s",
                problem: format!("must be 0 or more, got {}", self.landing_max_s),
            });
        }
        positive("gap_s", self.gap_s)?;
        positive("max_height_std_m", self.max_height_std_m)?;
        if self.step_interval_max_s <= self.step_interval_min_s {
            return Err(StepConfigError {
                key: "step_interval_max_s",
                problem: format!(
                    "must exceed step_interval_min_s ({})",
                    self.step_interval_min_s
                ),
            });
        }
        if !(2..=MAX_BOUT_PEAKS).contains(&self.bout_min_peaks) {
            return Err(StepConfigError {
                key: "bout_min_peaks",
                problem: format!("must be 2..={MAX_BOUT_PEAKS}, got {}", self.bout_min_peaks),
            });
        }
        if self.near_m > self.plateau_band_m {
            return Err(StepConfigError {
                key: "near_m",
                problem: format!("must not exceed plateau_band_m ({})", self.plateau_band_m),
            });
        }
        // A change of height smaller than the band a floor may wander in is
        // not told from that wander: it would never leave the plateau, or come
        // out as a transit with no span.
        if self.min_rise_m() < self.plateau_band_m {
            let (key, what) = match self.transit_min_rise_m {
                Some(_) => ("transit_min_rise_m", String::new()),
                None => (
                    "floor_height_m",
                    format!(" (a transit is half a floor: {} m)", self.min_rise_m()),
                ),
            };
            return Err(StepConfigError {
                key,
                problem: format!(
                    "is too small{what}: the smallest transit must be at least plateau_band_m ({} m), \
                     the range a floor's height may wander in",
                    self.plateau_band_m
                ),
            });
        }
        if self.settle_s * 0.5 < self.history_dt_s {
            return Err(StepConfigError {
                key: "settle_s",
                problem: format!(
                    "must be at least twice history_dt_s ({})",
                    self.history_dt_s
                ),
            });
        }
        Ok(())
    }
}
