//! The C ABI (`src/ffi/`, cargo feature `capi`) as C and C++ programs see it.
//!
//! - `depthc.h` is checked against the Rust side: every `extern "C"` function, `#[repr(C)]`
//!   struct and enumerator of `src/ffi/*.rs` is declared in the header with the same name,
//!   parameters (names and types) and values, and nothing else is.
//! - The library is built once with the feature (`cargo rustc --lib --features capi
//!   --crate-type cdylib`, into the same target directory, so only depthc itself is compiled
//!   again), `tests/c/abi_test.c` and `tests/c/abi_test.cpp` are compiled against the header
//!   with the system's `cc` and `c++` and run: a built-in model and a converted NCNN-conf model
//!   (whose outputs must equal [`Session::run_into`]'s bit for bit) and the error paths.

use crate::common;

use depthc::testing::{gpu, with_timeout};
use depthc::{models, Input, Model, Session};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

// ---- The header against the Rust side ------------------------------------------------------

/// The C spelling of a Rust FFI type.
fn c_type(rust: &str) -> String {
    let rust = rust.trim();
    if let Some(inner) = rust.strip_prefix("*const ") {
        return format!("{} const*", c_type(inner));
    }
    if let Some(inner) = rust.strip_prefix("*mut ") {
        return format!("{}*", c_type(inner));
    }
    match rust {
        "c_char" => "char".into(),
        "c_void" => "void".into(),
        "usize" => "size_t".into(),
        "i32" => "int32_t".into(),
        "u16" => "uint16_t".into(),
        "f32" => "float".into(),
        "f64" => "double".into(),
        "Status" => "depthc_status".into(),
        other => match other.strip_prefix("Depthc") {
            // DepthcSession → depthc_session
            Some(rest) => {
                let mut s = String::from("depthc");
                for c in rest.chars() {
                    if c.is_ascii_uppercase() {
                        s.push('_');
                    }
                    s.push(c.to_ascii_lowercase());
                }
                s
            }
            None => {
                panic!("c_abi test: no C spelling for the Rust type `{other}`; add it to c_type")
            }
        },
    }
}

/// A C type in the spelling of [`c_type`]: `const char **` → `char const**`.
fn normal_c_type(c: &str) -> String {
    let c = c.trim();
    let stars = c.chars().filter(|&ch| ch == '*').count();
    let base = c.trim_end_matches(|ch: char| ch == '*' || ch.is_whitespace());
    let base = match base.strip_prefix("const ") {
        Some(b) => format!("{} const", b.trim()),
        None => base.to_string(),
    };
    base + &"*".repeat(stars)
}

/// Splits a C declaration `TYPE NAME` (the name is the last identifier).
fn c_decl(decl: &str) -> (String, String) {
    let decl = decl.trim();
    let split = decl
        .rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .map_or(0, |i| i + 1);
    (decl[split..].to_string(), normal_c_type(&decl[..split]))
}

