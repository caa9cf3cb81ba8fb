//! Every gain a configuration asks for, computed once, before the loop starts.
//!
//! This is where the configuration meets the design toolbox: the plant of `[plant]`, the LQR of
//! `[lqr]`, the LQR with integral action of `[lqr_i]`, the observer of `[observer]`, the PD and
//! travel-rate gains. A design that cannot be made is reported as a [`ConfigError`] naming the
//! key to change (an unobservable `observer.measured`, a pole in `observer.poles` that cannot be
//! placed, weights in `lqr.q` that give no stabilising solution).

#![deny(unsafe_code)]

use heli_config::{Angle, Config, ConfigError, ConfigErrors, Disturbance, PoleSpec};
use heli_design::{Complex, DesignError, Pole};
use heli_model::{LinearModel, Plant, idx};
use nalgebra::{DMatrix, SMatrix};

/// The 3-state LQR on `[p, p_dot, e_dot]` with its feed-forward.
#[derive(Debug, Clone, PartialEq)]
pub struct LqrGains {
    /// `u = P r - K x`, 2x3.
    pub k: SMatrix<f64, 2, 3>,
    /// Feed-forward `P = inv(C inv(B K - A) B)`, 2x2, for `r = [p_c, e_dot_c]`.
    pub p: SMatrix<f64, 2, 2>,
    /// Closed-loop poles `eig(A - B K)`, rad/s.
    pub poles: Vec<Complex<f64>>,
    /// Rank of the controllability matrix of `(A, B)`.
    pub ctrb_rank: usize,
}

/// The 5-state LQR with integral action on `[p, p_dot, e_dot, gamma, zeta]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LqrIGains {
    /// `u = P r - K x`, 2x5.
    pub k: SMatrix<f64, 2, 5>,
    /// Feed-forward from the design's own state part `K_x` (first three columns):
    /// `P = inv(C inv(B K_x - A) B)`, so references are met before the integrators act.
    pub p: SMatrix<f64, 2, 2>,
    /// Closed-loop poles of the augmented system, rad/s.
    pub poles: Vec<Complex<f64>>,
    /// Rank of the controllability matrix of the augmented `(A, B)`.
    pub ctrb_rank: usize,
}

/// The continuous-time Luenberger observer on the 6-state model, augmented with the bias
/// states of `[observer] disturbances` (none: the report's 6 states).
#[derive(Debug, Clone, PartialEq)]
pub struct ObserverGains {
    /// The measured angles, in the order of `y`.
    pub measured: Vec<Angle>,
    /// The bias states after the six, in this order.
    pub disturbances: Vec<Disturbance>,
    /// `y = C x`, m x n (n = 6 + the biases).
    pub c: DMatrix<f64>,
    /// Gain, n x m.
    pub l: DMatrix<f64>,
    /// Achieved `eig(A - L C)` of the augmented pair, rad/s.
    pub poles: Vec<Complex<f64>>,
    /// Rank of the observability matrix of the augmented `(A, C)` (n: observable).
    pub obsv_rank: usize,
}

/// The PD pitch controller `V_d = k_pp (p_c - p) - k_pd p_dot` on `p_ddot = K1 V_d`.
#[derive(Debug, Clone, PartialEq)]
pub struct PitchPdGains {
    /// V/rad.
    pub k_pp: f64,
    /// V s/rad.
    pub k_pd: f64,
    /// Roots of `s^2 + K1 k_pd s + K1 k_pp`, rad/s.
    pub poles: [Complex<f64>; 2],
}

/// The travel-rate P controller `p_c = k_rp (lambda_dot_c - lambda_dot)`.
#[derive(Debug, Clone, PartialEq)]
pub struct TravelGains {
    /// rad per rad/s.
    pub k_rp: f64,
    /// Pole of `lambda_dot / lambda_dot_c = rho / (s + rho)`, `rho = K3 k_rp`, rad/s.
    pub pole: Complex<f64>,
}

