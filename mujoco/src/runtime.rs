//! One-time checks and handler installation, shared by every entry point that reaches MuJoCo.

use std::ffi::{CStr, CString};
use std::sync::OnceLock;

use mujoco_sys as sys;

use crate::{MjError, Result};

static INIT: OnceLock<Result<()>> = OnceLock::new();

/// Checks the library version against the headers and installs the shim's handlers, once per
/// process. Every constructor calls this before its first MuJoCo call.
pub(crate) fn ensure_init() -> Result<()> {
    INIT.get_or_init(|| {
        // SAFETY: mj_version takes no arguments and reads a constant.
        let library = unsafe { sys::mj_version() };
        if library != sys::mjVERSION_HEADER as i32 {
            return Err(MjError::VersionMismatch {
                library,
                header: sys::mjVERSION_HEADER,
            });
        }
        // SAFETY: writes two process-global function pointers before any other MuJoCo call
        // of ours; the handlers are valid for the whole process lifetime.
        unsafe { sys::csa_install_handlers() };
        Ok(())
    })
    .clone()
}

/// The MuJoCo library version, e.g. 222 for 2.2.2.
pub fn version() -> Result<i32> {
    ensure_init()?;
    // SAFETY: as above.
    Ok(unsafe { sys::mj_version() })
}

/// The message of the last MuJoCo error on this thread.
pub(crate) fn last_error() -> String {
    // SAFETY: the shim returns a pointer to a NUL-terminated thread-local buffer that stays
    // valid until the next guarded call on this thread; we copy it out at once.
    unsafe { CStr::from_ptr(sys::csa_last_error()) }
        .to_string_lossy()
        .into_owned()
}

/// Turns a guarded call's return code into a result.
pub(crate) fn check(call: &'static str, rc: i32) -> Result<()> {
    if rc == 0 {
        Ok(())
    } else {
        Err(MjError::Mujoco {
            call,
            message: last_error(),
        })
    }
}

/// Runs `mju_error(message)` under the shim's guard, so that tests can show a MuJoCo error
/// becomes an `Err` and the process lives. Returns that error.
pub fn raise_error_for_test(message: &str) -> MjError {
    if let Err(err) = ensure_init() {
        return err;
    }
    let Ok(message) = CString::new(message) else {
        return MjError::NulByte {
            what: "error message",
        };
    };
    // SAFETY: the message is a valid C string; mju_error longjmps back into the shim's guard.
    let rc = unsafe { sys::csa_mj_raise_error(message.as_ptr()) };
    match check("mju_error", rc) {
        Err(err) => err,
        Ok(()) => MjError::Mujoco {
            call: "mju_error",
            message: "returned normally".into(),
        },
    }
}

unsafe extern "C" {
    /// POSIX `_exit`: ends the process without running `atexit` handlers or static
    /// destructors.
    fn _exit(status: std::ffi::c_int) -> !;
}

/// Ends the process with `code` once standard output and error are flushed, without the C
/// libraries' exit-time teardown. Mesa's software renderer (and the LLVM it links) tear down
/// their own state at exit, and after vision runs that teardown has aborted the process
/// (`corrupted size vs. prev_size in fastbins`, exit 134) once every result was already
/// written; a binary that has finished its work calls this instead of returning from `main`.
/// Files closed or flushed before the call are on disk; nothing else of Rust's is torn down.
pub fn exit_without_teardown(code: i32) -> ! {
    use std::io::Write as _;
    let _ = std::io::stdout().flush();
    let _ = std::io::stderr().flush();
    // SAFETY: `_exit` takes any status and never returns; everything the caller wrote
    // through Rust is flushed above, and the kernel closes the process's files.
    unsafe { _exit(code) }
}
