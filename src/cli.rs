use clap::Parser;

#[derive(Debug, Parser)]
#[command(
    name = "altifuse",
    version,
    about = "Drift-free real-time height from an accelerometer and a barometer"
)]
pub struct Cli {}

pub fn main() -> anyhow::Result<()> {
    let _cli = Cli::parse();
    Ok(())
}
