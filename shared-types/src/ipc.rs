//! iceoryx2 set-up shared by every process and test: the [`Config`] built from
//! `config/iceoryx2.toml` with a prefix override, node creation, stale-node cleanup
//! (realtime.md §1.8) and a lockstep-clock participant.
//!
//! ```no_run
//! use shared_types::ipc::{IpcSetup, cleanup_stale_nodes, create_node};
//! let cfg = IpcSetup::new("mytest_1234_").config().unwrap();
//! let report = cleanup_stale_nodes(&cfg).unwrap();
//! eprintln!("removed {} stale nodes", report.removed);
//! let node = create_node(&cfg, "supervisor").unwrap();
//! ```

use crate::clock::{ClockFlag, clock_busy};
use crate::services::{PubSub, open_sim_clock};
use iceoryx2::config::Config;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use std::path::PathBuf;
use std::time::Duration;

/// The repository's iceoryx2 configuration, compiled in as the fallback when no file is found.
pub const BUILTIN_CONFIG_TOML: &str = include_str!("../../config/iceoryx2.toml");
/// Environment variable naming the iceoryx2 config file.
pub const CONFIG_ENV: &str = "TIDYARM_ICEORYX2_CONFIG";
/// Environment variable overriding the prefix (used when no prefix is given on the command line).
pub const PREFIX_ENV: &str = "TIDYARM_IPC_PREFIX";
/// Default prefix of a deployed system.
pub const DEFAULT_PREFIX: &str = "tidyarm_";

/// Errors of the iceoryx2 set-up.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The config file could not be read.
    #[error("unable to read iceoryx2 config {path} since {source}")]
    ReadConfig {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The config file is not a valid iceoryx2 config.
    #[error("unable to parse iceoryx2 config {path} since {message}")]
    ParseConfig {
        /// File (or `<builtin>`).
        path: String,
        /// Parser message (names the key).
        message: String,
    },
    /// A prefix, root path or name is not a valid iceoryx2 file/service/node name.
    #[error("unable to use {what} {value:?} since it is not a valid iceoryx2 name ({message})")]
    BadName {
        /// `prefix`, `root-path`, `service name`, `node name`.
        what: &'static str,
        /// The value.
        value: String,
        /// Why.
        message: String,
    },
    /// Node creation failed.
    #[error("unable to create iceoryx2 node {name} since {message}")]
    Node {
        /// Node name.
        name: String,
        /// Cause.
        message: String,
    },
    /// A service could not be opened.
    #[error("unable to open service {service} since {message}")]
    Service {
        /// Service name.
        service: String,
        /// Cause (last attempt).
        message: String,
    },
    /// A port could not be created or used.
    #[error("unable to {action} on {service} since {message}")]
    Port {
        /// What was attempted.
        action: &'static str,
        /// Service.
        service: String,
        /// Cause.
        message: String,
    },
}

/// How a process sets up iceoryx2: config file (optional), prefix, root path (optional).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcSetup {
    /// Config file; `None` = `$TIDYARM_ICEORYX2_CONFIG`, else `config/iceoryx2.toml` searched upward
    /// from the working directory and the executable, else the built-in copy.
    pub config_file: Option<PathBuf>,
    /// Prefix of every shm resource ("domain"); tests use a unique one each.
    pub prefix: String,
    /// Root path override (default from the file).
    pub root_path: Option<PathBuf>,
}

impl IpcSetup {
    /// A set-up with this prefix and default file search.
    pub fn new(prefix: &str) -> Self {
        Self {
            config_file: None,
            prefix: prefix.to_string(),
            root_path: None,
        }
    }

    /// The prefix from `--prefix` if given, else `$TIDYARM_IPC_PREFIX`, else [`DEFAULT_PREFIX`].
    pub fn from_cli(prefix: Option<&str>, config_file: Option<PathBuf>) -> Self {
        let prefix = prefix
            .map(str::to_string)
            .or_else(|| std::env::var(PREFIX_ENV).ok())
            .unwrap_or_else(|| DEFAULT_PREFIX.to_string());
        Self {
            config_file,
            prefix,
            root_path: None,
        }
    }

