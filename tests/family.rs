//! `heli sim --family N`: the robustness check as a user runs it (the lockstep flight of the
//! steps scenario on rigs drawn within the stated tolerances of configs/sim.toml's plant).

mod common;

use common::{heli, scratch, stderr, stdout, write_config};

/// The largest pitch final error the test accepts over the rigs, rad (the figure;
/// configs/sim.toml gives 0.0021 over 20 rigs, rig 19 of seed 1: `V_s_star` 8.7 V and a 5 %
/// weaker motor, saturated 15 % of the time; 0.0036 over 200, rig 58).
const WORST_PITCH_FINAL_ERROR_RAD: f64 = 0.01;

const FIGURES: [&str; 8] = [
    "pitch_rise_s",
    "pitch_overshoot",
    "pitch_final_error_rad",
    "elevation_rate_rise_s",
    "elevation_rate_overshoot",
    "elevation_rate_final_error_rad_per_s",
    "saturated_fraction",
    "max_abs_pitch_rad",
];

fn family(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["sim", "--config", "configs/sim.toml", "--json", "--family"];
    all.extend_from_slice(args);
    let out = heli(&all);
    assert!(out.status.success(), "{all:?}: {}", stderr(&out));
    serde_json::from_str(&stdout(&out)).unwrap()
}

/// The check: none of 200 rigs diverges or leaves the envelope, and the worst pitch
/// final error is under 0.01 rad (about 4 s of the debug build on two workers).
#[test]
fn two_hundred_rigs_fly_the_steps_within_the_envelope() {
    let s = family(&["200"]);
    assert_eq!(s["rigs"]["count"], 200);
    assert_eq!(s["diverged"], serde_json::json!([]), "{}", s["worst"]);
    assert_eq!(s["left_envelope"], serde_json::json!([]), "{}", s["worst"]);
    assert_eq!(s["exit_code"], 0);
    let worst_pitch = s["worst"]["pitch_final_error_rad"]["value"]
        .as_f64()
        .unwrap();
    assert!(
        worst_pitch < WORST_PITCH_FINAL_ERROR_RAD,
        "worst pitch final error {worst_pitch} rad: {}",
        s["worst"]
    );
}

#[test]
fn twenty_rigs_fly_the_steps_within_the_envelope_the_same_on_any_number_of_workers() {
    let s = family(&["20", "--jobs", "2"]);
    for key in [
        "scenario",
        "seed",
        "tolerances",
        "nominal",
        "rigs",
        "diverged",
        "left_envelope",
        "median",
        "worst",
        "beyond_motors",
        "worst_within_motors",
        "jobs",
        "simulated_s",
        "wall_s",
        "speed",
        "exit_code",
    ] {
        assert!(s.get(key).is_some(), "no {key} in {s}");
    }
    assert_eq!(s["scenario"], "steps");
    assert_eq!(s["seed"], 1);
    assert_eq!(s["rigs"]["count"], 20);
    let each = s["rigs"]["each"].as_array().unwrap();
    assert_eq!(each.len(), 20);
    for (i, r) in each.iter().enumerate() {
        assert_eq!(r["index"], i);
        for key in [
            "m_c",
            "m_p",
            "l_c",
            "l_h",
            "l_p",
            "k_f",
            "v_s_star",
            "thrust_front",
            "thrust_back",
            "motor_time_constant_s",
            "encoder_noise_counts",
            "seed",
            "diverged",
            "envelope",
            "exit_reason",
            "supervisor_state",
            "hold_v",
            "beyond_motors",
        ] {
            assert!(r.get(key).is_some(), "no {key} in rig {i}: {r}");
        }
        // The thrust factors average 1 (K_f is the pair's), one short of the other by 0-15 %.
        let [front, back] = ["thrust_front", "thrust_back"].map(|k| r[k].as_f64().unwrap());
        assert!(
            ((front + back) / 2.0 - 1.0).abs() < 1e-12,
            "rig {i}: {front} {back}"
        );
        assert!(front.min(back) / front.max(back) >= 0.85 - 1e-12, "rig {i}");
        // The weaker motor's voltage to hold 0.3 rad at level elevation.
        let weaker = front.min(back);
        let hold_v = r["v_s_star"].as_f64().unwrap() / (2.0 * weaker * 0.3f64.cos());
        assert!(
            (r["hold_v"].as_f64().unwrap() - hold_v).abs() < 1e-12,
            "rig {i}"
        );
        assert_eq!(r["beyond_motors"], hold_v > 5.0, "rig {i}");
        for f in FIGURES {
            assert!(r["figures"][f].is_number(), "rig {i}: {f} in {r}");
        }
    }
    assert_eq!(s["diverged"], serde_json::json!([]), "{s}");
    assert_eq!(s["left_envelope"], serde_json::json!([]), "{s}");
    assert_eq!(s["exit_code"], 0);
    for f in FIGURES {
        assert!(s["median"][f].is_number(), "median {f}: {}", s["median"]);
        let w = &s["worst"][f];
        let rig = w["rig"].as_u64().unwrap() as usize;
        assert_eq!(w["value"], each[rig]["figures"][f], "worst {f}");
        let most = each
            .iter()
            .map(|r| r["figures"][f].as_f64().unwrap())
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(w["value"].as_f64(), Some(most), "worst {f}");
    }
    // No rig of these twenty is beyond its motors: the worst within them is the worst.
    assert_eq!(s["beyond_motors"], serde_json::json!([]), "{s}");
    assert_eq!(s["worst_within_motors"], s["worst"]);
    let worst_pitch = s["worst"]["pitch_final_error_rad"]["value"]
        .as_f64()
        .unwrap();
    assert!(
        worst_pitch < WORST_PITCH_FINAL_ERROR_RAD,
        "worst pitch final error {worst_pitch} rad"
    );
    assert!(s["speed"]["simulated_s_per_wall_s"].as_f64().unwrap() > 1.0);
    assert!((s["simulated_s"].as_f64().unwrap() - 600.0).abs() < 1e-6);

    // A rig is the same whatever the family's size and the workers: the first three of the
    // twenty, flown as a family of three on one worker and on three.
    let one = family(&["3", "--jobs", "1"]);
    let three = family(&["3", "--jobs", "3"]);
    assert_eq!(one["rigs"]["each"], three["rigs"]["each"]);
    assert_eq!(one["rigs"]["each"].as_array().unwrap()[..], each[..3]);
    // Another seed, other rigs.
    let other = family(&["1", "--seed", "2"]);
    assert_ne!(other["rigs"]["each"][0], each[0]);
    assert_eq!(other["seed"], 2);
}