/// Everything designed from one configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Gains {
    /// The plant of `[plant]`.
    pub plant: Plant,
    /// Its linearisation about the equilibrium.
    pub linear: LinearModel,
    /// `[lqr]`.
    pub lqr: LqrGains,
    /// `[lqr_i]`.
    pub lqr_i: LqrIGains,
    /// `[observer]`.
    pub observer: ObserverGains,
    /// `[pd]`.
    pub pd: PitchPdGains,
    /// `[travel]`.
    pub travel: TravelGains,
}

/// Designs every gain of a configuration.
///
/// # Errors
/// Each design that cannot be made, as a [`ConfigError`] naming the key to change.
pub fn design(config: &Config) -> Result<Gains, ConfigErrors> {
    let plant = config.plant().map_err(|e| ConfigErrors(vec![e]))?;
    let linear = plant.linearize();
    let mut problems = Vec::new();
    let lqr = lqr(config, &plant).map_err(|e| problems.push(e)).ok();
    let lqr_i = lqr_i(config, &plant).map_err(|e| problems.push(e)).ok();
    let observer = observer(config, &linear).map_err(|e| problems.push(e)).ok();
    let pd = pd(config, &plant);
    let travel = travel(config, &plant);
    match (lqr, lqr_i, observer) {
        (Some(lqr), Some(lqr_i), Some(observer)) if problems.is_empty() => Ok(Gains {
            plant,
            linear,
            lqr,
            lqr_i,
            observer,
            pd,
            travel,
        }),
        _ => Err(ConfigErrors(problems)),
    }
}

/// A fixed-size matrix as a heap matrix for the design toolbox.
pub fn to_dynamic<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_column_slice(R, C, m.as_slice())
}

/// A heap matrix from the design toolbox as a fixed-size one.
///
/// # Panics
/// When the shape is not `R x C`: the toolbox returns the shapes its inputs imply, so a
/// mismatch is a bug in this crate, not a user error.
fn to_fixed<const R: usize, const C: usize>(m: &DMatrix<f64>) -> SMatrix<f64, R, C> {
    assert_eq!(m.shape(), (R, C), "design returned an unexpected shape");
    SMatrix::<f64, R, C>::from_column_slice(m.as_slice())
}

fn diagonal(weights: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(weights))
}

fn lqr(config: &Config, plant: &Plant) -> Result<LqrGains, ConfigError> {
    let m = plant.controller_model();
    let (a, b, c) = (to_dynamic(&m.a), to_dynamic(&m.b), to_dynamic(&m.c));
    let section = &config.file.lqr;
    let fail = |e: DesignError| config.error("lqr.q", format!("cannot design the LQR: {e}"));
    let ctrb_rank = heli_design::controllability_rank(&a, &b).map_err(fail)?;
    let design =
        heli_design::lqr(&a, &b, &diagonal(&section.q), &diagonal(&section.r)).map_err(fail)?;
    let p = heli_design::feedforward(&a, &b, &c, &design.k).map_err(fail)?;
    Ok(LqrGains {
        k: to_fixed(&design.k),
        p: to_fixed(&p),
        poles: design.poles,
        ctrb_rank,
    })
}

fn lqr_i(config: &Config, plant: &Plant) -> Result<LqrIGains, ConfigError> {
    let m = plant.integral_model();
    let (a, b) = (to_dynamic(&m.a), to_dynamic(&m.b));
    let section = &config.file.lqr_i;
    let fail = |e: DesignError| {
        config.error(
            "lqr_i.q",
            format!("cannot design the LQR with integral action: {e}"),
        )
    };
    let ctrb_rank = heli_design::controllability_rank(&a, &b).map_err(fail)?;
    let design =
        heli_design::lqr(&a, &b, &diagonal(&section.q), &diagonal(&section.r)).map_err(fail)?;
    let k: SMatrix<f64, 2, 5> = to_fixed(&design.k);
    let k_x: SMatrix<f64, 2, 3> = k.fixed_view::<2, 3>(0, 0).into_owned();
    let m3 = plant.controller_model();
    let p = heli_design::feedforward(
        &to_dynamic(&m3.a),
        &to_dynamic(&m3.b),
        &to_dynamic(&m3.c),
        &to_dynamic(&k_x),
    )
    .map_err(fail)?;
    Ok(LqrIGains {
        k,
        p: to_fixed(&p),
        poles: design.poles,
        ctrb_rank,
    })
}

