//! Every WGSL file in `shaders/` parses and validates with naga on its own (no device needed).

#[test]
fn every_shader_validates_with_naga() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("shaders/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "wgsl"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 10,
        "expected the shader families, found {}",
        files.len()
    );
    let mut failures = Vec::new();
    for path in &files {
        let mut src = std::fs::read_to_string(path).expect("read shader");
        // these families are compiled with the shared activation functions in front (src/ops)
        if [
            "conv.wgsl",
            "conv_deep.wgsl",
            "conv_gemm.wgsl",
            "conv_transpose.wgsl",
            "elementwise.wgsl",
            "winograd.wgsl",
        ]
        .iter()
        .any(|f| path.ends_with(f))
        {
            src = std::fs::read_to_string(dir.join("activation.wgsl")).expect("activation.wgsl")
                + &src;
        }
        match naga::front::wgsl::parse_str(&src) {
            Err(e) => failures.push(format!("{}: {}", path.display(), e.emit_to_string(&src))),
            Ok(module) => {
                let mut v = naga::valid::Validator::new(
                    naga::valid::ValidationFlags::all(),
                    naga::valid::Capabilities::all(),
                );
                if let Err(e) = v.validate(&module) {
                    failures.push(format!("{}: {}", path.display(), e.emit_to_string(&src)));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
