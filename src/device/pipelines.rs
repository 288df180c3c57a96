//! Compute pipelines, created when a model is loaded and shared between nodes that need the
//! same shader entry point with the same `override` constants.

use super::storage::{f16_storage_wgsl, Storage};
use crate::error::{Error, Result};
use crate::ops::KernelDef;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// A compiled compute pipeline, the layout of its bind group 0 and the contract it was built
/// from (uniform struct, binding count, workgroup size).
pub struct Kernel {
    /// `family/entry[constants]`, the GPU label.
    pub label: String,
    /// The compiled pipeline.
    pub pipeline: wgpu::ComputePipeline,
    /// The layout of its bind group 0.
    pub layout: wgpu::BindGroupLayout,
    /// The contract it was built from.
    pub def: &'static KernelDef,
    /// How its float storage bindings hold values ([`super::storage`]).
    pub storage: Storage,
    /// With f16 storage: the storage bindings the entry point uses that stay as they are
    /// (`u32` / `i32` words), to which a session must not bind a tensor. Empty for f32.
    pub word_bindings: Vec<u32>,
}

type Key = (&'static str, &'static str, Storage, Vec<(String, u64)>);

/// A compiled shader module and, for an f16 variant, the word bindings of each entry point.
struct Module {
    module: Arc<wgpu::ShaderModule>,
    word_bindings: HashMap<String, Vec<u32>>,
}

/// Shader modules and pipelines of one context, by shader family, storage, entry and constants.
#[derive(Default)]
pub struct PipelineCache {
    modules: Mutex<HashMap<(&'static str, Storage), Arc<Module>>>,
    kernels: Mutex<HashMap<Key, Arc<Kernel>>>,
}

/// The f16 variant of `wgsl` and, for every entry point, the storage bindings it uses that are
/// not converted (found by naga's validator, which records which globals an entry point uses).
fn f16_module_source(family: &str, wgsl: &str) -> Result<(String, HashMap<String, Vec<u32>>)> {
    let shader = f16_storage_wgsl(wgsl)
        .map_err(|e| Error::Gpu(format!("shaders/{family}.wgsl: f16 storage variant: {e}")))?;
    let module = naga::front::wgsl::parse_str(&shader.wgsl).map_err(|e| {
        Error::Gpu(format!(
            "shaders/{family}.wgsl: f16 storage variant does not parse: {}",
            e.emit_to_string(&shader.wgsl)
        ))
    })?;
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .map_err(|e| {
        Error::Gpu(format!(
            "shaders/{family}.wgsl: f16 storage variant does not validate: {}",
            e.emit_to_string(&shader.wgsl)
        ))
    })?;
    let mut words = HashMap::new();
    for (i, ep) in module.entry_points.iter().enumerate() {
        let fi = info.get_entry_point(i);
        let used: Vec<u32> = module
            .global_variables
            .iter()
            .filter(|(h, g)| {
                !fi[*h].is_empty()
                    && g.binding.as_ref().is_some_and(|rb| {
                        shader.bindings.iter().any(|b| {
                            !b.f16
                                && b.binding == rb.binding
                                && g.name.as_deref() == Some(b.name.as_str())
                        })
                    })
            })
            .filter_map(|(_, g)| g.binding.as_ref().map(|b| b.binding))
            .collect();
        words.insert(ep.name.clone(), used);
    }
    Ok((shader.wgsl, words))
}

impl PipelineCache {
    /// The kernel `def` (entry point `def.entry` of shader `def.family`) with the given override
    /// constants and the context's storage ([`super::Context::storage`]), compiled once per
    /// distinct key. Validation errors are returned, not panicked.
    pub fn get(
        &self,
        ctx: &super::Context,
        def: &'static KernelDef,
        constants: &[(&str, f64)],
    ) -> Result<Arc<Kernel>> {
        self.get_with_storage(ctx, def, constants, ctx.storage())
    }

    /// [`PipelineCache::get`] with the given storage (the device ceiling measures f32 kernels
    /// on any context).
    pub fn get_with_storage(
        &self,
        ctx: &super::Context,
        def: &'static KernelDef,
        constants: &[(&str, f64)],
        storage: Storage,
    ) -> Result<Arc<Kernel>> {
        let (family, wgsl, entry) = (def.family, def.wgsl, def.entry);
        let key: Key = (
            family,
            entry,
            storage,
            constants
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_bits()))
                .collect(),
        );
        // The scope lock before the cache's: compiling takes it (`ctx.scoped`), and a model's
        // load holds it around its pipelines, so this order is the only one.
        let _scope = ctx.scope_lock.enter();
        let mut kernels = self.kernels.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(k) = kernels.get(&key) {
            return Ok(k.clone());
        }
        let module = {
            let mut modules = self.modules.lock().unwrap_or_else(|p| p.into_inner());
            match modules.get(&(family, storage)) {
                Some(m) => m.clone(),
                None => {
                    let (source, word_bindings) = match storage {
                        Storage::F32 => (wgsl.to_string(), HashMap::new()),
                        Storage::F16 => f16_module_source(family, wgsl)?,
                    };
                    let m =
                        ctx.scoped(&format!("shaders/{family}.wgsl does not compile"), || {
                            // Our own shaders, whose loops are all bounded by uniforms: skip the loop
                            // counters naga would inject, which stop lavapipe from unrolling register
                            // tiles. Bounds checks stay on.
                            let checks = wgpu::ShaderRuntimeChecks {
                                force_loop_bounding: false,
                                ..wgpu::ShaderRuntimeChecks::checked()
                            };
                            let desc = wgpu::ShaderModuleDescriptor {
                                label: Some(family),
                                source: wgpu::ShaderSource::Wgsl(source.as_str().into()),
                            };
                            // SAFETY: the shaders are this crate's, every loop terminates.
                            Ok(unsafe { ctx.device.create_shader_module_trusted(desc, checks) })
                        })?;
                    let m = Arc::new(Module {
                        module: Arc::new(m),
                        word_bindings,
                    });
                    modules.insert((family, storage), m.clone());
                    m
                }
            }
        };
        let tag = match storage {
            Storage::F32 => "",
            Storage::F16 => "@f16",
        };
        let label = if constants.is_empty() {
            format!("{family}/{entry}{tag}")
        } else {
            let c: Vec<String> = constants.iter().map(|(k, v)| format!("{k}={v}")).collect();
            format!("{family}/{entry}{tag}[{}]", c.join(","))
        };
        let pipeline = ctx.scoped(&format!("pipeline {label}"), || {
            Ok(ctx
                .device
                .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(&label),
                    layout: None,
                    module: &module.module,
                    entry_point: Some(entry),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants,
                        zero_initialize_workgroup_memory: false,
                    },
                    cache: None,
                }))
        })?;
        let layout = pipeline.get_bind_group_layout(0);
        let kernel = Arc::new(Kernel {
            label,
            pipeline,
            layout,
            def,
            storage,
            word_bindings: module.word_bindings.get(entry).cloned().unwrap_or_default(),
        });
        kernels.insert(key, kernel.clone());
        Ok(kernel)
    }
}
