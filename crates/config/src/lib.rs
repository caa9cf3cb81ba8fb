//! The `heli` configuration: one TOML file describes a rig and its tuning.
//!
//! Every key has a default (the report's tuning on helicopters 3-10 with `V_s_star = 7.3 V`), so
//! a file that sets a few keys is valid. Unknown keys are refused. Every problem is reported as a
//! [`ConfigError`] naming the file, the dotted key and what was expected, and loading collects
//! all the problems it can find instead of stopping at the first.
//!
//! This crate checks what a single key or section can tell (types, lengths, ranges, the
//! `k_f`/`v_s_star` rule). Whether the tuning can be designed at all (controllability,
//! observability, pole placement) is for the crate that computes the gains, which reports its
//! failures with the same [`ConfigError`] and the key to change.

#![deny(unsafe_code)]

use std::fmt;
use std::path::Path;

use heli_model::{Geometry, Params, Plant, Preset, Thrust};
use serde::{Deserialize, Serialize};

mod schema;
mod validate;

pub use schema::*;

/// One problem with a configuration: the file, the dotted key and what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// The file as the user named it (or `<builtin>` for the defaults).
    pub file: String,
    /// Dotted key, e.g. `lqr.q` or `plant.m_c`; empty when the file as a whole is the problem.
    pub key: String,
    /// What was wrong and what was expected.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.file, self.message)
        } else {
            write!(f, "{}: key `{}`: {}", self.file, self.key, self.message)
        }
    }
}

impl std::error::Error for ConfigError {}

/// All the problems found in one configuration, in file order where it has one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigErrors(pub Vec<ConfigError>);

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for ConfigErrors {}

/// A parsed and checked configuration, with the name of the file it came from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Config {
    /// Where it came from (for messages); `<builtin>` for [`Config::builtin`].
    #[serde(skip)]
    pub source: String,
    /// The sections, with every default filled in.
    #[serde(flatten)]
    pub file: ConfigFile,
}

impl Config {
    /// The built-in defaults (the report's tuning on helicopters 3-10, `V_s_star = 7.3 V`).
    pub fn builtin() -> Self {
        Self {
            source: "<builtin>".to_owned(),
            file: ConfigFile::default(),
        }
    }

    /// Reads and checks a configuration file.
    ///
    /// # Errors
    /// The file cannot be read, is not TOML, has an unknown key or a value of the wrong type
    /// or range: every problem found, each naming the file and the key.
    pub fn load(path: &Path) -> Result<Self, ConfigErrors> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| {
            ConfigErrors(vec![ConfigError {
                file: name.clone(),
                key: String::new(),
                message: format!("cannot read the file: {e}"),
            }])
        })?;
        Self::parse(&text, &name)
    }

    /// Parses and checks configuration text; `source` names it in messages.
    ///
    /// # Errors
    /// As [`Config::load`], less the reading.
    pub fn parse(text: &str, source: &str) -> Result<Self, ConfigErrors> {
        let error = |key: String, message: String| ConfigError {
            file: source.to_owned(),
            key,
            message,
        };
        let table: toml::Table = toml::from_str(text).map_err(|e| {
            let message = e.message().to_owned();
            let location = e
                .span()
                .map(|span| {
                    let line = text[..span.start].matches('\n').count() + 1;
                    format!(" (line {line})")
                })
                .unwrap_or_default();
            ConfigErrors(vec![error(
                String::new(),
                format!("not valid TOML{location}: {message}"),
            )])
        })?;
        let file: ConfigFile = serde_path_to_error::deserialize(table).map_err(|e| {
            let key = e.path().to_string();
            let key = if key == "." { String::new() } else { key };
            let inner = e.into_inner().to_string();
            ConfigErrors(vec![describe_serde_error(source, key, inner)])
        })?;
        let problems = validate::check(&file);
        if !problems.is_empty() {
            return Err(ConfigErrors(
                problems
                    .into_iter()
                    .map(|(key, message)| error(key, message))
                    .collect(),
            ));
        }
        Ok(Self {
            source: source.to_owned(),
            file,
        })
    }

    /// A configuration from its sections as they were deserialised from elsewhere (a log's
    /// header, which holds every section with its defaults filled in), checked as a file is;
    /// `source` names it in messages.
    ///
    /// # Errors
    /// Every value out of its range, each naming the key.
    pub fn from_sections(file: ConfigFile, source: &str) -> Result<Self, ConfigErrors> {
        let problems = validate::check(&file);
        if !problems.is_empty() {
            return Err(ConfigErrors(
                problems
                    .into_iter()
                    .map(|(key, message)| ConfigError {
                        file: source.to_owned(),
                        key,
                        message,
                    })
                    .collect(),
            ));
        }
        Ok(Self {
            source: source.to_owned(),
            file,
        })
    }

    /// A [`ConfigError`] for this configuration's file.
    pub fn error(&self, key: &str, message: impl Into<String>) -> ConfigError {
        ConfigError {
            file: self.source.clone(),
            key: key.to_owned(),
            message: message.into(),
        }
    }

    /// The plant the `[plant]` section describes.
    ///
    /// # Errors
    /// Never for a configuration that passed [`Config::parse`]; the check is repeated here so
    /// that a hand-built `Config` cannot produce an unphysical plant.
    pub fn plant(&self) -> Result<Plant, ConfigError> {
        plant_of(&self.file.plant).map_err(|(key, message)| self.error(&key, message))
    }
}

