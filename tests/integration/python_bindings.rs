//! The Python bindings under `cargo test`: installs the module `depthc` (`pip install .`, maturin,
//! feature `python`) into a virtual environment in `target/python-venv` and runs
//! `tests/python/test_bindings.py` with pytest against this build's CLI. Needs python3 with pip,
//! venv, maturin, pytest, numpy, Pillow and safetensors (`.ci/setup` installs them); the venv sees
//! them (`--system-site-packages`), so the install needs no network.

use crate::common;

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Runs `cmd` to completion or kills it after `limit`; returns (success, stdout + stderr).
fn run_with_limit(mut cmd: Command, what: &str, limit: Duration) -> (bool, String) {
    let dir = common::repo().join("target/python-venv");
    let log = dir.join(format!("{}.log", what.replace(' ', "-")));
    let file = std::fs::File::create(&log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
    let err = file.try_clone().expect("clone the log file handle");
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::from(file))
        .stderr(Stdio::from(err))
        .spawn()
        .unwrap_or_else(|e| {
            panic!("cannot start {what}: {e} (is python3 installed? bash .ci/setup)")
        });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for the child") {
            break Some(s);
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let out = std::fs::read_to_string(&log).unwrap_or_default();
    match status {
        Some(s) => (s.success(), out),
        None => panic!("{what} did not finish within {} s:\n{out}", limit.as_secs()),
    }
}

fn venv() -> PathBuf {
    let dir = common::repo().join("target/python-venv");
    let python = dir.join("bin/python");
    if !python.exists() {
        let out = Command::new("python3")
            .args(["-m", "venv", "--system-site-packages"])
            .arg(&dir)
            .output()
            .expect("run python3 -m venv (is python3 installed? bash .ci/setup)");
        assert!(
            out.status.success(),
            "python3 -m venv {} failed:\n{}",
            dir.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    python
}

fn tail(s: &str, lines: usize) -> String {
    let v: Vec<&str> = s.lines().collect();
    v[v.len().saturating_sub(lines)..].join("\n")
}

#[test]
fn python_bindings_pass_pytest() {
    let repo = common::repo();
    let python = venv();
    let has = |module: &str| {
        Command::new(&python)
            .args(["-c", &format!("import {module}")])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    for module in ["maturin", "pytest", "numpy", "PIL", "safetensors"] {
        assert!(
            has(module),
            "the Python tests need the module '{module}' (bash .ci/setup installs it)"
        );
    }

    // `pip install .` as a user runs it, without build isolation (maturin comes from the system,
    // so no download) and with the dependencies already present. The build backend runs the
    // `maturin` executable from PATH, which a `pip install --user` may have put elsewhere.
    let locate = "import importlib.metadata as m, os; print(next(os.path.dirname(os.path.realpath(f.locate())) for f in m.files('maturin') if f.name == 'maturin' and f.parent.name == 'bin'))";
    let maturin_bin = Command::new(&python)
        .args(["-c", locate])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()));
    let path = std::env::var_os("PATH").unwrap_or_default();
    let path = std::env::join_paths(maturin_bin.into_iter().chain(std::env::split_paths(&path)))
        .expect("PATH with maturin's folder");
    let mut install = Command::new(&python);
    install.env("PATH", path);
    install
        .args(["-m", "pip", "install", "--no-build-isolation", "--no-deps"])
        .args([
            "--force-reinstall",
            "--no-cache-dir",
            "--disable-pip-version-check",
        ])
        .arg(&repo)
        .current_dir(&repo);
    let t0 = Instant::now();
    let (ok, out) = run_with_limit(install, "pip install", Duration::from_secs(45 * 60));
    assert!(ok, "pip install . failed:\n{}", tail(&out, 80));
    eprintln!("pip install .: {:.0} s", t0.elapsed().as_secs_f64());

    let mut pytest = Command::new(&python);
    pytest
        .args(["-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider"])
        .arg(repo.join("tests/python"))
        .env("DEPTHC_CLI", env!("CARGO_BIN_EXE_depthc"))
        .env(
            "XDG_RUNTIME_DIR",
            std::env::var("XDG_RUNTIME_DIR").unwrap_or_else(|_| "/tmp".into()),
        )
        .current_dir(&repo);
    let (ok, out) = run_with_limit(pytest, "pytest", Duration::from_secs(15 * 60));
    // Skips (tests needing ../shared) reported as the Rust tests report theirs; pytest -rs
    // prints `SKIPPED [1] tests/python/test_bindings.py:LINE: TEST: needs ...`.
    for line in out.lines().filter(|l| l.starts_with("SKIPPED ")) {
        let reason = line
            .split_once("] ")
            .and_then(|(_, r)| r.split_once(": "))
            .map_or(line, |(_, r)| r);
        let _ = writeln!(
            std::io::stderr().lock(),
            "{}python_bindings_pass_pytest: {reason}",
            depthc::testing::SKIP_MARK
        );
    }
    assert!(ok, "pytest tests/python failed:\n{}", tail(&out, 120));
    assert!(
        out.contains(" passed"),
        "pytest reported nothing passed:\n{out}"
    );
}
