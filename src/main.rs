fn main() -> std::process::ExitCode {
    match altifuse::cli::main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("altifuse: error: {}", altifuse::error_line(&e));
            std::process::ExitCode::FAILURE
        }
    }
}
