//! Quanser's HIL library, loaded at run time: the only module of the crate with `unsafe`.
//!
//! [`HilLibrary::load`] opens the shared library and resolves every function the backend
//! calls (a missing one is an error naming it, before any card is opened); [`Card`] is an open
//! card with safe methods, one per C function, which pass Rust slices as the C arrays and
//! return the C `t_error` as `Result<i32, i32>` (the negative code as the error). Nothing here
//! allocates after [`Card::open`] (the C strings of the card's names and options are built
//! there), so the backend's tick path stays allocation-free.

#![allow(unsafe_code)]

use std::ffi::{CString, c_char, c_double, c_int, c_uint, c_void};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use libloading::Library;

/// `t_error`: 0 or positive = success, negative = a Quanser error code.
type TError = c_int;
/// `t_card`, `t_task`: opaque pointers.
type Handle = *mut c_void;

type HilOpen = unsafe extern "C" fn(*const c_char, *const c_char, *mut Handle) -> TError;
type HilClose = unsafe extern "C" fn(Handle) -> TError;
type HilSetOptions = unsafe extern "C" fn(Handle, *const c_char, usize) -> TError;
type HilSetRanges =
    unsafe extern "C" fn(Handle, *const c_uint, c_uint, *const c_double, *const c_double) -> TError;
type HilSetQuadrature = unsafe extern "C" fn(Handle, *const c_uint, c_uint, *const c_int) -> TError;
type HilSetCounts = unsafe extern "C" fn(Handle, *const c_uint, c_uint, *const c_int) -> TError;
type HilReadEncoder = unsafe extern "C" fn(Handle, *const c_uint, c_uint, *mut c_int) -> TError;
type HilWriteAnalog =
    unsafe extern "C" fn(Handle, *const c_uint, c_uint, *const c_double) -> TError;
#[allow(clippy::type_complexity)]
type HilReadWrite = unsafe extern "C" fn(
    Handle,
    // inputs: analog, encoder, digital, other
    *const c_uint,
    c_uint,
    *const c_uint,
    c_uint,
    *const c_uint,
    c_uint,
    *const c_uint,
    c_uint,
    // outputs: analog, pwm, digital, other
    *const c_uint,
    c_uint,
    *const c_uint,
    c_uint,
    *const c_uint,
    c_uint,
    *const c_uint,
    c_uint,
    // input buffers
    *mut c_double,
    *mut c_int,
    *mut c_char,
    *mut c_double,
    // output buffers
    *const c_double,
    *const c_double,
    *const c_char,
    *const c_double,
) -> TError;
type HilWatchdogSetAnalog =
    unsafe extern "C" fn(Handle, *const c_uint, c_uint, *const c_double) -> TError;
type HilWatchdogStart = unsafe extern "C" fn(Handle, c_double) -> TError;
type HilCardCall = unsafe extern "C" fn(Handle) -> TError;
type HilTaskCreate =
    unsafe extern "C" fn(Handle, c_uint, *const c_uint, c_uint, *mut Handle) -> TError;
type HilTaskStart = unsafe extern "C" fn(Handle, c_int, c_double, c_uint) -> TError;
type HilTaskRead = unsafe extern "C" fn(Handle, c_uint, *mut c_int) -> TError;
type HilTaskCall = unsafe extern "C" fn(Handle) -> TError;
type MsgGetErrorMessage = unsafe extern "C" fn(*const c_char, TError, *mut c_char, usize) -> TError;

/// `HARDWARE_CLOCK_0`: the card's first hardware clock.
pub const HARDWARE_CLOCK_0: i32 = 0;
/// `ENCODER_QUADRATURE_4X`.
pub const ENCODER_QUADRATURE_4X: i32 = 4;

/// The file names searched when `[quanser] library` is unset, in order: the soname, then the
/// development name, each on the loader's path and then in [`SDK_LIB_DIR`].
pub const LIBRARY_NAMES: [&str; 2] = ["libhil.so.1", "libhil.so"];
/// Where the Quanser SDK for Linux installs its libraries.
pub const SDK_LIB_DIR: &str = "/opt/quanser/lib";
/// Quanser's common library, where `msg_get_error_messageA` lives on a real installation.
const COMMON_NAMES: [&str; 2] = ["libquanser_common.so.1", "libquanser_common.so"];