fn strip_c_comments(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(start) = rest.find("/*") {
        out.push_str(&rest[..start]);
        let end = rest[start..]
            .find("*/")
            .expect("an unterminated comment in depthc.h");
        rest = &rest[start + end + 2..];
    }
    out.push_str(rest);
    out.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .filter(|l| !l.trim_start().starts_with('#'))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Functions (name → parameters as (name, type), return type), struct fields (struct → (name,
/// type)) and enumerators (name → value), types in one spelling: C's, with `const` after what it
/// qualifies (`char const*`).
#[derive(Debug, Default, PartialEq)]
struct Abi {
    functions: BTreeMap<String, (Vec<(String, String)>, String)>,
    structs: BTreeMap<String, Vec<(String, String)>>,
    constants: BTreeMap<String, i64>,
}

fn header_abi(text: &str) -> Abi {
    let mut text = strip_c_comments(text).replace("extern \"C\" {", "");
    let mut abi = Abi::default();
    // Bodies first: `typedef enum|struct NAME { ... } NAME;`, each replaced by `;`.
    while let Some(open) = text.find('{') {
        let head_start = text[..open].rfind(';').map_or(0, |i| i + 1);
        let close = open + text[open..].find('}').expect("a closing brace");
        let end = close
            + text[close..]
                .find(';')
                .expect("a ; after the closing brace");
        let head = text[head_start..open]
            .split_whitespace()
            .collect::<Vec<_>>();
        let body = &text[open + 1..close];
        match head.as_slice() {
            ["typedef", "enum", _] => {
                for item in body.split(',') {
                    let (name, value) = item.split_once('=').expect("enumerators with values");
                    let value = value
                        .trim()
                        .parse()
                        .expect("an enumerator value that is a number");
                    abi.constants.insert(name.trim().to_string(), value);
                }
            }
            ["typedef", "struct", name] => {
                let fields = body.split(';').filter(|f| !f.trim().is_empty()).map(c_decl);
                abi.structs.insert(name.to_string(), fields.collect());
            }
            other => panic!("depthc.h: a brace after {other:?}, not a typedef enum or struct"),
        }
        text.replace_range(head_start..=end, ";");
    }
    for statement in text.split(';') {
        let s = statement.split_whitespace().collect::<Vec<_>>().join(" ");
        if let Some(open) = s.find('(') {
            let close = s.rfind(')').expect("a prototype's closing parenthesis");
            let (name, ret) = c_decl(&s[..open]);
            let params = match s[open + 1..close].trim() {
                "void" => vec![],
                p => p.split(',').map(c_decl).collect(),
            };
            abi.functions.insert(name, (params, ret));
        }
    }
    abi
}

/// What `src/ffi/*.rs` exports: `#[no_mangle] pub (unsafe) extern "C" fn`, `#[repr(C)] pub
/// struct` fields, the `Status` variants and `pub const DEPTHC_*: i32`.
fn rust_abi(sources: &[String]) -> Abi {
    let mut abi = Abi::default();
    for src in sources {
        let mut rest = src.as_str();
        while let Some(at) = rest.find("#[no_mangle]") {
            rest = &rest[at..];
            let sig_start = rest.find("fn ").unwrap() + 3;
            let body = rest.find('{').unwrap();
            let sig = rest[sig_start..body]
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ");
            let open = sig.find('(').unwrap();
            let close = sig.rfind(')').unwrap();
            let name = sig[..open].trim().to_string();
            let params = sig[open + 1..close]
                .split(',')
                .filter(|p| !p.trim().is_empty())
                .map(|p| {
                    let (n, t) = p.split_once(':').unwrap();
                    (n.trim().to_string(), c_type(t))
                })
                .collect();
            let ret = sig[close + 1..]
                .trim()
                .strip_prefix("->")
                .map_or("void".to_string(), c_type);
            abi.functions.insert(name, (params, ret));
            rest = &rest[body..];
        }
        let mut rest = src.as_str();
        while let Some(at) = rest.find("#[repr(C)]") {
            rest = &rest[at..];
            let decl_end = rest.find('{').unwrap();
            let decl = &rest[..decl_end];
            let end = rest.find("\n}").unwrap();
            let body = &rest[decl_end + 1..end];
            let name = decl.split_whitespace().last().unwrap().to_string();
            if decl.contains("pub struct") {
                let fields = body
                    .lines()
                    .filter_map(|l| l.trim().strip_prefix("pub "))
                    .map(|f| {
                        let (n, t) = f.trim_end_matches(',').split_once(':').unwrap();
                        (n.trim().to_string(), c_type(t))
                    })
                    .collect();
                abi.structs.insert(c_type(&name), fields);
            } else if decl.contains("pub enum") && name == "Status" {
                let variants = body.lines().map(str::trim);
                for line in variants.filter(|l| !l.starts_with("//") && l.contains('=')) {
                    let (variant, value) = line.trim_end_matches(',').split_once('=').unwrap();
                    let mut c = String::from("DEPTHC");
                    for ch in variant.trim().chars() {
                        if ch.is_ascii_uppercase() {
                            c.push('_');
                        }
                        c.push(ch.to_ascii_uppercase());
                    }
                    abi.constants.insert(c, value.trim().parse().unwrap());
                }
            }
            rest = &rest[end..];
        }
        for line in src.lines().map(str::trim) {
            if let Some(c) = line.strip_prefix("pub const DEPTHC_") {
                let (name, value) = c
                    .split_once(": i32 =")
                    .expect("pub const DEPTHC_*: i32 = N;");
                let value = value.trim().trim_end_matches(';').parse().unwrap();
                abi.constants.insert(format!("DEPTHC_{name}"), value);
            }
        }
    }
    abi
}

#[test]
fn header_declares_what_the_rust_side_exports() {
    let dir = common::repo().join("src/ffi");
    let mut sources = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "rs") {
            sources.push(std::fs::read_to_string(&path).unwrap());
        }
    }
    let rust = rust_abi(&sources);
    let header = header_abi(&std::fs::read_to_string(dir.join("depthc.h")).unwrap());
    // The parsers themselves: they must have found what is known to be there.
    assert!(rust.functions.len() >= 20, "{:?}", rust.functions.keys());
    assert_eq!(
        rust.functions["depthc_session_run"],
        (
            vec![
                ("session".into(), "depthc_session*".into()),
                ("inputs".into(), "depthc_input const*".into()),
                ("input_count".into(), "size_t".into()),
                ("outputs".into(), "depthc_output const*".into()),
                ("output_count".into(), "size_t".into()),
            ],
            "depthc_status".into()
        )
    );
    assert_eq!(rust.constants["DEPTHC_INVALID_ARGUMENT"], 1);
    assert_eq!(rust.structs["depthc_input"].len(), 4);
    for (name, (params, ret)) in &rust.functions {
        let Some((h_params, h_ret)) = header.functions.get(name) else {
            panic!("depthc.h does not declare {name}, which src/ffi exports");
        };
        assert_eq!(
            (params, ret),
            (h_params, h_ret),
            "{name}: Rust (left) and depthc.h (right) differ"
        );
    }
    for name in header.functions.keys() {
        assert!(
            rust.functions.contains_key(name),
            "depthc.h declares {name}, which src/ffi does not export"
        );
    }
    assert_eq!(
        rust.structs, header.structs,
        "struct fields: Rust (left), depthc.h (right)"
    );
    assert_eq!(
        rust.constants, header.constants,
        "enumerators: Rust (left), depthc.h (right)"
    );
}

#[test]
fn header_check_sees_a_changed_prototype() {
    let header = std::fs::read_to_string(common::repo().join("src/ffi/depthc.h")).unwrap();
    let good = header_abi(&header);
    let changed = header.replace("size_t input_count,", "uint32_t input_count,");
    assert_ne!(header_abi(&changed).functions, good.functions);
    let renumbered = header.replace("DEPTHC_BUSY = 11", "DEPTHC_BUSY = 13");
    assert_ne!(header_abi(&renumbered).constants, good.constants);
    let field = header.replace(
        "    size_t len;        /* elements:",
        "    uint32_t len;        /* elements:",
    );
    assert_ne!(header_abi(&field).structs, good.structs);
}

// ---- Building the library and the programs ---------------------------------------------------

struct Built {
    c: PathBuf,
    cpp: PathBuf,
    dir: PathBuf,
}

/// Runs `cmd` to completion within `limit`; its stdout, or a message with its output.
fn run_limited(mut cmd: Command, limit: Duration) -> Result<String, String> {
    let what = format!("{cmd:?}");
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("{what}: cannot start: {e}"))?;
    // Read both pipes on threads so a chatty child cannot block on a full pipe.
    let mut stdout = child.stdout.take().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let out = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut stdout, &mut s).map(|_| s)
    });
    let err = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut stderr, &mut s).map(|_| s)
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().map_err(|e| format!("{what}: {e}"))? {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("{what}: killed after {} s", limit.as_secs()));
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let out = out.join().unwrap().unwrap_or_default();
    let err = err.join().unwrap().unwrap_or_default();
    if !status.success() {
        return Err(format!(
            "{what}: {status}\n--- stdout\n{out}\n--- stderr\n{err}"
        ));
    }
    Ok(out)
}

