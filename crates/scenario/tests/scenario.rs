use heli_control::ElevationRef;
use heli_scenario::{Scenario, StartPose};

#[test]
fn steps_is_exactly_the_specified_sequence() {
    let s = Scenario::steps();
    assert_eq!(s.start, Some(StartPose::Hover));
    let at = |t: f64| s.references_at(t);
    for (t, p) in [
        (0.0, 0.0),
        (4.999, 0.0),
        (5.0, 0.3),
        (9.999, 0.3),
        (10.0, -0.3),
        (14.999, -0.3),
        (15.0, 0.0),
        (30.0, 0.0),
    ] {
        assert_eq!(at(t).pitch_rad, p, "pitch at {t}");
    }
    for (t, r) in [
        (17.999, 0.0),
        (18.0, 0.1),
        (20.999, 0.1),
        (21.0, 0.0),
        (23.0, -0.1),
        (25.999, -0.1),
        (26.0, 0.0),
    ] {
        assert_eq!(
            at(t).elevation,
            ElevationRef::Rate(r),
            "elevation rate at {t}"
        );
    }
    assert_eq!(at(12.0).travel_rate_rad_per_s, 0.0);
}

#[test]
fn report_lifts_off_holding_level_then_steps() {
    let s = Scenario::report();
    assert_eq!(
        s.start, None,
        "the report scenario starts where [sim] start says (the table)"
    );
    assert_eq!(s.references_at(0.0).elevation, ElevationRef::Angle(0.0));
    assert_eq!(s.references_at(13.0).pitch_rad, 0.3);
    assert_eq!(s.references_at(17.0).pitch_rad, -0.3);
    assert_eq!(s.references_at(25.0).elevation, ElevationRef::Rate(0.1));
    assert_eq!(s.references_at(30.0).elevation, ElevationRef::Rate(-0.1));
    assert_eq!(s.references_at(44.0).elevation, ElevationRef::Angle(0.0));
}

#[test]
fn files_load_and_bad_ones_name_the_key() {
    let s = Scenario::parse(
        "name = \"mine\"\nduration_s = 12\nstart = \"hover\"\nelevation = \"rate\"\n[[segment]]\nfrom_s = 1\nto_s = 2\npitch_rad = 0.2\n",
        "mine.toml",
    )
    .unwrap();
    assert_eq!(s.references_at(1.5).pitch_rad, 0.2);
    assert_eq!(s.references_at(2.5).elevation, ElevationRef::Rate(0.0));

    let e = Scenario::parse(
        "name = \"x\"\nduration_s = 5\n[[segment]]\nfrom_s = 3\nto_s = 1\n",
        "x.toml",
    )
    .unwrap_err();
    assert_eq!(e.key, "segment[0]", "{e}");
    let e = Scenario::parse("name = \"x\"\nduration_s = 5\nspeed = 3\n", "x.toml").unwrap_err();
    assert!(e.to_string().contains("speed"), "{e}");
    let e = Scenario::parse(
        "name = \"x\"\nduration_s = 5\n[[segment]]\nfrom_s = 0\nto_s = 1\npitch_rad = 2.0\n",
        "x.toml",
    )
    .unwrap_err();
    assert_eq!(e.key, "segment[0].pitch_rad");
    let e = Scenario::load("no-such-scenario").unwrap_err();
    assert!(e.to_string().contains("steps, report, hover"), "{e}");
}