/// Why the library could not be used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LoadError {
    /// No file could be loaded: what was tried, and the loader's last word.
    NotFound {
        /// The paths or names tried.
        tried: Vec<String>,
        /// The dynamic loader's message for the last one.
        reason: String,
    },
    /// The library loaded but lacks a function the backend needs.
    MissingSymbol {
        /// The library's path or name.
        library: String,
        /// The function.
        symbol: &'static str,
    },
}

impl std::fmt::Display for LoadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LoadError::NotFound { tried, reason } => write!(
                f,
                "Quanser's HIL library not found (tried {}: {reason}); install the Quanser SDK \
                 for Linux (it puts libhil.so in {SDK_LIB_DIR}), or set [quanser] library to \
                 its path",
                tried.join(", ")
            ),
            LoadError::MissingSymbol { library, symbol } => write!(
                f,
                "{library}: the HIL library has no function `{symbol}` (an incomplete or \
                 incompatible library: reinstall the Quanser SDK for Linux)"
            ),
        }
    }
}

impl std::error::Error for LoadError {}

/// The HIL library's functions, resolved.
pub struct HilLibrary {
    path: String,
    open: HilOpen,
    close: HilClose,
    set_options: HilSetOptions,
    set_ranges: HilSetRanges,
    set_quadrature: HilSetQuadrature,
    set_counts: HilSetCounts,
    read_encoder: HilReadEncoder,
    write_analog: HilWriteAnalog,
    read_write: Option<HilReadWrite>,
    watchdog_set_analog: HilWatchdogSetAnalog,
    watchdog_start: HilWatchdogStart,
    watchdog_reload: HilCardCall,
    watchdog_is_expired: HilCardCall,
    watchdog_clear: HilCardCall,
    watchdog_stop: HilCardCall,
    task_create: Option<HilTaskCreate>,
    task_start: Option<HilTaskStart>,
    task_read: Option<HilTaskRead>,
    task_stop: Option<HilTaskCall>,
    task_delete: Option<HilTaskCall>,
    message: Option<MsgGetErrorMessage>,
    // The libraries last: the function pointers above point into them and must not outlive
    // them (the struct drops its fields in order).
    _common: Option<Library>,
    _library: Library,
}

impl std::fmt::Debug for HilLibrary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HilLibrary")
            .field("path", &self.path)
            .field("read_write", &self.read_write.is_some())
            .field("tasks", &self.task_read.is_some())
            .field("messages", &self.message.is_some())
            .finish_non_exhaustive()
    }
}

/// Opens one file with the dynamic loader.
fn open_library(name: &Path) -> Result<Library, libloading::Error> {
    // SAFETY: loading a shared library runs its initialisers. The libraries loaded here are
    // Quanser's HIL library (or the stand-in built with this workspace), named by the config
    // or found under the SDK's documented names; running their initialisers is what using
    // them means.
    unsafe { Library::new(name) }
}

/// Resolves `name` in `lib` as a function of type `T`.
///
/// # Safety
/// `T` must be the function's C signature (the types in Quanser's `hil.h`), and the value
/// must not be used after `lib` is dropped.
unsafe fn symbol<T: Copy>(lib: &Library, name: &'static str) -> Option<T> {
    let mut cname = [0u8; 64];
    cname[..name.len()].copy_from_slice(name.as_bytes());
    // SAFETY: the caller guarantees the type; the symbol is copied out as a plain function
    // pointer whose lifetime the caller ties to `lib`.
    unsafe { lib.get::<T>(&cname[..=name.len()]).ok().map(|s| *s) }
}

