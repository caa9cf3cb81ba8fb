//! The observer gains of the shipped configurations, pinned to the values the implementation
//! before the speed-up of the observer placement gave (commit 2121ba8, `heli_design` placing
//! every ordering from scratch in complex arithmetic; printed with `{:?}`, which round-trips).
//!
//! For these configurations the minimum-gain placement is a near tie: the two smallest
//! candidates have norms within 3e-11 relative but differ by more than 1 in an entry
//! (mirror images in the pitch-travel coupling), so a placement that rounded differently could
//! pick the other one. The tolerance below is far tighter than that difference.

use std::path::Path;

use heli_config::{Angle, Config, PoleSpec};
use heli_design::{Complex, Pole};
use nalgebra::DMatrix;

/// Each gain entry within `TOL · max|L|` of the fixture (entries near zero are rounding noise
/// of the decoupled structure, so the tolerance is relative to the gain, not to the entry).
const TOL: f64 = 1e-9;

/// The shipped configurations and their plant presets.
const SHIPPED: [(&str, &str); 6] = [
    ("heli-1-2.toml", "heli-1-2"),
    ("heli-3-10.toml", "heli-3-10"),
    ("heli-lab-q8.toml", "heli-3-10"),
    ("hil-emulated.toml", "heli-3-10"),
    ("report.toml", "heli-3-10"),
    ("sim.toml", "heli-3-10"),
];

/// The gains of a preset with the default observer (all three angles measured, the report's
/// poles, 1 kHz loop), 6x3, row by row.
struct Fixture {
    preset: &'static str,
    /// `[observer]` in continuous time (`heli_gains::design`, `heli_design::place_observer`).
    continuous: [f64; 18],
    /// The discrete Luenberger gain (`heli_gains::luenberger_discrete`, the minimum-gain
    /// placement).
    discrete: [f64; 18],
}

#[rustfmt::skip]
const FIXTURES: [Fixture; 2] = [
    Fixture {
        preset: "heli-1-2",
        continuous: [
            285.41573542967916, 7.672320810177558, -4.090034157609395,
            20328.506322184552, 1098.492503474251, -573.5774871064722,
            7.6586346713870395, 288.85421371550456, 2.8525764500769477,
            1096.4538638338477, 20819.61826563246, 398.27448688022173,
            -4.059847065464273, 2.8049384228927536, 280.7300508548378,
            -570.3953143719165, 391.4824154963627, 19651.871261321317,
        ],
        discrete: [
            0.24798574554593478, 8.07278547233917e-7, 1.3448989834713432e-6,
            17.503645901519377, 0.00011576478671926383, 0.0001995233455520662,
            1.3222256501470037e-6, 0.24854533338615692, -0.0037167865406940656,
            0.00019460136382215554, 17.708594607265752, -0.5692774955101165,
            2.1802567186646193e-6, -0.0037167875958178335, 0.2474073577096345,
            -0.0005170267243919113, -0.5692776498979227, 17.534297823367666,
        ],
    },
    Fixture {
        preset: "heli-3-10",
        continuous: [
            285.41573542967933, 7.672320810177558, -4.090034157609395,
            20328.50632218457, 1098.492503474251, -573.5774871064722,
            7.658634671387098, 288.85421371550456, 2.8525764500769477,
            1096.4538638338558, 20819.61826563246, 398.27448688022173,
            -4.059847065464267, 2.8049384228927536, 280.7300508548378,
            -570.0403313483248, 391.4824154963627, 19651.871261321317,
        ],
        discrete: [
            0.24798574567816134, 5.626287890401356e-10, 4.973642733219208e-7,
            17.503645915528054, 3.3540280325672114e-6, 7.588860270502096e-5,
            -6.9864121183139255e-9, 0.248374608025498, 0.0037389339809088835,
            2.1875792797221294e-6, 17.6824456417736, 0.5726696714001727,
            8.050773136342171e-7, 0.003738937556141091, 0.24757808294220895,
            -0.0004113542558616956, 0.5726702363853066, 17.560446770179936,
        ],
    },
];

fn load(name: &str) -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    let mut config = Config::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
    // The fixtures are of the six-state observer: a config with bias states (sim.toml) has it
    // as the first six of its poles.
    if !config.file.observer.disturbances.is_empty() {
        config.file.observer.disturbances.clear();
        config.file.observer.poles.truncate(6);
    }
    config
}

fn assert_gain(got: &[f64], want: &[f64; 18], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    let scale = want.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= TOL * scale,
            "{what}: L[{}, {}] = {g:?}, was {w:?}",
            i / 3,
            i % 3
        );
    }
}

/// Every requested eigenvalue has its own achieved one within `1e-9 |λ|`.
fn assert_poles(achieved: &[Complex<f64>], requested: &[Complex<f64>], what: &str) {
    assert_eq!(achieved.len(), requested.len(), "{what}");
    let mut used = vec![false; achieved.len()];
    for r in requested {
        let (j, d) = achieved
            .iter()
            .enumerate()
            .filter(|(j, _)| !used[*j])
            .map(|(j, z)| (j, (z - r).norm()))
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .unwrap();
        assert!(d <= 1e-9 * r.norm(), "{what}: {r} missed by {d:e}");
        used[j] = true;
    }
}

