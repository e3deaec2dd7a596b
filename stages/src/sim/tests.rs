use super::*;
use altifuse_pipeline::wire::BaroSample;

fn spec(scenario: Scenario, sensor: SensorKind, seed: u64) -> SimSpec {
    SimSpec::new(scenario, sensor, seed)
}

fn run(s: &SimSpec) -> Vec<Record> {
    Simulator::new(s).unwrap().collect()
}

fn baro(recs: &[Record], reference: bool) -> Vec<BaroSample> {
    recs.iter()
        .filter_map(|r| match r {
            Record::Baro(b) if (b.source == BARO_REFERENCE) == reference => Some(*b),
            _ => None,
        })
        .collect()
}

fn imu(recs: &[Record]) -> Vec<ImuSample> {
    recs.iter()
        .filter_map(|r| match r {
            Record::Imu(s) => Some(*s),
            _ => None,
        })
        .collect()
}

fn truth(recs: &[Record]) -> Vec<TruthSample> {
    recs.iter()
        .filter_map(|r| match r {
            Record::Truth(s) => Some(*s),
            _ => None,
        })
        .collect()
}

/// Least-squares line through (t, y): (slope, residual std).
fn line_fit(t: &[f64], y: &[f64]) -> (f64, f64) {
    let n = t.len() as f64;
    let mt = t.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxy: f64 = t.iter().zip(y).map(|(a, b)| (a - mt) * (b - my)).sum();
    let sxx: f64 = t.iter().map(|a| (a - mt) * (a - mt)).sum();
    let slope = sxy / sxx;
    let res: f64 = t
        .iter()
        .zip(y)
        .map(|(a, b)| (b - my - slope * (a - mt)).powi(2))
        .sum();
    (slope, (res / (n - 2.0)).sqrt())
}

#[test]
fn names_round_trip() {
    for s in Scenario::ALL {
        assert_eq!(Scenario::from_name(s.name()), Some(s));
    }
    for s in SensorKind::ALL {
        assert_eq!(SensorKind::from_name(s.name()), Some(s));
    }
    assert_eq!(Scenario::from_name("escalator"), None);
    assert_eq!(SensorKind::from_name("MTIG"), None);
}

#[test]
fn same_seed_same_records_other_seed_other_records() {
    let a = run(&spec(Scenario::Stairs, SensorKind::Phone, 3));
    let b = run(&spec(Scenario::Stairs, SensorKind::Phone, 3));
    assert_eq!(a, b);
    let c = run(&spec(Scenario::Stairs, SensorKind::Phone, 4));
    assert_ne!(imu(&a)[100].accel_mps2, imu(&c)[100].accel_mps2);
    assert_ne!(truth(&a), truth(&c)); // the motion differs too
}

#[test]
fn rates_counts_and_time_order() {
    for sensor in SensorKind::ALL {
        let sim = Simulator::new(&spec(Scenario::Stairs, sensor, 1)).unwrap();
        let dur = sim.duration_s();
        let n_imu = sim.imu_samples_per_run();
        let n_steps = sim.truth_steps().len();
        let prof = sensor.profile();
        let recs: Vec<Record> = sim.collect();
        let imus = imu(&recs);
        assert_eq!(imus.len(), n_imu);
        assert_eq!(truth(&recs).len(), n_imu);
        assert!((n_imu as f64 - dur * 200.0).abs() < 1.0);
        for w in imus.windows(2) {
            let dt = w[1].header.sensor_time_s - w[0].header.sensor_time_s;
            assert!((dt - 0.005).abs() < 1e-9);
        }
        let nb = baro(&recs, false).len() as f64;
        let nr = baro(&recs, true).len() as f64;
        assert!(
            (nb - dur * prof.baro_rate_hz).abs() <= 1.0,
            "{nb} baro in {dur} s"
        );
        assert!(
            (nr - dur * prof.ref_rate_hz).abs() <= 1.0,
            "{nr} refbaro in {dur} s"
        );
        let steps = recs.iter().filter(|r| matches!(r, Record::Step(_))).count();
        assert_eq!(steps, n_steps);
        for w in recs.windows(2) {
            assert!(w[1].t_s() >= w[0].t_s());
        }
    }
    // a different IMU rate
    let mut s = spec(Scenario::Lift, SensorKind::Mtig, 2);
    s.imu_rate_hz = 100.0;
    let sim = Simulator::new(&s).unwrap();
    let dur = sim.duration_s();
    let n = imu(&sim.collect::<Vec<_>>()).len() as f64;
    assert!((n - dur * 100.0).abs() < 1.0);
}

