//! Scripted references: what the pilot's joystick would do, as a function of time.
//!
//! A scenario is a duration, a default elevation reference, an optional start pose for the
//! simulated rig, and segments `[from_s, to_s)` that set the pitch, elevation (rate or angle)
//! or travel-rate reference. Outside every segment the pitch and travel-rate references are 0
//! and the elevation reference is the default. Built in: `steps`, `report`, `hover`. Files
//! are TOML (see `docs/scenarios.md`).

#![deny(unsafe_code)]

use std::fmt;
use std::path::Path;

use heli_control::{ElevationRef, References};
use serde::{Deserialize, Serialize};

/// Where a scenario wants the simulated rig to start, overriding `[sim] start`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StartPose {
    /// On the table.
    Rest,
    /// At the equilibrium.
    Hover,
}

/// The elevation reference outside segments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DefaultElevation {
    /// Hold the arm level: the elevation-angle target 0 rad (lift-off and levelling).
    Level,
    /// Elevation rate 0 rad/s.
    Rate,
}

/// One segment of references on `[from_s, to_s)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// Start, s.
    pub from_s: f64,
    /// End (exclusive), s.
    pub to_s: f64,
    /// Pitch reference, rad.
    pub pitch_rad: Option<f64>,
    /// Elevation-rate reference, rad/s.
    pub elevation_rate_rad_per_s: Option<f64>,
    /// Elevation-angle target, rad.
    pub elevation_rad: Option<f64>,
    /// Travel-rate reference, rad/s.
    pub travel_rate_rad_per_s: Option<f64>,
}

impl Segment {
    fn new(from_s: f64, to_s: f64) -> Self {
        Self {
            from_s,
            to_s,
            pitch_rad: None,
            elevation_rate_rad_per_s: None,
            elevation_rad: None,
            travel_rate_rad_per_s: None,
        }
    }
    fn pitch(from_s: f64, to_s: f64, rad: f64) -> Self {
        Self {
            pitch_rad: Some(rad),
            ..Self::new(from_s, to_s)
        }
    }
    fn elevation_rate(from_s: f64, to_s: f64, rad_per_s: f64) -> Self {
        Self {
            elevation_rate_rad_per_s: Some(rad_per_s),
            ..Self::new(from_s, to_s)
        }
    }
    fn travel_rate(from_s: f64, to_s: f64, rad_per_s: f64) -> Self {
        Self {
            travel_rate_rad_per_s: Some(rad_per_s),
            ..Self::new(from_s, to_s)
        }
    }
    fn contains(&self, t_s: f64) -> bool {
        t_s >= self.from_s && t_s < self.to_s
    }
}

/// A scenario: references as a function of time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (the built-in's, or the file's `name`).
    pub name: String,
    /// How long a run of it lasts by default, s.
    pub duration_s: f64,
    /// Start pose of the simulated rig; `None`: the config's `[sim] start`.
    #[serde(default)]
    pub start: Option<StartPose>,
    /// Elevation reference outside segments (default `level`).
    #[serde(default = "default_elevation")]
    pub elevation: DefaultElevation,
    /// The segments; where several are active, the last one listed that sets a reference wins.
    #[serde(default, rename = "segment")]
    pub segments: Vec<Segment>,
}

fn default_elevation() -> DefaultElevation {
    DefaultElevation::Level
}

/// The names of the built-in scenarios.
pub const BUILTIN: [&str; 3] = ["steps", "report", "hover"];

/// A scenario that could not be loaded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScenarioError {
    /// The name or file given.
    pub source: String,
    /// The key at fault (empty for the file as a whole).
    pub key: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.source, self.message)
        } else {
            write!(f, "{}: key `{}`: {}", self.source, self.key, self.message)
        }
    }
}

impl std::error::Error for ScenarioError {}

impl Scenario {
    /// The step test: pitch +0.3 rad on [5, 10) s, -0.3 on [10, 15); elevation rate +0.1 rad/s
    /// on [18, 21), -0.1 on [23, 26); zero elsewhere. Starts at the equilibrium.
    pub fn steps() -> Self {
        Self {
            name: "steps".into(),
            duration_s: 30.0,
            start: Some(StartPose::Hover),
            elevation: DefaultElevation::Rate,
            segments: vec![
                Segment::pitch(5.0, 10.0, 0.3),
                Segment::pitch(10.0, 15.0, -0.3),
                Segment::elevation_rate(18.0, 21.0, 0.1),
                Segment::elevation_rate(23.0, 26.0, -0.1),
            ],
        }
    }

