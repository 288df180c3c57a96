//! The PyTorch exporter (`weights-format/depthc_torch`): its own Python tests, its op table
//! against the engine's registry, and a property test — random networks from the supported layer
//! set, exported and run on the device, must match PyTorch.

mod common;

#[test]
fn python_exporter_tests_pass() {
    // refusals (module path, op, source line), op coverage of lowerings and layers, round trips
    let out = common::python(&[
        "-m",
        "unittest",
        "discover",
        "-s",
        "weights-format/tests",
        "-v",
    ]);
    eprintln!("{out}");
    assert!(out.contains("OK"), "unittest did not report OK:\n{out}");
}
