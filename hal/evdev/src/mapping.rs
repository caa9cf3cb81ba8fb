//! Which evdev codes are the two axes and the three logical buttons, and parsing them from
//! the names of `linux/input-event-codes.h`.

use std::fmt;
use std::str::FromStr;

use evdev::{AbsoluteAxisCode, KeyCode};

/// Number of absolute-axis codes (`ABS_CNT`): valid codes are `0..ABS_CODE_COUNT`.
pub(crate) const ABS_CODE_COUNT: u16 = 0x40;
/// Number of key/button codes (`KEY_CNT`): valid codes are `0..KEY_CODE_COUNT`.
pub(crate) const KEY_CODE_COUNT: u16 = 0x300;

/// The device codes behind the joystick sample: two absolute axes (`EV_ABS` codes, e.g.
/// `ABS_X` = 0) and the buttons (`EV_KEY` codes, e.g. `BTN_TRIGGER` = 0x120) that drive the
/// logical [`heli_hal::buttons`] bits.
///
/// Build it from config strings with [`EvdevMapping::from_names`], which also rejects a
/// button or axis used twice; a literal with the fields set directly is taken as given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EvdevMapping {
    /// `EV_ABS` code of the axis reported as [`heli_hal::JoystickSample::x`].
    pub x_axis: u16,
    /// `EV_ABS` code of the axis reported as [`heli_hal::JoystickSample::y`].
    pub y_axis: u16,
    /// `EV_KEY` code that sets [`heli_hal::buttons::ARM`] while pressed.
    pub arm_button: u16,
    /// `EV_KEY` code that sets [`heli_hal::buttons::LAND`] while pressed.
    pub land_button: u16,
    /// `EV_KEY` code that sets [`heli_hal::buttons::CUT`] while pressed.
    pub cut_button: u16,
}

impl EvdevMapping {
    /// Parses a mapping from evdev code names: axes like `"ABS_X"`, `"ABS_Y"`, `"ABS_RZ"`,
    /// buttons like `"BTN_TRIGGER"`, `"BTN_THUMB"`, `"BTN_THUMB2"`, `"BTN_SOUTH"` (any `BTN_*`
    /// or `KEY_*` name). Names are case-insensitive and may be surrounded by blanks; a plain
    /// number (decimal, or hex with `0x`) is taken as the raw code.
    ///
    /// # Errors
    /// A [`MappingError`] naming the first bad argument ([`MappingError::field`]): an unknown
    /// name, a code out of range, or an axis or button given twice.
    pub fn from_names(
        x_axis: &str,
        y_axis: &str,
        arm: &str,
        land: &str,
        cut: &str,
    ) -> Result<Self, MappingError> {
        let x = parse_axis(x_axis, MappingField::XAxis)?;
        let y = parse_axis(y_axis, MappingField::YAxis)?;
        if y == x {
            return Err(MappingError::new(
                MappingField::YAxis,
                y_axis,
                Problem::Duplicate(MappingField::XAxis),
            ));
        }
        let arm_code = parse_button(arm, MappingField::ArmButton)?;
        let land_code = parse_button(land, MappingField::LandButton)?;
        if land_code == arm_code {
            return Err(MappingError::new(
                MappingField::LandButton,
                land,
                Problem::Duplicate(MappingField::ArmButton),
            ));
        }
        let cut_code = parse_button(cut, MappingField::CutButton)?;
        for (other, code) in [
            (MappingField::ArmButton, arm_code),
            (MappingField::LandButton, land_code),
        ] {
            if cut_code == code {
                return Err(MappingError::new(
                    MappingField::CutButton,
                    cut,
                    Problem::Duplicate(other),
                ));
            }
        }
        Ok(Self {
            x_axis: x,
            y_axis: y,
            arm_button: arm_code,
            land_button: land_code,
            cut_button: cut_code,
        })
    }
}

fn parse_number(s: &str) -> Option<u16> {
    if let Some(hex) = s.strip_prefix("0X") {
        u16::from_str_radix(hex, 16).ok()
    } else if !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) {
        s.parse().ok()
    } else {
        None
    }
}

