//! `hpano synth`: record a synthetic humanoid walk (issue 4).

#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    /// Output MCAP file.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    anyhow::bail!("hpano synth is being written (issue 4): {}", args.out.display())
}
