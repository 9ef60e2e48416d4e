//! `rig report`: a comparison on every scenario of a folder, the README's
//! results summary and the detailed results page regenerated from them.

use std::path::{Path, PathBuf};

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
    /// README to update between its results markers: one summary row per scenario.
    #[arg(long, default_value = "README.md")]
    readme: PathBuf,
    /// Page to update between its results markers: every controller's
    /// scores per scenario, with the figures.
    #[arg(long, default_value = "docs/results.md")]
    details: PathBuf,
}

/// Runs `rig report`.
pub fn execute(args: ReportArgs) -> Result<(), Failure> {
    let ReportArgs {
        scenarios,
        out,
        readme,
        details,
    } = args;
    let (readme, details) = (readme.as_path(), details.as_path());
    let files = compare::scenario_files(&scenarios)
        .with_context(|| format!("cannot list scenario folder {}", scenarios.display()))
        .map_err(Failure::input)?;
    if files.is_empty() {
        return Err(Failure::input(anyhow::anyhow!(
            "no *.toml scenario in {}",
            scenarios.display()
        )));
    }
    // Both pages are checked before the comparisons run, which take a while.
    let read_page = |path: &Path| -> Result<String, Failure> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))
            .map_err(Failure::input)?;
        compare::check_section(&text).map_err(|error| {
            Failure::input(anyhow::Error::new(error).context(path.display().to_string()))
        })?;
        Ok(text)
    };
    let readme_text = read_page(readme)?;
    let details_text = read_page(details)?;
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
    // Links in each page are relative to the page's own folder.
    let canonical = |path: &Path| {
        std::fs::canonicalize(path)
            .with_context(|| format!("cannot resolve {}", path.display()))
            .map_err(Failure::output)
    };
    let folder_of = |page: &Path| canonical(page).map(|page| page.parent().map(Path::to_path_buf));
    let details_dir = folder_of(details)?.unwrap_or_default();
    let readme_dir = folder_of(readme)?.unwrap_or_default();
    let figures = compare::relative_link(&details_dir, &canonical(&out)?);
    let details_link = compare::relative_link(&readme_dir, &canonical(details)?);
    for (path, text, section) in [
        (
            details,
            &details_text,
            compare::results_section(&comparisons, Some(&figures)),
        ),
        (
            readme,
            &readme_text,
            compare::summary_section(&comparisons, &details_link),
        ),
    ] {
        let updated = compare::splice_section(text, &section).map_err(|error| {
            Failure::input(anyhow::Error::new(error).context(path.display().to_string()))
        })?;
        std::fs::write(path, updated)
            .with_context(|| format!("cannot write {}", path.display()))
            .map_err(Failure::output)?;
    }
    println!(
        "updated {} (summary) and {} (details) with {} scenarios; figures in {}",
        readme.display(),
        details.display(),
        comparisons.len(),
        out.display()
    );
    Ok(())
}