impl HilLibrary {
    /// Loads the library at `path`, or when `None` searches [`LIBRARY_NAMES`] on the
    /// loader's path and then in [`SDK_LIB_DIR`]; resolves every function.
    ///
    /// # Errors
    /// [`LoadError::NotFound`] naming what was tried, [`LoadError::MissingSymbol`] naming the
    /// first function missing.
    pub fn load(path: Option<&Path>) -> Result<Arc<Self>, LoadError> {
        let candidates: Vec<PathBuf> = match path {
            Some(p) => vec![p.to_path_buf()],
            None => LIBRARY_NAMES
                .iter()
                .map(PathBuf::from)
                .chain(LIBRARY_NAMES.iter().map(|n| Path::new(SDK_LIB_DIR).join(n)))
                .collect(),
        };
        let mut reason = String::new();
        let mut found = None;
        for c in &candidates {
            match open_library(c) {
                Ok(lib) => {
                    found = Some((lib, c.display().to_string()));
                    break;
                }
                Err(e) => reason = e.to_string(),
            }
        }
        let Some((library, path)) = found else {
            return Err(LoadError::NotFound {
                tried: candidates.iter().map(|c| c.display().to_string()).collect(),
                reason,
            });
        };
        let missing = |symbol| LoadError::MissingSymbol {
            library: path.clone(),
            symbol,
        };
        macro_rules! required {
            ($name:literal) => {
                // SAFETY: the type is the function's signature in `hil.h` (the alias of the
                // field it is stored in), and the pointer is kept beside `library` in `Self`,
                // which drops the library last.
                unsafe { symbol(&library, $name) }.ok_or_else(|| missing($name))?
            };
        }
        macro_rules! optional {
            ($lib:expr, $name:literal) => {
                // SAFETY: as for `required!`.
                unsafe { symbol($lib, $name) }
            };
        }
        let mut common = None;
        let mut message = optional!(&library, "msg_get_error_messageA");
        if message.is_none() {
            let dir = Path::new(&path).parent().map(Path::to_path_buf);
            for name in COMMON_NAMES {
                let beside = dir.as_ref().map(|d| d.join(name));
                let lib = beside
                    .as_deref()
                    .and_then(|p| open_library(p).ok())
                    .or_else(|| open_library(Path::new(name)).ok())
                    .or_else(|| open_library(&Path::new(SDK_LIB_DIR).join(name)).ok());
                if let Some(lib) = lib {
                    message = optional!(&lib, "msg_get_error_messageA");
                    common = Some(lib);
                    break;
                }
            }
        }
        Ok(Arc::new(Self {
            open: required!("hil_open"),
            close: required!("hil_close"),
            set_options: required!("hil_set_card_specific_options"),
            set_ranges: required!("hil_set_analog_output_ranges"),
            set_quadrature: required!("hil_set_encoder_quadrature_mode"),
            set_counts: required!("hil_set_encoder_counts"),
            read_encoder: required!("hil_read_encoder"),
            write_analog: required!("hil_write_analog"),
            read_write: optional!(&library, "hil_read_write"),
            watchdog_set_analog: required!("hil_watchdog_set_analog_expiration_state"),
            watchdog_start: required!("hil_watchdog_start"),
            watchdog_reload: required!("hil_watchdog_reload"),
            watchdog_is_expired: required!("hil_watchdog_is_expired"),
            watchdog_clear: required!("hil_watchdog_clear"),
            watchdog_stop: required!("hil_watchdog_stop"),
            task_create: optional!(&library, "hil_task_create_encoder_reader"),
            task_start: optional!(&library, "hil_task_start"),
            task_read: optional!(&library, "hil_task_read_encoder"),
            task_stop: optional!(&library, "hil_task_stop"),
            task_delete: optional!(&library, "hil_task_delete"),
            message,
            path,
            _common: common,
            _library: library,
        }))
    }

    /// The file the library was loaded from (or the name the loader found).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Whether the library has the combined `hil_read_write`.
    pub fn has_read_write(&self) -> bool {
        self.read_write.is_some()
    }