/// The design toolbox's form of configured poles.
pub fn poles_of(specs: &[PoleSpec]) -> Vec<Pole> {
    specs
        .iter()
        .map(|s| match *s {
            PoleSpec::Real(re) => Pole::Real(re),
            PoleSpec::Pair([re, im]) => Pole::Pair { re, im },
        })
        .collect()
}

/// `y = C x` for the measured angles, m x 6.
pub fn output_matrix(measured: &[Angle]) -> DMatrix<f64> {
    let mut c = DMatrix::zeros(measured.len(), 6);
    for (row, angle) in measured.iter().enumerate() {
        c[(row, angle.state_index())] = 1.0;
    }
    c
}

/// How each bias of `disturbances` enters the state derivative (continuous) or one period's
/// step (discrete, `Some(T)`): an input bias through `B`'s (or `Bd`'s) column, the travel
/// acceleration's through `e_lambda_dot` (or its zero-order hold `[T^2/2, T]`), 6 x nd.
pub fn disturbance_columns(
    b: &DMatrix<f64>,
    disturbances: &[Disturbance],
    discrete_t: Option<f64>,
) -> DMatrix<f64> {
    let mut g = DMatrix::zeros(6, disturbances.len());
    for (j, d) in disturbances.iter().enumerate() {
        match d {
            Disturbance::VS => g.set_column(j, &b.column(0)),
            Disturbance::VD => g.set_column(j, &b.column(1)),
            Disturbance::Travel => match discrete_t {
                Some(t) => {
                    g[(idx::LAMBDA, j)] = 0.5 * t * t;
                    g[(idx::LAMBDA_DOT, j)] = t;
                }
                None => g[(idx::LAMBDA_DOT, j)] = 1.0,
            },
        }
    }
    g
}

/// `[[A, G], [0, D]]`: the model with constant biases `G` appended (`D` = 0 continuous,
/// identity discrete), and `[C, 0]`.
fn augment(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    c: &DMatrix<f64>,
    discrete: bool,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, nd) = (a.nrows(), g.ncols());
    let mut a_aug = DMatrix::zeros(n + nd, n + nd);
    a_aug.view_mut((0, 0), (n, n)).copy_from(a);
    a_aug.view_mut((0, n), (n, nd)).copy_from(g);
    if discrete {
        for i in 0..nd {
            a_aug[(n + i, n + i)] = 1.0;
        }
    }
    let mut c_aug = DMatrix::zeros(c.nrows(), n + nd);
    c_aug.view_mut((0, 0), (c.nrows(), n)).copy_from(c);
    (a_aug, c_aug)
}

fn disturbance_names(disturbances: &[Disturbance]) -> String {
    disturbances
        .iter()
        .map(|d| format!("\"{}\"", d.name()))
        .collect::<Vec<_>>()
        .join(", ")
}