/// libdepthc.so with the `capi` feature, built by cargo into this test's own target directory
/// and profile (the dependencies are already built there: only depthc is compiled), copied to
/// `target/c_abi/`, and the two programs compiled against it.
fn build() -> Result<Built, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    // target/<profile>/deps/c_abi-<hash>
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .ok_or("test binary path")?;
    let target_dir = profile_dir.parent().ok_or("test binary path")?;
    let profile = match profile_dir.file_name().and_then(|n| n.to_str()) {
        Some("debug") => "dev",
        Some(other) => other,
        None => "dev",
    };
    let repo = common::repo();
    let started = Instant::now();
    let mut cargo = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    cargo
        .current_dir(&repo)
        .args([
            "rustc",
            "--lib",
            "--features",
            "capi",
            "--crate-type",
            "cdylib",
        ])
        .args([
            "--profile",
            profile,
            "--message-format",
            "json-render-diagnostics",
        ])
        .arg("--target-dir")
        .arg(target_dir)
        // The programs need no debugger: a tenth of the size to link and copy.
        .args(["--", "-C", "strip=debuginfo"]);
    let json = run_limited(cargo, Duration::from_secs(1800))?;
    let library = json
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["reason"] == "compiler-artifact" && v["target"]["kind"][0] == "cdylib")
        .filter_map(|v| v["filenames"][0].as_str().map(PathBuf::from))
        .next_back()
        .ok_or_else(|| format!("cargo named no cdylib artifact:\n{json}"))?;
    eprintln!(
        "c_abi: built {} in {:.1} s",
        library.display(),
        started.elapsed().as_secs_f64()
    );
    // A private copy: another build of depthc as a cdylib (other features) writes the same path.
    // Copied, like the programs, under a temporary name and renamed, so test processes running
    // side by side (cargo nextest) never see a half-written file.
    let dir = target_dir.join("c_abi");
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let tmp = dir.join(format!("libdepthc.so.{}.tmp", std::process::id()));
    std::fs::copy(&library, &tmp).map_err(|e| format!("copy {}: {e}", library.display()))?;
    std::fs::rename(&tmp, dir.join("libdepthc.so")).map_err(|e| e.to_string())?;
    let c = compile(
        Language::C,
        &repo.join("tests/c/abi_test.c"),
        &dir,
        "abi_test",
    )?;
    let cpp = compile(
        Language::Cpp,
        &repo.join("tests/c/abi_test.cpp"),
        &dir,
        "abi_test_cpp",
    )?;
    Ok(Built { c, cpp, dir })
}