fn parse_axis(name: &str, field: MappingField) -> Result<u16, MappingError> {
    let s = name.trim().to_ascii_uppercase();
    let code = match parse_number(&s) {
        Some(n) => Some(n),
        None => AbsoluteAxisCode::from_str(&s).ok().map(|c| c.0),
    };
    match code {
        Some(c) if c < ABS_CODE_COUNT => Ok(c),
        _ => Err(MappingError::new(field, name, Problem::Unknown)),
    }
}

fn parse_button(name: &str, field: MappingField) -> Result<u16, MappingError> {
    let s = name.trim().to_ascii_uppercase();
    let code = match parse_number(&s) {
        Some(n) => Some(n),
        None => KeyCode::from_str(&s).ok().map(|c| c.0),
    };
    match code {
        Some(c) if c < KEY_CODE_COUNT => Ok(c),
        _ => Err(MappingError::new(field, name, Problem::Unknown)),
    }
}

/// Which argument of [`EvdevMapping::from_names`] was bad, so the caller can name its config
/// key (`joystick.arm_button`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MappingField {
    /// The x axis.
    XAxis,
    /// The y axis.
    YAxis,
    /// The arm button.
    ArmButton,
    /// The land button.
    LandButton,
    /// The cut button.
    CutButton,
}

impl MappingField {
    /// `"x axis"`, `"arm button"`, ...
    pub const fn as_str(self) -> &'static str {
        match self {
            MappingField::XAxis => "x axis",
            MappingField::YAxis => "y axis",
            MappingField::ArmButton => "arm button",
            MappingField::LandButton => "land button",
            MappingField::CutButton => "cut button",
        }
    }

    const fn is_axis(self) -> bool {
        matches!(self, MappingField::XAxis | MappingField::YAxis)
    }
}

impl fmt::Display for MappingField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Problem {
    Unknown,
    Duplicate(MappingField),
}

/// A bad name given to [`EvdevMapping::from_names`].
///
/// Displays as e.g. `unknown button "BTN_FOO" (expected an evdev name like BTN_TRIGGER, or a
/// code 0..=767)` or `button "BTN_TRIGGER" is already the arm button`, without the config
/// key: the caller prefixes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MappingError {
    field: MappingField,
    name: String,
    problem: Problem,
}

impl MappingError {
    fn new(field: MappingField, name: &str, problem: Problem) -> Self {
        Self {
            field,
            name: name.to_owned(),
            problem,
        }
    }

    /// The argument that was bad.
    pub fn field(&self) -> MappingField {
        self.field
    }

    /// The name as given.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl fmt::Display for MappingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = if self.field.is_axis() {
            "axis"
        } else {
            "button"
        };
        match self.problem {
            Problem::Unknown if self.field.is_axis() => write!(
                f,
                "unknown axis {:?} (expected an evdev name like ABS_X, or a code 0..={})",
                self.name,
                ABS_CODE_COUNT - 1
            ),
            Problem::Unknown => write!(
                f,
                "unknown button {:?} (expected an evdev name like BTN_TRIGGER, or a code 0..={})",
                self.name,
                KEY_CODE_COUNT - 1
            ),
            Problem::Duplicate(other) => {
                write!(f, "{what} {:?} is already the {other}", self.name)
            }
        }
    }
}

