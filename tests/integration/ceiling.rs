//! `depthc bench --ceiling`'s kernels compute what they claim (so their figures are figures of
//! real work): the FMA loop against a CPU evaluation of the same recurrence, every sgemm tile
//! against a CPU product on awkward shapes, the copies bit for bit; and the command's table.

use depthc::device::ceiling::{
    copy, fma_loop, fma_loop_reference, sgemm, sgemm_fits, GemmTile, FMA_ACCUMULATORS, GEMM_TILES,
};
use depthc::testing::with_timeout;
use depthc::{Context, Error};
use std::process::Command;

/// Deterministic values in [-1, 1).
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

#[test]
fn fma_loop_matches_the_cpu_recurrence() {
    with_timeout(300, || {
        let ctx = Context::new().expect("a Vulkan device (lavapipe in CI)");
        // 333 invocations: not a multiple of the workgroup. m far from 1, so that a missing or
        // extra step changes the result by far more than the tolerance.
        let (m, a) = (0.9375f32, 0.0625f32);
        for &acc in FMA_ACCUMULATORS {
            for iters in [0u32, 1, 3] {
                let got = fma_loop(&ctx, acc, 333, iters, m, a).expect("fma_loop");
                let want = fma_loop_reference(acc, 333, iters, m, a);
                assert_eq!(got.len(), want.len());
                for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-5 * w.abs(),
                        "{acc} accumulators, {iters} trips, invocation {i}: GPU {g}, CPU {w}"
                    );
                }
            }
        }
        match fma_loop(&ctx, 9, 64, 1, m, a) {
            Err(Error::Limit { needed: 9, .. }) => {}
            other => panic!("9 accumulators: expected a limit error, got {other:?}"),
        }
    });
}

#[test]
fn sgemm_matches_a_cpu_product_with_every_tile() {
    with_timeout(300, || {
        let ctx = Context::new().expect("a Vulkan device (lavapipe in CI)");
        // (M, N, K): odd everything; N < 4 and K = 1; M over one workgroup's rows (64 × tile
        // rows) for the small tiles, with a partial last row block.
        // And K = 1024: the largest B panel (64 KiB) for 4 vec4 columns, several column tiles.
        for (m, n, k) in [(37, 29, 53), (1, 3, 1), (131, 6, 7), (5, 40, 1024)] {
            let a = values(m * k, 1);
            let b = values(k * n, 2);
            for &tile in GEMM_TILES.iter().filter(|t| sgemm_fits(k, **t)) {
                let c = sgemm(&ctx, tile, (m, n, k), &a, &b).expect("sgemm");
                assert_eq!(c.len(), m * n);
                for i in 0..m {
                    for j in 0..n {
                        let (mut want, mut scale) = (0f64, 0f64);
                        for q in 0..k {
                            let p = a[i * k + q] as f64 * b[q * n + j] as f64;
                            want += p;
                            scale += p.abs();
                        }
                        let got = c[i * n + j] as f64;
                        assert!(
                            (got - want).abs() <= 1e-6 * scale + 1e-30,
                            "{tile}, {m}x{n}x{k}, C[{i}][{j}]: GPU {got}, CPU {want}"
                        );
                    }
                }
            }
        }
        let wide = GemmTile {
            rows: 1,
            vec4_cols: 8,
        };
        assert!(!sgemm_fits(1024, wide));
        match sgemm(&ctx, wide, (1, 1, 1024), &[0.0; 1024], &[0.0; 1024]) {
            Err(Error::Limit {
                needed: 8192,
                limit: 4096,
                ..
            }) => {}
            other => panic!("a 128 KiB B panel: expected a limit error, got {other:?}"),
        }
        match sgemm(&ctx, GEMM_TILES[0], (2, 2, 2), &[0.0; 3], &[0.0; 4]) {
            Err(Error::Input { .. }) => {}
            other => panic!("3 values for a 2x2 A: expected an input error, got {other:?}"),
        }
    });
}

#[test]
fn copies_are_exact() {
    with_timeout(120, || {
        let ctx = Context::new().expect("a Vulkan device (lavapipe in CI)");
        let data = values(1001, 3);
        let got = copy(&ctx, false, &data).expect("copy_f32");
        assert!(got
            .iter()
            .map(|v| v.to_bits())
            .eq(data.iter().map(|v| v.to_bits())));
        let got = copy(&ctx, true, &data[..1000]).expect("copy_vec4_f32");
        assert!(got
            .iter()
            .map(|v| v.to_bits())
            .eq(data[..1000].iter().map(|v| v.to_bits())));
        assert!(
            matches!(copy(&ctx, true, &data), Err(Error::Input { .. })),
            "a vec4 copy of 1001 values must be refused"
        );
    });
}

#[test]
fn bench_ceiling_prints_every_variant_and_the_best() {
    with_timeout(300, || {
        let out = Command::new(env!("CARGO_BIN_EXE_depthc"))
            .args(["bench", "--ceiling", "--quick", "--iters", "2"])
            .output()
            .expect("run depthc");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // One row per variant, each with a positive finite rate.
        let rows: Vec<&str> = stdout
            .lines()
            .filter(|l| ["fma ", "sgemm ", "copy "].iter().any(|k| l.starts_with(k)))
            .filter(|l| l.ends_with("GFLOP/s") || l.ends_with("GB/s"))
            .filter(|l| !l.contains(':'))
            .collect();
        assert_eq!(
            rows.len(),
            FMA_ACCUMULATORS.len() + 2 * GEMM_TILES.len() + 2,
            "{stdout}"
        );
        for row in &rows {
            let f: Vec<&str> = row.split_whitespace().collect();
            let rate: f64 = f[f.len() - 2].parse().unwrap_or(f64::NAN);
            assert!(rate.is_finite() && rate > 0.0, "{row}");
        }
        for line in [
            "best fma",
            "best sgemm 64x64x64",
            "best sgemm 256x32x288",
            "copy vec4:",
        ] {
            assert!(stdout.contains(line), "no '{line}' in\n{stdout}");
        }
        let ctx = Context::new().expect("a Vulkan device (lavapipe in CI)");
        if ctx.has_timestamps() {
            assert!(stdout.contains("GPU timestamps"), "{stdout}");
        }
        // A model and --ceiling together are refused.
        let out = Command::new(env!("CARGO_BIN_EXE_depthc"))
            .args(["bench", "ipbasic-fast", "--ceiling"])
            .output()
            .expect("run depthc");
        assert!(!out.status.success());
    });
}
