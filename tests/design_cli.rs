//! `heli design` against independent reference numbers.
//!
//! Fixture numbers: the project's reference design cases (MATLAB's `lqr` and a second
//! control library on the consistent model), copied here so the tests stand alone.

// Reference numbers are kept exactly as the independent tools printed them.
#![allow(clippy::excessive_precision)]

mod common;

use common::{heli, scratch, stderr, stdout, write_config};
use serde_json::Value;

fn design_json(args: &[&str]) -> Value {
    let mut all = vec!["design", "--json"];
    all.extend_from_slice(args);
    let out = heli(&all);
    assert!(out.status.success(), "heli design failed: {}", stderr(&out));
    serde_json::from_str(&stdout(&out)).expect("one JSON object")
}

fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .expect("rows")
        .iter()
        .map(|r| {
            r.as_array()
                .expect("row")
                .iter()
                .map(|x| x.as_f64().expect("number"))
                .collect()
        })
        .collect()
}

fn assert_matrix(actual: &Value, expected: &[&[f64]], what: &str) {
    let actual = matrix(actual);
    assert_eq!(actual.len(), expected.len(), "{what}: rows");
    for (r, (a_row, e_row)) in actual.iter().zip(expected).enumerate() {
        assert_eq!(a_row.len(), e_row.len(), "{what}: columns of row {r}");
        for (c, (&a, &e)) in a_row.iter().zip(e_row.iter()).enumerate() {
            // References printed to 10-11 significant digits: 1e-9 relative; zeros absolute.
            let ok = if e == 0.0 {
                a.abs() < 1e-9
            } else {
                ((a - e) / e).abs() < 1e-9
            };
            assert!(ok, "{what}[{r}][{c}] = {a}, expected {e}");
        }
    }
}

/// Sorted (re, im) pairs.
fn poles(v: &Value) -> Vec<(f64, f64)> {
    let mut p: Vec<(f64, f64)> = matrix(v).into_iter().map(|x| (x[0], x[1])).collect();
    p.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    p
}

fn assert_poles(actual: &Value, expected: &[(f64, f64)], rel: f64, what: &str) {
    let a = poles(actual);
    let mut e = expected.to_vec();
    e.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    assert_eq!(a.len(), e.len(), "{what}: count {a:?}");
    for (x, y) in a.iter().zip(&e) {
        let scale = (y.0 * y.0 + y.1 * y.1).sqrt();
        let dist = ((x.0 - y.0).powi(2) + (x.1 - y.1).powi(2)).sqrt();
        assert!(dist <= rel * scale, "{what}: {a:?} vs {e:?}");
    }
}

