//! No configuration the validation accepts makes the estimator write a
//! value that is not finite: every noise and std key at its upper bound
//! (alone, and all at once), the sea-level pressure at both ends of its
//! range, in both filters (the default one with its weather state, with and
//! without the reference), forward and smoothed, on both simulated sensors.
//! (`filter.baro_noise_m = 1e200` was accepted and wrote NaN stds.)

use altifuse_pipeline::recording::Record;
use altifuse_pipeline::wire::HeightEstimate;
use altifuse_pipeline::Config;
use altifuse_stages::estimator::smooth_records;
use altifuse_stages::sim::{Scenario, SensorKind, SimSpec, Simulator};
use altifuse_stages::Estimator;

/// Every bounded key, `section.key`, at its upper bound.
const AT_THE_BOUND: [(&str, f64); 14] = [
    ("filter.accel_noise_mps2", 10.0),
    ("filter.baro_noise_m", 100.0),
    ("filter.baro_quantization_m", 100.0),
    ("filter.bias_random_walk", 1.0),
    ("filter.initial_bias_std_mps2", 10.0),
    ("filter.initial_bias_sensor_std_mps2", 10.0),
    ("filter.motion_accel_error", 1.0),
    ("filter.weather_reference_factor", 100.0),
    ("filter.weather_unreferenced_std_m", 1000.0),
    ("filter.zupt_velocity_std_mps", 10.0),
    ("filter.rest_accel_std_mps2", 10.0),
    ("barometer.reference_noise_m", 100.0),
    ("barometer.reference_rate_std_mps", 1.0),
    ("barometer.reference_rate_walk", 1.0),
];

/// `keys = values` (dotted: `filter.baro_noise_m = 100.0`) after `extra`,
/// through the validation.
fn config(keys: &[(&str, f64)], extra: &str) -> Config {
    let mut text = String::from(extra);
    for (k, v) in keys {
        text += &format!("{k} = {v:?}\n");
    }
    Config::from_toml(&text, None).unwrap_or_else(|e| panic!("{text}: {e}"))
}

fn records(sensor: SensorKind) -> Vec<Record> {
    Simulator::new(&SimSpec::new(Scenario::Stairs, sensor, 1))
        .expect("valid spec")
        .collect()
}

/// The first estimate with a value that is not finite, forward or smoothed.
fn non_finite(records: &[Record], cfg: &Config) -> Option<String> {
    let mut est = Estimator::new(cfg);
    let mut e = HeightEstimate::default();
    let mut forward = Vec::new();
    for r in records {
        if est.push(r, &mut e) {
            forward.push(e);
        }
    }
    let smoothed = smooth_records(records, cfg);
    for (what, all) in [("forward", &forward), ("smoothed", &smoothed)] {
        assert!(!all.is_empty());
        for e in all.iter() {
            let v = [
                e.height_m,
                e.velocity_mps,
                e.height_std_m,
                e.accel_bias_mps2,
            ];
            if !v.iter().all(|x| x.is_finite()) {
                return Some(format!("{what} at t = {}: {v:?}", e.header.sensor_time_s));
            }
        }
    }
    None
}

#[test]
fn no_accepted_configuration_writes_a_value_that_is_not_finite() {
    let mut cases: Vec<Vec<(&str, f64)>> = AT_THE_BOUND.iter().map(|&kv| vec![kv]).collect();
    cases.push(AT_THE_BOUND.to_vec());
    cases.push(vec![("barometer.sea_level_pa", 30_000.0)]);
    cases.push(vec![("barometer.sea_level_pa", 120_000.0)]);
    let mut bad = Vec::new();
    for sensor in SensorKind::ALL {
        let recs = records(sensor);
        for mode in [
            "filter.mode = \"default\"\nfilter.weather_state = true\n",
            "filter.weather_state = true\nbarometer.use_reference = false\n",
            "filter.mode = \"paper\"\n",
        ] {
            for keys in &cases {
                if let Some(what) = non_finite(&recs, &config(keys, mode)) {
                    bad.push(format!("{}, {mode:?}, {keys:?}: {what}", sensor.name()));
                }
            }
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn beyond_the_bound_is_refused_naming_the_key() {
    for (key, max) in AT_THE_BOUND {
        let e = Config::from_toml(&format!("{key} = {:?}\n", max * 1.5), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains(&format!("`{key}` must be at most {max}")), "{e}");
        let e = Config::from_toml(&format!("{key} = 1e200\n"), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("`{key}`")) && e.contains("got 1e200"),
            "{e}"
        );
    }
}
