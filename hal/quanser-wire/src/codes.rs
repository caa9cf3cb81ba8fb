//! The stand-in's error codes: negative `t_error` values, with their text for
//! `msg_get_error_messageA`. They are ours (not Quanser's numbers): the host treats any
//! negative value as an error and prints [`message`].

/// A null pointer, a list over its bound, lists of different lengths, a channel the card does
/// not have, or a non-finite value.
pub const INVALID_ARGUMENT: i32 = -7001;
/// No emulated card answers at the path given as `card_identifier`.
pub const CARD_NOT_FOUND: i32 = -7002;
/// The card refused to open.
pub const CARD_REFUSED: i32 = -7003;
/// Something the stand-in (or the emulated Q8-USB) does not do.
pub const NOT_SUPPORTED: i32 = -7004;
/// The watchdog expired: the outputs hold their expiration states until cleared.
pub const WATCHDOG_EXPIRED: i32 = -7005;
/// The task's sample FIFO overflowed: the host did not read fast enough.
pub const BUFFER_OVERFLOW: i32 = -7006;
/// The card did not answer in time.
pub const TIMEOUT: i32 = -7007;
/// The card is gone (the cable is unplugged or the card process ended).
pub const DEVICE_DISCONNECTED: i32 = -7008;
/// The card's answer made no sense.
pub const PROTOCOL_ERROR: i32 = -7009;
/// The task was not started (or is stopped, or does not exist).
pub const TASK_NOT_STARTED: i32 = -7010;
/// The card is not of the type asked for.
pub const WRONG_CARD_TYPE: i32 = -7011;
/// A request came before `hil_open` succeeded on this connection.
pub const NOT_OPEN: i32 = -7012;

/// Every code, for tests and tables.
pub const ALL: [i32; 12] = [
    INVALID_ARGUMENT,
    CARD_NOT_FOUND,
    CARD_REFUSED,
    NOT_SUPPORTED,
    WATCHDOG_EXPIRED,
    BUFFER_OVERFLOW,
    TIMEOUT,
    DEVICE_DISCONNECTED,
    PROTOCOL_ERROR,
    TASK_NOT_STARTED,
    WRONG_CARD_TYPE,
    NOT_OPEN,
];

/// The text of a code (ASCII, no trailing period); non-negative values are "success".
pub fn message(code: i32) -> &'static str {
    match code {
        c if c >= 0 => "success",
        INVALID_ARGUMENT => {
            "invalid argument (null pointer, too many channels, or a channel or value the card does not take)"
        }
        CARD_NOT_FOUND => {
            "card not found: no emulated card answers at the card identifier's socket path"
        }
        CARD_REFUSED => "the card refused to open",
        NOT_SUPPORTED => "not supported by the stand-in HIL library",
        WATCHDOG_EXPIRED => "the watchdog expired: outputs are blocked until it is cleared",
        BUFFER_OVERFLOW => "buffer overflow: the task's samples were not read fast enough",
        TIMEOUT => "timeout: the card did not answer in time",
        DEVICE_DISCONNECTED => "device disconnected (cable unplugged or card gone)",
        PROTOCOL_ERROR => "protocol error: the card's answer made no sense",
        TASK_NOT_STARTED => "the task is not started",
        WRONG_CARD_TYPE => "the card is not of the requested type",
        NOT_OPEN => "the card is not open",
        _ => "unknown error code",
    }
}