#[test]
fn case_1_the_report() {
    let d = design_json(&["--config", "configs/report.toml"]);
    let k1 = d["plant"]["k1"].as_f64().unwrap();
    assert!(((k1 - 0.5429638854296397) / k1).abs() < 1e-12);
    assert!((d["plant"]["k3"].as_f64().unwrap() + 0.6117390287629593).abs() < 1e-12);

    assert_matrix(
        &d["lqr"]["k"],
        &[&[0.0, 0.0, 31.6227766017], &[10.0, 6.8436001041, 0.0]],
        "lqr.k",
    );
    assert_matrix(
        &d["lqr"]["p"],
        &[&[0.0, 31.6227766017], &[10.0, 0.0]],
        "lqr.p",
    );
    assert_poles(
        &d["lqr"]["poles"],
        &[
            (-1.8579138514, 1.4063409881),
            (-1.8579138514, -1.4063409881),
            (-2.7630567938, 0.0),
        ],
        1e-9,
        "lqr poles",
    );
    assert_eq!(d["lqr"]["ctrb_rank"], 3);

    assert_matrix(
        &d["lqr_i"]["k"],
        &[
            &[0.0, 0.0, 45.0439056958, 0.0, 1.2649110641],
            &[10.6793297417, 7.0240418664, 0.0, 1.0, 0.0],
        ],
        "lqr_i.k",
    );
    assert_poles(
        &d["lqr_i"]["poles"],
        &[
            (-1.8568755729, 1.4067490828),
            (-1.8568755729, -1.4067490828),
            (-0.1000499173, 0.0),
            (-0.0282850123, 0.0),
            (-3.9074500188, 0.0),
        ],
        1e-9,
        "lqr_i poles",
    );

    assert_eq!(d["observer"]["obsv_rank"], 6);
    assert_eq!(matrix(&d["observer"]["l"]).len(), 6);
    assert_eq!(matrix(&d["observer"]["l"])[0].len(), 3);
    let wanted: Vec<(f64, f64)> = [-150.0, -155.0, -130.0, -135.0, -140.0, -145.0]
        .iter()
        .map(|&p| (p, 0.0))
        .collect();
    assert_poles(&d["observer"]["poles"], &wanted, 1e-6, "observer poles");

    // PD and travel: the report's K_pp = 4/K1, K_pd = 2/K1; K_rp = -1.6 with its pole at -K3 K_rp.
    assert!((d["pd"]["k_pp"].as_f64().unwrap() - 4.0 * 1.8417431193).abs() < 1e-8);
    assert!((d["pd"]["k_pd"].as_f64().unwrap() - 3.6834862385).abs() < 1e-9);
    // s^2 + K1 K_pd s + K1 K_pp = s^2 + 2 s + 4: -1 +- j sqrt(3).
    let w = 3f64.sqrt();
    assert_poles(
        &d["pd"]["poles"],
        &[(-1.0, w), (-1.0, -w)],
        1e-9,
        "pd poles",
    );
    assert_eq!(d["travel"]["k_rp"], -1.6);
    let pole = d["travel"]["pole"].as_array().unwrap();
    assert!((pole[0].as_f64().unwrap() - 1.6 * -0.6117390287629593).abs() < 1e-12);
}

#[test]
fn case_1_reduced_observer() {
    let dir = scratch("reduced");
    let cfg = write_config(
        &dir,
        "reduced.toml",
        "[observer]\nmeasured = [\"e\", \"lambda\"]\npoles = [-130, -150, -100, -60, -7, -0.5]\n",
    );
    let d = design_json(&["--config", cfg.to_str().unwrap()]);
    assert_eq!(
        d["observer"]["measured"],
        serde_json::json!(["e", "lambda"])
    );
    assert_eq!(matrix(&d["observer"]["l"])[0].len(), 2);
    let wanted: Vec<(f64, f64)> = [-130.0, -150.0, -100.0, -60.0, -7.0, -0.5]
        .iter()
        .map(|&p| (p, 0.0))
        .collect();
    assert_poles(
        &d["observer"]["poles"],
        &wanted,
        1e-6,
        "reduced observer poles",
    );
}

#[test]
fn complex_observer_poles_are_placed() {
    let dir = scratch("complex");
    let cfg = write_config(
        &dir,
        "c.toml",
        "[observer]\npoles = [[-40, 20], [-60, 5], -80, -90]\n",
    );
    let d = design_json(&["--config", cfg.to_str().unwrap()]);
    assert_poles(
        &d["observer"]["poles"],
        &[
            (-40.0, 20.0),
            (-40.0, -20.0),
            (-60.0, 5.0),
            (-60.0, -5.0),
            (-80.0, 0.0),
            (-90.0, 0.0),
        ],
        1e-6,
        "complex observer poles",
    );
}

#[test]
fn case_2_another_group() {
    let dir = scratch("case2");
    let cfg = write_config(
        &dir,
        "case2.toml",
        "[plant]\nv_s_star = 6.5\n[lqr]\nq = [60, 10, 80]\nr = [1, 1]\n",
    );
    let d = design_json(&["--config", cfg.to_str().unwrap()]);
    assert!((d["plant"]["k1"].as_f64().unwrap() - 0.60979020979021).abs() < 1e-12);
    assert!((d["plant"]["k2"].as_f64().unwrap() - 0.098129438831650).abs() < 1e-12);
    assert_matrix(
        &d["lqr"]["k"],
        &[
            &[0.0, 0.0, 8.94427190999916],
            &[7.7459666924148314, 5.9502394466801425, 0.0],
        ],
        "lqr.k",
    );
    assert_matrix(
        &d["lqr"]["p"],
        &[&[0.0, 8.94427190999916], &[7.7459666924148314, 0.0]],
        "lqr.p",
    );
}

