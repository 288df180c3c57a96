//! How tensors are stored on the device: f32 (the default) or f16 ("f16 storage", ncnn's
//! `use_fp16_storage`): every float tensor, and every storage-buffer parameter, is held as f16
//! while every kernel still loads into f32, computes and accumulates in f32 and rounds only when
//! it stores. The host API stays f32: uploads and readbacks convert.
//!
//! The f16 kernels are not written by hand: [`f16_storage_wgsl`] derives each shader's f16
//! variant from its f32 source when the pipeline is built. Every storage binding of type
//! `array<f32>`, `array<vec2<f32>>` or `array<vec4<f32>>` becomes the f16 type; every load from
//! it is wrapped in `f32(..)` / `vecN<f32>(..)`, every store converts its value to f16 and a
//! compound store (`x[i] += v`) becomes a load, an f32 operation and a store. Bindings of other
//! types (`u32`, `i32` words) are left as they are; a session refuses to bind a tensor to one
//! (its op cannot take f16 tensors). Uniform buffers (the convolution weights) stay f32.
//!
//! What is checked, and what is not (f16: largest finite 65504, about 3 significant decimal
//! digits, relative rounding 2^-11 ≈ 4.9e-4, smallest subnormal 2^-24 ≈ 6.0e-8):
//! - at load, every storage-buffer parameter (biases, nconv and normalisation weights, filter
//!   tables, constants) with a value of magnitude above 65504, or whose non-zero values would all
//!   flush to zero (every one below 2^-25), refuses f16 with [`Error::Graph`] naming the node and
//!   the parameter;
//! - at run, an f32 input with a value of magnitude above 65504 is refused with [`Error::Input`]
//!   naming the input and the limit. Depth is in metres (KITTI's 80 m and u16 inputs, at most
//!   65.535 m or 256 m, fit), but is rounded to 2^-11 of its value: at most 3.1 cm at 64–128 m;
//! - activations between nodes are not checked (that would cost a pass over every tensor): a
//!   value beyond ±65504 is stored as ±infinity, and the error table in BENCHMARKS.md is the
//!   measure of what f16 storage does to each model.

use crate::error::{Error, Result};

/// The environment variable [`super::ContextOptions::from_env`] reads for
/// [`super::ContextOptions::storage`].
pub const STORAGE_VAR: &str = "DEPTHC_STORAGE";

/// The largest finite f16 value.
pub const F16_MAX: f32 = 65504.0;

/// Below this magnitude a value rounds to 0 in f16 (half the smallest subnormal, 2^-24).
pub const F16_FLUSH: f32 = 2.980_232_2e-8;

/// The element type of tensors on the device.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Storage {
    /// 4 bytes per value: exact with respect to the host's f32.
    #[default]
    F32,
    /// 2 bytes per value (needs the adapter's `shader-f16`); kernels compute in f32.
    F16,
}

impl Storage {
    /// `f32` or `f16` (what `DEPTHC_STORAGE` and `--storage` take).
    pub fn parse(s: &str) -> Result<Storage> {
        match s.trim().to_ascii_lowercase().as_str() {
            "" | "f32" => Ok(Storage::F32),
            "f16" => Ok(Storage::F16),
            other => Err(Error::Gpu(format!(
                "storage '{other}': expected f32 or f16"
            ))),
        }
    }

    /// `f32` or `f16`.
    pub fn name(self) -> &'static str {
        match self {
            Storage::F32 => "f32",
            Storage::F16 => "f16",
        }
    }

    /// Bytes per stored value.
    pub fn bytes(self) -> u64 {
        match self {
            Storage::F32 => 4,
            Storage::F16 => 2,
        }
    }

    /// Bytes of a buffer holding `n` values (at least 4, a multiple of 4: wgpu copies and
    /// writes whole 4-byte words).
    pub fn buffer_bytes(self, n: usize) -> u64 {
        (n.max(1) as u64 * self.bytes()).div_ceil(4) * 4
    }
}

/// `values` as the bytes of f16 values (round to nearest even), padded with a zero value to a
/// whole number of 4-byte words, into `out` (cleared first; reused by sessions so runs do not
/// allocate).
pub fn f16_bytes_into(values: &[f32], out: &mut Vec<u16>) {
    out.clear();
    out.extend(values.iter().map(|&v| half::f16::from_f32(v).to_bits()));
    if out.len() % 2 == 1 {
        out.push(0);
    }
}

/// The f32 values of f16 `bits` (exact), into `out` (its length is how many are read).
pub fn f16_to_f32(bits: &[u16], out: &mut [f32]) {
    for (o, &b) in out.iter_mut().zip(bits) {
        *o = half::f16::from_bits(b).to_f32();
    }
}

