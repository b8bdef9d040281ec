//! Real-time set-up helpers (issue 2 §3, realtime.md §3, §5 item 4).
//!
//! Start-up order inside the servo (and any process with an RT thread):
//! 1. parse the config;
//! 2. [`check_host`] — PREEMPT_RT, RLIMIT_RTPRIO, RLIMIT_MEMLOCK, RT group scheduling; with
//!    [`RtPolicy::Enforce`] a failed check refuses to command a real robot ([`RtChecks::enforce`]);
//! 3. spawn the helper threads (normal scheduling);
//! 4. [`lock_memory`] (`mlockall(MCL_CURRENT | MCL_FUTURE)` + malloc tuning) *before* iceoryx2
//!    nodes/ports are created, so their shm mappings are locked and populated;
//! 5. create nodes/ports on their owning threads, `update_connections`;
//! 6. on the RT thread: [`pin_current_thread`] to the configured CPU id, [`prefault_stack`],
//!    then [`set_current_thread_fifo`] (the calling thread only — helpers stay SCHED_OTHER);
//! 7. READY.
//!
//! Every function reports what it did as a [`StepOutcome`]; with the `warn` policy a failure is a
//! warning, with `enforce` the caller stops.

use crate::schema::RtPolicy;
use serde::Serialize;

/// Result of one set-up step or check.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepOutcome {
    /// Step name (`preempt_rt`, `rlimit_rtprio`, `mlockall`, `sched_fifo`, `affinity`, …).
    pub name: &'static str,
    /// Whether it succeeded / the check passed.
    pub ok: bool,
    /// Human-readable detail (the reason when it failed).
    pub detail: String,
}

impl StepOutcome {
    fn new(name: &'static str, ok: bool, detail: impl Into<String>) -> Self {
        Self {
            name,
            ok,
            detail: detail.into(),
        }
    }
}

/// Kernel real-time facts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KernelInfo {
    /// Contents of `/sys/kernel/realtime` (`Some(true)` when it reads 1).
    pub sys_kernel_realtime: Option<bool>,
    /// `uname -v` (kernel version string; contains `PREEMPT_RT` on RT kernels).
    pub uname_v: String,
    /// `uname -r`.
    pub uname_r: String,
    /// True when either source says PREEMPT_RT.
    pub preempt_rt: bool,
    /// `/proc/sys/kernel/sched_rt_runtime_us`.
    pub sched_rt_runtime_us: Option<i64>,
    /// `CONFIG_RT_GROUP_SCHED=y` found in the kernel config (RT budget of cgroups may be 0).
    pub rt_group_sched: Option<bool>,
}

fn uname() -> (String, String) {
    // SAFETY: utsname is plain data; uname fills it.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: valid pointer.
    if unsafe { libc::uname(&mut u) } != 0 {
        return (String::new(), String::new());
    }
    let s = |a: &[libc::c_char]| {
        let b: Vec<u8> = a
            .iter()
            .take_while(|&&c| c != 0)
            .map(|&c| c as u8)
            .collect();
        String::from_utf8_lossy(&b).into_owned()
    };
    (s(&u.version), s(&u.release))
}

/// Detects PREEMPT_RT from `/sys/kernel/realtime` and `uname -v`.
pub fn kernel_info() -> KernelInfo {
    let sys = std::fs::read_to_string("/sys/kernel/realtime")
        .ok()
        .map(|s| s.trim() == "1");
    let (v, r) = uname();
    let preempt_rt = sys == Some(true) || v.contains("PREEMPT_RT");
    let runtime = std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us")
        .ok()
        .and_then(|s| s.trim().parse().ok());
    let cfg_text = std::fs::read_to_string(format!("/boot/config-{r}")).ok();
    let rt_group_sched = cfg_text.map(|t| t.lines().any(|l| l.trim() == "CONFIG_RT_GROUP_SCHED=y"));
    KernelInfo {
        sys_kernel_realtime: sys,
        uname_v: v,
        uname_r: r,
        preempt_rt,
        sched_rt_runtime_us: runtime,
        rt_group_sched,
    }
}

/// A resource limit (soft, hard); `u64::MAX` = unlimited.
pub fn rlimit(resource: libc::__rlimit_resource_t) -> (u64, u64) {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: valid pointer.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 {
        return (0, 0);
    }
    let f = |v: libc::rlim_t| {
        if v == libc::RLIM_INFINITY {
            u64::MAX
        } else {
            v
        }
    };
    (f(r.rlim_cur), f(r.rlim_max))
}

fn is_root() -> bool {
    // SAFETY: no arguments.
    unsafe { libc::geteuid() == 0 }
}

/// The host checks of step 2.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RtChecks {
    /// Kernel facts.
    pub kernel: KernelInfo,
    /// One outcome per check.
    pub checks: Vec<StepOutcome>,
}

