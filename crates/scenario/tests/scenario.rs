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

mod cursor {
    use heli_control::{ElevationRef, References};
    use heli_scenario::{DefaultElevation, Scenario, ScenarioCursor, Segment};

    /// A small deterministic generator (no dependency).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> u64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            self.0 >> 11
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n
        }
        fn unit(&mut self) -> f64 {
            self.next() as f64 / (1u64 << 53) as f64
        }
    }

    fn bits(r: &References) -> [u64; 6] {
        let (tag, e) = match r.elevation {
            ElevationRef::Rate(v) => (0, v),
            ElevationRef::Angle(v) => (1, v),
        };
        [
            r.pitch_rad.to_bits(),
            tag,
            e.to_bits(),
            r.travel_rate_rad_per_s.to_bits(),
            r.joystick_xy[0].to_bits(),
            r.joystick_xy[1].to_bits(),
        ]
    }

    /// Ends on a coarse grid (so that segments share ends and times hit them exactly),
    /// some inverted or empty, some negative, some signed zeros.
    fn random_scenario(g: &mut Lcg) -> Scenario {
        let end = |g: &mut Lcg| match g.below(12) {
            0 => -0.0,
            1 => 0.0,
            2 => -1.5,
            _ => g.below(40) as f64 * 0.25,
        };
        let value = |g: &mut Lcg| (g.below(2) == 0).then(|| g.unit() - 0.5);
        let segments = (0..g.below(8))
            .map(|_| {
                let from_s = end(g);
                let to_s = if g.below(6) == 0 {
                    from_s - 0.25 * g.below(3) as f64
                } else {
                    from_s + 0.25 * (1 + g.below(16)) as f64
                };
                let rate = value(g);
                Segment {
                    from_s,
                    to_s,
                    pitch_rad: value(g),
                    elevation_rate_rad_per_s: rate,
                    elevation_rad: if rate.is_some() { None } else { value(g) },
                    travel_rate_rad_per_s: value(g),
                }
            })
            .collect();
        Scenario {
            name: "random".into(),
            duration_s: 10.0,
            start: None,
            elevation: if g.below(2) == 0 {
                DefaultElevation::Level
            } else {
                DefaultElevation::Rate
            },
            segments,
        }
    }

    fn assert_same(scenario: &Scenario, cursor: &mut ScenarioCursor, t: f64) {
        assert_eq!(
            bits(&cursor.references_at(t)),
            bits(&scenario.references_at(t)),
            "at {t} in {scenario:?}"
        );
    }

    #[test]
    fn the_cursor_is_the_scan_forward_back_and_jumping() {
        let mut g = Lcg(0x5eed);
        let mut scenarios: Vec<Scenario> = vec![Scenario::steps(), Scenario::report()];
        scenarios.push(Scenario::hover());
        scenarios.extend((0..400).map(|_| random_scenario(&mut g)));
        for scenario in &scenarios {
            let mut cursor = ScenarioCursor::new(scenario);
            // Forward at a loop's period (as the loop asks), over the ends exactly.
            for k in -2000..12_000 {
                assert_same(scenario, &mut cursor, f64::from(k) * 1e-3);
            }
            // Backwards.
            for k in (-100..400).rev() {
                assert_same(scenario, &mut cursor, f64::from(k) * 0.025);
            }
            // Jumps, the ends themselves, and the odd values.
            for _ in 0..300 {
                let t = match g.below(8) {
                    0 => f64::NAN,
                    1 => f64::INFINITY,
                    2 => f64::NEG_INFINITY,
                    3 => -0.0,
                    4 => g.below(44) as f64 * 0.25 - 1.5,
                    _ => g.unit() * 14.0 - 2.0,
                };
                assert_same(scenario, &mut cursor, t);
            }
        }
    }

    #[test]
    fn ends_that_are_not_numbers_fall_back_to_the_scan() {
        let mut scenario = Scenario::steps();
        scenario.segments[1].to_s = f64::NAN;
        scenario.segments[2].from_s = f64::INFINITY;
        scenario.segments[3].to_s = f64::INFINITY;
        let mut cursor = ScenarioCursor::new(&scenario);
        for k in (0..40_000).chain((0..40_000).rev()) {
            assert_same(&scenario, &mut cursor, f64::from(k) * 1e-3);
        }
        let mut scenario = Scenario::steps();
        scenario.segments[0].from_s = f64::NEG_INFINITY;
        scenario.segments[3].to_s = f64::INFINITY;
        let mut cursor = ScenarioCursor::new(&scenario);
        for k in (-1000..40_000).chain((-1000..40_000).rev()) {
            assert_same(&scenario, &mut cursor, f64::from(k) * 1e-3);
        }
        for t in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0] {
            assert_same(&scenario, &mut cursor, t);
        }
    }
}
