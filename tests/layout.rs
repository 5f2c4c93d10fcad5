//! The house rule a reader relies on: an operator named `family/name` (or just `family`) is
//! declared in `operators/<family>/src/<name>.rs` (`-` written `_`), or, for a family that one
//! generic node serves (`score/*`), in `operators/<family>/src/<family>.rs`.

mod common;

use common::nighthawk;
use std::path::Path;

#[test]
fn every_registered_operator_lives_where_its_name_says() {
    let output = nighthawk()
        .args(["operators", "--json"])
        .output()
        .expect("nighthawk operators");
    assert!(output.status.success(), "{output:?}");
    let operators: Vec<serde_json::Value> =
        serde_json::from_slice(&output.stdout).expect("a JSON list of operators");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut misplaced = Vec::new();
    for operator in &operators {
        let name = operator["name"].as_str().expect("a name");
        let (family, member) = name.split_once('/').unwrap_or((name, name));
        let src = root.join("operators").join(family).join("src");
        let declared_in = |file: &str| {
            std::fs::read_to_string(src.join(file))
                .is_ok_and(|text| text.contains(&format!("\"{name}\"")))
        };
        let own_file = format!("{}.rs", member.replace('-', "_"));
        if !(declared_in(&own_file) || declared_in(&format!("{family}.rs"))) {
            misplaced.push(format!(
                "{name}: not declared in operators/{family}/src/{own_file}"
            ));
        }
    }
    assert!(operators.len() >= 20, "{operators:?}");
    assert!(misplaced.is_empty(), "{misplaced:#?}");
}

#[test]
fn no_source_outside_tests_and_build_scripts_reads_where_it_was_built() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut offenders = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir)
            .expect("a readable directory")
            .flatten()
        {
            let path = entry.path();
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if path.is_dir() {
                // Tests, benchmarks and fixtures may use their checkout; the binary may not.
                if !matches!(
                    name.as_ref(),
                    "target" | ".git" | ".venv" | "tests" | "benches" | "docs" | "node_modules"
                ) {
                    stack.push(path);
                }
            } else if name.ends_with(".rs") && name != "build.rs" {
                let text = std::fs::read_to_string(&path).unwrap_or_default();
                let code = text.split("#[cfg(test)]").next().unwrap_or_default();
                if code.contains(&format!("{}!(\"CARGO_MANIFEST_DIR\")", "env")) {
                    offenders.push(path.display().to_string());
                }
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "find files at run time (nighthawk_runtime::home) instead: {offenders:#?}"
    );
}
