//! [`preflight`]: everything a command checks before anything moves, the same for every
//! command (`heli check-config`, `run`, `sim`, `bringup`, `emulate-rig`).

use heli_config::{Config, ConfigError, ControlMode};
use heli_engine::supervisor::{Supervisor, SupervisorSettings};
use heli_engine::{ControlLoop, SupervisedLoop};
use heli_gains::Gains;
use heli_scenario::Scenario;
use heli_telemetry::{FlightInfo, RunInfo};

use crate::{EXIT_CONFIG, Failure, settings};

/// The loop must be this much faster than the fastest pole it runs: `|s| T` at most this.
/// Discretised exactly the observer still works beyond it, but a pole within a few periods
/// of the loop amplifies every late wake-up and every quantisation step.
pub const MAX_POLE_TIMES_PERIOD: f64 = 0.5;

/// A configuration that passed every check, with what was built from it: the design, the
/// engine's control loop, the supervisor's settings and the scenario. Nothing has moved.
#[derive(Debug, Clone)]
pub struct Preflight {
    /// The configuration.
    pub config: Config,
    /// Every gain it asks for.
    pub gains: Gains,
    /// The references when no joystick flies (`--scenario`, else `[scenario] name`).
    pub scenario: Scenario,
    /// The engine's loop, built and ready for its first tick.
    pub control: ControlLoop,
    /// The supervisor's settings.
    pub supervisor: SupervisorSettings,
    /// The estimator's fastest pole, rad/s.
    pub fastest_estimator_pole_rad_per_s: f64,
}

/// Checks `config` completely, without touching any hardware: the designs (controllability,
/// observability, pole placement), the estimator and the controller against the loop rate,
/// the joystick mapping, `[scenario] name`, and the scenario `scenario` names (`--scenario`;
/// `None`: the config's).
///
/// # Errors
/// Exit 2, one line per problem, each naming the file and the key.
pub fn preflight(config: &Config, scenario: Option<&str>) -> Result<Preflight, Failure> {
    let loaded = Scenario::load(scenario.unwrap_or(&config.file.scenario.name));
    match (check(config), loaded) {
        (Ok(checked), Ok(scenario)) => Ok(checked.with_scenario(scenario)),
        (checked, loaded) => {
            let mut lines = checked.err().unwrap_or_default();
            // The config's own scenario is among the checks; `--scenario` is not.
            if let (Some(_), Err(e)) = (scenario, loaded) {
                lines.push(e.to_string());
            }
            Err(refusal(&lines))
        }
    }
}

/// [`preflight`] with a scenario given as a value (tests, tools).
///
/// # Errors
/// As [`preflight`].
pub fn preflight_with(config: &Config, scenario: Scenario) -> Result<Preflight, Failure> {
    check(config)
        .map(|checked| checked.with_scenario(scenario))
        .map_err(|lines| refusal(&lines))
}

fn refusal(lines: &[String]) -> Failure {
    Failure {
        message: lines.join("\n"),
        exit_code: EXIT_CONFIG,
    }
}

/// What [`check`] built, before the scenario is chosen.
struct Checked {
    config: Config,
    gains: Gains,
    control: ControlLoop,
    supervisor: SupervisorSettings,
    fastest: f64,
}

impl Checked {
    fn with_scenario(self, scenario: Scenario) -> Preflight {
        Preflight {
            config: self.config,
            gains: self.gains,
            scenario,
            control: self.control,
            supervisor: self.supervisor,
            fastest_estimator_pole_rad_per_s: self.fastest,
        }
    }
}