/// Whether the parameter `values` fit f16 storage: `Err` says why not (the first value over
/// [`F16_MAX`], or that every non-zero value is under [`F16_FLUSH`]).
pub fn check_f16_range(values: &[f32]) -> std::result::Result<(), String> {
    if let Some((i, v)) = values
        .iter()
        .enumerate()
        .find(|(_, v)| v.abs() > F16_MAX || v.is_nan())
    {
        return Err(format!(
            "value {v} at index {i} is outside the f16 range (|x| <= {F16_MAX})"
        ));
    }
    let nonzero = values.iter().filter(|v| **v != 0.0).count();
    if nonzero > 0 && values.iter().all(|v| v.abs() < F16_FLUSH) {
        return Err(format!(
            "all {nonzero} non-zero values are below {F16_FLUSH:e} and would be stored as 0 in f16"
        ));
    }
    Ok(())
}

/// A storage binding of a shader and whether its f16 variant stores it as f16.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StorageBinding {
    /// `@binding(N)` of group 0.
    pub binding: u32,
    /// The variable's name.
    pub name: String,
    /// `true` for `array<f32>` / `array<vecN<f32>>` (f16 in the variant), `false` otherwise.
    pub f16: bool,
}

/// The f16-storage variant of a shader ([`f16_storage_wgsl`]).
#[derive(Clone, Debug)]
pub struct F16Shader {
    /// The WGSL source, `enable f16;` first.
    pub wgsl: String,
    /// Every storage binding of the module.
    pub bindings: Vec<StorageBinding>,
}

/// The element type of a storage array: (f32 type, f16 type) for the float ones.
fn float_element(ty: &str) -> Option<(&'static str, &'static str)> {
    match ty.replace(' ', "").as_str() {
        "f32" => Some(("f32", "f16")),
        "vec2<f32>" => Some(("vec2<f32>", "vec2<f16>")),
        "vec4<f32>" => Some(("vec4<f32>", "vec4<f16>")),
        _ => None,
    }
}