#[test]
fn bad_rates_are_rejected() {
    for r in [0.0, -5.0, f64::NAN, f64::INFINITY, 1e6] {
        let mut s = spec(Scenario::Lift, SensorKind::Phone, 1);
        s.imu_rate_hz = r;
        assert!(matches!(Simulator::new(&s), Err(SimError::BadImuRate(_))));
    }
}

/// The noise-free vertical acceleration (true specific force rotated by the
/// true attitude, minus the true g), double-integrated, reproduces the truth
/// height; the true body rates integrate to the true attitude.
#[test]
fn truth_kinematics_are_consistent() {
    for sc in Scenario::ALL {
        let sim = Simulator::new(&spec(sc, SensorKind::Phone, 5)).unwrap();
        let dt = 1.0 / sim.spec.imu_rate_hz;
        let g = sim.params.gravity_mps2;
        let tr = &sim.truth;
        let quat = |p: &TruthPoint| {
            UnitQuaternion::new_normalize(Quaternion::new(p.q[0], p.q[1], p.q[2], p.q[3]))
        };
        let a_up = |p: &TruthPoint| quat(p).transform_vector(&Vector3::from(p.force)).z - g;
        let (mut h, mut v) = (tr[0].height_m, 0.0);
        let mut worst = 0.0f64;
        let mut q = quat(&tr[0]);
        let mut worst_angle = 0.0f64;
        for k in 1..tr.len() {
            let (a0, a1) = (a_up(&tr[k - 1]), a_up(&tr[k]));
            let v1 = v + 0.5 * dt * (a0 + a1);
            // exact for a cubic height between samples
            h += 0.5 * dt * (v + v1) - dt * dt * (a1 - a0) / 12.0;
            v = v1;
            worst = worst.max((h - tr[k].height_m).abs());
            let w = 0.5 * (Vector3::from(tr[k - 1].rate) + Vector3::from(tr[k].rate));
            q *= UnitQuaternion::from_scaled_axis(w * dt);
            worst_angle = worst_angle.max(q.angle_to(&quat(&tr[k])));
        }
        assert!(
            worst < 0.005,
            "{sc:?}: height from acceleration off by {worst} m"
        );
        assert!(
            worst_angle.to_degrees() < 0.2,
            "{sc:?}: attitude from gyro off by {} deg",
            worst_angle.to_degrees()
        );
        // every scenario starts and ends at rest at the same height
        let (first, last) = (tr[0], tr[tr.len() - 1]);
        assert!((first.height_m - last.height_m).abs() < 1e-6, "{sc:?}");
        assert!(sim.height_per_loop_m.abs() < 1e-6);
    }
}

#[test]
fn at_rest_on_the_table_the_accelerometer_reads_g_up() {
    for sensor in SensorKind::ALL {
        let sim = Simulator::new(&spec(Scenario::Lift, sensor, 9)).unwrap();
        let p = sim.params.clone();
        let recs: Vec<Record> = sim.collect();
        let rest: Vec<ImuSample> = imu(&recs).into_iter().take(15 * 200).collect();
        let n = rest.len() as f64;
        let mean = [0, 1, 2].map(|a| rest.iter().map(|s| s.accel_mps2[a]).sum::<f64>() / n);
        // eq. 2 at rest, flat: y = (b_x, b_y, (1 + D_z)·g + b_z); the bias wander adds ≲ 0.01
        let want = [
            p.accel_bias_mps2[0],
            p.accel_bias_mps2[1],
            (1.0 + p.accel_gain_error[2]) * p.gravity_mps2 + p.accel_bias_mps2[2],
        ];
        for a in 0..3 {
            assert!(
                (mean[a] - want[a]).abs() < 0.015,
                "{sensor:?} axis {a}: {} vs {}",
                mean[a],
                want[a]
            );
        }
        assert!((mean[2] - 9.81).abs() < 0.3 && mean[0].abs() < 0.2 && mean[1].abs() < 0.2);
        // white noise at the profile's level
        let sd = (rest
            .iter()
            .map(|s| (s.accel_mps2[0] - mean[0]).powi(2))
            .sum::<f64>()
            / (n - 1.0))
            .sqrt();
        assert!(
            (sd / p.accel_noise_std_mps2 - 1.0).abs() < 0.1,
            "{sensor:?}: {sd}"
        );
        // the AHRS quaternion's vertical, applied to the reading, gives about g
        let s = rest[100];
        let q = UnitQuaternion::new_normalize(Quaternion::new(
            s.orientation_wxyz[0],
            s.orientation_wxyz[1],
            s.orientation_wxyz[2],
            s.orientation_wxyz[3],
        ));
        let up = q.transform_vector(&Vector3::from(s.accel_mps2)).z;
        assert!((up - 9.81).abs() < 0.6, "{up}");
    }
    // chest-mounted: the sensor's x axis is up, the quaternion knows it
    let recs = run(&spec(Scenario::Stairs, SensorKind::Mtig, 9));
    let rest = &imu(&recs)[..1000];
    let ax = rest.iter().map(|s| s.accel_mps2[0]).sum::<f64>() / 1000.0;
    assert!((ax - 9.81).abs() < 0.3, "{ax}");
    let ups: f64 = rest
        .iter()
        .map(|s| {
            let [w, x, y, z] = s.orientation_wxyz;
            let q = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z));
            q.transform_vector(&Vector3::from(s.accel_mps2)).z
        })
        .sum::<f64>()
        / 1000.0;
    assert!((ups - 9.8123).abs() < 0.12, "{ups}");
}

