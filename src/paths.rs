//! A command's outputs must not be its inputs: `altifuse replay rec.csv
//! --out rec.csv` would truncate the recording before reading it, and
//! report an empty replay as a success. Every command that writes files
//! checks them here before it creates any.

use std::path::{Path, PathBuf};

use anyhow::bail;

/// One file a command reads or writes: what it is (as the user named it,
/// `--out`, `the recording`), and its path.
pub type Named<'a> = (&'a str, &'a Path);

/// `-`: standard input as an input, standard output as an output.
pub fn is_std(p: &Path) -> bool {
    p.as_os_str() == "-"
}

/// An input as messages name it: `<stdin>` for `-`.
pub fn input_name(p: &Path) -> &Path {
    if is_std(p) {
        Path::new("<stdin>")
    } else {
        p
    }
}

/// An output as messages name it: `standard output` for `-`.
pub fn output_name(p: &Path) -> String {
    if is_std(p) {
        "standard output".into()
    } else {
        p.display().to_string()
    }
}

/// An output file, or standard output for `-`, buffered (64 KiB), truncated.
pub fn create(
    path: &Path,
    what: &str,
) -> anyhow::Result<std::io::BufWriter<Box<dyn std::io::Write>>> {
    reserve_one(what, path)?.writer()
}

/// An output opened but not yet truncated: what it held is still there.
/// [`reserve`] opens every output of a command this way, so that one that
/// cannot be opened (no such folder, no permission) fails before any other
/// loses its old content; [`Reserved::writer`] truncates it when the command
/// is ready to write. A file that [`reserve`] created and no writer used is
/// removed again when the reservation is dropped.
pub struct Reserved {
    path: PathBuf,
    /// `None`: standard output.
    file: Option<std::fs::File>,
    created: bool,
}

impl Reserved {
    /// The output, truncated now if it is a regular file, buffered (64 KiB).
    pub fn writer(mut self) -> anyhow::Result<std::io::BufWriter<Box<dyn std::io::Write>>> {
        use anyhow::Context;
        let w: Box<dyn std::io::Write> = match self.file.take() {
            None => Box::new(std::io::stdout()),
            Some(f) => {
                // devices and pipes (`/dev/null`) cannot be truncated, nor need it
                if f.metadata().is_ok_and(|m| m.is_file()) {
                    f.set_len(0)
                        .with_context(|| format!("cannot truncate {}", self.path.display()))?;
                }
                Box::new(f)
            }
        };
        self.created = false;
        Ok(std::io::BufWriter::with_capacity(1 << 16, w))
    }
}