    /// The first card-clock (task) function the library lacks, if any.
    pub fn missing_task_function(&self) -> Option<&'static str> {
        [
            ("hil_task_create_encoder_reader", self.task_create.is_some()),
            ("hil_task_start", self.task_start.is_some()),
            ("hil_task_read_encoder", self.task_read.is_some()),
            ("hil_task_stop", self.task_stop.is_some()),
            ("hil_task_delete", self.task_delete.is_some()),
        ]
        .into_iter()
        .find_map(|(name, there)| (!there).then_some(name))
    }

    /// The text of error `code` into `buffer` (NUL-terminated by the library), as a string
    /// slice of it; `None` without the message function or when it fails. Allocates nothing.
    pub fn error_message<'b>(&self, code: i32, buffer: &'b mut [u8]) -> Option<&'b str> {
        let f = self.message?;
        if buffer.is_empty() {
            return None;
        }
        buffer[0] = 0;
        // SAFETY: `buffer` is valid for `buffer.len()` bytes, which is the length passed; a
        // NULL locale is the documented default.
        let r = unsafe {
            f(
                std::ptr::null(),
                code,
                buffer.as_mut_ptr().cast(),
                buffer.len(),
            )
        };
        if r < 0 {
            return None;
        }
        let end = buffer.iter().position(|&b| b == 0).unwrap_or(buffer.len());
        std::str::from_utf8(&buffer[..end])
            .ok()
            .filter(|s| !s.is_empty())
    }
}

/// A result of the C API: the non-negative value, or the negative error code.
pub type HilResult = Result<i32, i32>;

fn check(r: TError) -> HilResult {
    if r < 0 { Err(r) } else { Ok(r) }
}

fn len(channels: &[u32]) -> c_uint {
    // Channel lists are a handful of channels: the cast cannot truncate.
    channels.len() as c_uint
}

/// A pointer to `s`, or NULL for an empty slice (the API's "unused group").
fn ptr_or_null<T>(s: &[T]) -> *const T {
    if s.is_empty() {
        std::ptr::null()
    } else {
        s.as_ptr()
    }
}

/// An open card (and its encoder task, when one was created).
pub struct Card {
    lib: Arc<HilLibrary>,
    card: Handle,
    task: Option<Handle>,
}

impl std::fmt::Debug for Card {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Card")
            .field("library", &self.lib.path)
            .field("task", &self.task.is_some())
            .finish_non_exhaustive()
    }
}

// SAFETY: a card handle is an opaque pointer owned by this value alone; the HIL API may be
// called from any one thread at a time, and `&mut self` on every call gives exactly that.
unsafe impl Send for Card {}

/// A C string of `text` (which the config has checked has no NUL byte).
fn c_string(text: &str) -> CString {
    CString::new(text.replace('\0', "")).unwrap_or_default()
}

