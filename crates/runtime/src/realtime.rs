//! Real-time setup of the calling thread: `SCHED_FIFO` priority, CPU affinity, locked memory,
//! a pre-faulted stack. Each step the system refuses gives one warning naming the cause and
//! the fix; the run goes on, degraded, and says so.

use std::fmt::Write as _;

use nix::sched::{CpuSet, sched_setaffinity};
use nix::sys::mman::{MlockAllFlags, mlockall};
use nix::unistd::Pid;
use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id,
};

/// What to set up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RealtimeSettings {
    /// `SCHED_FIFO` priority 1..99; 0: normal scheduling.
    pub priority: u8,
    /// CPU to pin to.
    pub cpu: Option<usize>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` and pre-fault the stack.
    pub lock_memory: bool,
    /// Stack to pre-fault, bytes.
    pub prefault_stack_bytes: usize,
    /// Ask the kernel for at most this wake-up latency from idle states while the daemon
    /// runs (`/dev/cpu_dma_latency`, the PM QoS interface cyclictest uses), us; `None`: leave
    /// the power management alone. Deep C-states cost hundreds of microseconds to wake from.
    pub cpu_dma_latency_us: Option<u32>,
}

/// What the setup achieved: every refused step with its cause and fix.
#[derive(Debug, Default)]
pub struct RealtimeReport {
    /// One line per refused step.
    pub warnings: Vec<String>,
    /// The open PM QoS request: the kernel honours it while the file stays open.
    pub latency_request: Option<std::fs::File>,
}

impl Clone for RealtimeReport {
    /// A copy of the findings; the latency request stays with the original.
    fn clone(&self) -> Self {
        Self {
            warnings: self.warnings.clone(),
            latency_request: None,
        }
    }
}

impl RealtimeReport {
    /// `realtime: ok` or `realtime: degraded (...)`, for the log header and status.
    pub fn status(&self) -> String {
        if self.warnings.is_empty() {
            "realtime: ok".to_owned()
        } else {
            let mut s = "realtime: degraded (".to_owned();
            for (i, w) in self.warnings.iter().enumerate() {
                if i > 0 {
                    s.push_str("; ");
                }
                let _ = write!(s, "{}", w.split(':').next().unwrap_or(w));
            }
            s.push(')');
            s
        }
    }
    /// Whether every step succeeded.
    pub fn is_ok(&self) -> bool {
        self.warnings.is_empty()
    }
}

/// Sets up the calling thread. Runs before the loop: it allocates (the warnings).
pub fn setup_current_thread(s: &RealtimeSettings) -> RealtimeReport {
    let mut report = RealtimeReport::default();
    if s.priority > 0 {
        let value = ThreadPriorityValue::try_from(s.priority.min(99));
        let result = match value {
            Ok(v) => set_thread_priority_and_policy(
                thread_native_id(),
                ThreadPriority::Crossplatform(v),
                ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
            )
            .map_err(|e| format!("{e:?}")),
            Err(e) => Err(e.to_string()),
        };
        if let Err(e) = result {
            report.warnings.push(format!(
                "no SCHED_FIFO priority {}: {e}. Fix: run with CAP_SYS_NICE (the systemd unit grants it with \
                 AmbientCapabilities=CAP_SYS_NICE and LimitRTPRIO=99), or an rtprio limit in \
                 /etc/security/limits.conf; inside a cgroup without an RT budget set \
                 kernel.sched_rt_runtime_us or run as a system service; or set [realtime] priority = 0",
                s.priority
            ));
        }
    }
    if let Some(cpu) = s.cpu {
        let mut set = CpuSet::new();
        let result = set
            .set(cpu)
            .and_then(|()| sched_setaffinity(Pid::from_raw(0), &set));
        if let Err(e) = result {
            report.warnings.push(format!(
                "no affinity to CPU {cpu}: {e}. Fix: name a CPU this machine has and the service's cgroup allows \
                 (nproc, AllowedCPUs=), or leave [realtime] cpu unset"
            ));
        }
    }
    if s.lock_memory {
        if let Err(e) = mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            report.warnings.push(format!(
                "memory not locked: {e}. Fix: LimitMEMLOCK=infinity in the systemd unit, or CAP_IPC_LOCK, or \
                 `ulimit -l unlimited`; or set [realtime] lock_memory = false"
            ));
        }
        prefault_stack(s.prefault_stack_bytes);
    }
    if let Some(us) = s.cpu_dma_latency_us {
        match request_cpu_latency(us) {
            Ok(file) => report.latency_request = Some(file),
            Err(e) => report.warnings.push(format!(
                "no CPU wake-up latency request ({us} us): {e}. Fix: run with write access to /dev/cpu_dma_latency \
                 (root, or DeviceAllow=/dev/cpu_dma_latency rw in the unit), or set [realtime] cpu_dma_latency_us unset"
            )),
        }
    }
    report
}

/// Writes the request to `/dev/cpu_dma_latency` and keeps the file open.
fn request_cpu_latency(us: u32) -> std::io::Result<std::fs::File> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")?;
    f.write_all(&us.to_ne_bytes())?;
    Ok(f)
}

/// Touches `bytes` of stack so the first deep call on the tick path does not page-fault.
fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 16 * 1024;
    fn touch(left: usize) {
        let mut page = [0u8; CHUNK];
        for i in (0..CHUNK).step_by(4096) {
            page[i] = 1;
        }
        std::hint::black_box(&mut page);
        if left > CHUNK {
            touch(left - CHUNK);
        }
    }
    touch(bytes);
}