impl RtChecks {
    /// True when every check passed.
    pub fn all_ok(&self) -> bool {
        self.checks.iter().all(|c| c.ok)
    }
    /// The failed checks as "name: detail" lines.
    pub fn failures(&self) -> Vec<String> {
        self.checks
            .iter()
            .filter(|c| !c.ok)
            .map(|c| format!("{}: {}", c.name, c.detail))
            .collect()
    }
    /// Applies the policy: `Enforce` turns any failure into an error naming every reason; `Warn`
    /// returns the failures for logging.
    pub fn enforce(&self, policy: RtPolicy) -> Result<Vec<String>, RtError> {
        let f = self.failures();
        match policy {
            RtPolicy::Enforce if !f.is_empty() => Err(RtError::ChecksFailed(f.join("; "))),
            _ => Ok(f),
        }
    }
}

/// Errors of the real-time set-up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RtError {
    /// Policy `enforce` and a check failed.
    #[error("unable to command a real robot since real-time checks failed (policy enforce): {0}")]
    ChecksFailed(String),
    /// A system call failed.
    #[error("unable to {action} since {reason}")]
    Syscall {
        /// What was attempted.
        action: String,
        /// errno text.
        reason: String,
    },
}

fn os_err(action: impl Into<String>, rc: i32) -> RtError {
    RtError::Syscall {
        action: action.into(),
        reason: std::io::Error::from_raw_os_error(rc).to_string(),
    }
}

/// Step 2: checks PREEMPT_RT, RLIMIT_RTPRIO ≥ `priority`, RLIMIT_MEMLOCK unlimited (or root) and
/// RT group scheduling.
pub fn check_host(priority: i32) -> RtChecks {
    let kernel = kernel_info();
    let mut checks = Vec::new();
    checks.push(StepOutcome::new(
        "preempt_rt",
        kernel.preempt_rt,
        format!(
            "/sys/kernel/realtime={:?}, uname -v {:?}",
            kernel.sys_kernel_realtime, kernel.uname_v
        ),
    ));
    let (rt_soft, rt_hard) = rlimit(libc::RLIMIT_RTPRIO);
    let rt_ok = is_root() || rt_soft >= priority as u64;
    checks.push(StepOutcome::new(
        "rlimit_rtprio",
        rt_ok,
        format!(
            "RLIMIT_RTPRIO soft {rt_soft} hard {rt_hard}, need ≥ {priority} (LimitRTPRIO= in the unit or /etc/security/limits.conf){}",
            if is_root() { " — running as root" } else { "" }
        ),
    ));
    let (ml_soft, ml_hard) = rlimit(libc::RLIMIT_MEMLOCK);
    let ml_ok = is_root() || ml_soft == u64::MAX;
    checks.push(StepOutcome::new(
        "rlimit_memlock",
        ml_ok,
        format!(
            "RLIMIT_MEMLOCK soft {} hard {}, need unlimited (LimitMEMLOCK=infinity)",
            fmt_lim(ml_soft),
            fmt_lim(ml_hard)
        ),
    ));
    let grp_ok = kernel.rt_group_sched != Some(true);
    checks.push(StepOutcome::new(
        "rt_group_sched",
        grp_ok,
        match kernel.rt_group_sched {
            Some(true) => {
                "CONFIG_RT_GROUP_SCHED=y: cgroups may have zero RT budget (EPERM even as root)"
                    .to_string()
            }
            Some(false) => "CONFIG_RT_GROUP_SCHED not set".to_string(),
            None => "kernel config not readable; assumed unset".to_string(),
        },
    ));
    RtChecks { kernel, checks }
}

fn fmt_lim(v: u64) -> String {
    if v == u64::MAX {
        "unlimited".into()
    } else {
        v.to_string()
    }
}

/// Step 4: `mlockall(MCL_CURRENT | MCL_FUTURE)` and glibc malloc tuning (never trim, never mmap),
/// so freed memory is never returned and no page faults happen later.
pub fn lock_memory() -> StepOutcome {
    // SAFETY: mallopt only changes allocator tunables.
    unsafe {
        libc::mallopt(libc::M_TRIM_THRESHOLD, -1);
        libc::mallopt(libc::M_MMAP_MAX, 0);
    }
    // SAFETY: plain syscall.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        StepOutcome::new(
            "mlockall",
            true,
            "MCL_CURRENT|MCL_FUTURE locked; malloc trim/mmap disabled",
        )
    } else {
        let e = std::io::Error::last_os_error();
        StepOutcome::new("mlockall", false, format!("mlockall failed: {e}"))
    }
}