fn observer(config: &Config, linear: &LinearModel) -> Result<ObserverGains, ConfigError> {
    let section = &config.file.observer;
    let a6 = to_dynamic(&linear.a);
    let c6 = output_matrix(&section.measured);
    let names: Vec<_> = section.measured.iter().map(|a| a.name()).collect();
    let obsv_rank6 = heli_design::observability_rank(&a6, &c6)
        .map_err(|e| config.error("observer.measured", e.to_string()))?;
    if obsv_rank6 < 6 {
        return Err(config.error(
            "observer.measured",
            format!(
                "y = [{}] is not observable (observability rank {obsv_rank6} of 6){}",
                names.join(", "),
                if section.measured.contains(&Angle::Lambda) {
                    ""
                } else {
                    ": travel is not seen; measure \"lambda\""
                }
            ),
        ));
    }
    let g = disturbance_columns(&to_dynamic(&linear.b), &section.disturbances, None);
    let (a, c) = augment(&a6, &g, &c6, false);
    let n = a.nrows();
    let obsv_rank = heli_design::observability_rank(&a, &c)
        .map_err(|e| config.error("observer.disturbances", e.to_string()))?;
    if obsv_rank < n {
        return Err(config.error(
            "observer.disturbances",
            format!(
                "the biases [{}] cannot be told apart from the state with y = [{}] (observability rank {obsv_rank} of {n})",
                disturbance_names(&section.disturbances),
                names.join(", ")
            ),
        ));
    }
    let l =
        heli_design::place_observer(&a, &c, &poles_of(&section.poles)).map_err(|e| match e {
            DesignError::NotObservable { rank, n } => config.error(
                "observer.measured",
                format!(
                    "y = [{}] is not observable (rank {rank} of {n})",
                    names.join(", ")
                ),
            ),
            other => config.error(
                "observer.poles",
                format!("cannot place the observer poles: {other}"),
            ),
        })?;
    let poles = heli_design::eigenvalues(&(&a - &l * &c)).map_err(|e| {
        config.error(
            "observer.poles",
            format!("cannot check the placed poles: {e}"),
        )
    })?;
    Ok(ObserverGains {
        measured: section.measured.clone(),
        disturbances: section.disturbances.clone(),
        c,
        l,
        poles,
        obsv_rank,
    })
}

/// Roots of `s^2 + a1 s + a0`, real ones first in ascending order, pairs with `im >= 0` first.
fn quadratic_roots(a1: f64, a0: f64) -> [Complex<f64>; 2] {
    let disc = a1 * a1 - 4.0 * a0;
    if disc >= 0.0 {
        let s = disc.sqrt();
        [
            Complex::new((-a1 - s) / 2.0, 0.0),
            Complex::new((-a1 + s) / 2.0, 0.0),
        ]
    } else {
        let w = (-disc).sqrt() / 2.0;
        [Complex::new(-a1 / 2.0, w), Complex::new(-a1 / 2.0, -w)]
    }
}

fn pd(config: &Config, plant: &Plant) -> PitchPdGains {
    let k1 = plant.derived().k1;
    // The report's tuned choice unless the config sets them.
    let lab = heli_control::PdGains::lab(k1);
    let k_pp = config.file.pd.k_pp.unwrap_or(lab.k_pp);
    let k_pd = config.file.pd.k_pd.unwrap_or(lab.k_pd);
    PitchPdGains {
        k_pp,
        k_pd,
        poles: quadratic_roots(k1 * k_pd, k1 * k_pp),
    }
}

fn travel(config: &Config, plant: &Plant) -> TravelGains {
    let k_rp = config.file.travel.k_rp;
    TravelGains {
        k_rp,
        pole: Complex::new(-plant.derived().k3 * k_rp, 0.0),
    }
}

