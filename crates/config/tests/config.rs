//! Parsing, defaults and the messages a user sees for a bad file.

use heli_config::{Angle, Config, PoleSpec};

fn errors(text: &str) -> Vec<String> {
    match Config::parse(text, "rig.toml") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.0.iter().map(ToString::to_string).collect(),
    }
}

#[test]
fn an_empty_file_is_the_report_tuning() {
    let c = Config::parse("", "empty.toml").unwrap();
    assert_eq!(
        c,
        Config {
            source: "empty.toml".into(),
            ..Config::builtin()
        }
    );
    assert_eq!(c.file.lqr.q, [10.0, 1.0, 1000.0]);
    assert_eq!(c.file.lqr_i.r, [0.5, 0.1]);
    assert_eq!(
        c.file.observer.measured,
        vec![Angle::P, Angle::E, Angle::Lambda]
    );
    assert!((c.plant().unwrap().derived().v_s_star - 7.3).abs() < 1e-12);
}

#[test]
fn a_few_keys_override_the_defaults() {
    let c = Config::parse(
        "[plant]\npreset = \"heli-1-2\"\nv_s_star = 8.0\n[observer]\nmeasured = [\"e\", \"lambda\"]\npoles = [-10, [-2, 1], -3, -4, -5]\n",
        "x.toml",
    )
    .unwrap();
    assert_eq!(c.file.plant.preset, "heli-1-2");
    assert!((c.plant().unwrap().derived().v_s_star - 8.0).abs() < 1e-12);
    assert_eq!(c.plant().unwrap().params().m_p, 0.65);
    assert_eq!(c.file.observer.poles[1], PoleSpec::Pair([-2.0, 1.0]));
    assert_eq!(
        c.file.lqr.r,
        [1.0, 0.1],
        "untouched sections keep their defaults"
    );
}

#[test]
fn k_f_replaces_the_default_hover_voltage() {
    let c = Config::parse("[plant]\nk_f = 0.15\n", "x.toml").unwrap();
    let plant = c.plant().unwrap();
    assert_eq!(plant.params().k_f, 0.15);
    assert!((plant.derived().v_s_star - 7.3 * 0.136827 / 0.15).abs() < 1e-3);
}

#[test]
fn setting_both_k_f_and_v_s_star_is_refused() {
    let e = errors("[plant]\nk_f = 0.15\nv_s_star = 7.0\n");
    assert_eq!(e.len(), 1, "{e:?}");
    assert!(e[0].starts_with("rig.toml: key `plant.k_f`:"), "{e:?}");
}

#[test]
fn an_unknown_key_is_named_with_its_section() {
    let e = errors("[lqr]\nqq = [1, 2, 3]\n");
    assert!(
        e[0].starts_with("rig.toml: key `lqr.qq`: unknown key"),
        "{e:?}"
    );
    assert!(e[0].contains("expected"), "{e:?}");
    let e = errors("[lqrr]\nq = [1, 2, 3]\n");
    assert!(
        e[0].starts_with("rig.toml: key `lqrr`: unknown key"),
        "{e:?}"
    );
}

#[test]
fn a_wrong_length_of_q_is_named() {
    let e = errors("[lqr_i]\nq = [1, 2, 3]\n");
    assert!(e[0].starts_with("rig.toml: key `lqr_i.q`:"), "{e:?}");
    assert!(e[0].contains("length"), "{e:?}");
}

#[test]
fn a_negative_mass_is_named() {
    let e = errors("[plant]\nm_c = -1.92\n");
    assert!(e[0].starts_with("rig.toml: key `plant.m_c`:"), "{e:?}");
    assert!(e[0].contains("positive"), "{e:?}");
}

#[test]
fn wrong_types_and_bad_toml_are_reported() {
    let e = errors("[travel]\nk_rp = \"fast\"\n");
    assert!(e[0].starts_with("rig.toml: key `travel.k_rp`:"), "{e:?}");
    let e = errors("[lqr\nq = 1\n");
    assert!(
        e[0].starts_with("rig.toml: not valid TOML (line 1)"),
        "{e:?}"
    );
    let e = errors("[observer]\nmeasured = [\"q\"]\n");
    assert!(
        e[0].starts_with("rig.toml: key `observer.measured"),
        "{e:?}"
    );
    let e = errors("[plant]\npreset = \"heli-11\"\n");
    assert!(
        e[0].starts_with("rig.toml: key `plant.preset`:") && e[0].contains("heli-3-10"),
        "{e:?}"
    );
}

#[test]
fn range_problems_are_all_collected() {
    let e = errors(
        "[lqr]\nr = [0, 1]\n[travel]\nk_rp = 1.6\n[pd]\nk_pp = -1\n[observer]\npoles = [-1, 2, [-1, -1]]\n",
    );
    let keys: Vec<_> = e
        .iter()
        .map(|s| s.split('`').nth(1).unwrap_or("").to_owned())
        .collect();
    for key in ["lqr.r", "travel.k_rp", "pd.k_pp", "observer.poles"] {
        assert!(
            keys.iter().any(|k| k == key),
            "no problem named {key}: {e:#?}"
        );
    }
    assert!(
        e.iter().filter(|s| s.contains("observer.poles")).count() >= 3,
        "{e:#?}"
    );
}

#[test]
fn a_missing_file_names_the_file() {
    let e = Config::load(std::path::Path::new("/nonexistent/heli.toml")).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("/nonexistent/heli.toml: cannot read the file"),
        "{e}"
    );
}

#[test]
fn messages_read_well() {
    let e = errors("[lqr]\nqq = [1, 2, 3]\n");
    assert_eq!(
        e,
        vec!["rig.toml: key `lqr.qq`: unknown key, expected `q` or `r`".to_owned()]
    );
}

#[test]
fn the_extended_kalman_filters_keys_are_checked() {
    let ok = Config::parse(
        "[estimator]\nkind = \"ekf\"\n[kalman]\nq_thrust = [1e-8, 2e-8]\nthrust_variance_initial = 0.04\n",
        "rig.toml",
    )
    .unwrap();
    assert_eq!(ok.file.estimator.kind, heli_config::EstimatorKind::Ekf);
    assert_eq!(ok.file.kalman.q_thrust, [1e-8, 2e-8]);
    let e = errors("[kalman]\nq_thrust = [1e-8, -1.0]\n");
    assert!(
        e[0].starts_with("rig.toml: key `kalman.q_thrust`:"),
        "{e:?}"
    );
    let e = errors("[kalman]\nthrust_variance_initial = 0.0\n");
    assert!(
        e[0].starts_with("rig.toml: key `kalman.thrust_variance_initial`:"),
        "{e:?}"
    );
    // Its thrust factors are its bias states: the linear filters' are refused beside them.
    let e = errors(
        "[estimator]\nkind = \"ekf\"\n[observer]\ndisturbances = [\"v_d\"]\npoles = [-8, -9, -10, -11, -30, -35, -5]\n",
    );
    assert!(
        e.iter()
            .any(|m| m.starts_with("rig.toml: key `observer.disturbances`:") && m.contains("ekf")),
        "{e:?}"
    );
}