    /// A unique prefix for a test: `<name>_<pid>_<n>_` (sanitised).
    pub fn unique_for_test(name: &str) -> Self {
        use std::sync::atomic::{AtomicU32, Ordering};
        static N: AtomicU32 = AtomicU32::new(0);
        let clean: String = name
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .take(40)
            .collect();
        let p = format!(
            "t{}_{}_{}_",
            clean,
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        Self::new(&p)
    }

    /// Locates the config file to use.
    pub fn resolve_file(&self) -> Option<PathBuf> {
        if let Some(f) = &self.config_file {
            return Some(f.clone());
        }
        if let Ok(f) = std::env::var(CONFIG_ENV) {
            return Some(PathBuf::from(f));
        }
        let mut starts = Vec::new();
        if let Ok(d) = std::env::current_dir() {
            starts.push(d);
        }
        if let Ok(e) = std::env::current_exe()
            && let Some(d) = e.parent()
        {
            starts.push(d.to_path_buf());
        }
        for s in starts {
            for dir in s.ancestors() {
                let f = dir.join("config").join("iceoryx2.toml");
                if f.is_file() {
                    return Some(f);
                }
            }
        }
        None
    }

    /// Builds the iceoryx2 [`Config`].
    pub fn config(&self) -> Result<Config, IpcError> {
        let (origin, text) = match self.resolve_file() {
            Some(p) => {
                let t = std::fs::read_to_string(&p).map_err(|source| IpcError::ReadConfig {
                    path: p.clone(),
                    source,
                })?;
                (p.display().to_string(), t)
            }
            None => (
                "<builtin config/iceoryx2.toml>".to_string(),
                BUILTIN_CONFIG_TOML.to_string(),
            ),
        };
        let mut cfg: Config = toml::from_str(&text).map_err(|e| IpcError::ParseConfig {
            path: origin,
            message: e.to_string(),
        })?;
        cfg.global.prefix =
            FileName::new(self.prefix.as_bytes()).map_err(|e| IpcError::BadName {
                what: "prefix",
                value: self.prefix.clone(),
                message: format!("{e:?}"),
            })?;
        if let Some(r) = &self.root_path {
            let mut s = r.display().to_string();
            if !s.ends_with('/') {
                s.push('/');
            }
            let p = Path::new(s.as_bytes()).map_err(|e| IpcError::BadName {
                what: "root-path",
                value: s.clone(),
                message: format!("{e:?}"),
            })?;
            cfg.global.set_root_path(&p);
        }
        Ok(cfg)
    }
}

/// Creates a node with signal handling disabled (processes handle their own signals).
pub fn create_node(cfg: &Config, name: &str) -> Result<Node<ipc::Service>, IpcError> {
    let n: NodeName = name.try_into().map_err(|e| IpcError::BadName {
        what: "node name",
        value: name.to_string(),
        message: format!("{e:?}"),
    })?;
    NodeBuilder::new()
        .name(&n)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .config(cfg)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::Node {
            name: name.to_string(),
            message: format!("{e:?}"),
        })
}

/// A service name.
pub fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    name.try_into().map_err(|e| IpcError::BadName {
        what: "service name",
        value: name.to_string(),
        message: format!("{e:?}"),
    })
}