impl std::error::Error for MappingError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_to_kernel_codes() {
        let m =
            EvdevMapping::from_names("ABS_X", "ABS_RZ", "BTN_TRIGGER", "BTN_THUMB", "BTN_THUMB2")
                .unwrap();
        assert_eq!(
            m,
            EvdevMapping {
                x_axis: 0x00,
                y_axis: 0x05,
                arm_button: 0x120,
                land_button: 0x121,
                cut_button: 0x122,
            }
        );
        let m = EvdevMapping::from_names(" abs_y ", "ABS_X", "BTN_SOUTH", "btn_east", "KEY_SPACE")
            .unwrap();
        assert_eq!(
            (
                m.x_axis,
                m.y_axis,
                m.arm_button,
                m.land_button,
                m.cut_button
            ),
            (0x01, 0x00, 0x130, 0x131, 57)
        );
    }

    #[test]
    fn numbers_are_raw_codes() {
        let m = EvdevMapping::from_names("0", "1", "288", "0x121", "767").unwrap();
        assert_eq!(
            (
                m.x_axis,
                m.y_axis,
                m.arm_button,
                m.land_button,
                m.cut_button
            ),
            (0, 1, 288, 0x121, 767)
        );
        // Out of range codes are refused, as are negative or malformed numbers.
        let e = EvdevMapping::from_names("64", "1", "288", "289", "290").unwrap_err();
        assert_eq!((e.field(), e.name()), (MappingField::XAxis, "64"));
        let e = EvdevMapping::from_names("0", "1", "288", "289", "768").unwrap_err();
        assert_eq!((e.field(), e.name()), (MappingField::CutButton, "768"));
        let e = EvdevMapping::from_names("0", "-1", "288", "289", "290").unwrap_err();
        assert_eq!(e.field(), MappingField::YAxis);
        let e = EvdevMapping::from_names("0", "1", "", "289", "290").unwrap_err();
        assert_eq!(e.field(), MappingField::ArmButton);
    }

    #[test]
    fn bad_names_say_which_and_what() {
        let e = EvdevMapping::from_names("ABS_X", "ABS_Y", "BTN_TRIGGER", "BTN_FOO", "BTN_THUMB2")
            .unwrap_err();
        assert_eq!(e.field(), MappingField::LandButton);
        assert_eq!(e.name(), "BTN_FOO");
        assert!(
            e.to_string().starts_with("unknown button \"BTN_FOO\""),
            "{e}"
        );
        let e = EvdevMapping::from_names(
            "ABS_X",
            "ABS_WHAT",
            "BTN_TRIGGER",
            "BTN_THUMB",
            "BTN_THUMB2",
        )
        .unwrap_err();
        assert_eq!(e.field(), MappingField::YAxis);
        assert!(
            e.to_string().starts_with("unknown axis \"ABS_WHAT\""),
            "{e}"
        );
        // A button name is not an axis, nor the other way round.
        let e = EvdevMapping::from_names(
            "BTN_TRIGGER",
            "ABS_Y",
            "BTN_TRIGGER",
            "BTN_THUMB",
            "BTN_THUMB2",
        )
        .unwrap_err();
        assert_eq!(e.field(), MappingField::XAxis);
        let e = EvdevMapping::from_names("ABS_X", "ABS_Y", "ABS_Z", "BTN_THUMB", "BTN_THUMB2")
            .unwrap_err();
        assert_eq!(e.field(), MappingField::ArmButton);
    }

    #[test]
    fn duplicates_are_refused() {
        let e =
            EvdevMapping::from_names("ABS_X", "ABS_X", "BTN_TRIGGER", "BTN_THUMB", "BTN_THUMB2")
                .unwrap_err();
        assert_eq!(e.field(), MappingField::YAxis);
        assert_eq!(e.to_string(), "axis \"ABS_X\" is already the x axis");
        // Same code under two spellings.
        let e = EvdevMapping::from_names("ABS_X", "ABS_Y", "BTN_TRIGGER", "BTN_THUMB", "288")
            .unwrap_err();
        assert_eq!(e.field(), MappingField::CutButton);
        assert_eq!(e.to_string(), "button \"288\" is already the arm button");
        let e = EvdevMapping::from_names("ABS_X", "ABS_Y", "BTN_TRIGGER", "BTN_THUMB", "BTN_THUMB")
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "button \"BTN_THUMB\" is already the land button"
        );
        let e =
            EvdevMapping::from_names("ABS_X", "ABS_Y", "BTN_TRIGGER", "BTN_TRIGGER", "BTN_THUMB")
                .unwrap_err();
        assert_eq!(e.field(), MappingField::LandButton);
    }
}
