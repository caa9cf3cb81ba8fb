//! The per-period calls of the stand-in allocate nothing (the card handle's buffers and the
//! stream are reused).

mod common;

use common::*;
use heli_emulators::CardSettings;

#[global_allocator]
static GLOBAL: heli_alloc_counter::CountingAllocator = heli_alloc_counter::CountingAllocator;

#[test]
fn read_write_reload_read_write_and_task_reads_do_not_allocate() {
    let bench = Bench::start(CardSettings::default());
    let card = open_at(&bench.path).unwrap();
    init(card, 0.5).unwrap();
    let task = task_create(card, 100, &ENCODERS).unwrap();
    assert_eq!(task_start(task, 0, 1000.0, u32::MAX), 0);
    let mut buf = [0i32; 30];
    // Warm up (first-use thread-locals in std, if any).
    assert_eq!(task_read(task, 1, &mut buf), 1);
    assert!(read_write(card, [0.5, 0.5]).is_ok());
    let (errors, n) = heli_alloc_counter::allocations_in(|| {
        let mut errors = 0;
        for _ in 0..100 {
            errors += i32::from(task_read(task, 1, &mut buf) != 1);
            errors += i32::from(read_write(card, [0.5, 0.5]).is_err());
            errors += i32::from(reload(card) != 1);
            errors += i32::from(read(card).is_err());
            errors += i32::from(write(card, [0.5, 0.5]) != 0);
        }
        errors
    });
    assert_eq!(errors, 0);
    assert_eq!(n, 0, "allocations in 100 periods");
    task_end(task);
    close(card);
    bench.finish();
}