fn has_default_observer(config: &Config) -> bool {
    let o = &config.file.observer;
    let poles: Vec<PoleSpec> = [-150.0, -155.0, -130.0, -135.0, -140.0, -145.0]
        .into_iter()
        .map(PoleSpec::Real)
        .collect();
    o.measured == [Angle::P, Angle::E, Angle::Lambda]
        && o.poles == poles
        && config.file.control_loop.rate_hz == 1000.0
}

#[test]
fn shipped_observer_gains_are_those_of_the_previous_implementation() {
    for (name, preset) in SHIPPED {
        let config = load(name);
        assert_eq!(config.file.plant.preset, preset, "{name}");
        assert!(
            has_default_observer(&config),
            "{name}: the fixtures are for the default observer"
        );
        let fixture = FIXTURES.iter().find(|f| f.preset == preset).unwrap();
        let gains = heli_gains::design(&config).unwrap();

        let what = format!("{name}, continuous");
        assert_gain(
            gains.observer.l.transpose().as_slice(),
            &fixture.continuous,
            &what,
        );
        let requested: Vec<Complex<f64>> = config
            .file
            .observer
            .poles
            .iter()
            .map(|p| match *p {
                PoleSpec::Real(re) => Complex::new(re, 0.0),
                PoleSpec::Pair(_) => unreachable!("the default poles are real"),
            })
            .collect();
        assert_poles(&gains.observer.poles, &requested, &what);

        let what = format!("{name}, discrete");
        let d = heli_gains::luenberger_discrete(&config, &gains).unwrap();
        assert_gain(d.l.transpose().as_slice(), &fixture.discrete, &what);
        let t = heli_gains::loop_period_s(&config);
        let requested: Vec<Complex<f64>> = requested.iter().map(|s| (s * t).exp()).collect();
        assert_poles(&d.poles_z, &requested, &what);
    }
}

/// `(Ad, C Ad, poles)` of the discrete Luenberger design of `config`, as
/// `heli_gains::luenberger_discrete` makes them.
fn discrete_problem(config: &Config) -> (DMatrix<f64>, DMatrix<f64>, Vec<Pole>) {
    let gains = heli_gains::design(config).unwrap();
    let t = heli_gains::loop_period_s(config);
    let ad = heli_design::c2d_zoh(
        &heli_gains::to_dynamic(&gains.linear.a),
        &heli_gains::to_dynamic(&gains.linear.b),
        t,
    )
    .unwrap()
    .ad;
    let c = heli_gains::output_matrix(&config.file.observer.measured);
    let poles = heli_gains::discrete_observer_poles(config);
    let cad = c * &ad;
    (ad, cad, poles)
}

/// The minimum-gain placement (one prepared pair, repeated orderings skipped) keeps, bit for
/// bit, the first gain of the smallest norm among the 18 orderings placed one by one with
/// `place_observer`: on two shipped configurations, and on a reduced measured set and with a
/// complex pair (the general sweeps).
#[test]
fn min_gain_is_the_smallest_of_the_orderings_placed_one_by_one() {
    let mut cases: Vec<(String, Config)> = ["heli-1-2.toml", "sim.toml"]
        .into_iter()
        .map(|name| (name.to_owned(), load(name)))
        .collect();
    let mut reduced = load("sim.toml");
    reduced.file.observer.measured = vec![Angle::E, Angle::Lambda];
    reduced.file.observer.poles = [-8.0, -9.0, -10.0, -11.0, -30.0, -35.0]
        .into_iter()
        .map(PoleSpec::Real)
        .collect();
    cases.push(("e, lambda".to_owned(), reduced));
    let mut pair = load("sim.toml");
    pair.file.observer.poles = vec![
        PoleSpec::Pair([-150.0, 20.0]),
        PoleSpec::Real(-130.0),
        PoleSpec::Real(-135.0),
        PoleSpec::Real(-140.0),
        PoleSpec::Real(-145.0),
    ];
    cases.push(("a complex pair".to_owned(), pair));

    for (name, config) in &cases {
        let (ad, cad, poles) = discrete_problem(config);
        let speed = |p: &Pole| match *p {
            Pole::Real(re) => re.abs(),
            Pole::Pair { re, im } => re.hypot(im),
        };
        let mut ascending = poles.clone();
        ascending.sort_by(|x, y| speed(x).total_cmp(&speed(y)));
        let mut descending = ascending.clone();
        descending.reverse();
        let mut best: Option<DMatrix<f64>> = None;
        for base in [poles.clone(), ascending, descending] {
            for shift in 0..base.len() {
                let mut ordering = base.clone();
                ordering.rotate_left(shift);
                let l = heli_design::place_observer(&ad, &cad, &ordering)
                    .unwrap_or_else(|e| panic!("{name}: {e}"));
                if best.as_ref().is_none_or(|b| l.norm() < b.norm()) {
                    best = Some(l);
                }
            }
        }
        let got = heli_gains::place_observer_min_gain(&ad, &cad, &poles).unwrap();
        assert_eq!(got, best.unwrap(), "{name}");
    }
}