    /// Like the report's Figure 11: lift off the table and level out (elevation target 0 rad),
    /// pitch steps both ways, then elevation-rate steps up and down, then level out again.
    /// Also a travel-rate step for `pd-travel`.
    pub fn report() -> Self {
        Self {
            name: "report".into(),
            duration_s: 45.0,
            start: None,
            elevation: DefaultElevation::Level,
            segments: vec![
                Segment::pitch(12.0, 16.0, 0.3),
                Segment::pitch(16.0, 20.0, -0.3),
                Segment::travel_rate(12.0, 20.0, 0.3),
                Segment::elevation_rate(24.0, 27.0, 0.1),
                Segment::elevation_rate(29.0, 32.0, -0.1),
            ],
        }
    }

    /// Lift off (from wherever `[sim] start` says) and hold the arm level.
    pub fn hover() -> Self {
        Self {
            name: "hover".into(),
            duration_s: 30.0,
            start: None,
            elevation: DefaultElevation::Level,
            segments: Vec::new(),
        }
    }

    /// A built-in scenario by name, or a scenario file.
    ///
    /// # Errors
    /// Neither a built-in name nor a readable, valid scenario file.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        match name_or_path {
            "steps" => return Ok(Self::steps()),
            "report" => return Ok(Self::report()),
            "hover" => return Ok(Self::hover()),
            _ => {}
        }
        let path = Path::new(name_or_path);
        let error = |key: &str, message: String| ScenarioError {
            source: name_or_path.to_owned(),
            key: key.to_owned(),
            message,
        };
        if !path.exists() {
            return Err(error(
                "",
                format!(
                    "no such scenario: built in are {}, or give a scenario file",
                    BUILTIN.join(", ")
                ),
            ));
        }
        let text =
            std::fs::read_to_string(path).map_err(|e| error("", format!("cannot read: {e}")))?;
        Self::parse(&text, name_or_path)
    }

    /// Parses a scenario file's text; `source` names it in messages.
    ///
    /// # Errors
    /// Not TOML, unknown keys, or segments that do not make sense.
    pub fn parse(text: &str, source: &str) -> Result<Self, ScenarioError> {
        let error = |key: String, message: String| ScenarioError {
            source: source.to_owned(),
            key,
            message,
        };
        let table: toml::Table = toml::from_str(text)
            .map_err(|e| error(String::new(), format!("not valid TOML: {}", e.message())))?;
        let scenario: Scenario = serde_path_to_error::deserialize(table).map_err(|e| {
            let key = e.path().to_string();
            let message = e.into_inner().to_string();
            error(
                if key == "." { String::new() } else { key },
                message.lines().next().unwrap_or("").to_owned(),
            )
        })?;
        scenario
            .check()
            .map_err(|(key, message)| error(key, message))?;
        Ok(scenario)
    }

    fn check(&self) -> Result<(), (String, String)> {
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return Err((
                "duration_s".into(),
                format!(
                    "must be a positive number of seconds, got {}",
                    self.duration_s
                ),
            ));
        }
        for (i, s) in self.segments.iter().enumerate() {
            let key = format!("segment[{i}]");
            if !(s.from_s.is_finite() && s.to_s.is_finite() && s.from_s >= 0.0 && s.to_s > s.from_s)
            {
                return Err((
                    key,
                    format!("needs 0 <= from_s < to_s, got [{}, {})", s.from_s, s.to_s),
                ));
            }
            if s.elevation_rate_rad_per_s.is_some() && s.elevation_rad.is_some() {
                return Err((
                    key,
                    "set elevation_rate_rad_per_s or elevation_rad, not both".into(),
                ));
            }
            for (name, v, limit) in [
                ("pitch_rad", s.pitch_rad, 0.6),
                ("elevation_rate_rad_per_s", s.elevation_rate_rad_per_s, 1.0),
                ("elevation_rad", s.elevation_rad, 0.6),
                ("travel_rate_rad_per_s", s.travel_rate_rad_per_s, 3.0),
            ] {
                if let Some(v) = v
                    && !(v.is_finite() && v.abs() <= limit)
                {
                    return Err((
                        format!("{key}.{name}"),
                        format!("must be within +-{limit}, got {v}"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The references outside every segment.
    fn default_references(&self) -> References {
        References {
            elevation: match self.elevation {
                DefaultElevation::Level => ElevationRef::Angle(0.0),
                DefaultElevation::Rate => ElevationRef::Rate(0.0),
            },
            ..References::default()
        }
    }

    /// The references at time `t_s` (pure: the same time gives the same references).
    /// [`ScenarioCursor`] gives the same, faster, for times that mostly go forward.
    pub fn references_at(&self, t_s: f64) -> References {
        let mut r = self.default_references();
        for s in self.segments.iter().filter(|s| s.contains(t_s)) {
            if let Some(p) = s.pitch_rad {
                r.pitch_rad = p;
            }
            if let Some(rate) = s.elevation_rate_rad_per_s {
                r.elevation = ElevationRef::Rate(rate);
            }
            if let Some(angle) = s.elevation_rad {
                r.elevation = ElevationRef::Angle(angle);
            }
            if let Some(rate) = s.travel_rate_rad_per_s {
                r.travel_rate_rad_per_s = rate;
            }
        }
        r
    }
}

/// A scenario's references as a table of the intervals between its segments' ends, with a
/// cursor at the interval of the latest lookup: [`Scenario::references_at`], bit for bit, in
/// a few comparisons per lookup while time goes forward (a jump, or time going back, looks
/// the interval up again). Built once (it allocates); lookups allocate nothing.
///
/// Between two neighbouring ends (every segment's `from_s` and `to_s`, sorted) the set of
/// segments that contain a time does not change, so neither do the references: the table
/// holds them as [`Scenario::references_at`] gives them at the interval's start.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioCursor {
    /// The segments' ends, ascending, each once (empty without segments).
    bounds: Box<[f64]>,
    /// `refs[k]`: the references on `[bounds[k - 1], bounds[k])` (`refs[0]` before the
    /// first end, the last after the last end: the defaults).
    refs: Box<[References]>,
    /// The interval of the latest lookup.
    cursor: usize,
    /// That interval's ends, `[lo, hi)`: `bounds[cursor - 1]` (-inf before the first end) and
    /// `bounds[cursor]` (+inf after the last): one test on the way, no indexing. (A time the
    /// index tests would keep but these do not, NaN or +inf, seeks the same interval again.)
    lo: f64,
    hi: f64,
    /// `refs[cursor]`.
    current: References,
    /// A segment's end is not a number: no table, every lookup asks the scenario.
    fallback: Option<Scenario>,
}

impl ScenarioCursor {
    /// The table of `scenario`, its cursor before the first segment.
    pub fn new(scenario: &Scenario) -> Self {
        let defaults = scenario.default_references();
        if scenario
            .segments
            .iter()
            .any(|s| s.from_s.is_nan() || s.to_s.is_nan())
        {
            return Self {
                bounds: Box::new([]),
                refs: Box::new([defaults]),
                cursor: 0,
                lo: f64::NEG_INFINITY,
                hi: f64::INFINITY,
                current: defaults,
                fallback: Some(scenario.clone()),
            };
        }
        let mut bounds: Vec<f64> = scenario
            .segments
            .iter()
            .flat_map(|s| [s.from_s, s.to_s])
            .collect();
        bounds.sort_by(f64::total_cmp);
        // -0 and +0 are the same end (the comparisons of `contains` do not tell them apart).
        bounds.dedup_by(|a, b| a == b);
        let refs: Vec<References> = std::iter::once(defaults)
            .chain(bounds.iter().map(|&b| scenario.references_at(b)))
            .collect();
        let mut cursor = Self {
            bounds: bounds.into_boxed_slice(),
            refs: refs.into_boxed_slice(),
            cursor: 0,
            lo: f64::NEG_INFINITY,
            hi: f64::INFINITY,
            current: defaults,
            fallback: None,
        };
        cursor.go_to(0);
        cursor
    }

    /// The references at time `t_s`: [`Scenario::references_at`] of the scenario the cursor
    /// was built from.
    #[inline]
    pub fn references_at(&mut self, t_s: f64) -> References {
        if !(self.lo <= t_s && t_s < self.hi) {
            self.seek(t_s);
        }
        match &self.fallback {
            None => self.current,
            Some(scenario) => scenario.references_at(t_s),
        }
    }

    /// Moves the cursor to the interval of `t_s` (NaN: before the first end, where no
    /// segment contains it either).
    #[inline(never)]
    fn seek(&mut self, t_s: f64) {
        let k = if t_s.is_nan() {
            0
        } else {
            self.bounds.partition_point(|&b| b <= t_s)
        };
        self.go_to(k);
    }

    /// Puts the cursor on interval `k`: its ends and references.
    fn go_to(&mut self, k: usize) {
        self.cursor = k;
        self.lo = if k == 0 {
            f64::NEG_INFINITY
        } else {
            self.bounds[k - 1]
        };
        self.hi = self.bounds.get(k).copied().unwrap_or(f64::INFINITY);
        self.current = self.refs[k];
    }
}