/// A discrete estimator for the loop: the model discretised (zero-order hold) at the loop
/// period and a measurement-update gain, used as `x_bar = Ad x_hat + Bd u`,
/// `x_hat = x_bar + L (y - C x_bar)`.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteEstimatorGains {
    /// 6x6.
    pub ad: SMatrix<f64, 6, 6>,
    /// 6x2.
    pub bd: SMatrix<f64, 6, 2>,
    /// Gain with one column per angle `[p, e, lambda]`; unmeasured columns are zero.
    pub l: SMatrix<f64, 6, 3>,
    /// Which of `[p, e, lambda]` are measured.
    pub measured: [bool; 3],
    /// Which biases `[v_s, v_d, travel]` are estimated.
    pub disturbed: [bool; 3],
    /// How each bias moves the state in one period, columns `[v_s, v_d, travel]` (zero for a
    /// bias not estimated): `Bd`'s columns and the zero-order hold of a travel acceleration.
    pub gd: SMatrix<f64, 6, 3>,
    /// The bias states' gain, rows `[d_s, d_d, d_lambda]` (zero for a bias not estimated),
    /// columns as `l`'s.
    pub ld: SMatrix<f64, 3, 3>,
    /// Eigenvalues of the augmented error dynamics `(I - L C) Ad` (inside the unit circle),
    /// 6 + the biases.
    pub poles_z: Vec<Complex<f64>>,
}

/// The loop period of a configuration, s.
pub fn loop_period_s(config: &Config) -> f64 {
    1.0 / config.file.control_loop.rate_hz
}

fn discretise(config: &Config, gains: &Gains) -> Result<(DMatrix<f64>, DMatrix<f64>), ConfigError> {
    let d = heli_design::c2d_zoh(
        &to_dynamic(&gains.linear.a),
        &to_dynamic(&gains.linear.b),
        loop_period_s(config),
    )
    .map_err(|e| config.error("loop.rate_hz", format!("cannot discretise the model: {e}")))?;
    Ok((d.ad, d.bd))
}

/// Which of `[p, e, lambda]` `[observer] measured` lists.
pub fn measured_mask(config: &Config) -> [bool; 3] {
    mask(&config.file.observer.measured)
}

fn mask(measured: &[Angle]) -> [bool; 3] {
    let mut m = [false; 3];
    for a in measured {
        m[output_column(*a)] = true;
    }
    m
}

fn output_column(a: Angle) -> usize {
    match a {
        Angle::P => 0,
        Angle::E => 1,
        Angle::Lambda => 2,
    }
}

/// The discrete model augmented with the bias states of `[observer] disturbances`:
/// `(Ad_aug, C_aug)`.
fn augmented_discrete(
    config: &Config,
    ad: &DMatrix<f64>,
    bd: &DMatrix<f64>,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let section = &config.file.observer;
    let g = disturbance_columns(bd, &section.disturbances, Some(loop_period_s(config)));
    augment(ad, &g, &output_matrix(&section.measured), true)
}

/// The key to change when a discrete estimator cannot see its state: the bias states when
/// there are any (the six-state pair was checked observable with the continuous design), else
/// the measured set.
fn unobservable_key(config: &Config) -> &'static str {
    if config.file.observer.disturbances.is_empty() {
        "observer.measured"
    } else {
        "observer.disturbances"
    }
}

fn finish_estimator(
    config: &Config,
    key: &str,
    (ad, bd): (DMatrix<f64>, DMatrix<f64>),
    (ad_aug, c_aug): (&DMatrix<f64>, &DMatrix<f64>),
    l: &DMatrix<f64>,
) -> Result<DiscreteEstimatorGains, ConfigError> {
    let section = &config.file.observer;
    let measured = &section.measured;
    let mut l3 = SMatrix::<f64, 6, 3>::zeros();
    let mut ld = SMatrix::<f64, 3, 3>::zeros();
    let mut gd = SMatrix::<f64, 6, 3>::zeros();
    let mut disturbed = [false; 3];
    for (j, angle) in measured.iter().enumerate() {
        let col = output_column(*angle);
        for i in 0..6 {
            l3[(i, col)] = l[(i, j)];
        }
        for (k, d) in section.disturbances.iter().enumerate() {
            ld[(d.index(), col)] = l[(6 + k, j)];
        }
    }
    for (k, d) in section.disturbances.iter().enumerate() {
        disturbed[d.index()] = true;
        for i in 0..6 {
            gd[(i, d.index())] = ad_aug[(i, 6 + k)];
        }
    }
    let n = ad_aug.nrows();
    let error = (DMatrix::identity(n, n) - l * c_aug) * ad_aug;
    let poles_z = heli_design::eigenvalues(&error).map_err(|e| config.error(key, e.to_string()))?;
    if let Some(z) = poles_z.iter().find(|z| z.norm() >= 1.0) {
        return Err(config.error(
            key,
            format!(
                "the discrete estimator is unstable (pole |z| = {:.6})",
                z.norm()
            ),
        ));
    }
    Ok(DiscreteEstimatorGains {
        ad: to_fixed(&ad),
        bd: to_fixed(&bd),
        l: l3,
        measured: mask(measured),
        disturbed,
        gd,
        ld,
        poles_z,
    })
}

