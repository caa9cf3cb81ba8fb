//! The Q8-USB backend against the stand-in HIL library, loaded by path exactly as `heli run`
//! loads the real one, and an emulated card served on a Unix socket by a thread of this test
//! (the stand-in talks to it as the real library talks to a card over USB).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use heli_emulators::{CardEvent, CardFaults, CardSettings, CardStats, EmulatedCard};
use heli_hal::{ErrorKind, MotorVolts, Rig};
use heli_hal_quanser::{CardClock, LoadError, OpenError, QuanserRig, QuanserSettings};
use heli_hal_sim::{SimRig, SimSettings, Start};
use heli_model::{Params, Plant, Preset, Thrust};

#[global_allocator]
static GLOBAL: heli_alloc_counter::CountingAllocator = heli_alloc_counter::CountingAllocator;

/// One card at a time: each is a 1 kHz thread on a shared two-CPU machine.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// `lib{name}.so`, built by cargo beside this test binary (this package dev-depends on the
/// stand-in crates, so `cargo test` builds their shared libraries into `deps/`).
fn library(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap();
    let lib = dir.join(format!("lib{name}.so"));
    assert!(lib.exists(), "{} not built", lib.display());
    lib
}

/// The lab's card as `configs/heli-lab-q8.toml` sets it up, through `library`.
fn lab_card(library: PathBuf) -> QuanserSettings {
    QuanserSettings {
        library: Some(library),
        card_type: "q8_usb".to_owned(),
        card_identifier: "0".to_owned(),
        card_options: "update_rate=normal".to_owned(),
        watchdog_s: 0.1,
        clock: CardClock::Host,
        rate_hz: 1000.0,
        encoder_channels: [0, 1, 2],
        analog_channels: [0, 1],
        analog_range_v: [-10.0, 10.0],
        task_buffer_samples: 100,
    }
}

fn hovering_rig() -> SimRig {
    let plant =
        Plant::new(Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(7.3)).unwrap());
    SimRig::new(
        plant,
        SimSettings {
            start: Start::Hover,
            ..SimSettings::idealized()
        },
    )
}

/// An emulated card serving `socket` on a thread until dropped.
struct Card {
    stop: Arc<AtomicU32>,
    thread: Option<JoinHandle<(CardStats, Vec<CardEvent>)>>,
    socket: PathBuf,
}