/// Every check, every problem collected (in the order a user fixes them: the designs, the
/// loop rate, the joystick, the scenario).
fn check(config: &Config) -> Result<Checked, Vec<String>> {
    let mut problems: Vec<ConfigError> = Vec::new();
    let gains = heli_gains::design(config)
        .map_err(|e| problems.extend(e.0))
        .ok();
    let period_s = settings::loop_period_s(config);
    let rate = config.file.control_loop.rate_hz;
    let mut built = None;
    if let Some(gains) = &gains {
        match settings::control_loop(config, gains) {
            Ok((control, fastest)) => {
                if fastest * period_s > MAX_POLE_TIMES_PERIOD
                    && config.file.estimator.kind == heli_config::EstimatorKind::Luenberger
                {
                    problems.push(config.error(
                        "observer.poles",
                        format!(
                            "the fastest observer pole ({fastest:.0} rad/s) is too fast for the {rate} Hz loop: |s| T = {:.2}, at most {MAX_POLE_TIMES_PERIOD} (raise loop.rate_hz to at least {:.0} Hz or slow the pole)",
                            fastest * period_s,
                            fastest / MAX_POLE_TIMES_PERIOD
                        ),
                    ));
                }
                built = Some((control, fastest));
            }
            Err(e) => problems.push(e),
        }
        let controller_poles: Vec<f64> = match config.file.control.mode {
            ControlMode::Lqr => gains.lqr.poles.iter().map(|p| p.norm()).collect(),
            ControlMode::LqrI => gains.lqr_i.poles.iter().map(|p| p.norm()).collect(),
            ControlMode::Pd | ControlMode::PdTravel => {
                gains.pd.poles.iter().map(|p| p.norm()).collect()
            }
            ControlMode::Feedforward => Vec::new(),
        };
        let fastest = controller_poles.iter().copied().fold(0.0, f64::max);
        if fastest * period_s > MAX_POLE_TIMES_PERIOD {
            problems.push(config.error(
                "loop.rate_hz",
                format!("the controller's fastest closed-loop pole ({fastest:.0} rad/s) is too fast for the {rate} Hz loop"),
            ));
        }
    }
    if let Some(gains) = &gains {
        let v_s_star = gains.plant.derived().v_s_star;
        let most = 2.0 * config.file.control.motor_max_v;
        if most <= v_s_star {
            problems.push(config.error(
                "control.motor_max_v",
                format!(
                    "the motors cannot lift the arm: both at {} V give {most} V, the rig needs V_s_star = {v_s_star:.2} V to hover",
                    config.file.control.motor_max_v
                ),
            ));
        }
    }
    if let Err(e) = settings::joystick_mapping(config) {
        problems.push(e);
    }
    if let Err(e) = Scenario::load(&config.file.scenario.name) {
        problems.push(config.error("scenario.name", e.to_string()));
    }
    match (gains, built) {
        (Some(gains), Some((control, fastest))) if problems.is_empty() => Ok(Checked {
            supervisor: settings::supervisor_settings(config, &gains),
            config: config.clone(),
            gains,
            control,
            fastest,
        }),
        _ => Err(problems.iter().map(ToString::to_string).collect()),
    }
}

impl Preflight {
    /// The flight: the engine's control loop under a new supervisor with the scenario's and
    /// the joystick's references. `in_flight`: the rig starts in the air (a simulated rig at
    /// the equilibrium), so the supervisor starts flying; else it starts disarmed. A bounded
    /// run (`duration_s`) lands so that it is on the table when the time is up.
    pub fn flight(&self, duration_s: Option<f64>, in_flight: bool) -> SupervisedLoop {
        let supervisor = if in_flight {
            Supervisor::in_flight(self.supervisor)
        } else {
            Supervisor::new(self.supervisor)
        };
        SupervisedLoop::new(
            self.control.clone(),
            supervisor,
            settings::references(&self.config, &self.scenario),
            duration_s,
        )
    }

    /// The estimator's one name (`derivative`, `luenberger`, `kalman`, `kalman-imu`).
    pub fn estimator_name(&self) -> &'static str {
        self.control.estimator().name()
    }

    /// The controller's name (`lqr-i`, ...).
    pub fn mode_name(&self) -> &'static str {
        self.control.controller().mode().name()
    }

    /// The header facts of a log this program writes of this flight (`source`: `"sim"`,
    /// `"run"` or `"replay"`), with what [`Preflight::flight`] is given (`duration_s`,
    /// `in_flight`), so that `heli replay` can build the same flight.
    pub fn run_info(
        &self,
        source: &'static str,
        duration_s: Option<f64>,
        in_flight: bool,
    ) -> RunInfo {
        RunInfo {
            source,
            program: format!("heli {}", env!("CARGO_PKG_VERSION")),
            loop_rate_hz: self.config.file.control_loop.rate_hz,
            estimator: Some(self.estimator_name().to_owned()),
            realtime: None,
            flight: Some(FlightInfo {
                scenario_name: self.scenario.name.clone(),
                // A scenario always serialises (strings, numbers, options, a list).
                scenario_toml: toml::to_string(&self.scenario).unwrap_or_default(),
                duration_s,
                in_flight,
            }),
        }
    }
}
