//! Hostile scenario files: every shipped scenario, mutated at random (a
//! value replaced by NaN, infinity, a huge number, a wrong type; a line
//! deleted or doubled; an unknown key; the text cut short), is either
//! accepted and then runs, or refused with one line that names the field
//! or the line and column, and never panics. A few refusals also go
//! through `rig sim`, which must exit 2 with that one line.

use std::path::{Path, PathBuf};
use std::process::Command;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestRunner};
use rig::Scenario;
use rig::compare::scenario_files;
use rig::sim::Simulation;
use rig_tests::{rig_binary, scratch_dir, workspace_root};

/// Values a hostile or careless file might hold, TOML spelling.
const VALUES: &[&str] = &[
    "nan",
    "+inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-320",
    "0",
    "-1",
    "18446744073709551616",
    "\"text\"",
    "true",
    "[]",
    "[nan, 1.0]",
    "{}",
    "1979-05-27T07:32:00Z",
];

/// One change to a scenario's text.
#[derive(Clone, Debug)]
enum Mutation {
    /// The value of assignment line `line` (modulo their count) replaced.
    Value { line: usize, value: usize },
    /// Line `line` deleted.
    Delete { line: usize },
    /// Line `line` written twice.
    Double { line: usize },
    /// An unknown key inserted after line `line`.
    Unknown { line: usize },
    /// The text cut after `at` characters.
    Truncate { at: usize },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let line = 0usize..10_000;
    prop_oneof![
        4 => (line.clone(), 0..VALUES.len()).prop_map(|(line, value)| Mutation::Value { line, value }),
        1 => line.clone().prop_map(|line| Mutation::Delete { line }),
        1 => line.clone().prop_map(|line| Mutation::Double { line }),
        1 => line.clone().prop_map(|line| Mutation::Unknown { line }),
        1 => (0usize..100_000).prop_map(|at| Mutation::Truncate { at }),
    ]
}

fn apply(text: &str, mutations: &[Mutation]) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for mutation in mutations {
        if lines.is_empty() {
            break;
        }
        match *mutation {
            Mutation::Value { line, value } => {
                let assignments: Vec<usize> = (0..lines.len())
                    .filter(|&i| {
                        let trimmed = lines[i].trim_start();
                        !trimmed.starts_with('#')
                            && !trimmed.starts_with('[')
                            && trimmed.contains('=')
                    })
                    .collect();
                if let Some(&i) = assignments.get(line % assignments.len().max(1)) {
                    let key = lines[i].split('=').next().unwrap_or_default().to_string();
                    lines[i] = format!("{key}= {}", VALUES[value]);
                }
            }
            Mutation::Delete { line } => {
                let i = line % lines.len();
                lines.remove(i);
            }
            Mutation::Double { line } => {
                let i = line % lines.len();
                let copy = lines[i].clone();
                lines.insert(i, copy);
            }
            Mutation::Unknown { line } => {
                let i = line % lines.len();
                lines.insert(i + 1, "bogus_field = 1".to_string());
            }
            Mutation::Truncate { at } => {
                let joined = lines.join("\n");
                let cut: String = joined
                    .chars()
                    .take(at % (joined.chars().count() + 1))
                    .collect();
                lines = cut.lines().map(str::to_string).collect();
            }
        }
    }
    lines.join("\n")
}

/// A refusal is one line, naming a field (`invalid value for `…``, `unknown
/// field`, `missing field`) or a place in the file (`path:line:column`).
fn assert_one_clear_line(error: &str, label: &str) {
    assert!(
        !error.is_empty() && !error.contains('\n'),
        "not one line: {error:?}"
    );
    let located = error
        .strip_prefix(label)
        .and_then(|rest| rest.strip_prefix(':'))
        .and_then(|rest| {
            let mut parts = rest.splitn(3, ':');
            let line: usize = parts.next()?.parse().ok()?;
            let column: usize = parts.next()?.parse().ok()?;
            Some(line > 0 && column > 0)
        })
        .unwrap_or(false);
    let names_a_field = error.contains("invalid value for `");
    assert!(
        located || names_a_field,
        "names neither a field nor a place: {error}"
    );
}

