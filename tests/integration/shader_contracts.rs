//! The Rust ↔ WGSL contract of every kernel, checked by reflecting the shaders with naga (no
//! device needed). For each `depthc::ops::kernels()` entry: the entry point exists; the group-0
//! bindings it actually uses (naga's per-entry-point global-use analysis) are exactly
//! `0..bindings` — the uniform plus what the Rust dispatch binds; binding 0 is a uniform of the
//! struct the Rust side fills, with the same name, size (naga's `Layouter`), field names and
//! field offsets; the workgroup size is the `WG_SIZE` override the Rust side sets. And every entry
//! point of every `shaders/*.wgsl` has a definition, so none goes unchecked.

use depthc::ops::{kernels, KernelDef, WG_SIZE};
use std::collections::{BTreeMap, BTreeSet};

struct Shader {
    module: naga::Module,
    info: naga::valid::ModuleInfo,
    layouter: naga::proc::Layouter,
}

fn load(family: &str, src: &str) -> Shader {
    let module = naga::front::wgsl::parse_str(src)
        .unwrap_or_else(|e| panic!("{family}: {}", e.emit_to_string(src)));
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("{family}: {}", e.emit_to_string(src)));
    let mut layouter = naga::proc::Layouter::default();
    layouter
        .update(module.to_ctx())
        .unwrap_or_else(|e| panic!("{family}: layout: {e}"));
    Shader {
        module,
        info,
        layouter,
    }
}

/// Every way `def` disagrees with its shader.
fn mismatches(def: &KernelDef, sh: &Shader) -> Vec<String> {
    let what = format!("{}/{}", def.family, def.entry);
    let m = &sh.module;
    let Some(index) = m.entry_points.iter().position(|e| e.name == def.entry) else {
        return vec![format!(
            "{what}: no such entry point in shaders/{}.wgsl",
            def.family
        )];
    };
    let ep = &m.entry_points[index];
    let uses = sh.info.get_entry_point(index);
    let mut errs = Vec::new();

    // Bindings the entry point really uses (not merely declared in the module).
    let mut used: Vec<(u32, &naga::GlobalVariable)> = Vec::new();
    for (handle, var) in m.global_variables.iter() {
        if uses[handle].is_empty() {
            continue;
        }
        match &var.binding {
            Some(rb) if rb.group == 0 => used.push((rb.binding, var)),
            Some(rb) => errs.push(format!(
                "{what}: {:?} is in group {}; the Rust side binds group 0 only",
                var.name, rb.group
            )),
            None => {}
        }
    }
    used.sort_by_key(|(b, _)| *b);
    let numbers: Vec<u32> = used.iter().map(|(b, _)| *b).collect();
    let expected: Vec<u32> = (0..def.bindings).collect();
    if numbers != expected {
        errs.push(format!(
            "{what}: the shader uses bindings {numbers:?}, the Rust side binds {expected:?} \
             (the uniform + {} buffers)",
            def.bindings.saturating_sub(1)
        ));
    }

    // The uniform at binding 0.
    match used.iter().find(|(b, _)| *b == 0) {
        None => errs.push(format!("{what}: binding 0 (the uniform) is not used")),
        Some((_, var)) => {
            let ty = &m.types[var.ty];
            if var.space != naga::AddressSpace::Uniform {
                errs.push(format!(
                    "{what}: binding 0 is {:?}, not a uniform",
                    var.space
                ));
            }
            if ty.name.as_deref() != Some(def.uniform.name) {
                errs.push(format!(
                    "{what}: binding 0 is a {:?}, the Rust side fills {}",
                    ty.name, def.uniform.name
                ));
            }
            let size = sh.layouter[var.ty].size as usize;
            if size != def.uniform.size {
                errs.push(format!(
                    "{what}: WGSL {} is {size} bytes, Rust {} is {} bytes",
                    def.uniform.name, def.uniform.name, def.uniform.size
                ));
            }
            match &ty.inner {
                naga::TypeInner::Struct { members, .. } => {
                    let wgsl: Vec<(String, usize)> = members
                        .iter()
                        .map(|f| (f.name.clone().unwrap_or_default(), f.offset as usize))
                        .collect();
                    let rust: Vec<(String, usize)> = def
                        .uniform
                        .fields
                        .iter()
                        .map(|(n, o)| (n.to_string(), *o))
                        .collect();
                    if wgsl != rust {
                        errs.push(format!(
                            "{what}: {} fields (name, offset) differ: WGSL {wgsl:?}, Rust {rust:?}",
                            def.uniform.name
                        ));
                    }
                }
                other => errs.push(format!("{what}: binding 0 is not a struct: {other:?}")),
            }
        }
    }

    // @workgroup_size(WG_SIZE), one-dimensional.
    let from_override = match ep.workgroup_size_overrides {
        Some([Some(x), None, None]) => matches!(
            m.global_expressions[x],
            naga::Expression::Override(o) if m.overrides[o].name.as_deref() == Some(WG_SIZE)
        ),
        _ => false,
    };
    if !from_override || ep.workgroup_size[1..] != [1, 1] {
        errs.push(format!(
            "{what}: the workgroup size must be @workgroup_size({WG_SIZE}) (set from the Rust \
             side), got {:?} / {:?}",
            ep.workgroup_size, ep.workgroup_size_overrides
        ));
    }
    if def.workgroup_size == 0 {
        errs.push(format!("{what}: workgroup size 0"));
    }
    errs
}

#[test]
fn every_kernel_matches_its_shader() {
    let defs = kernels();
    assert!(!defs.is_empty(), "ops::kernels() is empty");
    let mut shaders: BTreeMap<&str, Shader> = BTreeMap::new();
    let mut failures = Vec::new();
    let mut seen = BTreeSet::new();
    for def in &defs {
        if !seen.insert((def.family, def.entry)) {
            failures.push(format!("{}/{}: defined twice", def.family, def.entry));
        }
        let sh = shaders
            .entry(def.family)
            .or_insert_with(|| load(def.family, def.wgsl));
        failures.extend(mismatches(def, sh));
    }

    // Every entry point of every shader file is dispatched through a definition.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("shaders/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "wgsl"))
        .collect();
    files.sort();
    // conv, conv_transpose and elementwise are compiled with this file in front (src/ops)
    let activation = std::fs::read_to_string(dir.join("activation.wgsl")).expect("activation.wgsl");
    for path in files {
        let family = path
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        let mut src = std::fs::read_to_string(&path).expect("read shader");
        let def = defs.iter().find(|d| d.family == family);
        if def.is_some_and(|d| d.wgsl == format!("{activation}{src}")) {
            src = format!("{activation}{src}");
        }
        let sh = load(&family, &src);
        for ep in &sh.module.entry_points {
            if !seen.contains(&(family.as_str(), ep.name.as_str())) {
                failures.push(format!(
                    "{family}/{}: an entry point without a KernelDef in ops::kernels()",
                    ep.name
                ));
            }
        }
        if let Some(def) = def {
            if def.wgsl != src {
                failures.push(format!(
                    "{family}: the source the ops include is not shaders/{family}.wgsl"
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} contract mismatches:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
