//! The code's own boundaries (ARCHITECTURE.md, docs/style.md), checked on the sources: the
//! command line is private to the binary (the library's one entry to it is `run_cli`), no
//! library module imports from `cli/`, and many parameters go in structs, not lint
//! exceptions.

mod common;

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn sources(dirs: &[&str]) -> Vec<(PathBuf, String)> {
    let mut files = Vec::new();
    for d in dirs {
        rust_files(&common::root().join(d), &mut files);
    }
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            (p, text)
        })
        .collect()
}

#[test]
fn the_command_line_is_private_to_the_binary() {
    let lib = std::fs::read_to_string(common::root().join("src/lib.rs")).unwrap();
    assert!(
        lib.lines().any(|l| l.trim() == "mod cli;"),
        "src/lib.rs must declare `mod cli;` (private)"
    );
    assert!(!lib.contains("pub mod cli"), "cli is public in src/lib.rs");
    for (p, text) in sources(&[
        "src",
        "crates/odocal-py/src",
        "tests",
        "examples",
        "benches",
    ]) {
        let in_cli = p.components().any(|c| c.as_os_str() == "cli");
        // src/lib.rs's `run_cli` is the one way in (checked above: `mod cli;`).
        if in_cli || p.ends_with("tests/code_rules.rs") || p.ends_with("src/lib.rs") {
            continue;
        }
        for (i, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            assert!(
                !code.contains("cli::"),
                "{}:{}: reaches into the command line: {line}",
                p.display(),
                i + 1
            );
        }
    }
}

#[test]
fn no_lint_exception_for_many_arguments() {
    for (p, text) in sources(&[
        "src",
        "crates/odocal-py/src",
        "tests",
        "examples",
        "benches",
    ]) {
        if p.ends_with("tests/code_rules.rs") {
            continue;
        }
        assert!(
            !text.contains("clippy::too_many_arguments"),
            "{}: #[allow(clippy::too_many_arguments)]: use a parameter struct",
            p.display()
        );
    }
}