#[test]
fn ahrs_tilt_error_is_a_few_tenths_of_a_degree() {
    let sim = Simulator::new(&spec(Scenario::Stairs, SensorKind::Mtig, 2)).unwrap();
    let tr: Vec<[f64; 4]> = sim.truth.iter().map(|p| p.q).collect();
    let recs: Vec<Record> = sim.collect();
    let mut sum_sq = 0.0;
    let mut worst = 0.0f64;
    let imus = imu(&recs);
    for (s, qt) in imus.iter().zip(&tr) {
        let [w, x, y, z] = s.orientation_wxyz;
        let q = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z));
        let qt = UnitQuaternion::new_normalize(Quaternion::new(qt[0], qt[1], qt[2], qt[3]));
        // tilt: angle between the true and the reported sensor vertical
        let up_t = qt.inverse_transform_vector(&Vector3::z());
        let up_r = q.inverse_transform_vector(&Vector3::z());
        let e = up_t.angle(&up_r).to_degrees();
        sum_sq += e * e;
        worst = worst.max(e);
    }
    let rms = (sum_sq / imus.len() as f64).sqrt();
    assert!(rms > 0.05 && rms < 1.0, "tilt error rms {rms} deg");
    assert!(worst < 2.0, "{worst}");
}

#[test]
fn barometer_noise_and_quantisation_match_the_profile() {
    for sensor in SensorKind::ALL {
        let sim = Simulator::new(&spec(Scenario::Lift, sensor, 4)).unwrap();
        let p = sim.params.clone();
        let recs: Vec<Record> = sim.collect();
        // the first 19 s the device lies still on the table
        let still: Vec<BaroSample> = baro(&recs, false)
            .into_iter()
            .filter(|b| b.header.sensor_time_s < 19.0)
            .collect();
        let t: Vec<f64> = still.iter().map(|b| b.header.sensor_time_s).collect();
        let y: Vec<f64> = still.iter().map(|b| b.pressure_pa).collect();
        let (_, sd) = line_fit(&t, &y);
        let want = (p.baro_noise_pa.powi(2) + p.baro_quant_pa.powi(2) / 12.0).sqrt();
        let tol = if sensor == SensorKind::Mtig {
            0.2
        } else {
            0.12
        };
        assert!(
            (sd / want - 1.0).abs() < tol,
            "{sensor:?}: {sd} Pa vs {want}"
        );
        // noise in height: ~1 m (mtig), ~0.1 m (phone)
        let sd_m = sd / pressure_gradient(p.site_altitude_m);
        assert!((sd_m / sensor.profile().baro_noise_m - 1.0).abs() < tol);
        for b in baro(&recs, false).iter().chain(&baro(&recs, true)) {
            let q = if b.source == BARO_REFERENCE {
                p.ref_quant_pa
            } else {
                p.baro_quant_pa
            };
            let k = b.pressure_pa / q;
            assert!(
                (k - k.round()).abs() < 1e-6,
                "{} not a multiple of {q}",
                b.pressure_pa
            );
            assert!(b.temperature_c.is_finite());
        }
        // the pressure level is that of the site's altitude (eq. 5)
        let h = altitude_of(y[0]) - p.site_altitude_m;
        assert!(
            (h - 1.10).abs() < 5.0 * sensor.profile().baro_noise_m,
            "{h}"
        );
    }
}

