//! The "bring your own model" example of weights-format/README.md runs: a user's RGB-guided network
//! trained for a few steps on `depthc synth` frames, exported, run with `depthc run` (checked
//! against PyTorch inside the script, with the default kernels and with each kernel variant the
//! tuner could pick) and `depthc complete --rgb --calib`, then scored.

use crate::common;

#[test]
fn bring_your_own_model_example_runs() {
    let work = common::repo()
        .join("target/tmp")
        .join(format!("byom_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let log = common::python(&[
        "weights-format/examples/byom_guided.py",
        "--depthc",
        env!("CARGO_BIN_EXE_depthc"),
        "--work",
        &work.to_string_lossy(),
        "--frames",
        "2",
        "--steps",
        "25",
        "--every-variant",
    ]);
    eprintln!("{log}");
    assert!(log.contains("depthc run vs PyTorch"), "{log}");
    assert!(log.contains("every kernel variant forced: "), "{log}");
    assert!(
        log.contains("depthc run [variant "),
        "no variant was offered: {log}"
    );
    let completed: Vec<_> = std::fs::read_dir(work.join("completed"))
        .expect("completed folder")
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
        .collect();
    assert_eq!(completed.len(), 2, "{log}");
    let _ = std::fs::remove_dir_all(&work);
}
