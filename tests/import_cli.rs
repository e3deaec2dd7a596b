//! `altifuse import` run as a binary on the real recordings in ../shared/data.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use altifuse_pipeline::recording::{Record, RecordingReader};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data");

fn data(rel: &str) -> PathBuf {
    let p = Path::new(DATA).join(rel);
    assert!(p.exists(), "real data missing: {}", p.display());
    p
}

fn altifuse(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .args(args)
        .output()
        .expect("run altifuse")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// (imu, imu with quaternion, baro, landmark) counts of a written recording,
/// failing on any line the reader rejects.
fn counts(out: &Path) -> (usize, usize, usize, usize) {
    let r = RecordingReader::open(out).unwrap();
    let (mut imu, mut q, mut baro, mut lm) = (0, 0, 0, 0);
    for rec in r {
        match rec.unwrap_or_else(|e| panic!("{e}")) {
            Record::Imu(x) => {
                imu += 1;
                q += usize::from(x.has_orientation != 0);
            }
            Record::Baro(_) => baro += 1,
            Record::Landmark(_) => lm += 1,
            other => panic!("unexpected {other:?}"),
        }
    }
    (imu, q, baro, lm)
}

/// How many gaps the reader notes in a written recording: a real phone's
/// 1 Hz (phyphox) or 0.7 Hz (CoreMotion) barometer is not silent between
/// its samples (it was, once per sample, by a fixed 1 s threshold).
fn gap_count(out: &Path) -> u64 {
    let mut r = RecordingReader::open(out).unwrap();
    for rec in r.by_ref() {
        rec.unwrap_or_else(|e| panic!("{e}"));
    }
    r.gaps().1
}

#[test]
fn ipin_real_file() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("t51.csv");
    let input = data("ipin2023/T51r2_stairs_mezzanine_S7.txt");
    let o = altifuse(&["import", "--from", "ipin", s(&input), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert_eq!(counts(&out), (15078, 15078, 3016, 16));
    assert_eq!(gap_count(&out), 0);
    assert!(err.contains("imu (with quaternion): 15078 rows"), "{err}");
    assert!(err.contains("landmark: 16 rows"), "{err}");
    assert!(err.contains("49.97 Hz"), "{err}");
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("# altifuse recording v1\n# imported by altifuse"));
    assert!(text.contains("# log header: Model: SM-G930F"));
}

#[test]
fn phyphox_real_folder() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("p.csv");
    let o = altifuse(&[
        "import",
        "--from",
        "phyphox",
        s(&data("phyphox-iphone")),
        "--out",
        s(&out),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert_eq!(counts(&out), (20164, 0, 188, 0));
    assert!(err.contains("imu (no quaternion): 20164 rows"), "{err}");
    assert_eq!(gap_count(&out), 0);
    // and replay warns of none
    let est = d.path().join("e.csv");
    let o = altifuse(&["replay", s(&out), "--out", s(&est)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("gap"), "{err}");
}

#[test]
fn coremotion_real_episode_both_ways() {
    let d = tempfile::tempdir().unwrap();
    let folder = data("coremotion-iphone");
    let a = d.path().join("a.csv");
    let o = altifuse(&[
        "import",
        "--from",
        "coremotion",
        s(&folder),
        "--episode",
        "stairway_workout",
        "--out",
        s(&a),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (imu, q, baro, lm) = counts(&a);
    assert_eq!((q, lm), (imu, 0));
    assert!(imu > 1800, "{imu}");
    let text = std::fs::read_to_string(&a).unwrap();
    let alt = text
        .lines()
        .filter(|l| l.starts_with("# cmaltimeter,"))
        .count();
    assert_eq!(alt, baro);
    assert_eq!(baro, 52);
    assert_eq!(gap_count(&a), 0);

    let b = d.path().join("b.csv");
    let prefix = folder.join("stairway_workout");
    let o = altifuse(&[
        "import",
        "--from",
        "coremotion",
        s(&prefix),
        "--out",
        s(&b),
        "--quiet",
    ]);
    assert!(o.status.success());
    assert!(o.stderr.is_empty());
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());

    // a folder without --episode is refused, listing the episodes
    let o = altifuse(&["import", "--from", "coremotion", s(&folder), "--out", s(&b)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("--episode") && err.contains("escalator_fun"),
        "{err}"
    );
}

/// Every record of a written recording (the comments, which name the input,
/// aside), as text: a missing temperature is NaN, which no NaN equals.
fn records(out: &Path) -> Vec<String> {
    RecordingReader::open(out)
        .unwrap()
        .map(|r| format!("{:?}", r.unwrap_or_else(|e| panic!("{e}"))))
        .collect()
}

/// `a` and `b` equal, or the first difference.
fn same(a: &[String], b: &[String]) {
    if let Some(i) = (0..a.len().min(b.len())).find(|&i| a[i] != b[i]) {
        panic!("record {i}: {} vs {}", a[i], b[i]);
    }
    assert_eq!(a.len(), b.len());
}

/// `files` of `from` copied into `to`, each with a UTF-8 byte order mark
/// put before it (as Excel's "CSV UTF-8" and Notepad save).
fn copied_with_bom(from: &Path, files: &[&str], to: &Path) {
    for f in files {
        let dst = to.join(f);
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        let mut bytes = b"\xEF\xBB\xBF".to_vec();
        bytes.extend(std::fs::read(from.join(f)).unwrap());
        std::fs::write(dst, bytes).unwrap();
    }
}

/// A byte order mark before each file of a phyphox folder or a CoreMotion
/// episode changes nothing (phyphox refused the folder: the mark made the
/// first header line "not a phyphox header").
#[test]
fn a_byte_order_mark_before_each_file_changes_nothing() {
    let d = tempfile::tempdir().unwrap();
    let import = |from: &str, input: &Path, out: &Path| {
        let o = altifuse(&[
            "import",
            "--from",
            from,
            s(input),
            "--out",
            s(out),
            "--quiet",
        ]);
        assert!(
            o.status.success(),
            "{from} {}: {}",
            input.display(),
            String::from_utf8_lossy(&o.stderr)
        );
        records(out)
    };
    let phy = data("phyphox-iphone");
    let bom = d.path().join("phy");
    copied_with_bom(
        &phy,
        &[
            "Accelerometer.csv",
            "Barometer.csv",
            "Gyroscope.csv",
            "meta/device.csv",
            "meta/time.csv",
        ],
        &bom,
    );
    let (a, b) = (d.path().join("a.csv"), d.path().join("b.csv"));
    let want = import("phyphox", &phy, &a);
    same(&import("phyphox", &bom, &b), &want);
    assert!(want.len() > 20000);
    // the meta notes are read through the mark too
    let notes = |p: &Path| -> Vec<String> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .filter(|l| l.starts_with("# phyphox meta"))
            .map(String::from)
            .collect()
    };
    assert!(!notes(&a).is_empty());
    assert_eq!(notes(&b), notes(&a));

    let cm = data("coremotion-iphone");
    let files = ["accel", "gyro", "attitude", "baro"].map(|k| format!("stairway_workout_{k}.csv"));
    let files: Vec<&str> = files.iter().map(String::as_str).collect();
    let bom = d.path().join("cm");
    copied_with_bom(&cm, &files, &bom);
    let want = import("coremotion", &cm.join("stairway_workout"), &a);
    assert_eq!(
        import("coremotion", &bom.join("stairway_workout"), &b),
        want
    );
    assert!(want.len() > 1800);
}

/// Times of the `baro` rows of a written recording.
fn baro_times(out: &Path) -> Vec<f64> {
    RecordingReader::open(out)
        .unwrap()
        .filter_map(|r| match r.unwrap_or_else(|e| panic!("{e}")) {
            Record::Baro(b) => Some(b.header.sensor_time_s),
            _ => None,
        })
        .collect()
}

/// The mean NIS `altifuse replay` reports for a recording.
fn replay_nis(rec: &Path, dir: &Path) -> f64 {
    let o = altifuse(&["replay", s(rec), "--out", s(&dir.join("est.csv"))]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    let at = err.find("mean NIS ").unwrap_or_else(|| panic!("{err}")) + 9;
    err[at..]
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn a_late_barometer_moved_earlier_fits_the_filter_better() {
    let d = tempfile::tempdir().unwrap();
    let ep = data("coremotion-iphone").join("riding_the_elevator_is_fun");
    let (a, b) = (d.path().join("a.csv"), d.path().join("b.csv"));
    let import = |out: &Path, delay: &str| {
        altifuse(&[
            "import",
            "--from",
            "coremotion",
            s(&ep),
            "--out",
            s(out),
            "--baro-delay",
            delay,
            "--quiet",
        ])
    };
    for (out, delay) in [(&a, "0"), (&b, "3")] {
        let o = import(out, delay);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    // every barometer row 3 s earlier, the file in time order (the reader checks)
    let (ta, tb) = (baro_times(&a), baro_times(&b));
    assert_eq!(ta.len(), tb.len());
    assert!(ta.iter().zip(&tb).all(|(x, y)| (x - y - 3.0).abs() < 1e-6));
    assert!(std::fs::read_to_string(&b)
        .unwrap()
        .contains("# --baro-delay 3: the 131 barometer samples"));
    // measured: mean NIS 185 as logged, 87 moved 3 s earlier
    let (nis_a, nis_b) = (replay_nis(&a, d.path()), replay_nis(&b, d.path()));
    assert!(nis_b < 0.6 * nis_a, "{nis_a} → {nis_b}");
    let o = import(&b, "inf");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--baro-delay inf is not a duration"));
}

#[test]
fn cli_errors_are_clear() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("x.csv");
    let o = altifuse(&[
        "import",
        "--from",
        "ipin",
        "/no/such/log.txt",
        "--out",
        s(&out),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("/no/such/log.txt"), "{err}");

    let o = altifuse(&["import", "--from", "gpx", "in", "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("unknown format") && err.contains("coremotion"),
        "{err}"
    );

    let input = data("ipin2023/T21r1_flat_S7.txt");
    let o = altifuse(&[
        "import",
        "--from",
        "ipin",
        s(&input),
        "--episode",
        "x",
        "--out",
        s(&out),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--episode applies to --from coremotion"));

    let bad_out = d.path().join("no/such/dir/out.csv");
    let o = altifuse(&["import", "--from", "ipin", s(&input), "--out", s(&bad_out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("no/such/dir/out.csv"), "{err}");

    // a malformed line is reported with file and line, and the import goes on
    let bad = d.path().join("bad.txt");
    std::fs::write(
        &bad,
        "ACCE;0.01;5.00;0;0;9.8;3\nGYRO;0.01;5.00;0;0;0;3\nACCE;0.03;5.02;0;0\nACCE;0.05;5.04;0;0;9.8;3\nGYRO;0.05;5.04;0;0;0;3\n",
    )
    .unwrap();
    let o = altifuse(&["import", "--from", "ipin", s(&bad), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains(&format!("{}:3: ACCE line has 5 fields", bad.display())),
        "{err}"
    );
    assert_eq!(counts(&out).0, 2);
}

#[test]
fn xbus_real_capture() {
    // The xbus importer is the xsens helper's; this checks the CLI path to it.
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("x.csv");
    let input = data("xsens-xbus/1/output.bin");
    let o = altifuse(&["import", "--from", "xbus", s(&input), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let (imu, q, baro, lm) = counts(&out);
    assert_eq!((imu, baro, lm), (96, 0, 0));
    // samples whose StatusWord says the device's filter is not valid lose their
    // orientation (the projection stage's attitude filter takes over), and say so
    assert!(
        q == 96
            || err
                .contains("without orientation: the device flagged its filter output as not valid"),
        "{q} with quaternion; {err}"
    );
    assert!(err.contains("wrote") && err.contains("100.00 Hz"), "{err}");
}

#[test]
fn cmaltimeter_comments_read_back() {
    use altifuse_pipeline::import::coremotion;
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("e.csv");
    let prefix = data("coremotion-iphone").join("escalator_fun");
    let o = altifuse(&[
        "import",
        "--from",
        "coremotion",
        s(&prefix),
        "--out",
        s(&out),
        "--quiet",
    ]);
    assert!(o.status.success());
    let from_file = coremotion::altimeter_from_recording(&out).unwrap();
    let direct = coremotion::altimeter(&prefix).unwrap();
    assert_eq!(from_file, direct);
    assert_eq!(direct.len(), 27);
    let bad = d.path().join("bad.csv");
    std::fs::write(&bad, "# altifuse recording v1\n# cmaltimeter,12.5\n").unwrap();
    let e = coremotion::altimeter_from_recording(&bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.csv: line 2"), "{e}");
}

/// `import --from FORMAT -` reads a one-file format from standard input, as
/// replay, eval and check read `-` (it failed: "cannot read -: No such
/// file"); a folder format says it needs a path.
#[test]
fn standard_input_is_read_as_the_one_file() {
    use std::io::Write;
    use std::process::Stdio;
    let d = tempfile::tempdir().unwrap();
    let input = data("ipin2023/T21r1_flat_S7.txt");
    let (a, b) = (d.path().join("file.csv"), d.path().join("stdin.csv"));
    let o = altifuse(&["import", "--from", "ipin", s(&input), "--out", s(&a)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut child = Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .args(["import", "--from", "ipin", "-", "--out", s(&b)])
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let bytes = std::fs::read(&input).unwrap();
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(&bytes).unwrap();
    drop(stdin);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("from <stdin> (ipin)"), "{err}");
    same(&records(&b), &records(&a));
    let text = std::fs::read_to_string(&b).unwrap();
    assert!(
        text.contains("# imported from IPIN logfile <stdin>"),
        "{text:.400}"
    );

    let o = altifuse(&["import", "--from", "phyphox", "-", "--out", s(&b)]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--from phyphox reads a folder") && err.contains("not -"),
        "{err}"
    );
}