#[test]
fn the_text_names_the_tolerances_every_figure_and_the_speed() {
    let out = heli(&["sim", "--family", "2"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    for line in [
        "tolerances: masses and lengths +-5 % each",
        "K_f +-15 %",
        "weaker than the other by 0-15 % (thrust factors averaging 1)",
        "motor lag 0.020-0.050 s",
        "encoder noise 0.10-0.50 counts rms",
        "pitch rise",
        "pitch overshoot",
        "pitch final error",
        "elevation-rate rise",
        "elevation-rate overshoot",
        "elevation-rate final error",
        "saturated ticks",
        "diverged or left the envelope: none of 2",
        "x real time",
        "rigs/s",
    ] {
        assert!(text.contains(line), "no {line:?} in\n{text}");
    }
}

#[test]
fn what_does_not_go_with_a_family_is_refused_before_anything_flies() {
    let dir = scratch("family-refusals");
    let ideal = write_config(
        &dir,
        "ideal.toml",
        &std::fs::read_to_string(common::root().join("configs/sim.toml"))
            .unwrap()
            .replace("ideal = false ", "ideal = true "),
    );
    let ideal = ideal.to_str().unwrap();
    let cases: [(&[&str], &str); 11] = [
        (&["--rig", "1"], "--rig goes with --family"),
        (&["--family", "2", "--rig", "2"], "rigs 0 to 1"),
        (&["--family", "2", "--rig", "1", "--jobs", "2"], "--jobs"),
        (&["--family", "0"], "--family"),
        (&["--family", "x"], "--family"),
        (&["--family", "2", "--jobs", "0"], "--jobs"),
        (&["--jobs", "2"], "--jobs"),
        (
            &["--family", "2", "--scenario", "report"],
            "--scenario report",
        ),
        (&["--family", "2", "--log", "x.cbor"], "--log"),
        (&["--family", "2", "--duration", "5"], "--duration"),
        (&["--family", "2", "--config", ideal], "sim.ideal"),
    ];
    for (args, named) in cases {
        let mut all = vec!["sim"];
        all.extend_from_slice(args);
        let out = heli(&all);
        assert_eq!(out.status.code(), Some(2), "{all:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(named), "{all:?}: {}", stderr(&out));
        assert!(stdout(&out).is_empty(), "{all:?}: {}", stdout(&out));
    }
}

#[test]
fn seed_also_seeds_a_single_flight() {
    let run = |seed: &str| {
        let out = heli(&[
            "sim",
            "--scenario",
            "steps",
            "--duration",
            "2",
            "--json",
            "--seed",
            seed,
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        serde_json::from_str::<serde_json::Value>(&stdout(&out)).unwrap()
    };
    let (a, b) = (run("5"), run("6"));
    assert_eq!(a["seed"], 5);
    assert_eq!(b["seed"], 6);
    assert_ne!(
        a["final_state"], b["final_state"],
        "another seed, the same noise"
    );
}

#[test]
fn one_rig_of_the_family_flies_alone_with_its_log_as_the_family_flew_it() {
    let dir = scratch("family-rig");
    let log = dir.join("rig16.cbor");
    let family = family(&["20", "--jobs", "2"]);
    let rig = &family["rigs"]["each"][16];
    let out = heli(&[
        "sim",
        "--config",
        "configs/sim.toml",
        "--family",
        "20",
        "--rig",
        "16",
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    // It says which rig it is.
    let said = stderr(&out);
    assert!(said.contains("rig 16: m_c "), "{said}");
    assert!(
        said.contains(&format!("seed {}", rig["seed"])),
        "{said} for {rig}"
    );
    // The flight is the family's rig 16, to the bit.
    let alone: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(alone["scenario"], "steps");
    assert_eq!(alone["max_abs_pitch"], rig["figures"]["max_abs_pitch_rad"]);
    assert_eq!(
        alone["saturated_fraction"],
        rig["figures"]["saturated_fraction"]
    );
    let worst_pitch_final = alone["tracking"]["pitch"]["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["final_error"].as_f64().unwrap())
        .fold(0.0, f64::max);
    assert_eq!(
        Some(worst_pitch_final),
        rig["figures"]["pitch_final_error_rad"].as_f64()
    );
    // Its log reads back, every tick of 30 s.
    let summary = heli(&["log", "summary", log.to_str().unwrap()]);
    assert!(summary.status.success(), "{}", stderr(&summary));
    assert!(
        stdout(&summary).contains("30000 ticks"),
        "{}",
        stdout(&summary)
    );
}
