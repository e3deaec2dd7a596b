//! altifuse: the command-line front end. Each subcommand is a module of
//! [`cmd`] with a clap `Args` and a `run` function; `main` only parses the
//! arguments and calls it, so tests can call the same `run`.

pub mod check;
pub mod cli;
pub mod cmd;
pub mod paths;
pub mod pipeline;
pub mod plot;

/// An error and its causes on one line, `outer: cause: …`, as `{:#}` prints
/// it, except that a cause whose text the line already holds is not
/// repeated (an error type that prints its source in its own message, as
/// `cannot read X: No such file…` does, would otherwise show it twice).
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.is_empty() {
            line = text;
        } else if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
    }
    line
}

/// `n` with its noun, `one` or `many` as `n` asks: "1 gap", "3 gaps" (a
/// message of a count read "1 gaps").
pub fn counted(n: impl Into<u64>, one: &str, many: &str) -> String {
    match n.into() {
        1 => format!("1 {one}"),
        n => format!("{n} {many}"),
    }
}

#[cfg(test)]
mod tests {
    use super::{counted, error_line};

    #[test]
    fn one_is_singular() {
        assert_eq!(counted(1u64, "gap", "gaps"), "1 gap");
        assert_eq!(counted(0u64, "gap", "gaps"), "0 gaps");
        assert_eq!(counted(2u32, "bad line", "bad lines"), "2 bad lines");
    }

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read {path}: {source}")]
    struct ReadError {
        path: String,
        source: std::io::Error,
    }

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let io = std::io::Error::from(std::io::ErrorKind::NotFound);
        let shown = io.to_string();
        let e = anyhow::Error::new(ReadError {
            path: "x.csv".into(),
            source: io,
        });
        // `{:#}` repeats it
        assert_eq!(
            format!("{e:#}"),
            format!("cannot read x.csv: {shown}: {shown}")
        );
        assert_eq!(error_line(&e), format!("cannot read x.csv: {shown}"));
        // a context above it, and a cause not in the message, are kept
        let e = e.context("importing x.csv");
        assert_eq!(
            error_line(&e),
            format!("importing x.csv: cannot read x.csv: {shown}")
        );
        let e = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_line(&e), "outer: inner");
    }
}
