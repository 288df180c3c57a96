//! The Rust ↔ WGSL contract of every compute kernel.
//!
//! Each WGSL uniform struct has a Rust mirror declared with [`uniform_struct!`]: `#[repr(C)]`,
//! `bytemuck::Pod`, the same name and the same field names (padding fields included). Each entry
//! point the Rust side dispatches has one [`KernelDef`]: its shader, its uniform struct, how many
//! bindings of group 0 it uses (the uniform at binding 0, then a dispatch's `binds` at 1, 2, …)
//! and its workgroup size, which the shader reads from its `override WG_SIZE: u32` and the Rust
//! side both sets as a pipeline constant and uses for the dispatch grid. Every family module lists
//! its definitions in a `KERNELS` table; [`super::kernels`] collects them.
//!
//! Checked twice: `tests/integration/shader_contracts.rs` reflects every entry point with naga (the bindings it
//! uses, the uniform struct's size, field names and offsets, the workgroup size override), and a
//! session refuses a dispatch whose uniform or binding count differs from its kernel's definition.

/// A `#[repr(C)]` Pod struct mirrored by the WGSL uniform struct [`UniformStruct::NAME`].
/// Implemented by [`uniform_struct!`].
pub trait UniformStruct: bytemuck::Pod {
    /// The struct's name, in Rust and in WGSL.
    const NAME: &'static str;
    /// (field name, byte offset) in declaration order.
    const FIELDS: &'static [(&'static str, usize)];
}

/// Declares a uniform struct: `#[repr(C)]`, `Pod`, and its [`UniformStruct`] description.
/// Field names must be the WGSL struct's (padding included; `vec4<u32>` is `[u32; 4]` at a
/// 16-byte offset, which explicit padding fields provide).
macro_rules! uniform_struct {
    ($(#[$meta:meta])* struct $name:ident { $($(#[$fmeta:meta])* $field:ident: $ty:ty),* $(,)? }) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
        struct $name {
            $($(#[$fmeta])* $field: $ty),*
        }

        impl $crate::ops::kernel::UniformStruct for $name {
            const NAME: &'static str = stringify!($name);
            const FIELDS: &'static [(&'static str, usize)] =
                &[$((stringify!($field), ::core::mem::offset_of!($name, $field))),*];
        }
    };
}
pub(crate) use uniform_struct;

/// The bytes of one uniform struct, and which struct they are.
#[derive(Clone, Debug)]
pub struct Uniform {
    name: &'static str,
    bytes: Vec<u8>,
}

impl Uniform {
    /// The uniform for `params`, recording its type.
    pub fn of<T: UniformStruct>(params: &T) -> Uniform {
        Uniform {
            name: T::NAME,
            bytes: bytemuck::bytes_of(params).to_vec(),
        }
    }

    /// The Rust (and WGSL) struct name.
    pub fn name(&self) -> &'static str {
        self.name
    }

    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }
}

/// A uniform struct as a kernel definition names it.
#[derive(Debug)]
pub struct UniformDecl {
    pub name: &'static str,
    /// `size_of` the Rust struct, in bytes.
    pub size: usize,
    /// (field name, byte offset) in declaration order.
    pub fields: &'static [(&'static str, usize)],
}

impl UniformDecl {
    pub const fn of<T: UniformStruct>() -> UniformDecl {
        UniformDecl {
            name: T::NAME,
            size: std::mem::size_of::<T>(),
            fields: T::FIELDS,
        }
    }
}

/// The name of every shader's workgroup-size override.
pub const WG_SIZE: &str = "WG_SIZE";

/// One entry point the Rust side dispatches.
#[derive(Debug)]
pub struct KernelDef {
    /// The shader family: `shaders/<family>.wgsl`, also the pipeline-cache module key.
    pub family: &'static str,
    /// Its source (`include_str!`).
    pub wgsl: &'static str,
    pub entry: &'static str,
    /// The struct bound at binding 0.
    pub uniform: UniformDecl,
    /// Bindings of group 0 the entry point uses: the uniform, then the dispatch's binds.
    pub bindings: u32,
    /// Invocations per workgroup: the shader's `WG_SIZE` override, set from here.
    pub workgroup_size: u32,
}
