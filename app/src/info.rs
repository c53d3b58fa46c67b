//! `hpano info`: what a recording holds and what we understood of it.

#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    /// The MCAP recording to summarise.
    pub file: std::path::PathBuf,
    /// Print stable JSON for scripts instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: InfoArgs) -> anyhow::Result<()> {
    anyhow::bail!("hpano info is being written (issue 2): {}", args.file.display())
}
