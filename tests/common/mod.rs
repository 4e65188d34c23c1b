//! Shared helpers for integration tests: the odocal binary, fixture paths, and the Python
//! oracle environment (rosbags, mcap, scipy, evo, polars, rerun-sdk) in `.venv`.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn fixture(rel: &str) -> PathBuf {
    root().join("fixtures").join(rel)
}

/// The third-party recordings in `../shared/data` (next to the checkout).
pub fn shared_data(name: &str) -> PathBuf {
    root().join("..").join("shared").join("data").join(name)
}

/// Path of a Python interpreter that has the packages of `tests/requirements.txt`.
/// Creates `.venv` and installs them on first use (once per test binary), so `cargo test`
/// works on a fresh machine that has python3; `.ci/run` does the same up front.
pub fn python() -> PathBuf {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        let root = root();
        let venv = root.join(".venv");
        let py = venv.join("bin").join("python");
        let req = root.join("tests").join("requirements.txt");
        let want = std::fs::read_to_string(&req).expect("tests/requirements.txt");
        let stamp = venv.join(".odocal-requirements");
        if std::fs::read_to_string(&stamp).ok().as_deref() == Some(want.as_str()) && py.exists() {
            return py;
        }
        if !py.exists() {
            run(Command::new("python3").args(["-m", "venv"]).arg(&venv));
        }
        run(Command::new(&py)
            .args(["-m", "pip", "install", "-q", "-r"])
            .arg(&req));
        std::fs::write(&stamp, want).unwrap();
        py
    })
    .clone()
}

/// Runs a Python script (inline source) with arguments; panics with its stderr on failure and
/// returns its stdout.
pub fn run_python(script: &str, args: &[&dyn AsRef<std::ffi::OsStr>]) -> String {
    let mut cmd = Command::new(python());
    cmd.arg("-c").arg(script);
    for a in args {
        cmd.arg(a.as_ref());
    }
    let out = cmd.output().expect("run python");
    assert!(
        out.status.success(),
        "python failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn run(cmd: &mut Command) {
    let status = cmd
        .status()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(status.success(), "{cmd:?} failed");
}

/// The odocal binary built for these tests.
pub fn odocal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_odocal"))
}

pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

pub fn exists(p: &Path) -> bool {
    p.exists()
}

/// Runs a command and asserts it succeeded, showing its stderr otherwise.
pub trait RunOk {
    fn run_ok(&mut self) -> std::process::Output;
}

impl RunOk for Command {
    fn run_ok(&mut self) -> std::process::Output {
        let out = self
            .output()
            .unwrap_or_else(|e| panic!("cannot run {self:?}: {e}"));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        out
    }
}