/// Step 6: SCHED_FIFO at `priority` for the calling thread only.
pub fn set_current_thread_fifo(priority: i32) -> StepOutcome {
    let p = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self is always valid; p is a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &p) };
    if rc == 0 {
        StepOutcome::new(
            "sched_fifo",
            true,
            format!("SCHED_FIFO {priority} on the calling thread"),
        )
    } else {
        StepOutcome::new(
            "sched_fifo",
            false,
            format!(
                "SCHED_FIFO {priority}: {}",
                os_err("set the calling thread's policy", rc)
            ),
        )
    }
}

/// Current scheduling policy and priority of the calling thread.
pub fn current_thread_sched() -> (i32, i32) {
    let mut pol = 0;
    let mut p = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid pointers.
    unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut pol, &mut p) };
    (pol, p.sched_priority)
}

/// Step 6: pins the calling thread to CPU `cpu` by id (works for isolated CPUs that are absent
/// from the process's current mask listing).
pub fn pin_current_thread(cpu: usize) -> StepOutcome {
    if cpu >= libc::CPU_SETSIZE as usize {
        return StepOutcome::new("affinity", false, format!("cpu {cpu} ≥ CPU_SETSIZE"));
    }
    // SAFETY: cpu_set_t is plain data, CPU_SET within bounds (checked above).
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::pthread_setaffinity_np(libc::pthread_self(), size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        StepOutcome::new("affinity", true, format!("pinned to cpu {cpu}"))
    } else {
        StepOutcome::new(
            "affinity",
            false,
            format!("pin to cpu {cpu}: {}", os_err("pin the calling thread", rc)),
        )
    }
}

/// Step 6: touches `bytes` of stack so later calls of the RT thread cannot page-fault on it.
#[inline(never)]
pub fn prefault_stack(bytes: usize) -> StepOutcome {
    const CHUNK: usize = 16 * 1024;
    fn touch(remaining: usize) -> u8 {
        let mut buf = [0u8; CHUNK];
        let mut i = 0;
        while i < CHUNK {
            // SAFETY: in bounds; volatile so the store is not optimised away.
            unsafe { std::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
            i += 4096;
        }
        let here = std::hint::black_box(&buf)[0];
        if remaining > CHUNK {
            here.wrapping_add(touch(remaining - CHUNK))
        } else {
            here
        }
    }
    let _ = std::hint::black_box(touch(bytes));
    StepOutcome::new(
        "prefault_stack",
        true,
        format!("{bytes} bytes of stack touched"),
    )
}

/// Everything the RT thread did to itself, for the servo's start-up report.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct RtSetupReport {
    /// Outcomes in order.
    pub steps: Vec<StepOutcome>,
}

impl RtSetupReport {
    /// Failed step names and details.
    pub fn failures(&self) -> Vec<String> {
        self.steps
            .iter()
            .filter(|s| !s.ok)
            .map(|s| format!("{}: {}", s.name, s.detail))
            .collect()
    }
}

/// Step 6 for the calling thread: pin (when `cpu` is set), prefault, SCHED_FIFO.
pub fn elevate_current_thread(
    priority: i32,
    cpu: Option<usize>,
    prefault_bytes: usize,
) -> RtSetupReport {
    let mut r = RtSetupReport::default();
    if let Some(c) = cpu {
        r.steps.push(pin_current_thread(c));
    }
    r.steps.push(prefault_stack(prefault_bytes));
    r.steps.push(set_current_thread_fifo(priority));
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_name_every_requirement_and_policy_applies() {
        let c = check_host(80);
        let names: Vec<_> = c.checks.iter().map(|s| s.name).collect();
        assert_eq!(
            names,
            [
                "preempt_rt",
                "rlimit_rtprio",
                "rlimit_memlock",
                "rt_group_sched"
            ]
        );
        assert!(c.enforce(RtPolicy::Warn).is_ok());
        if !c.all_ok() {
            let e = c.enforce(RtPolicy::Enforce).unwrap_err();
            assert!(e.to_string().contains("policy enforce"));
        }
        assert!(!c.kernel.uname_r.is_empty());
    }

    #[test]
    fn thread_setup_runs_on_a_scratch_thread() {
        std::thread::spawn(|| {
            assert!(prefault_stack(64 * 1024).ok);
            assert!(pin_current_thread(0).ok, "cpu 0 always exists");
            assert!(!pin_current_thread(100_000).ok);
            let r = set_current_thread_fifo(10);
            if r.ok {
                assert_eq!(current_thread_sched(), (libc::SCHED_FIFO, 10));
            } else {
                assert!(r.detail.contains("SCHED_FIFO"));
            }
        })
        .join()
        .unwrap();
        // the main test thread is untouched
        assert_ne!(current_thread_sched().0, libc::SCHED_FIFO);
    }
}