#[test]
fn weather_drift_shows_in_both_barometers_and_cancels_in_their_difference() {
    // 30 min of the looping lift scenario (phone): the reference sees +190 Pa/h
    let mut sim = Simulator::looping(&spec(Scenario::Lift, SensorKind::Phone, 6)).unwrap();
    let period = sim.duration_s();
    let noise_ref = sim.params.ref_noise_pa;
    let mut refs = Vec::new();
    let mut mobile_rest = Vec::new(); // (loop, pressure) while on the table at each loop's start
    for r in sim.by_ref() {
        let t = r.t_s();
        if t > 1800.0 {
            break;
        }
        if let Record::Baro(b) = r {
            let loop_t = t % period;
            if b.source == BARO_REFERENCE {
                refs.push((t, b.pressure_pa));
            } else if loop_t < 18.0 {
                mobile_rest.push(((t / period).floor(), t, b.pressure_pa));
            }
        }
    }
    let t: Vec<f64> = refs.iter().map(|x| x.0).collect();
    let y: Vec<f64> = refs.iter().map(|x| x.1).collect();
    let (slope, sd) = line_fit(&t, &y);
    assert!(
        (slope * 3600.0 - 190.0).abs() < 3.0,
        "{} Pa/h",
        slope * 3600.0
    );
    assert!((sd / noise_ref - 1.0).abs() < 0.1);
    // mobile minus reference at rest on the table: the same in the first and the last loop
    let ref_at = |tq: f64| {
        let (s, _) = line_fit(&t, &y);
        let my = y.iter().sum::<f64>() / y.len() as f64;
        let mt = t.iter().sum::<f64>() / t.len() as f64;
        my + s * (tq - mt)
    };
    let last_loop = mobile_rest.last().unwrap().0;
    let diff = |lp: f64| {
        let v: Vec<f64> = mobile_rest
            .iter()
            .filter(|x| x.0 == lp)
            .map(|x| x.2 - ref_at(x.1))
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (d0, d1) = (diff(0.0), diff(last_loop));
    assert!(last_loop >= 10.0);
    assert!((d0 - d1).abs() < 0.5, "{d0} vs {d1}");
    // while the mobile barometer alone moved by ~190 Pa/h × the elapsed time
    let m0 = mobile_rest.iter().find(|x| x.0 == 0.0).unwrap();
    let m1 = mobile_rest.iter().rev().find(|x| x.0 == last_loop).unwrap();
    let expect = 190.0 * (m1.1 - m0.1) / 3600.0;
    assert!(
        ((m1.2 - m0.2) - expect).abs() < 10.0,
        "{} vs {expect}",
        m1.2 - m0.2
    );
}

#[test]
fn stairs_rise_3_42_m_with_twenty_steps_each_way() {
    let sim = Simulator::new(&spec(Scenario::Stairs, SensorKind::Phone, 8)).unwrap();
    let steps = sim.truth_steps().to_vec();
    let h0 = sim.truth[0].height_m;
    let dur = sim.duration_s();
    let height = |t: f64| sim.height_at(t);
    let up: Vec<_> = steps.iter().filter(|s| s.rise_m > 0.1).collect();
    let down: Vec<_> = steps.iter().filter(|s| s.rise_m < -0.1).collect();
    assert_eq!((up.len(), down.len()), (20, 20));
    assert!((up.iter().map(|s| s.rise_m).sum::<f64>() - 3.42).abs() < 1e-9);
    assert!((down.iter().map(|s| s.rise_m).sum::<f64>() + 3.42).abs() < 1e-9);
    assert!(steps
        .iter()
        .all(|s| s.rise_m.abs() < 1e-12 || (s.rise_m.abs() - 0.171).abs() < 1e-9));
    assert!(steps.len() > 40 + 10, "level steps too: {}", steps.len());
    // standing at the top before the squats: 3.42 m above the start
    let top = up.last().unwrap().t_s + 3.9;
    assert!(
        (height(top) - h0 - 3.42).abs() < 0.03,
        "{}",
        height(top) - h0
    );
    // each step's rise shows in the truth (interior steps of each flight)
    for flight in up.chunks(10).chain(down.chunks(10)) {
        for w in flight[1..flight.len() - 1].windows(2) {
            let dh = height(w[1].t_s) - height(w[0].t_s);
            assert!((dh - w[0].rise_m).abs() < 0.04, "{dh} vs {}", w[0].rise_m);
        }
    }
    // five squats at the top: the truth dips by 0.28–0.38 m five times
    let (t0, t1) = (top, down[0].t_s - 2.0);
    let mut dips = 0;
    let mut below = false;
    let mut t = t0;
    while t < t1 {
        let d = height(t) - h0 - 3.42;
        if !below && d < -0.2 {
            dips += 1;
            below = true;
        } else if below && d > -0.08 {
            below = false;
        }
        t += 0.01;
    }
    assert_eq!(dips, 5);
    assert!(dur > 60.0 && dur < 110.0, "{dur}");
}

#[test]
fn elevator_rides_cruise_at_up_to_1_5_m_s_without_steps_during_rides() {
    let sim = Simulator::new(&spec(Scenario::Elevator, SensorKind::Phone, 2)).unwrap();
    let dt = 1.0 / 200.0;
    let tr = &sim.truth;
    let mut vmax = 0.0f64;
    let mut moving_since = None;
    let mut rides = 0;
    for k in 1..tr.len() {
        let v = (tr[k].height_m - tr[k - 1].height_m) / dt;
        vmax = vmax.max(v.abs());
        let t = k as f64 * dt;
        if v.abs() > 0.5 && moving_since.is_none() {
            moving_since = Some(t);
            rides += 1;
            // no foot placement during a ride
            assert!(sim.truth_steps().iter().all(|s| (s.t_s - t).abs() > 1.0));
        } else if v.abs() < 0.05 {
            moving_since = None;
        }
    }
    assert!(vmax > 1.2 && vmax < 1.7, "{vmax}");
    assert!(rides >= 4, "{rides}");
    let floors: Vec<f64> = tr.iter().map(|p| p.height_m).collect();
    let span = floors.iter().cloned().fold(f64::MIN, f64::max)
        - floors.iter().cloned().fold(f64::MAX, f64::min);
    assert!(span > 3.0, "{span}");
}

#[test]
fn office_lasts_ten_minutes_and_changes_floors_both_ways() {
    let sim = Simulator::new(&spec(Scenario::Office, SensorKind::Mtig, 1)).unwrap();
    assert!(sim.duration_s() >= 600.0, "{}", sim.duration_s());
    let steps = sim.truth_steps();
    let up = steps.iter().filter(|s| s.rise_m > 0.1).count();
    let down = steps.iter().filter(|s| s.rise_m < -0.1).count();
    assert!(up >= 18 && up == down, "{up} {down}");
    let hs: Vec<f64> = sim.truth.iter().map(|p| p.height_m).collect();
    let top = hs.iter().cloned().fold(f64::MIN, f64::max) - hs[0];
    assert!(top > 3.0 * 3.2 && top < 3.0 * 3.8 + 0.2, "{top}");
    assert!(sim.params.weather_drift_pa_per_h.abs() >= 50.0);
}

#[test]
fn looping_continues_time_and_draws_new_noise() {
    let s = spec(Scenario::Lift, SensorKind::Phone, 1);
    let single: Vec<Record> = run(&s);
    let mut sim = Simulator::looping(&s).unwrap();
    let n = sim.imu_samples_per_run();
    let period = sim.duration_s();
    let mut imus = Vec::new();
    let mut truths = Vec::new();
    let mut first_loop = Vec::new();
    for r in sim.by_ref() {
        if r.t_s() <= period - 0.005 + 1e-9 {
            first_loop.push(r);
        }
        match r {
            Record::Imu(s) => imus.push(s),
            Record::Truth(t) => truths.push(t),
            _ => {}
        }
        if imus.len() >= 2 * n + 10 && truths.len() == imus.len() {
            break;
        }
    }
    // the first run of the looping simulator is the single run
    assert_eq!(first_loop, single);
    for w in imus.windows(2) {
        assert!((w[1].header.sensor_time_s - w[0].header.sensor_time_s - 0.005).abs() < 1e-9);
    }
    // same truth, new noise in the second run
    assert_eq!(truths[5].height_m, truths[n + 5].height_m);
    assert_ne!(imus[5].accel_mps2, imus[n + 5].accel_mps2);
}

/// eq. 5 applied to the simulated pressures, minus the reference
/// barometer's height change, gives the truth height up to the barometer
/// noise; without the reference it drifts with the weather.
#[test]
fn barometric_height_with_reference_tracks_the_truth() {
    for sensor in SensorKind::ALL {
        let sim = Simulator::new(&spec(Scenario::Office, sensor, 3)).unwrap();
        let p = sim.params.clone();
        let recs: Vec<Record> = sim.collect();
        let tr = truth(&recs);
        let refs = baro(&recs, true);
        let ref_h = |t: f64| {
            let k = refs
                .partition_point(|b| b.header.sensor_time_s <= t)
                .clamp(1, refs.len() - 1);
            let (a, b) = (&refs[k - 1], &refs[k]);
            let f = ((t - a.header.sensor_time_s)
                / (b.header.sensor_time_s - a.header.sensor_time_s))
                .clamp(0.0, 1.0);
            altitude_of(a.pressure_pa)
                + f * (altitude_of(b.pressure_pa) - altitude_of(a.pressure_pa))
        };
        let ref0 = altitude_of(refs[0].pressure_pa);
        let truth_at = |t: f64| tr[((t * 200.0).round() as usize).min(tr.len() - 1)].height_m;
        let mut err_ref = Vec::new();
        let mut err_raw = Vec::new();
        for b in baro(&recs, false) {
            let t = b.header.sensor_time_s;
            let h = altitude_of(b.pressure_pa) - p.site_altitude_m;
            err_raw.push((t, h - truth_at(t)));
            err_ref.push((t, h - (ref_h(t) - ref0) - truth_at(t)));
        }
        let mean = |v: &[(f64, f64)]| v.iter().map(|x| x.1).sum::<f64>() / v.len() as f64;
        let m = mean(&err_ref);
        let rms =
            (err_ref.iter().map(|x| (x.1 - m).powi(2)).sum::<f64>() / err_ref.len() as f64).sqrt();
        let want = (p.baro_noise_m.powi(2) + p.ref_noise_m.powi(2)).sqrt();
        assert!(
            (rms / want - 1.0).abs() < 0.15,
            "{sensor:?}: rms {rms} m vs {want}"
        );
        // the first and last 100 s agree with the reference, drift without it
        let n = err_ref.len();
        let k = (100.0 * p.baro_rate_hz) as usize;
        let drift_ref = mean(&err_ref[n - k..]) - mean(&err_ref[..k]);
        let drift_raw = mean(&err_raw[n - k..]) - mean(&err_raw[..k]);
        let dt = err_raw[n - k / 2].0 - err_raw[k / 2].0;
        let expect = -p.weather_drift_pa_per_h * dt / 3600.0 / pressure_gradient(p.site_altitude_m);
        assert!(
            drift_ref.abs() < 0.2 * p.baro_noise_m.max(0.3),
            "{sensor:?}: {drift_ref}"
        );
        assert!(
            (drift_raw - expect).abs() < 0.25 * expect.abs() + 0.3 * p.baro_noise_m,
            "{sensor:?}: {drift_raw} vs {expect}"
        );
    }
}

#[test]
fn disturbances_are_off_by_default_and_do_what_they_say() {
    let s = spec(Scenario::Lift, SensorKind::Phone, 2);
    let plain = run(&s);
    let none: Vec<Record> = Simulator::new(&s)
        .unwrap()
        .with_disturbances(Disturbances::default())
        .unwrap()
        .collect();
    assert_eq!(plain, none);
    let d = Disturbances {
        pressure_spikes_per_min: 6.0,
        imu_jitter_s: 0.001,
        imu_drop_prob: 0.02,
        ..Disturbances::default()
    };
    let sim = Simulator::new(&s).unwrap().with_disturbances(d).unwrap();
    let n_spikes = sim.spikes.len();
    let n_nominal = sim.imu_samples_per_run();
    let noise = sim.params.baro_noise_pa;
    let dist: Vec<Record> = sim.collect();
    for w in dist.windows(2) {
        assert!(w[1].t_s() >= w[0].t_s(), "time backwards");
    }
    // ~6 per minute over 60 s
    assert!((2..=14).contains(&n_spikes), "{n_spikes}");
    // the spikes show as outliers against the undisturbed pressures (same noise draws)
    let (a, b) = (baro(&plain, false), baro(&dist, false));
    assert_eq!(a.len(), b.len());
    let outliers = a
        .iter()
        .zip(&b)
        .filter(|(x, y)| (x.pressure_pa - y.pressure_pa).abs() > 5.0 * noise)
        .count();
    assert!(
        outliers >= n_spikes,
        "{outliers} outliers for {n_spikes} spikes"
    );
    assert_eq!(
        baro(&plain, true),
        baro(&dist, true),
        "the reference sees no spikes"
    );
    // about 2 % of the IMU samples lost, each with its truth row
    let (imus, truths) = (imu(&dist), truth(&dist));
    assert_eq!(imus.len(), truths.len());
    let lost = 1.0 - imus.len() as f64 / n_nominal as f64;
    assert!((lost - 0.02).abs() < 0.006, "{lost}");
    // timestamps off the 200 Hz grid by ~1 ms
    let offs: Vec<f64> = imus
        .iter()
        .map(|s| {
            let t = s.header.sensor_time_s;
            t - (t * 200.0).round() / 200.0
        })
        .collect();
    let sd = (offs.iter().map(|e| e * e).sum::<f64>() / offs.len() as f64).sqrt();
    assert!((sd / 0.001 - 1.0).abs() < 0.15, "{sd}");
    // out-of-range values are errors naming the field
    let e = Simulator::new(&s)
        .unwrap()
        .with_disturbances(Disturbances {
            imu_drop_prob: 0.9,
            ..Disturbances::default()
        })
        .err()
        .unwrap();
    assert!(e.to_string().contains("imu_drop_prob"), "{e}");
}

/// The coloured barometer error: a Gauss-Markov height error of the std and
/// time constant asked for, on the worn barometer only, every other draw as
/// without it.
#[test]
fn a_coloured_barometer_error_has_its_std_and_time_constant() {
    let s = spec(Scenario::Office, SensorKind::Phone, 4);
    let plain = run(&s);
    let d = Disturbances {
        baro_coloured_m: 0.1,
        baro_coloured_tau_s: 3.0,
        ..Disturbances::default()
    };
    let sim = Simulator::new(&s).unwrap().with_disturbances(d).unwrap();
    let rate = sim.params.baro_rate_hz;
    let site = sim.params.site_altitude_m;
    let col: Vec<Record> = sim.collect();
    assert_eq!(imu(&plain), imu(&col), "the IMU is as without it");
    assert_eq!(
        baro(&plain, true),
        baro(&col, true),
        "the reference sees none of it"
    );
    // the difference of the two worn barometers is the coloured error alone
    // (the same white noise draws), in height: Δp ≈ −ρ·g·Δh at the site
    let slope = profile::pressure_at(site + 1.0) - profile::pressure_at(site);
    let e: Vec<f64> = baro(&plain, false)
        .iter()
        .zip(baro(&col, false))
        .map(|(a, b)| (b.pressure_pa - a.pressure_pa) / slope)
        .collect();
    assert!(e.len() > 10_000, "{}", e.len());
    let n = e.len() as f64;
    let m = e.iter().sum::<f64>() / n;
    let var = e.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    // quantisation of both adds a little; 600 s holds ~200 time constants
    assert!((var.sqrt() - 0.1).abs() < 0.02, "std {}", var.sqrt());
    let lag = (rate * 3.0).round() as usize;
    let cov = e
        .iter()
        .zip(&e[lag..])
        .map(|(a, b)| (a - m) * (b - m))
        .sum::<f64>()
        / (n - lag as f64);
    let rho = cov / var;
    assert!(
        (rho - (-1.0f64).exp()).abs() < 0.1,
        "autocorrelation at τ {rho}"
    );
    // a time constant is needed
    let e = Simulator::new(&s)
        .unwrap()
        .with_disturbances(Disturbances {
            baro_coloured_m: 0.1,
            baro_coloured_tau_s: 0.0,
            ..Disturbances::default()
        })
        .err()
        .unwrap();
    assert!(e.to_string().contains("baro_coloured_tau_s"), "{e}");
}

/// The low-passed barometer: the worn barometer's pressure through a
/// first-order filter of the time constant asked for, which on a lift's
/// steady ride lags the plain one by that time constant; nothing else moves.
#[test]
fn a_low_passed_barometer_lags_by_its_time_constant() {
    let s = spec(Scenario::Elevator, SensorKind::Phone, 2);
    let plain = run(&s);
    for tau in [0.5, 2.0] {
        let d = Disturbances {
            baro_lowpass_s: tau,
            ..Disturbances::default()
        };
        let lp: Vec<Record> = Simulator::new(&s)
            .unwrap()
            .with_disturbances(d)
            .unwrap()
            .collect();
        assert_eq!(imu(&plain), imu(&lp), "the IMU is as without it");
        assert_eq!(baro(&plain, true), baro(&lp, true), "the reference too");
        let (a, b) = (baro(&plain, false), baro(&lp, false));
        let t: Vec<f64> = a.iter().map(|x| x.header.sensor_time_s).collect();
        let pa: Vec<f64> = a.iter().map(|x| x.pressure_pa).collect();
        let pb: Vec<f64> = b.iter().map(|x| x.pressure_pa).collect();
        // the shift (0–4 s, 0.04 s steps) that best lays the plain series on
        // the low-passed one
        let rate = 1.0 / (t[1] - t[0]);
        let sse = |k: usize| -> f64 {
            (k..pa.len())
                .map(|i| (pb[i] - pa[i - k]).powi(2))
                .sum::<f64>()
                / (pa.len() - k) as f64
        };
        let best = (0..=(4.0 * rate) as usize)
            .min_by(|&x, &y| sse(x).total_cmp(&sse(y)))
            .unwrap();
        let lag = best as f64 / rate;
        assert!((lag - tau).abs() <= 0.25 * tau + 0.05, "τ {tau}: lag {lag}");
    }
    let e = Simulator::new(&s)
        .unwrap()
        .with_disturbances(Disturbances {
            baro_lowpass_s: -1.0,
            ..Disturbances::default()
        })
        .err()
        .unwrap();
    assert!(e.to_string().contains("baro_lowpass_s"), "{e}");
}

/// The scripted invariants hold for every seed, not only the ones above.
#[test]
fn every_seed_gives_a_well_formed_scenario() {
    for seed in 1..=10u64 {
        for sc in Scenario::ALL {
            let sim = Simulator::new(&spec(sc, SensorKind::Mtig, seed)).unwrap();
            let tr = &sim.truth;
            assert!(
                (tr[0].height_m - tr[tr.len() - 1].height_m).abs() < 1e-6,
                "{sc:?} {seed}"
            );
            // physical human motion: vertical acceleration below 1 g, turn rates below ~4 rad/s
            let dt = 1.0 / 200.0;
            let mut worst_horiz = 0.0f64;
            for k in 1..tr.len() - 1 {
                let a =
                    (tr[k + 1].height_m - 2.0 * tr[k].height_m + tr[k - 1].height_m) / (dt * dt);
                assert!(
                    a.abs() < 9.81,
                    "{sc:?} {seed}: {a} m/s² at {}",
                    k as f64 * dt
                );
                assert!(Vector3::from(tr[k].rate).norm() < 4.0, "{sc:?} {seed}");
                if sc != Scenario::Lift {
                    // walking: trunk fore-aft acceleration peaks at 3–5 m/s² (RMS ~1–1.5)
                    let p = &tr[k];
                    let q = UnitQuaternion::new_normalize(Quaternion::new(
                        p.q[0], p.q[1], p.q[2], p.q[3],
                    ));
                    let a = q.transform_vector(&Vector3::from(p.force));
                    let horiz = (a.x * a.x + a.y * a.y).sqrt();
                    worst_horiz = worst_horiz.max(horiz);
                }
            }
            assert!(
                worst_horiz < 5.0,
                "{sc:?} {seed}: horizontal {worst_horiz} m/s²"
            );
            let steps = sim.truth_steps();
            let up = steps.iter().filter(|s| s.rise_m > 0.1).count();
            let down = steps.iter().filter(|s| s.rise_m < -0.1).count();
            assert_eq!(up, down, "{sc:?} {seed}");
            match sc {
                Scenario::Stairs => assert_eq!(up, 20),
                Scenario::Office => assert!(sim.duration_s() >= 600.0 && up >= 18),
                _ => assert_eq!(up, 0),
            }
            assert!(steps.windows(2).all(|w| w[1].t_s > w[0].t_s));
        }
    }
}

#[test]
fn exact_parts_take_away_their_error_and_nothing_else() {
    let s = spec(Scenario::Stairs, SensorKind::Mtig, 3);
    let plain = run(&s);
    let sim = Simulator::new(&s).unwrap().with_exact(Exact {
        reference: true,
        ahrs: true,
    });
    let tr: Vec<[f64; 4]> = sim.truth.iter().map(|p| p.q).collect();
    let exact: Vec<Record> = sim.collect();
    // the worn barometer, the accelerometer, the gyro and the truth: unchanged
    assert_eq!(baro(&plain, false), baro(&exact, false));
    assert_eq!(truth(&plain), truth(&exact));
    let (ip, ie) = (imu(&plain), imu(&exact));
    assert_eq!(ip.len(), ie.len());
    for (a, b) in ip.iter().zip(&ie) {
        assert_eq!((a.accel_mps2, a.gyro_rps), (b.accel_mps2, b.gyro_rps));
    }
    // the AHRS: the true attitude (the plain run's is tilted)
    let tilt = |q: [f64; 4], qt: [f64; 4]| {
        let q = UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3]));
        let qt = UnitQuaternion::new_normalize(Quaternion::new(qt[0], qt[1], qt[2], qt[3]));
        let up = |q: UnitQuaternion<f64>| q.inverse_transform_vector(&Vector3::z());
        up(q).angle(&up(qt)).to_degrees()
    };
    let worst = |v: &[ImuSample]| {
        v.iter()
            .zip(&tr)
            .map(|(s, qt)| tilt(s.orientation_wxyz, *qt))
            .fold(0.0f64, f64::max)
    };
    assert!(worst(&ie) < 1e-6, "{}", worst(&ie));
    assert!(worst(&ip) > 0.05, "{}", worst(&ip));
    // the reference: a smooth weather curve (the plain one scatters by its 0.38 m noise)
    let wobble = |r: &[BaroSample]| {
        let p: Vec<f64> = r.iter().map(|b| b.pressure_pa).collect();
        let d2: Vec<f64> = p.windows(3).map(|w| w[0] - 2.0 * w[1] + w[2]).collect();
        (d2.iter().map(|d| d * d).sum::<f64>() / d2.len() as f64).sqrt()
    };
    let (rp, re) = (baro(&plain, true), baro(&exact, true));
    assert_eq!(rp.len(), re.len());
    assert!(wobble(&re) < 1e-3, "{}", wobble(&re));
    assert!(wobble(&rp) > 5.0, "{}", wobble(&rp));
}
