#!/usr/bin/env bash
# Times every model here on depthc (Vulkan) and on the same PyTorch reference modules (CUDA where
# there is a GPU, else the CPU), same machine, same run, and writes a markdown table
# (target/bench/gpu.md unless --out). Arguments go to benches/gpu_bench.py (--help lists them).
# DEPTHC_BIN=PATH uses that depthc binary instead of building the release one.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
if [ -z "${DEPTHC_BIN:-}" ]; then
  cargo build --release --quiet --manifest-path "$repo/Cargo.toml"
  DEPTHC_BIN="$repo/target/release/depthc"
fi
# This checkout's depthc_torch / depthc_models first, even where another copy is installed.
export PYTHONPATH="$repo/weights-format${PYTHONPATH:+:$PYTHONPATH}"
exec python3 "$repo/benches/gpu_bench.py" --depthc "$DEPTHC_BIN" "$@"
