//! The C ABI (cargo feature `capi`): `extern "C"` functions over [`crate::Context`],
//! [`crate::Model`] and [`crate::Session`], declared in `src/ffi/depthc.h` (C) and wrapped by
//! `src/ffi/depthc.hpp` (C++ RAII). README.md, "C and C++", says how to build and link it.
//!
//! Every function returns a [`Status`] (the two string accessors excepted); a failing call
//! stores a message naming the problem, read with [`depthc_last_error`] on the same thread. Every
//! body runs inside `guard`, so a panic becomes [`Status::Panic`] and never unwinds into C.
//! Pointers are checked for null and alignment, lengths are passed explicitly and checked
//! against the session's shapes. `tests/integration/c_abi.rs` checks the header against these signatures
//! and runs the C and C++ test programs in `tests/c/`.

mod model;
mod session;

pub use model::*;
pub use session::*;

use crate::error::Error;
use std::cell::RefCell;
use std::ffi::{c_char, CStr, CString};
use std::fmt::Display;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// `depthc_status`: what every function returns.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Success.
    Ok = 0,
    /// An argument of the C call itself is unusable: an unknown input kind, a string that is
    /// not UTF-8, a misaligned or overlapping buffer, an index out of range, a dimension array too
    /// small.
    InvalidArgument = 1,
    /// A pointer that must not be null was null.
    NullPointer = 2,
    /// An input or output is missing, unknown to the model, of the wrong length or shape, or
    /// holds values the model cannot take (NaN, negative depth): [`Error::Input`].
    Input = 3,
    /// A shape rule refused the size a session was planned for: [`Error::Shape`].
    Shape = 4,
    /// A size exceeds a device limit (or the C layer's own): [`Error::Limit`].
    Limit = 5,
    /// A file could not be read: [`Error::Io`].
    Io = 6,
    /// A model file is malformed or its graph invalid: [`Error::ModelFile`], [`Error::Graph`].
    Model = 7,
    /// The device refused an operation: [`Error::Gpu`].
    Gpu = 8,
    /// No usable Vulkan adapter: [`Error::NoAdapter`].
    NoAdapter = 9,
    /// The GPU did not finish in time: [`Error::Timeout`].
    Timeout = 10,
    /// The session is being run by another thread right now.
    Busy = 11,
    /// depthc panicked (a bug); the call was abandoned, nothing unwound into the caller.
    Panic = 12,
    /// The device was lost ([`Error::DeviceLost`]): destroy the context and create another.
    DeviceLost = 13,
    /// A device allocation failed ([`Error::OutOfMemory`]); the context stays usable.
    OutOfMemory = 14,
}

impl Status {
    /// The enumerator's name in depthc.h.
    fn name(self) -> &'static CStr {
        match self {
            Status::Ok => c"DEPTHC_OK",
            Status::InvalidArgument => c"DEPTHC_INVALID_ARGUMENT",
            Status::NullPointer => c"DEPTHC_NULL_POINTER",
            Status::Input => c"DEPTHC_INPUT",
            Status::Shape => c"DEPTHC_SHAPE",
            Status::Limit => c"DEPTHC_LIMIT",
            Status::Io => c"DEPTHC_IO",
            Status::Model => c"DEPTHC_MODEL",
            Status::Gpu => c"DEPTHC_GPU",
            Status::NoAdapter => c"DEPTHC_NO_ADAPTER",
            Status::Timeout => c"DEPTHC_TIMEOUT",
            Status::Busy => c"DEPTHC_BUSY",
            Status::Panic => c"DEPTHC_PANIC",
            Status::DeviceLost => c"DEPTHC_DEVICE_LOST",
            Status::OutOfMemory => c"DEPTHC_OUT_OF_MEMORY",
        }
    }

    const ALL: [Status; 15] = [
        Status::Ok,
        Status::InvalidArgument,
        Status::NullPointer,
        Status::Input,
        Status::Shape,
        Status::Limit,
        Status::Io,
        Status::Model,
        Status::Gpu,
        Status::NoAdapter,
        Status::Timeout,
        Status::Busy,
        Status::Panic,
        Status::DeviceLost,
        Status::OutOfMemory,
    ];
}