#[test]
fn an_unobservable_measured_set_is_refused_naming_the_key() {
    let dir = scratch("unobservable");
    let cfg = write_config(&dir, "bad.toml", "[observer]\nmeasured = [\"p\", \"e\"]\n");
    let out = heli(&["design", "--config", cfg.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert_eq!(err.lines().count(), 1, "one clear line: {err}");
    assert!(err.contains("bad.toml: key `observer.measured`"), "{err}");
    assert!(
        err.contains("not observable") && err.contains("rank 4"),
        "{err}"
    );
    assert!(stdout(&out).is_empty());
}

#[test]
fn a_bad_config_exits_2_naming_the_key() {
    let dir = scratch("badkey");
    let cfg = write_config(&dir, "bad.toml", "[lqr_i]\nq = [1, 2, 3]\n");
    let out = heli(&["design", "--config", cfg.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("key `lqr_i.q`"), "{}", stderr(&out));
}

#[test]
fn tables_show_every_part_of_the_design() {
    let out = heli(&["design", "--config", "configs/report.toml"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    for part in [
        "Plant",
        "V_s_star",
        "Linear model",
        "LQR on",
        "LQR with integral action",
        "Luenberger observer",
        "PD pitch",
        "Travel rate",
    ] {
        assert!(text.contains(part), "no {part} in:\n{text}");
    }
    assert!(text.contains("31.622777"), "{text}");
}

#[test]
fn every_shipped_config_designs() {
    for entry in std::fs::read_dir(common::root().join("configs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let out = heli(&["design", "--config", path.to_str().unwrap()]);
            assert!(out.status.success(), "{}: {}", path.display(), stderr(&out));
        }
    }
}

#[test]
fn the_json_gives_the_augmented_observer_and_the_discrete_estimator_the_loop_flies() {
    let out = heli(&["design", "--config", "configs/sim.toml", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let d: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    // sim.toml: bias states on V_s and V_d, so eight states.
    let observer = &d["observer"];
    assert_eq!(observer["disturbances"], serde_json::json!(["v_s", "v_d"]));
    assert_eq!(observer["l"].as_array().unwrap().len(), 8);
    assert_eq!(observer["poles"].as_array().unwrap().len(), 8);
    assert_eq!(observer["obsv_rank"], 8);
    let estimator = &d["estimator"];
    assert_eq!(estimator["kind"], "kalman");
    assert_eq!(estimator["prediction"], "nonlinear");
    assert_eq!(estimator["l"].as_array().unwrap().len(), 6);
    let ld = estimator["l_disturbance"].as_array().unwrap();
    assert_eq!(ld.len(), 3);
    // The travel bias is not estimated: its row is zero; the others are not.
    assert!(ld[2].as_array().unwrap().iter().all(|v| v == 0.0));
    assert!(ld[0].as_array().unwrap().iter().any(|v| v != 0.0));
    let poles = estimator["poles_z"].as_array().unwrap();
    assert_eq!(poles.len(), 8);
    for z in poles {
        let (re, im) = (z[0].as_f64().unwrap(), z[1].as_f64().unwrap());
        assert!(re.hypot(im) < 1.0, "{z}");
    }
}

#[test]
fn the_json_gives_the_extended_filters_noise_for_sim_e_lambda() {
    let out = heli(&["design", "--config", "configs/sim-e-lambda.toml", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let d: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let estimator = &d["estimator"];
    assert_eq!(estimator["kind"], "ekf");
    assert_eq!(estimator["prediction"], "nonlinear");
    assert_eq!(estimator["measured"], serde_json::json!(["e", "lambda"]));
    let states = estimator["states"].as_array().unwrap();
    assert_eq!(states.len(), 8);
    assert_eq!(states[6], "delta_f");
    // One process noise per state, the thrust factors' last.
    let q = estimator["q"].as_array().unwrap();
    assert_eq!(q.len(), 8);
    assert_eq!(q[7], 1e-8);
    assert_eq!(estimator["thrust_variance_initial"], 0.1);
}