/// `[observer] poles` (s-plane) as the discrete observer's poles at the loop period:
/// `z = exp(s T)`.
pub fn discrete_observer_poles(config: &Config) -> Vec<Pole> {
    let t = loop_period_s(config);
    config
        .file
        .observer
        .poles
        .iter()
        .map(|s| match *s {
            PoleSpec::Real(re) => Pole::Real((re * t).exp()),
            PoleSpec::Pair([re, im]) => {
                let z = Complex::new(re * t, im * t).exp();
                Pole::Pair { re: z.re, im: z.im }
            }
        })
        .collect()
}

/// The Luenberger observer of `[observer]` at the loop period: each continuous pole `s` is
/// mapped to `z = exp(s T)` and placed on the current-estimator error dynamics
/// `(I - L C) Ad = Ad - L (C Ad)`.
///
/// # Errors
/// Unobservable measured set, or poles that cannot be placed, naming the key.
pub fn luenberger_discrete(
    config: &Config,
    gains: &Gains,
) -> Result<DiscreteEstimatorGains, ConfigError> {
    let (ad, bd) = discretise(config, gains)?;
    let poles = discrete_observer_poles(config);
    let (ad_aug, c_aug) = augmented_discrete(config, &ad, &bd);
    let l = place_observer_min_gain(&ad_aug, &(&c_aug * &ad_aug), &poles).map_err(|e| match e {
        DesignError::NotObservable { rank, n } => config.error(
            unobservable_key(config),
            format!("the measured set is not observable (rank {rank} of {n})"),
        ),
        other => config.error(
            "observer.poles",
            format!("cannot place the discrete observer poles: {other}"),
        ),
    })?;
    finish_estimator(config, "observer.poles", (ad, bd), (&ad_aug, &c_aug), &l)
}

/// The steady-state Kalman filter: `[kalman] q` per tick, `[kalman] r` for the measured
/// angles of `[observer] measured`, gain from the discrete Riccati equation.
///
/// # Errors
/// A Riccati equation without a stabilising solution, naming `kalman.q`.
pub fn kalman_discrete(
    config: &Config,
    gains: &Gains,
) -> Result<DiscreteEstimatorGains, ConfigError> {
    let (ad, bd) = discretise(config, gains)?;
    let section = &config.file.observer;
    let measured = &section.measured;
    let (ad_aug, c_aug) = augmented_discrete(config, &ad, &bd);
    let r: Vec<f64> = measured
        .iter()
        .map(|a| config.file.kalman.r[output_column(*a)])
        .collect();
    let mut q = config.file.kalman.q.to_vec();
    q.extend(
        section
            .disturbances
            .iter()
            .map(|d| config.file.kalman.q_disturbance[d.index()]),
    );
    let k = heli_design::kalman_gain_discrete(&ad_aug, &c_aug, &diagonal(&q), &diagonal(&r))
        .map_err(|e| match e {
            DesignError::NotDetectable | DesignError::NotObservable { .. } => config.error(
                unobservable_key(config),
                format!("the Kalman filter cannot see every state with these measurements: {e}"),
            ),
            other => config.error(
                "kalman.q",
                format!("cannot design the Kalman filter: {other}"),
            ),
        })?;
    finish_estimator(config, "kalman.q", (ad, bd), (&ad_aug, &c_aug), &k.l)
}