/// C99 with `cc` (or `$CC`), C++11 with `c++` (or `$CXX`).
#[derive(Clone, Copy)]
enum Language {
    C,
    Cpp,
}

/// Compiles `source` against depthc.h and the library in `dir` into `dir/exe`, warnings as
/// errors.
fn compile(language: Language, source: &Path, dir: &Path, exe: &str) -> Result<PathBuf, String> {
    let (compiler, std, libs) = match language {
        Language::C => (
            std::env::var("CC").unwrap_or_else(|_| "cc".into()),
            "-std=c99",
            &["-lm", "-pthread"][..],
        ),
        Language::Cpp => (
            std::env::var("CXX").unwrap_or_else(|_| "c++".into()),
            "-std=c++11",
            &[][..],
        ),
    };
    let tmp = dir.join(format!("{exe}.{}.tmp", std::process::id()));
    let mut cc = Command::new(compiler);
    cc.arg(std)
        .args(["-Wall", "-Wextra", "-pedantic", "-Werror", "-O1"])
        .arg("-I")
        .arg(common::repo().join("src/ffi"))
        .arg(source)
        .arg("-o")
        .arg(&tmp)
        .arg("-L")
        .arg(dir)
        .arg("-ldepthc")
        .args(libs)
        .arg(format!("-Wl,-rpath,{}", dir.display()));
    run_limited(cc, Duration::from_secs(300))?;
    std::fs::rename(&tmp, dir.join(exe)).map_err(|e| e.to_string())?;
    Ok(dir.join(exe))
}