/// Why a call failed: the status it returns and the message [`depthc_last_error`] gives.
pub(crate) struct Failure {
    status: Status,
    message: String,
}

impl Failure {
    pub(crate) fn new(status: Status, message: impl Into<String>) -> Failure {
        Failure {
            status,
            message: message.into(),
        }
    }

    pub(crate) fn invalid(message: impl Into<String>) -> Failure {
        Failure::new(Status::InvalidArgument, message)
    }

    fn null(param: impl Display) -> Failure {
        Failure::new(Status::NullPointer, format!("`{param}` is a null pointer"))
    }
}

impl From<Error> for Failure {
    fn from(e: Error) -> Failure {
        let status = match &e {
            Error::NoAdapter(_) => Status::NoAdapter,
            Error::Gpu(_) => Status::Gpu,
            Error::ModelFile { .. } | Error::Graph { .. } => Status::Model,
            Error::Shape { .. } => Status::Shape,
            Error::Input { .. } => Status::Input,
            Error::Limit { .. } | Error::TooLarge(_) => Status::Limit,
            Error::DeviceLost { .. } => Status::DeviceLost,
            Error::OutOfMemory { .. } => Status::OutOfMemory,
            Error::Io { .. } => Status::Io,
            Error::Timeout { .. } => Status::Timeout,
        };
        Failure::new(status, e.to_string())
    }
}

pub(crate) type CallResult = std::result::Result<(), Failure>;

thread_local! {
    /// The message of the last call on this thread that failed.
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_last_error(message: String) {
    // A NUL inside (a file name can hold one) would cut the C string short.
    let message = CString::new(message.replace('\0', "\\0")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = message);
}

/// Runs one C entry point's body: its error becomes a status and the thread's last-error message
/// (prefixed with the function's name); a panic is caught here and reported as
/// [`Status::Panic`], so no unwinding crosses into C.
pub(crate) fn guard(function: &str, body: impl FnOnce() -> CallResult) -> Status {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => Status::Ok,
        Ok(Err(f)) => {
            set_last_error(format!("{function}: {}", f.message));
            f.status
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "(no message)".to_string());
            set_last_error(format!(
                "{function}: depthc panicked (a bug; the call was abandoned): {what}"
            ));
            Status::Panic
        }
    }
}

/// `*p` as a reference, refused when null or misaligned.
pub(crate) unsafe fn deref<'a, T>(p: *const T, param: impl Display) -> Result<&'a T, Failure> {
    if p.is_null() {
        return Err(Failure::null(param));
    }
    if !p.is_aligned() {
        return Err(Failure::invalid(format!(
            "`{param}` is not aligned to {} bytes",
            align_of::<T>()
        )));
    }
    // SAFETY: non-null and aligned; that it points to a live T is the caller's contract.
    Ok(unsafe { &*p })
}

/// Writes `value` through an out-parameter, refused when null or misaligned.
pub(crate) unsafe fn write_out<T>(p: *mut T, param: impl Display, value: T) -> CallResult {
    if p.is_null() {
        return Err(Failure::null(param));
    }
    if !p.is_aligned() {
        return Err(Failure::invalid(format!(
            "`{param}` is not aligned to {} bytes",
            align_of::<T>()
        )));
    }
    // SAFETY: non-null and aligned; that it points to writable memory is the caller's contract.
    unsafe { p.write(value) };
    Ok(())
}

/// Sets `*p` to null where `p` itself is usable, so a failed create leaves no stale handle.
pub(crate) unsafe fn clear_out<T>(p: *mut *mut T) {
    if !p.is_null() && p.is_aligned() {
        // SAFETY: as in `write_out`.
        unsafe { p.write(std::ptr::null_mut()) };
    }
}

