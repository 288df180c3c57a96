//! On a headless machine (no `XDG_RUNTIME_DIR`, or one that does not exist) the Vulkan loader's
//! Wayland code would print `error: XDG_RUNTIME_DIR is invalid or not set in the environment.`
//! once per driver, worded like depthc's own errors; depthc gives it a private runtime directory
//! first (`device::quiet_headless_runtime_dir`), so commands print only their own output.

use std::process::Command;

#[test]
fn depthc_devices_on_a_headless_machine_prints_no_runtime_dir_error() {
    for (label, value) in [
        ("unset", None),
        ("missing", Some("/nonexistent/depthc-runtime")),
    ] {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_depthc"));
        cmd.arg("devices").env_remove("XDG_RUNTIME_DIR");
        if let Some(v) = value {
            cmd.env("XDG_RUNTIME_DIR", v);
        }
        let out = cmd.output().expect("run depthc devices");
        let (stdout, stderr) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        assert!(out.status.success(), "{label}: {stdout}{stderr}");
        assert!(
            !stderr.contains("XDG_RUNTIME_DIR"),
            "XDG_RUNTIME_DIR {label}: the driver's noise reached the terminal:\n{stderr}"
        );
        assert!(
            stdout.contains("[0] "),
            "{label}: no device listed:\n{stdout}"
        );
    }
}