fn built() -> &'static Built {
    static BUILT: OnceLock<Result<Built, String>> = OnceLock::new();
    match BUILT.get_or_init(build) {
        Ok(b) => b,
        Err(e) => panic!("building the C ABI and its test programs failed: {e}"),
    }
}

/// A fresh folder for one test's files.
fn scratch(name: &str) -> PathBuf {
    let dir = built().dir.join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs a test program; its stdout (it exits 1 naming the first failed check).
fn program(exe: &Path, args: &[&str]) -> String {
    let mut cmd = Command::new(exe);
    cmd.args(args);
    let out = run_limited(cmd, Duration::from_secs(300)).unwrap_or_else(|e| panic!("{e}"));
    let last = out.lines().last().unwrap_or("");
    assert!(last.ends_with("checks passed"), "{out}");
    out
}

fn read_values<T: bytemuck::Pod>(path: &Path) -> Vec<T> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    bytemuck::pod_collect_to_vec(&bytes)
}

/// Runs `model` through the Rust API on the inputs the program wrote to `dir` and compares
/// every output it wrote with [`Session::run_into`]'s, bit for bit. Returns the values compared.
fn compare_with_rust_api(model: &Arc<Model>, h: usize, w: usize, dir: &Path) -> usize {
    let mut session = Session::for_size(model, 1, h, w).unwrap();
    let f32s: Vec<f32> = read_values(&dir.join("f32.in"));
    let kitti: Vec<u16> = read_values(&dir.join("kitti.in"));
    let mm: Vec<u16> = read_values(&dir.join("millimetres.in"));
    assert!(
        f32s.iter().any(|&d| d > 0.0),
        "the program's frame is empty"
    );
    let names: Vec<String> = session.outputs().iter().map(|o| o.name.clone()).collect();
    let mut compared = 0;
    for (kind, input) in [
        ("f32", Input::F32(&f32s)),
        ("kitti", Input::KittiDepth(&kitti)),
        ("millimetres", Input::Millimetres(&mm)),
    ] {
        let mut results: Vec<Vec<f32>> = session
            .outputs()
            .iter()
            .map(|o| vec![0.0; o.len()])
            .collect();
        let mut slices: Vec<(&str, &mut [f32])> = names
            .iter()
            .map(String::as_str)
            .zip(results.iter_mut().map(Vec::as_mut_slice))
            .collect();
        session
            .run_into(&[("sparse_depth", input)], &mut slices)
            .unwrap();
        for (name, want) in names.iter().zip(&results) {
            let got: Vec<f32> = read_values(&dir.join(format!("{kind}.{name}")));
            assert_eq!(got.len(), want.len(), "{kind}.{name}: length");
            if let Some(i) = (0..got.len()).find(|&i| got[i].to_bits() != want[i].to_bits()) {
                panic!(
                    "{kind}.{name}: value {i} is {} through the C ABI, {} through Session::run_into",
                    got[i], want[i]
                );
            }
            compared += got.len();
        }
    }
    compared
}

const BUILTIN: &str = "ipbasic-gaussian-extrapolate";

fn builtin_through(exe: fn(&Built) -> &Path, name: &str) {
    let dir = scratch(name);
    let (h, w) = (24, 40);
    program(
        exe(built()),
        &[
            "run",
            BUILTIN,
            &h.to_string(),
            &w.to_string(),
            dir.to_str().unwrap(),
        ],
    );
    with_timeout(300, move || {
        let model = models::resolve(&gpu(), BUILTIN).unwrap();
        let compared = compare_with_rust_api(&model, h, w, &dir);
        assert_eq!(compared, 3 * h * w);
    });
}

#[test]
fn c_program_runs_a_builtin_model_as_the_rust_api_does() {
    builtin_through(|b| &b.c, "c_builtin");
}

#[test]
fn cpp_program_runs_a_builtin_model_as_the_rust_api_does() {
    builtin_through(|b| &b.cpp, "cpp_builtin");
}