/// The steady-state Kalman filter with the IMU (`[imu] use_in_estimator`): the encoders-only
/// filter of [`kalman_discrete`], and a second gain for the ticks on which a new IMU sample
/// comes.
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanImuGains {
    /// The encoders-only filter, exactly as [`kalman_discrete`] designs it.
    pub encoders: DiscreteEstimatorGains,
    /// The gain for `y = [p, e, lambda, p_imu, e_imu, p_dot_imu, e_dot_imu]`, 6x7: encoder
    /// columns as in [`DiscreteEstimatorGains::l`] (unmeasured ones zero), then the IMU's.
    pub l_imu: SMatrix<f64, 6, 7>,
    /// Eigenvalues of the error dynamics `(I - L_imu C_imu) Ad` of an IMU tick (inside the
    /// unit circle).
    pub poles_z_imu: Vec<Complex<f64>>,
}

/// The Kalman filter with the IMU: the encoders-only gain of [`kalman_discrete`], and the
/// steady-state gain (discrete Riccati equation, `[kalman] q` per tick) for the encoders of
/// `[observer] measured` together with the IMU's `[p, e, p_dot, e_dot]`, whose noise variances
/// are `[imu] accel_angle_variance_rad2` (angles) and `[imu] gyro_rate_variance` (rates).
///
/// The second gain is the steady state of a filter that sees the IMU on every tick; the IMU
/// comes only every few ticks (`[imu] request_hz` against `[loop] rate_hz`), so on those
/// ticks it is weighted less than the time-varying optimum would: conservative, and the same
/// gain on every IMU tick whatever the spacing. (On the simulated rig, a one-shot update from
/// the encoders-only prior and the periodic Riccati solution for 100 Hz in 1 kHz were no
/// better: model mismatch, not sensor noise, dominates the rate error there.)
///
/// # Errors
/// As [`kalman_discrete`]; an IMU design that fails names `kalman.q`, an unstable one
/// `imu.accel_angle_variance_rad2`.
pub fn kalman_imu_discrete(config: &Config, gains: &Gains) -> Result<KalmanImuGains, ConfigError> {
    let encoders = kalman_discrete(config, gains)?;
    let ad = to_dynamic(&encoders.ad);
    let measured = &config.file.observer.measured;
    let imu = &config.file.imu;
    let m = measured.len();
    // The IMU rows: p, e (accelerometer), p_dot, e_dot (gyro).
    let imu_states = [idx::P, idx::E, idx::P_DOT, idx::E_DOT];
    let mut c = DMatrix::zeros(m + 4, 6);
    c.rows_mut(0, m).copy_from(&output_matrix(measured));
    for (i, &state) in imu_states.iter().enumerate() {
        c[(m + i, state)] = 1.0;
    }
    let mut r: Vec<f64> = measured
        .iter()
        .map(|a| config.file.kalman.r[output_column(*a)])
        .collect();
    r.extend([
        imu.accel_angle_variance_rad2,
        imu.accel_angle_variance_rad2,
        imu.gyro_rate_variance,
        imu.gyro_rate_variance,
    ]);
    let k =
        heli_design::kalman_gain_discrete(&ad, &c, &diagonal(&config.file.kalman.q), &diagonal(&r))
            .map_err(|e| {
                config.error(
                    "kalman.q",
                    format!("cannot design the Kalman filter with the IMU: {e}"),
                )
            })?;
    let mut l_imu = SMatrix::<f64, 6, 7>::zeros();
    for (j, angle) in measured.iter().enumerate() {
        l_imu.set_column(output_column(*angle), &k.l.column(j));
    }
    for i in 0..4 {
        l_imu.set_column(3 + i, &k.l.column(m + i));
    }
    let key = "imu.accel_angle_variance_rad2";
    let error = (DMatrix::identity(6, 6) - &k.l * &c) * &ad;
    let poles_z_imu =
        heli_design::eigenvalues(&error).map_err(|e| config.error(key, e.to_string()))?;
    if let Some(z) = poles_z_imu.iter().find(|z| z.norm() >= 1.0) {
        return Err(config.error(
            key,
            format!(
                "the discrete estimator with the IMU is unstable (pole |z| = {:.6})",
                z.norm()
            ),
        ));
    }
    Ok(KalmanImuGains {
        encoders,
        l_imu,
        poles_z_imu,
    })
}

