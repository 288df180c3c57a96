//! The integration tests, one module per area, in one test binary: each binary links wgpu,
//! naga and the engine, so one binary links once, and its tests share the process's test
//! device (`depthc::testing::gpu`) and the variant-sweep context (`common::forcing`) instead of
//! opening them per file. `cargo test --test integration -- MODULE::` runs one area.
//! `fuzz_regressions.rs` and `steady_state_alloc.rs` stay binaries of their own: each installs a
//! counting global allocator.

mod common;

mod byom;
mod c_abi;
mod ceiling;
mod complete;
mod complete_scans;
mod dav2;
mod edges;
mod eirnet;
mod embedding;
mod eval;
mod exporter;
mod f16_storage;
mod fixtures;
mod geometry;
mod golden;
mod gpu_bench;
mod headless;
mod hf;
mod hfd;
mod ipbasic_golden;
mod m2g;
mod model_errors;
mod pipelined;
mod profile;
mod project;
mod propagation;
mod python_bindings;
mod range_eval;
mod range_image;
mod resize;
mod rgb_guided;
mod robustness;
mod run;
mod shader_contracts;
mod shaders_validate;
mod synth;
mod training;
mod transformer;
mod tune;