/// Runs `open` up to 25 times with a 10 ms back-off: a concurrent cleanup or creation can make an
/// open fail transiently (`IsMarkedForDestruction`, `HangsInCreation`, `SystemInFlux`,
/// realtime.md §1.8).
pub fn retry_open<T>(
    service: &str,
    mut open: impl FnMut() -> Result<T, String>,
) -> Result<T, IpcError> {
    let mut last = String::new();
    for attempt in 0..25 {
        match open() {
            Ok(v) => return Ok(v),
            Err(e) => {
                last = e;
                if attempt == 0 {
                    // typical cause after a crash: dead nodes still registered
                    std::thread::sleep(Duration::from_millis(1));
                } else {
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
        }
    }
    Err(IpcError::Service {
        service: service.to_string(),
        message: last,
    })
}

/// What [`cleanup_stale_nodes`] found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Live nodes.
    pub alive: usize,
    /// Dead nodes whose resources were removed.
    pub removed: usize,
    /// Dead nodes whose removal failed (permissions, concurrent cleanup).
    pub failed: usize,
    /// Nodes that could not be inspected.
    pub inaccessible: usize,
}

/// Lists every node of `cfg`'s domain and removes the stale resources of dead ones (a SIGKILLed
/// peer, realtime.md §1.8). Call at start-up, not in a loop.
pub fn cleanup_stale_nodes(cfg: &Config) -> Result<CleanupReport, IpcError> {
    let mut r = CleanupReport::default();
    Node::<ipc::Service>::list(cfg, |state| {
        match state {
            NodeState::Alive(_) => r.alive += 1,
            NodeState::Dead(v) => match v.try_remove_stale_resources() {
                Ok(()) => r.removed += 1,
                Err(_) => r.failed += 1,
            },
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => r.inaccessible += 1,
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Port {
        action: "list nodes",
        service: "<all>".into(),
        message: format!("{e:?}"),
    })?;
    Ok(r)
}

/// Counts the nodes of `cfg`'s domain as (alive, dead).
pub fn count_nodes(cfg: &Config) -> Result<(usize, usize), IpcError> {
    let (mut a, mut d) = (0, 0);
    Node::<ipc::Service>::list(cfg, |state| {
        match state {
            NodeState::Alive(_) => a += 1,
            NodeState::Dead(_) => d += 1,
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Port {
        action: "list nodes",
        service: "<all>".into(),
        message: format!("{e:?}"),
    })?;
    Ok((a, d))
}

/// A participant of the lockstep clock: publishes busy/idle flags on `sim/clock`.
///
/// ```no_run
/// # use shared_types::ipc::*;
/// # let cfg = IpcSetup::new("x_").config().unwrap();
/// # let node = create_node(&cfg, "planner").unwrap();
/// let mut clock = ClockParticipant::new(&node, "planner", 0).unwrap();
/// clock.set_busy(0).unwrap();
/// // ... think ...
/// clock.set_idle(0).unwrap();
/// ```
pub struct ClockParticipant {
    _service: PubSub<ClockFlag>,
    publisher: Publisher<ipc::Service, ClockFlag, ()>,
    id: u64,
    name: String,
    seq: u64,
}

impl ClockParticipant {
    /// Registers participant `index` of this process under `name` (initially idle).
    pub fn new(node: &Node<ipc::Service>, name: &str, index: u16) -> Result<Self, IpcError> {
        let service = open_sim_clock(node)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| IpcError::Port {
                action: "create publisher",
                service: crate::services::SIM_CLOCK.into(),
                message: format!("{e:?}"),
            })?;
        let id = ((std::process::id() as u64) << 16) | index as u64;
        let mut p = Self {
            _service: service,
            publisher,
            id,
            name: name.to_string(),
            seq: 0,
        };
        p.send(clock_busy::IDLE, 0)?;
        Ok(p)
    }
    fn send(&mut self, busy: u32, robot_time_ns: u64) -> Result<(), IpcError> {
        self.send_flag(busy, robot_time_ns, 0)
    }
    fn send_flag(&mut self, busy: u32, robot_time_ns: u64, cycles: u64) -> Result<(), IpcError> {
        self.seq += 1;
        let mut f = ClockFlag::new(self.id, &self.name, busy, self.seq, robot_time_ns);
        f.idle_cycles = cycles;
        self.publisher
            .send_copy(f)
            .map(|_| ())
            .map_err(|e| IpcError::Port {
                action: "send clock flag",
                service: crate::services::SIM_CLOCK.into(),
                message: format!("{e:?}"),
            })
    }
    /// Busy: robot time must not advance (lockstep) until [`set_idle`](Self::set_idle).
    pub fn set_busy(&mut self, robot_time_ns: u64) -> Result<(), IpcError> {
        self.send(clock_busy::BUSY, robot_time_ns)
    }
    /// Idle.
    pub fn set_idle(&mut self, robot_time_ns: u64) -> Result<(), IpcError> {
        self.send(clock_busy::IDLE, robot_time_ns)
    }
    /// Idle for exactly `cycles` more cycles, then busy again (lockstep): robot time advances by
    /// that many periods however late this process gets the CPU back.
    pub fn set_idle_for(&mut self, cycles: u64, robot_time_ns: u64) -> Result<(), IpcError> {
        self.send_flag(clock_busy::IDLE_FOR, robot_time_ns, cycles)
    }
    /// Participant id.
    pub fn id(&self) -> u64 {
        self.id
    }
    /// Something drives robot time by these flags: `sim/clock` has a subscriber (a lockstep
    /// simulator). False on a real cell and under a simulator on the realtime clock, where the
    /// flags are read by nobody.
    pub fn driven(&self) -> bool {
        use iceoryx2::service::port_factory::PortFactory as _;
        self._service.dynamic_config().number_of_subscribers() > 0
    }
}

impl Drop for ClockParticipant {
    fn drop(&mut self) {
        let _ = self.send(clock_busy::LEAVING, 0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_config_parses_and_prefix_applies() {
        let s = IpcSetup {
            config_file: Some(PathBuf::from("/nonexistent/x.toml")),
            ..IpcSetup::new("a_")
        };
        assert!(matches!(s.config(), Err(IpcError::ReadConfig { .. })));
        let cfg: Config = toml::from_str(BUILTIN_CONFIG_TOML).unwrap();
        assert_eq!(cfg.global.prefix.as_bytes(), b"tidyarm_");
        let s = IpcSetup::unique_for_test("ipc::builtin");
        let c = s.config().unwrap();
        assert_eq!(c.global.prefix.as_bytes(), s.prefix.as_bytes());
        let bad = IpcSetup::new("bad/prefix");
        assert!(matches!(
            bad.config(),
            Err(IpcError::BadName { what: "prefix", .. })
        ));
    }

    #[test]
    fn a_clock_participant_is_driven_only_while_sim_clock_has_a_reader() {
        let s = IpcSetup::unique_for_test("ipc_clock_driven");
        let cfg = s.config().unwrap();
        let node = create_node(&cfg, "test").unwrap();
        let cp = ClockParticipant::new(&node, "client", 0).unwrap();
        assert!(
            !cp.driven(),
            "nobody reads sim/clock (a real cell, a realtime simulator)"
        );
        let svc = crate::services::open_sim_clock(&node).unwrap();
        let reader = svc.subscriber_builder().create().unwrap();
        assert!(cp.driven(), "a lockstep simulator reads the flags");
        drop(reader);
        assert!(!cp.driven());
    }

    #[test]
    fn services_open_and_stale_nodes_are_cleaned() {
        let s = IpcSetup::unique_for_test("ipc_services");
        let cfg = s.config().unwrap();
        let node = create_node(&cfg, "test").unwrap();
        let st = crate::services::open_robot_state(&node).unwrap();
        let mo = crate::services::open_robot_motion(&node).unwrap();
        let pubr = st.publisher_builder().create().unwrap();
        let sub = st.subscriber_builder().create().unwrap();
        let rs = crate::state::RobotState {
            cycle: 42,
            ..Default::default()
        };
        pubr.send_copy(rs).unwrap();
        assert_eq!(sub.receive().unwrap().unwrap().payload().cycle, 42);
        let mp = mo.publisher_builder().create().unwrap();
        let ms = mo.subscriber_builder().create().unwrap();
        for i in 1..=4 {
            mp.send_copy(crate::motion::MotionCommand::stop(i)).unwrap();
        }
        for i in 1..=4 {
            assert_eq!(ms.receive().unwrap().unwrap().payload().id, i, "FIFO order");
        }
        let mut cp = ClockParticipant::new(&node, "t", 0).unwrap();
        cp.set_busy(5).unwrap();
        let r = cleanup_stale_nodes(&cfg).unwrap();
        assert_eq!(r.alive, 1);
        assert_eq!(r.removed, 0);
    }
}