impl Drop for Reserved {
    fn drop(&mut self) {
        if self.created && self.file.is_some() {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Opens every output (`-`: standard output) without truncating any; if one
/// cannot be opened, the error names it and the files this call created are
/// removed, so every existing output keeps what it held.
pub fn reserve(outputs: &[Named]) -> anyhow::Result<Vec<Reserved>> {
    // on an error, dropping the ones already open removes those created
    outputs
        .iter()
        .map(|&(what, path)| reserve_one(what, path))
        .collect()
}

fn reserve_one(what: &str, path: &Path) -> anyhow::Result<Reserved> {
    use anyhow::Context;
    if is_std(path) {
        return Ok(Reserved {
            path: path.to_path_buf(),
            file: None,
            created: false,
        });
    }
    let existed = std::fs::symlink_metadata(path).is_ok();
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .with_context(|| format!("cannot create {what} {}", path.display()))?;
    Ok(Reserved {
        path: path.to_path_buf(),
        file: Some(file),
        created: !existed,
    })
}

/// Refuses when an output is one of the inputs, or two outputs are the same
/// file, or two outputs are both `-` (standard output). The same file: for two existing regular files the same device and
/// inode (so a hard link, a symlink or `./x` is caught); otherwise the same
/// absolute path. Devices, pipes and sockets (`/dev/null`, `/dev/stdout`)
/// may be named any number of times.
pub fn distinct(inputs: &[Named], outputs: &[Named]) -> anyhow::Result<()> {
    for (i, &(what, out)) in outputs.iter().enumerate() {
        if is_std(out) {
            if let Some((other, _)) = outputs[..i].iter().find(|(_, p)| is_std(p)) {
                bail!("{other} and {what} are both - (standard output): give one of them a file");
            }
            continue;
        }
        for &(in_what, input) in inputs.iter().filter(|(_, p)| !is_std(p)) {
            if same_file(out, input) {
                bail!(
                    "{what} {} is {in_what} {}: writing it would destroy what is read; give another path",
                    out.display(),
                    input.display()
                );
            }
        }
        for &(other, path) in outputs[..i].iter().filter(|(_, p)| !is_std(p)) {
            if same_file(out, path) {
                bail!(
                    "{other} {} and {what} {} are the same file: give each its own path",
                    path.display(),
                    out.display()
                );
            }
        }
    }
    Ok(())
}

fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.is_file() && y.is_file() && x.dev() == y.dev() && x.ino() == y.ino(),
        // one does not exist yet: only the same name can be the same file
        (Err(_), _) | (_, Err(_)) => match (absolute(a), absolute(b)) {
            (Some(x), Some(y)) => x == y,
            _ => false,
        },
    }
}

/// The absolute path with `.` and `..` resolved in the name, and the folder
/// resolved through the file system where it exists (symlinks included).
fn absolute(p: &Path) -> Option<PathBuf> {
    let abs = std::path::absolute(p).ok()?;
    let mut clean = PathBuf::new();
    for c in abs.components() {
        match c {
            std::path::Component::ParentDir => {
                clean.pop();
            }
            std::path::Component::CurDir => {}
            c => clean.push(c),
        }
    }
    let (Some(dir), Some(name)) = (clean.parent(), clean.file_name()) else {
        return Some(clean);
    };
    Some(match std::fs::canonicalize(dir) {
        Ok(d) => d.join(name),
        Err(_) => clean.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_output_that_is_an_input_is_refused_by_any_name() {
        let dir = tempfile::tempdir().unwrap();
        let rec = dir.path().join("rec.csv");
        std::fs::write(&rec, "x").unwrap();
        let link = dir.path().join("link.csv");
        std::os::unix::fs::symlink(&rec, &link).unwrap();
        let hard = dir.path().join("hard.csv");
        std::fs::hard_link(&rec, &hard).unwrap();
        let dotted = dir.path().join(".").join("sub").join("..").join("rec.csv");
        for out in [&rec, &link, &hard, &dotted] {
            let e = distinct(&[("the recording", &rec)], &[("--out", out)]).unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.contains("--out") && msg.contains("the recording") && msg.contains("rec.csv"),
                "{msg}"
            );
        }
        // and the recording is untouched
        assert_eq!(std::fs::read_to_string(&rec).unwrap(), "x");
        let other = dir.path().join("est.csv");
        distinct(&[("the recording", &rec)], &[("--out", &other)]).unwrap();
    }

    #[test]
    fn two_outputs_must_differ_even_before_they_exist() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.csv");
        let a2 = dir.path().join("sub").join("..").join("a.csv");
        let b = dir.path().join("b.csv");
        let e = distinct(&[], &[("--out", &a), ("--events", &a2)]).unwrap_err();
        assert!(e.to_string().contains("same file"), "{e}");
        distinct(&[], &[("--out", &a), ("--events", &b)]).unwrap();
        // a relative name and its absolute form
        let cwd = std::env::current_dir().unwrap();
        let rel = Path::new("x-not-here.csv");
        assert!(same_file(rel, &cwd.join(rel)));
    }

    #[test]
    fn dash_is_standard_input_or_output_not_a_file() {
        let dash = Path::new("-");
        let f = Path::new("x.csv");
        // stdin in, stdout out: not the same file
        distinct(&[("the recording", dash)], &[("--out", dash)]).unwrap();
        distinct(
            &[("the recording", dash)],
            &[("--out", dash), ("--events", f)],
        )
        .unwrap();
        let e = distinct(&[], &[("--out", dash), ("--events", dash)]).unwrap_err();
        assert!(e.to_string().contains("standard output"), "{e}");
    }

    #[test]
    fn devices_may_be_named_twice() {
        let null = Path::new("/dev/null");
        distinct(
            &[("the recording", null)],
            &[("--out", null), ("--events", null)],
        )
        .unwrap();
    }
}
