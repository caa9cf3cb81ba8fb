//! `cargo bench -p heli-runtime`: the compute time of one full tick of the real-time loop, as
//! the daemon runs it: read (the simulated rig's read, after its physics step), the
//! `[e, lambda]` observer, `lqr-i`, the supervisor, mixing, the motor write and the telemetry
//! push, measured on the monotonic clock from wake-up to the end of the push. 10 s at 1 kHz
//! on a real-time thread (SCHED_FIFO 80 where allowed); median and p99.9 printed, per stage
//! too.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use heli_config::Config;
use heli_engine::supervisor::Supervisor;
use heli_engine::{ReferenceSource, SupervisedLoop};
use heli_hal_sim::{SimRig, SimSettings, Start};
use heli_runtime::clock::MonotonicClock;
use heli_runtime::control::ControlThread;
use heli_runtime::realtime::{RealtimeSettings, setup_current_thread};
use heli_scenario::Scenario;

fn main() {
    let config = Config::parse(
        "[sim]\nstart = \"hover\"\n[observer]\nmeasured = [\"e\", \"lambda\"]\npoles = [-8.0, -9.0, -10.0, -11.0, -30.0, -35.0]\n[lqr_i]\nq = [20.0, 3.0, 1000.0, 5.0, 100.0]\n",
        "bench",
    )
    .expect("valid");
    let gains = heli_gains::design(&config).expect("designs");
    let (control, _) = heli_flight::settings::control_loop(&config, &gains).expect("builds");
    let supervisor = Supervisor::new(heli_flight::settings::supervisor_settings(&config, &gains));
    let rig = SimRig::new(
        gains.plant,
        SimSettings {
            start: Start::Hover,
            ..SimSettings::default()
        },
    );
    let (producer, mut consumer) = rtrb::RingBuffer::new(1 << 15);
    let done = Arc::new(AtomicBool::new(false));
    let drain_done = Arc::clone(&done);
    let drainer = std::thread::spawn(move || {
        while !drain_done.load(std::sync::atomic::Ordering::Acquire) || !consumer.is_empty() {
            while consumer.pop().is_ok() {}
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    });
    let thread = ControlThread {
        done: Arc::clone(&done),
        ..ControlThread::new(
            rig,
            SupervisedLoop::new(
                control,
                supervisor,
                ReferenceSource {
                    scenario: Scenario::steps(),
                    joystick_scale: [0.5, 0.3],
                },
                Some(10.0),
            ),
            Arc::new(MonotonicClock),
            producer,
            Box::new(|rig: &mut SimRig, dt: f64| {
                rig.advance(dt);
                None
            }),
        )
    };
    let report = std::thread::spawn(move || {
        let rt = setup_current_thread(&RealtimeSettings {
            priority: 80,
            cpu: None,
            lock_memory: true,
            prefault_stack_bytes: 256 * 1024,
            cpu_dma_latency_us: Some(0),
        });
        (thread.run(), rt)
    })
    .join()
    .expect("the loop ran");
    let _ = drainer.join();
    let (c, rt) = report;
    let p = |h: &heli_runtime::histogram::Histogram| {
        let q = h.percentiles();
        format!("median {:.2} us, p99.9 {:.2} us", q.p50, q.p999)
    };
    println!(
        "tick/full (read + [e, lambda] observer + lqr-i + supervisor + mixing + write + telemetry push): {} over {} ticks ({})",
        p(&c.stages.tick),
        c.ticks,
        rt.status()
    );
    println!(
        "  read {}; estimate {}; control {}; write {}",
        p(&c.stages.read),
        p(&c.stages.estimate),
        p(&c.stages.control),
        p(&c.stages.write)
    );
    println!(
        "  wake-up latency {}; {} missed periods",
        p(&c.wake_latency),
        c.missed_periods
    );
}