/// The property for one text: refused clearly, or accepted and runnable
/// (200 ticks, and never a panic either way).
fn check(text: &str, label: &Path) -> Result<Option<String>, TestCaseError> {
    let outcome = std::panic::catch_unwind(|| Scenario::parse(text, label));
    let Ok(parsed) = outcome else {
        return Err(TestCaseError::fail(format!(
            "Scenario::parse panicked on:\n{text}"
        )));
    };
    match parsed {
        Err(error) => {
            let error = error.to_string();
            assert_one_clear_line(&error, &label.display().to_string());
            Ok(Some(error))
        }
        Ok(scenario) => {
            let ran = std::panic::catch_unwind(|| {
                let mut simulation = Simulation::new(&scenario).map_err(|e| e.to_string())?;
                for _ in 0..simulation.ticks().min(200) {
                    simulation.step().map_err(|e| e.to_string())?;
                }
                Ok::<(), String>(())
            });
            match ran {
                Ok(Ok(())) => Ok(None),
                Ok(Err(error)) => Err(TestCaseError::fail(format!(
                    "accepted but does not run ({error}):\n{text}"
                ))),
                Err(_) => Err(TestCaseError::fail(format!("the run panicked on:\n{text}"))),
            }
        }
    }
}

/// `rig sim FILE`, its output in `dir/out`.
fn rig_sim(file: &Path, dir: &Path) -> std::process::Output {
    Command::new(rig_binary())
        .args([
            "sim",
            file.to_str().unwrap(),
            "--out",
            dir.join("out").to_str().unwrap(),
        ])
        .output()
        .unwrap()
}

#[test]
fn mutated_shipped_scenarios_are_accepted_or_refused_in_one_line_never_a_panic() {
    let root = workspace_root();
    let label = PathBuf::from("mutated.toml");
    let mut refusals = Vec::new();
    for file in scenario_files(&root.join("scenarios")).unwrap() {
        let text = std::fs::read_to_string(&file).unwrap();
        let mut runner = TestRunner::new(Config {
            cases: 2000,
            rng_seed: RngSeed::Fixed(0x5CE4_A210),
            failure_persistence: None,
            ..Config::default()
        });
        let strategy = proptest::collection::vec(mutation(), 1..4);
        let refused_here = std::cell::RefCell::new(Vec::new());
        let result = runner.run(&strategy, |mutations| {
            let mutated = apply(&text, &mutations);
            if let Some(error) = check(&mutated, &label)? {
                refused_here.borrow_mut().push((mutated, error));
            }
            Ok(())
        });
        let refused_here = refused_here.into_inner();
        if let Err(failure) = result {
            panic!("{}: {failure}", file.display());
        }
        // The mutations do bite: most are refused.
        assert!(
            refused_here.len() > 1000,
            "{}: {} refused",
            file.display(),
            refused_here.len()
        );
        refusals.extend(refused_here.into_iter().take(2));
    }
    // Through the binary: exit 2 and the same single line, prefixed.
    let dir = scratch_dir("scenario-fuzz");
    for (index, (text, error)) in refusals.iter().enumerate() {
        let path = dir.join(format!("mutated-{index}.toml"));
        std::fs::write(&path, text).unwrap();
        let output = rig_sim(&path, &dir);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{stderr}");
        let expected = error.replacen("mutated.toml", path.to_str().unwrap(), 1);
        assert_eq!(stderr.trim_end(), format!("error: {expected}"), "{text}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn empty_non_utf8_and_huge_files_are_refused_in_one_line() {
    let dir = scratch_dir("scenario-hostile");
    let cases: [(&str, Vec<u8>, &str); 4] = [
        ("empty", Vec::new(), "missing field `scenario`"),
        (
            "binary",
            vec![0xFF, 0xFE, 0x00, 0x9F],
            "stream did not contain valid UTF-8",
        ),
        ("spaces", vec![b' '; 4096], "missing field `scenario`"),
        (
            "deep",
            b"a = "
                .iter()
                .copied()
                .chain(std::iter::repeat_n(b'[', 100_000))
                .collect(),
            ":1:",
        ),
    ];
    for (name, bytes, needle) in cases {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, &bytes).unwrap();
        let output = rig_sim(&path, &dir);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{name}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{name}: {stderr}");
        assert!(stderr.contains(needle), "{name}: {stderr}");
        assert!(stderr.contains(path.to_str().unwrap()), "{name}: {stderr}");
    }
    let _ = std::fs::remove_dir_all(dir);
}