impl Card {
    /// `hil_open(card_type, card_identifier)`.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn open(lib: &Arc<HilLibrary>, card_type: &str, identifier: &str) -> Result<Self, i32> {
        let (t, id) = (c_string(card_type), c_string(identifier));
        let mut card: Handle = std::ptr::null_mut();
        // SAFETY: both strings are NUL-terminated and live across the call; `card` is a valid
        // out-pointer.
        check(unsafe { (lib.open)(t.as_ptr(), id.as_ptr(), &mut card) })?;
        if card.is_null() {
            return Err(-1);
        }
        Ok(Self {
            lib: Arc::clone(lib),
            card,
            task: None,
        })
    }

    /// The library the card was opened with.
    pub fn library(&self) -> &HilLibrary {
        &self.lib
    }

    /// `hil_set_card_specific_options`.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn set_card_specific_options(&mut self, options: &str) -> HilResult {
        let o = c_string(options);
        let n = o.as_bytes().len();
        // SAFETY: `o` is NUL-terminated and `n` bytes long without the NUL; the card is open.
        check(unsafe { (self.lib.set_options)(self.card, o.as_ptr(), n) })
    }

    /// `hil_set_analog_output_ranges`, one range for every channel.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn set_analog_output_ranges(
        &mut self,
        channels: &[u32],
        min_v: f64,
        max_v: f64,
    ) -> HilResult {
        let mut mins = [0.0f64; 8];
        let mut maxs = [0.0f64; 8];
        let n = channels.len().min(8);
        mins[..n].fill(min_v);
        maxs[..n].fill(max_v);
        // SAFETY: the three arrays hold at least `n` elements each and outlive the call.
        check(unsafe {
            (self.lib.set_ranges)(
                self.card,
                channels.as_ptr(),
                n as c_uint,
                mins.as_ptr(),
                maxs.as_ptr(),
            )
        })
    }

    /// `hil_set_encoder_quadrature_mode`, 4X on every channel.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn set_encoder_quadrature_4x(&mut self, channels: &[u32]) -> HilResult {
        let modes = [ENCODER_QUADRATURE_4X; 8];
        let n = channels.len().min(8);
        // SAFETY: both arrays hold at least `n` elements.
        check(unsafe {
            (self.lib.set_quadrature)(self.card, channels.as_ptr(), n as c_uint, modes.as_ptr())
        })
    }

    /// `hil_set_encoder_counts`.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn set_encoder_counts(&mut self, channels: &[u32], counts: &[i32]) -> HilResult {
        let n = channels.len().min(counts.len());
        // SAFETY: both arrays hold at least `n` elements.
        check(unsafe {
            (self.lib.set_counts)(self.card, channels.as_ptr(), n as c_uint, counts.as_ptr())
        })
    }

    /// `hil_read_encoder`: `counts[i]` from `channels[i]`.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn read_encoder(&mut self, channels: &[u32], counts: &mut [i32]) -> HilResult {
        let n = channels.len().min(counts.len());
        // SAFETY: `channels` holds `n` elements and `counts` room for `n`.
        check(unsafe {
            (self.lib.read_encoder)(
                self.card,
                channels.as_ptr(),
                n as c_uint,
                counts.as_mut_ptr(),
            )
        })
    }

    /// `hil_write_analog`.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn write_analog(&mut self, channels: &[u32], volts: &[f64]) -> HilResult {
        let n = channels.len().min(volts.len());
        // SAFETY: both arrays hold at least `n` elements.
        check(unsafe {
            (self.lib.write_analog)(self.card, channels.as_ptr(), n as c_uint, volts.as_ptr())
        })
    }

    /// Reads `encoders` into `counts` and writes `volts` to `analog`: one `hil_read_write`
    /// where the library has it, else `hil_read_encoder` then `hil_write_analog`.
    ///
    /// # Errors
    /// The library's negative error code (of the first call that failed).
    pub fn read_write(
        &mut self,
        encoders: &[u32],
        counts: &mut [i32],
        analog: &[u32],
        volts: &[f64],
    ) -> HilResult {
        let Some(f) = self.lib.read_write else {
            self.read_encoder(encoders, counts)?;
            return self.write_analog(analog, volts);
        };
        let ne = encoders.len().min(counts.len());
        let na = analog.len().min(volts.len());
        let null_ch: *const c_uint = std::ptr::null();
        // SAFETY: the encoder and analog-output channel arrays hold `ne` and `na` elements
        // and their buffers as many; every unused group is (NULL, 0) with NULL buffers, as
        // the API documents.
        check(unsafe {
            f(
                self.card,
                null_ch,
                0,
                ptr_or_null(&encoders[..ne]),
                ne as c_uint,
                null_ch,
                0,
                null_ch,
                0,
                ptr_or_null(&analog[..na]),
                na as c_uint,
                null_ch,
                0,
                null_ch,
                0,
                null_ch,
                0,
                std::ptr::null_mut(),
                counts.as_mut_ptr(),
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                volts.as_ptr(),
                std::ptr::null(),
                std::ptr::null(),
                std::ptr::null(),
            )
        })
    }

    /// `hil_watchdog_set_analog_expiration_state`: what the card drives `channels` to by
    /// itself when its watchdog expires.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn watchdog_set_analog_expiration_state(
        &mut self,
        channels: &[u32],
        volts: &[f64],
    ) -> HilResult {
        let n = channels.len().min(volts.len());
        // SAFETY: both arrays hold at least `n` elements.
        check(unsafe {
            (self.lib.watchdog_set_analog)(
                self.card,
                channels.as_ptr(),
                n as c_uint,
                volts.as_ptr(),
            )
        })
    }

    /// `hil_watchdog_start`.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn watchdog_start(&mut self, timeout_s: f64) -> HilResult {
        // SAFETY: the card is open.
        check(unsafe { (self.lib.watchdog_start)(self.card, timeout_s) })
    }

    /// `hil_watchdog_reload`: `Ok(1)` reloaded in time, `Ok(0)` it had expired.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn watchdog_reload(&mut self) -> HilResult {
        // SAFETY: the card is open.
        check(unsafe { (self.lib.watchdog_reload)(self.card) })
    }

    /// `hil_watchdog_is_expired`: `Ok(1)` expired, `Ok(0)` not.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn watchdog_is_expired(&mut self) -> HilResult {
        // SAFETY: the card is open.
        check(unsafe { (self.lib.watchdog_is_expired)(self.card) })
    }

    /// `hil_watchdog_clear`.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn watchdog_clear(&mut self) -> HilResult {
        // SAFETY: the card is open.
        check(unsafe { (self.lib.watchdog_clear)(self.card) })
    }

    /// `hil_watchdog_stop`.
    ///
    /// # Errors
    /// The library's negative error code.
    pub fn watchdog_stop(&mut self) -> HilResult {
        // SAFETY: the card is open.
        check(unsafe { (self.lib.watchdog_stop)(self.card) })
    }

    /// Creates and starts an encoder reader task on `channels`, buffering `buffer_samples`,
    /// sampling at `frequency_hz` on the card's first hardware clock until stopped.
    ///
    /// # Errors
    /// `Err(None)` when the library has no task functions (see
    /// [`HilLibrary::missing_task_function`]), else the library's negative error code.
    pub fn start_encoder_task(
        &mut self,
        channels: &[u32],
        buffer_samples: u32,
        frequency_hz: f64,
    ) -> Result<(), Option<i32>> {
        let (Some(create), Some(start), Some(delete)) = (
            self.lib.task_create,
            self.lib.task_start,
            self.lib.task_delete,
        ) else {
            return Err(None);
        };
        self.stop_task();
        let mut task: Handle = std::ptr::null_mut();
        // SAFETY: `channels` holds its length in elements; `task` is a valid out-pointer.
        let r = unsafe {
            create(
                self.card,
                buffer_samples,
                channels.as_ptr(),
                len(channels),
                &mut task,
            )
        };
        check(r).map_err(Some)?;
        if task.is_null() {
            return Err(Some(-1));
        }
        // SAFETY: `task` was just created on this card; u32::MAX samples is "until stopped".
        let r = unsafe { start(task, HARDWARE_CLOCK_0, frequency_hz, u32::MAX) };
        if let Err(e) = check(r) {
            // SAFETY: the task exists and was not started; deleting it is its end.
            unsafe { delete(task) };
            return Err(Some(e));
        }
        self.task = Some(task);
        Ok(())
    }

    /// `hil_task_read_encoder` for one sample (blocks until the card has sampled).
    ///
    /// # Errors
    /// `Err(-1)` without a task, else the library's negative error code.
    pub fn read_task_sample(&mut self, counts: &mut [i32]) -> HilResult {
        let (Some(task), Some(read)) = (self.task, self.lib.task_read) else {
            return Err(-1);
        };
        // SAFETY: the task reads as many channels as it was created with, which is
        // `counts.len()` (the backend passes the same three-channel arrays).
        check(unsafe { read(task, 1, counts.as_mut_ptr()) })
    }

    /// Stops and deletes the encoder task, if one runs.
    pub fn stop_task(&mut self) {
        if let Some(task) = self.task.take() {
            // SAFETY: `task` was created on this card and is deleted once (taken out).
            unsafe {
                if let Some(stop) = self.lib.task_stop {
                    stop(task);
                }
                if let Some(delete) = self.lib.task_delete {
                    delete(task);
                }
            }
        }
    }
}

impl Drop for Card {
    fn drop(&mut self) {
        self.stop_task();
        // SAFETY: the card was opened by `open` and is closed once, here.
        unsafe { (self.lib.close)(self.card) };
    }
}
