fn main() -> std::process::ExitCode {
    match altifuse::cli::main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("altifuse: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
