//! `--rerun`: the Rerun sinks a verb streams to, shared by `sim`, `compare`
//! and `run`.

use rig::rerun::RerunSink;

use super::Failure;

/// `--rerun`, repeatable: several sinks at once.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct RerunArgs {
    /// Stream to Rerun: `spawn` (start a viewer), `connect [ADDR]` (a running
    /// viewer; ADDR is HOST:PORT or a rerun+http://…/proxy URL, default
    /// 127.0.0.1:9876) or `save FILE.rrd`. Repeat for several sinks.
    #[arg(long = "rerun", num_args = 1..=2, value_names = ["SINK", "TARGET"], action = clap::ArgAction::Append)]
    rerun: Vec<String>,
}

impl RerunArgs {
    /// The sinks, validated before anything runs.
    pub fn sinks(&self) -> Result<Vec<RerunSink>, Failure> {
        rig::rerun::parse_sinks(&self.rerun)
            .map_err(|message| Failure::input(anyhow::anyhow!(message)))
    }
}