#[test]
fn c_and_cpp_programs_run_a_converted_ncnn_model_as_the_rust_api_does() {
    let checkpoint = "ncnn_conf_l1_kitti.state_dict.safetensors";
    let Some(shared) = common::shared_or_skip(&[&format!("weights/official/{checkpoint}")]) else {
        return;
    };
    let path = common::converted_model(&shared, checkpoint);
    let (h, w) = (32, 96);
    for (exe, name) in [(&built().c, "c_ncnn"), (&built().cpp, "cpp_ncnn")] {
        let dir = scratch(name);
        // 3 x 5 is too small for the network's pooling: the programs check DEPTHC_SHAPE.
        let (hs, ws) = (h.to_string(), w.to_string());
        let args = [
            "run",
            path.to_str().unwrap(),
            &hs,
            &ws,
            dir.to_str().unwrap(),
            "3",
            "5",
        ];
        let out = program(exe, &args);
        assert!(
            out.contains("too small") && out.contains("smaller than the window"),
            "{out}"
        );
        let path = path.clone();
        with_timeout(600, move || {
            let model = Model::load(&gpu(), &path).unwrap();
            // depth, confidence, input_confidence: three outputs, each given three ways.
            assert_eq!(compare_with_rust_api(&model, h, w, &dir), 3 * 3 * h * w);
        });
    }
}

#[test]
fn c_program_refuses_bad_calls_with_messages_that_name_the_problem() {
    let dir = scratch("c_errors");
    let out = program(&built().c, &["errors", dir.to_str().unwrap()]);
    // Each kind of mistake the issue names, seen in the program's own report.
    for check in [
        "ok: context_create(NULL)",
        "ok: run(input one value short)",
        "ok: run(an input the model lacks)",
        "ok: run(no inputs)",
        "ok: model_load(a text file)",
        "ok: session_create(h = 0)",
        "ok: run(NaN depth)",
        "ok: run(negative depth)",
        "ok: a run while another thread runs the session",
        "ok: depthc_test_panic",
    ] {
        assert!(out.contains(check), "no '{check}' in:\n{out}");
    }
}

#[test]
fn cpp_program_refuses_bad_calls_with_exceptions_that_name_the_problem() {
    let dir = scratch("cpp_errors");
    let out = program(&built().cpp, &["errors", dir.to_str().unwrap()]);
    for check in [
        "ok: a file that is not a model",
        "ok: an input one value short",
        "ok: a missing input",
        "ok: a session of width 0",
    ] {
        assert!(out.contains(check), "no '{check}' in:\n{out}");
    }
}

#[test]
fn readme_c_example_compiles_and_runs() {
    let readme = std::fs::read_to_string(common::repo().join("README.md")).unwrap();
    let section = &readme[readme
        .find("## C and C++")
        .expect("README: a section 'C and C++'")..];
    let start = section
        .find("```c\n")
        .expect("README, C and C++: a ```c block")
        + 5;
    let example = &section[start..start + section[start..].find("```").unwrap()];
    let dir = scratch("readme_example");
    std::fs::write(dir.join("app.c"), example).unwrap();
    let exe = compile(
        Language::C,
        &dir.join("app.c"),
        &built().dir,
        "readme_example/app",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let out =
        run_limited(Command::new(exe), Duration::from_secs(300)).unwrap_or_else(|e| panic!("{e}"));
    // The one return at 12 m, dilated into its neighbour by IP-Basic.
    assert_eq!(out, "12.00 m at row 200, column 601\n");
}

#[test]
fn c_and_cpp_programs_feed_intrinsics() {
    let fixture = common::repo().join("tests/fixtures/slice__intrinsics_column.safetensors");
    let c = program(&built().c, &["intrinsics", fixture.to_str().unwrap()]);
    assert!(
        c.contains("ok: run(two cameras)") && c.contains("ok: run(a negative focal length)"),
        "{c}"
    );
    let cpp = program(&built().cpp, &["intrinsics", fixture.to_str().unwrap()]);
    assert!(cpp.contains("ok: a zero focal length"), "{cpp}");
}