impl Card {
    fn start(dir: &Path, faults: CardFaults) -> Self {
        let socket = dir.join("q8.sock");
        let stop = Arc::new(AtomicU32::new(0));
        let flag = Arc::clone(&stop);
        let path = socket.clone();
        let thread = std::thread::spawn(move || {
            let card = EmulatedCard::new(
                hovering_rig(),
                CardSettings {
                    faults,
                    ..CardSettings::default()
                },
            );
            let mut events = Vec::new();
            card.serve(&path, Some(60.0), &flag, &mut |e| events.push(e))
                .unwrap();
            (card.stats(), events)
        });
        let deadline = Instant::now() + Duration::from_secs(5);
        while !socket.exists() {
            assert!(
                Instant::now() < deadline,
                "the card's socket never appeared"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        Self {
            stop,
            thread: Some(thread),
            socket,
        }
    }

    fn settings(&self, clock: CardClock) -> QuanserSettings {
        QuanserSettings {
            card_identifier: self.socket.display().to_string(),
            clock,
            ..lab_card(library("hil_standin"))
        }
    }

    fn finish(mut self) -> (CardStats, Vec<CardEvent>) {
        self.stop.store(1, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap()
    }
}

impl Drop for Card {
    fn drop(&mut self) {
        self.stop.store(1, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("heli-quanser-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// One tick as the control loop makes it: read, then write.
fn tick(rig: &mut QuanserRig, volts: MotorVolts) {
    if rig.paces_loop() {
        rig.wait_for_sample();
    }
    rig.read().expect("read");
    rig.write_motors(volts).expect("write");
}

#[test]
fn ticks_through_the_library_allocate_nothing_on_either_clock() {
    let _one = exclusive();
    let dir = scratch("alloc");
    let card = Card::start(&dir, CardFaults::default());
    for clock in [CardClock::Host, CardClock::Card] {
        let mut rig = QuanserRig::open(card.settings(clock)).expect("the card opens");
        assert!(rig.has_read_write(), "the stand-in has hil_read_write");
        let hover = MotorVolts::new(3.65, 3.65);
        for _ in 0..50 {
            tick(&mut rig, hover);
        }
        let ((), n) = heli_alloc_counter::allocations_in(|| {
            for _ in 0..1000 {
                tick(&mut rig, hover);
            }
        });
        assert_eq!(n, 0, "{clock:?}: {n} allocations in 1000 ticks");
    }
    let (stats, _) = card.finish();
    assert!(stats.writes >= 2100, "{stats:?}");
}

#[test]
fn start_up_is_the_lab_models_and_every_exit_leaves_the_motors_at_0_v() {
    let _one = exclusive();
    let dir = scratch("startup");
    let card = Card::start(&dir, CardFaults::default());
    {
        let mut rig = QuanserRig::open(card.settings(CardClock::Host)).expect("the card opens");
        // Encoder counts are set to 0 at open: the first read is the pose then.
        let first = rig.read().unwrap().counts;
        assert!(
            first.travel.abs() <= 1 && first.pitch.abs() <= 1,
            "{first:?}"
        );
        rig.write_motors(MotorVolts::new(4.0, 3.0)).unwrap();
        // Dropped with the motors at 4 V and 3 V.
    }
    let (stats, events) = card.finish();
    assert_eq!(stats.outputs_v, [0.0, 0.0], "{stats:?}");
    assert!(
        events
            .iter()
            .any(|e| matches!(e, CardEvent::WatchdogStarted { timeout_s, .. } if (*timeout_s - 0.1).abs() < 1e-12)),
        "{events:?}"
    );
    // The watchdog was stopped at the close: it never expired.
    assert!(
        !events
            .iter()
            .any(|e| matches!(e, CardEvent::WatchdogExpired { .. })),
        "{events:?}"
    );
    assert!(
        events
            .iter()
            .any(|e| matches!(e, CardEvent::Closed { outputs_v, .. } if *outputs_v == [0.0, 0.0])),
        "{events:?}"
    );
}

#[test]
fn the_card_clock_paces_reads_one_period_apart() {
    let _one = exclusive();
    let dir = scratch("paced");
    let card = Card::start(&dir, CardFaults::default());
    let mut rig = QuanserRig::open(card.settings(CardClock::Card)).expect("the card opens");
    assert!(rig.paces_loop());
    tick(&mut rig, MotorVolts::ZERO);
    let started = Instant::now();
    for _ in 0..500 {
        tick(&mut rig, MotorVolts::ZERO);
    }
    let took = started.elapsed().as_secs_f64();
    // 500 samples at 1 kHz on the card's clock: half a second, whatever this thread does.
    assert!((0.45..0.7).contains(&took), "{took} s for 500 card periods");
    drop(rig);
    let (stats, _) = card.finish();
    assert!(stats.task_samples >= 500, "{stats:?}");
    assert_eq!(stats.task_overflows, 0);
}

#[test]
fn an_expired_watchdog_and_an_unplugged_cable_are_rig_errors_with_the_cards_text() {
    let _one = exclusive();
    let dir = scratch("faults");
    let card = Card::start(
        &dir,
        CardFaults {
            watchdog_expires_after_s: Some(0.3),
            ..CardFaults::default()
        },
    );
    let mut rig = QuanserRig::open(card.settings(CardClock::Host)).expect("the card opens");
    let deadline = Instant::now() + Duration::from_secs(3);
    let error = loop {
        assert!(Instant::now() < deadline, "the watchdog never expired");
        let _ = rig.read();
        match rig.write_motors(MotorVolts::new(1.0, 1.0)) {
            Ok(()) => std::thread::sleep(Duration::from_millis(1)),
            Err(e) => break e,
        }
    };
    assert_eq!(error.kind, ErrorKind::WatchdogTripped, "{error}");
    drop(rig);
    drop(card);

    let dir = scratch("cable");
    let card = Card::start(
        &dir,
        CardFaults {
            reads_fail_after_s: Some(0.2),
            ..CardFaults::default()
        },
    );
    let mut rig = QuanserRig::open(card.settings(CardClock::Host)).expect("the card opens");
    let deadline = Instant::now() + Duration::from_secs(3);
    let error = loop {
        assert!(Instant::now() < deadline, "the reads never failed");
        let r = rig.read().and_then(|_| rig.write_motors(MotorVolts::ZERO));
        match r {
            Ok(()) => std::thread::sleep(Duration::from_millis(1)),
            Err(e) => break e,
        }
    };
    assert_eq!(error.kind, ErrorKind::LinkLost, "{error}");
    let (code, text) = rig.last_error().expect("the card's error is kept");
    assert!(code < 0);
    let text = text.expect("the stand-in has msg_get_error_messageA");
    assert!(!text.is_empty());
    let mut detail = String::new();
    rig.write_error_detail(&mut detail).unwrap();
    assert!(detail.contains(text), "{detail}");
    eprintln!("unplugged cable: {error}; {detail}");
}

#[test]
fn a_missing_library_a_missing_function_and_a_refused_open_are_named() {
    let _one = exclusive();
    let missing = QuanserRig::open(lab_card("/nonexistent/libhil.so.1".into())).unwrap_err();
    match &missing {
        OpenError::Load(LoadError::NotFound { tried, .. }) => {
            assert_eq!(tried, &["/nonexistent/libhil.so.1".to_owned()]);
        }
        other => panic!("{other:?}"),
    }
    assert!(
        missing.to_string().contains("install the Quanser SDK"),
        "{missing}"
    );

    let partial = QuanserRig::open(lab_card(library("hil_standin_partial"))).unwrap_err();
    match &partial {
        OpenError::Load(LoadError::MissingSymbol { symbol, .. }) => {
            assert_eq!(*symbol, "hil_watchdog_reload");
        }
        other => panic!("{other:?}"),
    }
    assert!(
        partial.to_string().contains("`hil_watchdog_reload`"),
        "{partial}"
    );

    let dir = scratch("refused");
    let card = Card::start(
        &dir,
        CardFaults {
            refuse_open: true,
            ..CardFaults::default()
        },
    );
    let refused = QuanserRig::open(card.settings(CardClock::Host)).unwrap_err();
    match &refused {
        OpenError::Card { step, code, text } => {
            assert!(step.starts_with("hil_open"), "{step}");
            assert!(*code < 0);
            assert!(text.is_some(), "{refused}");
        }
        other => panic!("{other:?}"),
    }
    let (stats, _) = card.finish();
    assert_eq!(stats.writes, 0, "nothing was written: {stats:?}");
}