/// The plant of a `[plant]` section, or the dotted key and message of what is wrong with it.
pub(crate) fn plant_of(section: &PlantSection) -> Result<Plant, (String, String)> {
    let preset = Preset::from_name(&section.preset).ok_or_else(|| {
        let names: Vec<_> = Preset::ALL
            .iter()
            .map(|p| format!("\"{}\"", p.name()))
            .collect();
        (
            "plant.preset".to_owned(),
            format!(
                "unknown preset \"{}\", expected one of {}",
                section.preset,
                names.join(", ")
            ),
        )
    })?;
    let base = preset.geometry();
    let geometry = Geometry {
        g: section.g.unwrap_or(base.g),
        l_c: section.l_c.unwrap_or(base.l_c),
        l_h: section.l_h.unwrap_or(base.l_h),
        l_p: section.l_p.unwrap_or(base.l_p),
        m_c: section.m_c.unwrap_or(base.m_c),
        m_p: section.m_p.unwrap_or(base.m_p),
    };
    let thrust = match (section.k_f, section.v_s_star) {
        (Some(_), Some(_)) => {
            return Err((
                "plant.k_f".to_owned(),
                "set either `k_f` (N/V) or `v_s_star` (V), not both: one is derived from the other"
                    .to_owned(),
            ));
        }
        (Some(k_f), None) => Thrust::MotorConstant(k_f),
        (None, Some(v)) => Thrust::HoverVoltage(v),
        (None, None) => Thrust::HoverVoltage(DEFAULT_V_S_STAR),
    };
    let plant = Params::new(geometry, thrust)
        .map(Plant::new)
        .map_err(|e| (format!("plant.{}", e.parameter), e.reason))?;
    // Two motors at the DAC's +-24 V at most: a rig that needs more to hover is a typo.
    let v_s_star = plant.derived().v_s_star;
    if !(v_s_star.is_finite() && v_s_star <= MAX_V_S_STAR) {
        let key = if section.k_f.is_some() {
            "plant.k_f"
        } else {
            "plant.v_s_star"
        };
        return Err((
            key.to_owned(),
            format!(
                "gives a hover voltage V_s_star of {v_s_star} V; two motors give at most {MAX_V_S_STAR} V"
            ),
        ));
    }
    Ok(plant)
}

/// The highest hover voltage a rig can have: both motors at the DAC's 24 V, V.
pub const MAX_V_S_STAR: f64 = 48.0;

fn describe_serde_error(source: &str, key: String, inner: String) -> ConfigError {
    // The path already ends at the offending key; the message may carry a trailing
    // "in `table`" context line that only repeats it.
    let first_line = inner.lines().next().unwrap_or_default().trim();
    let message = match first_line.strip_prefix("unknown field `") {
        Some(rest) => {
            let expected = rest.split_once('`').map_or("", |(_, e)| e);
            format!("unknown key{}", expected.trim_end_matches(','))
        }
        None => first_line.to_owned(),
    };
    ConfigError {
        file: source.to_owned(),
        key,
        message,
    }
}

/// What the default config assumes for the hover voltage when neither `k_f` nor `v_s_star` is
/// set: the report's measurement, V.
pub const DEFAULT_V_S_STAR: f64 = 7.3;

/// A pole as written in a config: a number for a real pole, `[re, im]` for a complex-conjugate
/// pair (`im > 0`, the pair `re +- j im`), in rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PoleSpec {
    /// A real pole, rad/s.
    Real(f64),
    /// A complex-conjugate pair `[re, im]`, rad/s.
    Pair([f64; 2]),
}

impl PoleSpec {
    /// How many eigenvalues this spec stands for.
    pub fn count(&self) -> usize {
        match self {
            PoleSpec::Real(_) => 1,
            PoleSpec::Pair(_) => 2,
        }
    }
}

/// An angle the encoders measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Angle {
    /// Pitch.
    P,
    /// Elevation.
    E,
    /// Travel.
    Lambda,
}

impl Angle {
    /// Index of the angle in the six-state vector.
    pub fn state_index(self) -> usize {
        match self {
            Angle::P => heli_model::idx::P,
            Angle::E => heli_model::idx::E,
            Angle::Lambda => heli_model::idx::LAMBDA,
        }
    }
    /// The name used in configs.
    pub fn name(self) -> &'static str {
        match self {
            Angle::P => "p",
            Angle::E => "e",
            Angle::Lambda => "lambda",
        }
    }
}
