//! The PyTorch package `weights-format/` (issue 22): it installs into a fresh virtual environment
//! and its trainer's entry point runs there, and the trainer's own tests
//! (`weights-format/tests/test_training.py`: every recipe 20 CPU steps on ../shared frames, the
//! loss falls, the exported model run by this build's `depthc run` reproduces the checkpoint;
//! `--resume` bit-exact, also after a kill; two `torchrun` processes equal one with the doubled
//! batch; bad input) pass with this build's binary as the validation backend.

use crate::common;

/// Runs the trainer's tests whose names match one of `filters` (unittest `-k`).
fn trainer_tests_pass(filters: &[&str]) {
    let mut args = vec![
        "-m",
        "unittest",
        "weights-format/tests/test_training.py",
        "-v",
    ];
    for f in filters {
        args.extend(["-k", f]);
    }
    let out = common::python_command()
        .args(&args)
        .env("DEPTHC_BIN", env!("CARGO_BIN_EXE_depthc"))
        .output()
        .expect("run python3 (bash .ci/setup installs torch)");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{text}");
    assert!(out.status.success(), "the trainer's tests failed:\n{text}");
    // skipped tests print "skipped": with ../shared required, nothing may skip
    if std::env::var("DEPTHC_REQUIRE_SHARED").as_deref() == Ok("1") {
        assert!(!text.contains("skipped"), "trainer tests skipped:\n{text}");
    }
}

/// Every recipe: 20 CPU steps, the loss falls, the exported model reproduces the checkpoint.
#[test]
fn every_recipe_trains_with_this_builds_binary_as_validation_backend() {
    trainer_tests_pass(&["EveryRecipeTrains"]);
}

/// `--resume` bit-exact (2 × 5 steps, and a run killed between checkpoints), `torchrun` with two
/// processes against one with the doubled batch, bad input, `--list`.
#[test]
fn the_trainer_resumes_distributes_and_refuses_bad_input() {
    trainer_tests_pass(&["Resume", "Distributed", "BadInput"]);
}

#[test]
fn the_package_installs_in_a_fresh_venv_and_lists_the_recipes() {
    // --system-site-packages: torch comes from the machine (a fresh venv would download 1 GB);
    // the package itself is installed from this checkout, and run from outside it.
    let venv = common::repo().join("target/package-venv");
    let _ = std::fs::remove_dir_all(&venv);
    let run = |cmd: &mut std::process::Command, what: &str| {
        let out = cmd
            .output()
            .unwrap_or_else(|e| panic!("cannot start {what}: {e}"));
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.status.success(), "{what} failed:\n{text}");
        text
    };
    run(
        std::process::Command::new("python3")
            .args(["-m", "venv", "--system-site-packages"])
            .arg(&venv),
        "python3 -m venv",
    );
    let python = venv.join("bin/python");
    run(
        std::process::Command::new(&python)
            .args(["-m", "pip", "install", "-q", "--no-deps"])
            .arg(common::repo().join("weights-format")),
        "pip install ./weights-format",
    );
    let listed = run(
        std::process::Command::new(&python)
            .args(["-m", "depthc_models.train", "--list"])
            .env_remove("PYTHONPATH")
            .current_dir(std::env::temp_dir()),
        "python -m depthc_models.train --list",
    );
    for recipe in ["eirnet", "nnnet-stage1", "nnnet-stage2", "m2g", "hfd-vits"] {
        assert!(listed.contains(recipe), "--list lacks {recipe}:\n{listed}");
    }
    let site = run(
        std::process::Command::new(&python)
            .args([
                "-c",
                "import depthc_torch, depthc_models, os; \
                 print(depthc_torch.__file__); \
                 print(os.path.isfile(os.path.join(os.path.dirname(depthc_models.__file__), 'penet_keys.json')))",
            ])
            .env_remove("PYTHONPATH")
            .current_dir(std::env::temp_dir()),
        "import the installed packages",
    );
    assert!(
        site.contains("package-venv") && site.trim_end().ends_with("True"),
        "imported from elsewhere, or the package data is missing:\n{site}"
    );
    let _ = std::fs::remove_dir_all(&venv);
}
