//! `rig report`: a comparison on every scenario of a folder, and the
//! README's results section regenerated from them.

use std::path::PathBuf;

use anyhow::Context as _;
use rig::compare;

use super::compare::compare_one;
use super::load;
use crate::cli::Failure;

/// The arguments of `rig report`.
#[derive(clap::Args)]
pub struct ReportArgs {
    /// Folder of scenario files.
    #[arg(long, default_value = "scenarios")]
    scenarios: PathBuf,
    /// Output folder for per-scenario results and figures.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// README to update between its results markers.
    #[arg(long, default_value = "README.md")]
    readme: PathBuf,
}

/// Runs `rig report`.
pub fn execute(args: ReportArgs) -> Result<(), Failure> {
    let ReportArgs {
        scenarios,
        out,
        readme,
    } = args;
    let files = compare::scenario_files(&scenarios)
        .with_context(|| format!("cannot list scenario folder {}", scenarios.display()))
        .map_err(Failure::input)?;
    if files.is_empty() {
        return Err(Failure::input(anyhow::anyhow!(
            "no *.toml scenario in {}",
            scenarios.display()
        )));
    }
    let mut comparisons = Vec::with_capacity(files.len());
    for file in &files {
        let scenario = load(file, None)?;
        comparisons.push(compare_one(
            file,
            &out.join(&scenario.scenario.name),
            false,
            &[],
        )?);
    }
    let figures = out.to_string_lossy().into_owned();
    let section = compare::results_section(&comparisons, Some(&figures));
    let text = std::fs::read_to_string(&readme)
        .with_context(|| format!("cannot read {}", readme.display()))
        .map_err(Failure::input)?;
    let updated = compare::splice_readme(&text, &section)
        .with_context(|| readme.display().to_string())
        .map_err(Failure::input)?;
    std::fs::write(&readme, updated)
        .with_context(|| format!("cannot write {}", readme.display()))
        .map_err(Failure::output)?;
    println!(
        "updated {} with {} scenarios; figures in {}",
        readme.display(),
        comparisons.len(),
        out.display()
    );
    Ok(())
}
