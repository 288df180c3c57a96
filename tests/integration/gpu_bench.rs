//! `benches/gpu.sh --quick` on this machine's path (lavapipe + PyTorch on the CPU): it builds the
//! model from the reference module, times both sides and writes the markdown table.

use std::process::Command;

#[test]
fn gpu_sh_quick_writes_the_table() {
    depthc::testing::with_timeout(180, || {
        let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let dir = repo
            .join("target/tmp")
            .join(format!("gpu_bench_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("models")).unwrap();
        let out_md = dir.join("gpu.md");
        let out = Command::new("bash")
            .arg(repo.join("benches/gpu.sh"))
            .args(["--quick", "--device", "cpu"])
            // an empty --models: the model is written from the reference module
            .arg("--models")
            .arg(dir.join("models"))
            .arg("--work")
            .arg(&dir)
            .arg("--out")
            .arg(&out_md)
            .env("DEPTHC_BIN", env!("CARGO_BIN_EXE_depthc"))
            .output()
            .expect("run benches/gpu.sh");
        let log = format!(
            "{}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.status.success(), "{log}");
        let table = std::fs::read_to_string(&out_md).expect("the table");
        let _ = std::fs::remove_dir_all(&dir);
        assert!(
            table.contains(
                "| model | size | depthc ms | torch ms | ratio (depthc / torch) | reference |"
            ),
            "{table}"
        );
        let row = table
            .lines()
            .find(|l| l.starts_with("| ncnn_unguided | 64x96 |"))
            .unwrap_or_else(|| panic!("no NCNN unguided row in\n{table}"));
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        let (d, t, r): (f64, f64, f64) = (
            cells[3].parse().unwrap_or(f64::NAN),
            cells[4].parse().unwrap_or(f64::NAN),
            cells[5].parse().unwrap_or(f64::NAN),
        );
        assert!(d > 0.0 && t > 0.0, "{row}");
        // The ratio is of the unrounded times, the cells are rounded to 0.1 ms and 0.01: it
        // lies between the ratios of the cells' rounding intervals (at a few ms that interval is
        // wide: 5.6 / 3.0 printed with the ratio 1.84, which a 1 % bound refused).
        let (lo, hi) = ((d - 0.05) / (t + 0.05), (d + 0.05) / (t - 0.05).max(1e-9));
        assert!(
            r >= lo - 0.005 && r <= hi + 0.005,
            "{row}: ratio outside [{lo:.3}, {hi:.3}]"
        );
        assert!(
            table.contains(" (cpu);"),
            "the header names the PyTorch device: {table}"
        );
    });
}