/// `len` elements at `p` (null allowed only when `len` is 0).
pub(crate) unsafe fn slice<'a, T>(
    p: *const T,
    len: usize,
    param: impl Display,
) -> Result<&'a [T], Failure> {
    check_buffer(p, len, param)?;
    if len == 0 {
        return Ok(&[]);
    }
    // SAFETY: checked non-null, aligned and within isize::MAX bytes; that `len` elements live
    // there is the caller's contract.
    Ok(unsafe { std::slice::from_raw_parts(p, len) })
}

/// `len` writable elements at `p` (null allowed only when `len` is 0).
pub(crate) unsafe fn slice_mut<'a, T>(
    p: *mut T,
    len: usize,
    param: impl Display,
) -> Result<&'a mut [T], Failure> {
    check_buffer(p, len, param)?;
    if len == 0 {
        return Ok(&mut []);
    }
    // SAFETY: as in `slice`; the caller's run checks that no two buffers overlap.
    Ok(unsafe { std::slice::from_raw_parts_mut(p, len) })
}

fn check_buffer<T>(p: *const T, len: usize, param: impl Display) -> CallResult {
    if p.is_null() && len > 0 {
        return Err(Failure::new(
            Status::NullPointer,
            format!("`{param}` is a null pointer, with length {len}"),
        ));
    }
    if !p.is_null() && !p.is_aligned() {
        return Err(Failure::invalid(format!(
            "`{param}` is not aligned to {} bytes",
            align_of::<T>()
        )));
    }
    if len
        .checked_mul(size_of::<T>().max(1))
        .is_none_or(|b| b > isize::MAX as usize)
    {
        return Err(Failure::invalid(format!(
            "`{param}`: length {len} is larger than any buffer can be"
        )));
    }
    Ok(())
}

/// A NUL-terminated UTF-8 string argument.
pub(crate) unsafe fn string<'a>(p: *const c_char, param: impl Display) -> Result<&'a str, Failure> {
    if p.is_null() {
        return Err(Failure::null(param));
    }
    // SAFETY: non-null; that it is NUL-terminated is the caller's contract.
    unsafe { CStr::from_ptr(p) }
        .to_str()
        .map_err(|e| Failure::invalid(format!("`{param}` is not UTF-8: {e}")))
}

/// Names as C strings, kept beside a handle so the pointers handed out live as long as it.
pub(crate) fn c_names<'a>(
    what: &str,
    names: impl Iterator<Item = &'a str>,
) -> Result<Vec<CString>, Failure> {
    names
        .map(|n| {
            CString::new(n).map_err(|_| {
                Failure::new(
                    Status::Model,
                    format!("{what} name {n:?} holds a NUL byte, which C strings cannot"),
                )
            })
        })
        .collect()
}

/// Element `index` of `items`, or an error naming the count.
pub(crate) fn nth<'a, T>(items: &'a [T], index: usize, what: &str) -> Result<&'a T, Failure> {
    items.get(index).ok_or_else(|| {
        Failure::invalid(format!(
            "index {index} is out of range: there are {} {what}",
            items.len()
        ))
    })
}

/// The message of the last call on this thread that failed (`""` before any failure). The
/// pointer stays valid until the next failing call on this thread.
#[no_mangle]
pub extern "C" fn depthc_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// The enumerator name of a status (`"DEPTHC_INPUT"`), or `"(unknown status)"`.
#[no_mangle]
pub extern "C" fn depthc_status_name(status: i32) -> *const c_char {
    Status::ALL
        .iter()
        .find(|s| **s as i32 == status)
        .map_or(c"(unknown status)", |s| s.name())
        .as_ptr()
}

/// The library's version, `MAJOR.MINOR.PATCH`.
#[no_mangle]
pub extern "C" fn depthc_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// Panics inside the library on purpose, so a test can see the boundary catch it: returns
/// [`Status::Panic`] with the message in [`depthc_last_error`].
#[no_mangle]
pub extern "C" fn depthc_test_panic() -> Status {
    guard("depthc_test_panic", || {
        panic!("the panic depthc_test_panic raises on purpose")
    })
}