/// Observer placement that depends as little as it can on the order the poles are listed in.
///
/// With several outputs the gain for a set of poles is not unique, and the eigenvector
/// assignment behind [`heli_design::place_observer`] settles on different gains for different
/// orderings of the same poles. On this plant, whose elevation and pitch-travel parts are
/// decoupled, some orderings give a decoupled gain and others a gain a thousand times larger
/// that couples them (and amplifies encoder noise by as much). So the requested order, the
/// poles sorted by speed both ways, and every rotation of those three are tried (18 orderings
/// for six poles; a complex pair moves as one), and the gain with the smallest Frobenius norm
/// is kept, the first tried among equal norms. (All 720 orderings would cost 40 times the
/// placements, at every start.)
///
/// The pair `(A, C)` is checked and prepared once for all orderings
/// ([`heli_design::ObserverPlacement`]), and an ordering already tried (the rotations of the
/// requested order are often those of a sorted one) is not placed again: the placement is a
/// function of the ordering, so the gain kept is the same.
///
/// # Errors
/// As [`heli_design::place_observer`], when no ordering can be placed.
pub fn place_observer_min_gain(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    poles: &[Pole],
) -> Result<DMatrix<f64>, DesignError> {
    let speed = |p: &Pole| match *p {
        Pole::Real(re) => re.abs(),
        Pole::Pair { re, im } => re.hypot(im),
    };
    let mut placement = heli_design::ObserverPlacement::new(a, c)?;
    let given: Vec<Pole> = poles.to_vec();
    let mut ascending = given.clone();
    ascending.sort_by(|x, y| speed(x).total_cmp(&speed(y)));
    let mut descending = ascending.clone();
    descending.reverse();
    let mut tried: Vec<Vec<Pole>> = Vec::new();
    let mut best: Option<(f64, DMatrix<f64>)> = None;
    let mut first_error = None;
    for base in [given, ascending, descending] {
        for shift in 0..base.len().max(1) {
            let mut candidate = base.clone();
            candidate.rotate_left(shift);
            if tried.iter().any(|t| same_ordering(t, &candidate)) {
                continue;
            }
            match placement.place(&candidate) {
                Ok(l) => {
                    let norm = l.norm();
                    if best.as_ref().is_none_or(|(b, _)| norm < *b) {
                        best = Some((norm, l));
                    }
                }
                Err(
                    e @ (DesignError::NotObservable { .. }
                    | DesignError::DimensionMismatch { .. }
                    | DesignError::NonFinite { .. }),
                ) => {
                    return Err(e);
                }
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
            tried.push(candidate);
        }
    }
    match (best, first_error) {
        (Some((_, l)), _) => Ok(l),
        (None, Some(e)) => Err(e),
        (None, None) => heli_design::place_observer(a, c, poles),
    }
}

/// The same poles in the same order, bit for bit (so that a placement of one is that of the
/// other).
fn same_ordering(x: &[Pole], y: &[Pole]) -> bool {
    let bits = |p: &Pole| match *p {
        Pole::Real(re) => (0, re.to_bits(), 0),
        Pole::Pair { re, im } => (1, re.to_bits(), im.to_bits()),
    };
    x.len() == y.len() && x.iter().zip(y).all(|(p, q)| bits(p) == bits(q))
}