/// The source without `//` comments (block comments are refused by the caller), so that
/// brackets and names in comments do not take part in the rewrite.
fn strip_line_comments(src: &str) -> String {
    src.lines()
        .map(|l| match l.find("//") {
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn is_ident(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_'
}

/// The index of the bracket closing the one at `open` (`[`/`(`), or an error.
fn matching(src: &[u8], open: usize) -> std::result::Result<usize, String> {
    let mut depth = 0usize;
    for (i, &c) in src.iter().enumerate().skip(open) {
        match c {
            b'[' | b'(' => depth += 1,
            b']' | b')' => {
                depth -= 1;
                if depth == 0 {
                    return Ok(i);
                }
            }
            _ => {}
        }
    }
    Err(format!("unbalanced bracket at byte {open}"))
}

/// The end (exclusive, at the `;`) of the expression starting at `from`: the first `;` outside
/// brackets.
fn statement_end(src: &[u8], from: usize) -> std::result::Result<usize, String> {
    let mut depth = 0i64;
    for (i, &c) in src.iter().enumerate().skip(from) {
        match c {
            b'[' | b'(' => depth += 1,
            b']' | b')' => depth -= 1,
            b';' if depth == 0 => return Ok(i),
            _ => {}
        }
    }
    Err(format!("no ';' after the store at byte {from}"))
}

/// Rewrites every access to the f16 arrays `arrays` (name → (f32 type, f16 type)) in `src`.
fn rewrite_accesses(
    src: &str,
    arrays: &[(String, &'static str, &'static str)],
) -> std::result::Result<String, String> {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len() + src.len() / 4);
    let mut i = 0;
    while i < b.len() {
        let at_word = i == 0 || !is_ident(b[i - 1]);
        let hit = at_word
            .then(|| {
                arrays.iter().find(|(n, _, _)| {
                    let n = n.as_bytes();
                    b[i..].starts_with(n) && b.get(i + n.len()).is_none_or(|&c| !is_ident(c))
                })
            })
            .flatten();
        let Some((name, t32, t16)) = hit else {
            // Copy one whole character (the source may hold UTF-8 outside comments? keep it).
            let ch = src[i..].chars().next().unwrap_or(' ');
            out.push(ch);
            i += ch.len_utf8();
            continue;
        };
        let mut j = i + name.len();
        while j < b.len() && b[j].is_ascii_whitespace() {
            j += 1;
        }
        if b.get(j) != Some(&b'[') {
            // The declaration, or `arrayLength(&name)`: not an element access.
            out.push_str(name);
            i += name.len();
            continue;
        }
        let close = matching(b, j)?;
        let index = rewrite_accesses(&src[j + 1..close], arrays)?;
        let access = format!("{name}[{index}]");
        let mut k = close + 1;
        while k < b.len() && b[k].is_ascii_whitespace() {
            k += 1;
        }
        let compound = match (b.get(k), b.get(k + 1)) {
            (Some(b'='), Some(c)) if *c != b'=' => Some(None),
            (Some(op @ (b'+' | b'-' | b'*' | b'/')), Some(b'=')) => Some(Some(*op as char)),
            _ => None,
        };
        match compound {
            Some(op) => {
                let rhs_start = k + if op.is_some() { 2 } else { 1 };
                let end = statement_end(b, rhs_start)?;
                let rhs = rewrite_accesses(src[rhs_start..end].trim(), arrays)?;
                match op {
                    None => out.push_str(&format!("{access} = {t16}({rhs})")),
                    Some(op) => {
                        out.push_str(&format!("{access} = {t16}({t32}({access}) {op} ({rhs}))"))
                    }
                }
                i = end;
            }
            None => {
                if matches!(b.get(k), Some(b'.') | Some(b'[')) {
                    // A component store (`x[i].y = v`) cannot be rewritten as a whole-element
                    // store; find it and refuse rather than miscompile.
                    let mut m = k;
                    while m < b.len()
                        && (is_ident(b[m]) || b[m] == b'.' || b[m].is_ascii_whitespace())
                    {
                        m += 1;
                    }
                    if b.get(m) == Some(&b'=') && b.get(m + 1) != Some(&b'=') {
                        return Err(format!(
                            "component store into '{name}' is not supported by the f16 rewrite"
                        ));
                    }
                }
                out.push_str(&format!("{t32}({access})"));
                i = close + 1;
            }
        }
    }
    Ok(out)
}

/// The f16-storage variant of the shader `src` (see the module doc), or why it cannot be made.
/// The result is WGSL for naga to validate like any shader (`tests/integration/f16_storage.rs` validates the
/// variant of every shader).
pub fn f16_storage_wgsl(src: &str) -> std::result::Result<F16Shader, String> {
    if src.contains("/*") {
        return Err("block comments are not supported by the f16 rewrite".into());
    }
    let text = strip_line_comments(src);
    let mut bindings = Vec::new();
    let mut arrays = Vec::new();
    let mut lines = Vec::new();
    for line in text.lines() {
        let Some(at) = line.find("var<storage") else {
            lines.push(line.to_string());
            continue;
        };
        let binding = line
            .find("@binding(")
            .and_then(|p| {
                let rest = &line[p + 9..];
                rest[..rest.find(')')?].trim().parse::<u32>().ok()
            })
            .ok_or_else(|| format!("storage declaration without @binding: {line}"))?;
        let decl = &line[at..];
        let after = &decl[decl.find('>').ok_or("malformed var<storage")? + 1..];
        let (name, ty) = after
            .split_once(':')
            .ok_or_else(|| format!("storage declaration without a type: {line}"))?;
        let name = name.trim().to_string();
        let ty = ty.trim().trim_end_matches(';').trim();
        let elem = ty
            .strip_prefix("array<")
            .and_then(|t| t.strip_suffix('>'))
            .ok_or_else(|| format!("storage '{name}' is not a runtime-sized array: {ty}"))?;
        match float_element(elem) {
            Some((t32, t16)) => {
                lines.push(line.replacen(ty, &format!("array<{t16}>"), 1));
                arrays.push((name.clone(), t32, t16));
                bindings.push(StorageBinding {
                    binding,
                    name,
                    f16: true,
                });
            }
            None => {
                lines.push(line.to_string());
                bindings.push(StorageBinding {
                    binding,
                    name,
                    f16: false,
                });
            }
        }
    }
    // Longest names first, so that a name that prefixes another is matched whole.
    arrays.sort_by_key(|(n, _, _)| std::cmp::Reverse(n.len()));
    let body = rewrite_accesses(&lines.join("\n"), &arrays)?;
    Ok(F16Shader {
        wgsl: format!("enable f16;\n{body}\n"),
        bindings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const SRC: &str = "
@group(0) @binding(1) var<storage, read> a_in: array<f32>;
@group(0) @binding(2) var<storage, read> a_in4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> words: array<u32>;
@group(0) @binding(4) var<storage, read_write> a_out: array<f32>; // out [n]
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) g: vec3<u32>) {
    let i = g.x;
    if (i >= arrayLength(&a_out)) { return; }
    let v = a_in4[i / 4u];
    a_out[i] = a_in[i] * v.x + f32(words[i]);
    a_out[i] += a_in[a_in4.len_is_not_used_but(i)];
    if (a_in[i] == 0.0) { a_out[i] = 1.0; }
}";

    #[test]
    fn rewrite_converts_float_bindings_loads_and_stores() {
        let src = SRC.replace("a_in[a_in4.len_is_not_used_but(i)]", "a_in[i + 1u]");
        let s = f16_storage_wgsl(&src).unwrap();
        assert!(s.wgsl.starts_with("enable f16;"));
        assert!(s.wgsl.contains("a_in: array<f16>"), "{}", s.wgsl);
        assert!(s.wgsl.contains("a_in4: array<vec4<f16>>"));
        assert!(s.wgsl.contains("words: array<u32>"));
        assert!(
            s.wgsl.contains("let v = vec4<f32>(a_in4[i / 4u]);"),
            "{}",
            s.wgsl
        );
        assert!(
            s.wgsl
                .contains("a_out[i] = f16(f32(a_in[i]) * v.x + f32(words[i]));"),
            "{}",
            s.wgsl
        );
        assert!(
            s.wgsl
                .contains("a_out[i] = f16(f32(a_out[i]) + (f32(a_in[i + 1u])));"),
            "{}",
            s.wgsl
        );
        assert!(s
            .wgsl
            .contains("if (f32(a_in[i]) == 0.0) { a_out[i] = f16(1.0); }"));
        assert!(s.wgsl.contains("arrayLength(&a_out)"));
        let f16: Vec<u32> = s
            .bindings
            .iter()
            .filter(|b| b.f16)
            .map(|b| b.binding)
            .collect();
        assert_eq!(f16, [1, 2, 4]);
        assert!(!s.wgsl.contains("// out"), "comments are stripped");
        // and it is WGSL naga accepts
        let module = naga::front::wgsl::parse_str(&s.wgsl).unwrap();
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        )
        .validate(&module)
        .unwrap();
    }

    #[test]
    fn rewrite_refuses_component_stores_and_block_comments() {
        let e = f16_storage_wgsl(&SRC.replace("let v = a_in4[i / 4u];", "a_in4x[i].y = 1.0;"));
        assert!(e.is_ok(), "a different name is not an access");
        let src = SRC.replace(
            "@group(0) @binding(2) var<storage, read> a_in4",
            "@group(0) @binding(2) var<storage, read_write> a_in4",
        );
        let e = f16_storage_wgsl(&src.replace(
            "let v = a_in4[i / 4u];",
            "a_in4[i].y = 1.0; let v = a_in4[0];",
        ))
        .unwrap_err();
        assert!(e.contains("component store into 'a_in4'"), "{e}");
        assert!(f16_storage_wgsl("/* x */")
            .unwrap_err()
            .contains("block comments"));
    }

    #[test]
    fn host_conversion_rounds_and_pads() {
        let mut bits = Vec::new();
        f16_bytes_into(&[1.0, 65504.0, 1e-8, 80.01], &mut bits);
        assert_eq!(bits.len(), 4);
        f16_bytes_into(&[1.0, -2.0, 0.5], &mut bits);
        assert_eq!(bits, [0x3c00, 0xc000, 0x3800, 0]);
        let mut back = [0f32; 3];
        f16_to_f32(&bits, &mut back);
        assert_eq!(back, [1.0, -2.0, 0.5]);
        assert_eq!(Storage::F16.buffer_bytes(3), 8);
        assert_eq!(Storage::F16.buffer_bytes(4), 8);
        assert_eq!(Storage::F32.buffer_bytes(3), 12);
    }

    #[test]
    fn range_check_names_the_value() {
        assert!(check_f16_range(&[1.0, -65504.0, 0.0]).is_ok());
        let e = check_f16_range(&[1.0, 70000.0]).unwrap_err();
        assert!(
            e.contains("70000") && e.contains("index 1") && e.contains("65504"),
            "{e}"
        );
        let e = check_f16_range(&[1e-9, 0.0, -2e-9]).unwrap_err();
        assert!(e.contains("2 non-zero values"), "{e}");
        assert!(
            check_f16_range(&[1e-9, 1e-3]).is_ok(),
            "only wholesale flushes refuse"
        );
        assert_eq!(Storage::parse("F16").unwrap(), Storage::F16);
        assert!(Storage::parse("bf16")
            .unwrap_err()
            .to_string()
            .contains("f32 or f16"));
    }
}
