//! `robot-sim run --trace-out FILE`: the simulated arm's true trajectory, one record per KRC
//! cycle, for tests and the fault matrix that must judge the motion by what the arm did, not by
//! what a (possibly dead) servo reported.
//!
//! The file: the 8-byte magic `TDYTRC02`, then fixed-size little-endian records of
//! [`TraceRecord::BYTES`] bytes: robot time (u64 ns), the host's CLOCK_MONOTONIC when the cycle
//! ran (u64 ns; what lets a test place a signal it sent on the arm's time line), the measured joints (7 × f64, rad), the
//! joint velocities (7 × f64, rad/s), the TCP position (3 × f64, base, m), the external force at
//! the TCP (3 × f64, base, N). Written through a buffer from the controller thread and flushed
//! when `robot-sim run` ends (also on SIGTERM/SIGINT).

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use super::world::{CycleHook, WorldSnapshot};

/// The file's magic.
pub const TRACE_MAGIC: &[u8; 8] = b"TDYTRC02";

/// One cycle of the true trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRecord {
    /// Robot time, ns.
    pub robot_time_ns: u64,
    /// CLOCK_MONOTONIC when the cycle ran, ns.
    pub host_mono_ns: u64,
    /// Joints, rad.
    pub q_rad: [f64; 7],
    /// Joint velocities, rad/s.
    pub qd_radps: [f64; 7],
    /// TCP position (base), m.
    pub tcp_m: [f64; 3],
    /// External force at the TCP (base), N.
    pub force_n: [f64; 3],
}

impl TraceRecord {
    /// Bytes of one record.
    pub const BYTES: usize = 2 * 8 + 20 * 8;

    fn from_snapshot(s: &WorldSnapshot, host_mono_ns: u64) -> Self {
        let t = s.t_base_tool.translation.vector;
        Self {
            robot_time_ns: s.robot_time_ns,
            host_mono_ns,
            q_rad: s.q_msr_rad,
            qd_radps: s.qd_radps,
            tcp_m: [t.x, t.y, t.z],
            force_n: [
                s.ext_wrench_tcp[0],
                s.ext_wrench_tcp[1],
                s.ext_wrench_tcp[2],
            ],
        }
    }

    fn write(&self, out: &mut impl Write) -> std::io::Result<()> {
        out.write_all(&self.robot_time_ns.to_le_bytes())?;
        out.write_all(&self.host_mono_ns.to_le_bytes())?;
        for v in self
            .q_rad
            .iter()
            .chain(&self.qd_radps)
            .chain(&self.tcp_m)
            .chain(&self.force_n)
        {
            out.write_all(&v.to_le_bytes())?;
        }
        Ok(())
    }

    fn read(b: &[u8]) -> Self {
        let f =
            |i: usize| f64::from_le_bytes(b[16 + 8 * i..24 + 8 * i].try_into().expect("8 bytes"));
        let mut r = Self {
            robot_time_ns: u64::from_le_bytes(b[..8].try_into().expect("8 bytes")),
            host_mono_ns: u64::from_le_bytes(b[8..16].try_into().expect("8 bytes")),
            q_rad: [0.0; 7],
            qd_radps: [0.0; 7],
            tcp_m: [0.0; 3],
            force_n: [0.0; 3],
        };
        for j in 0..7 {
            r.q_rad[j] = f(j);
            r.qd_radps[j] = f(7 + j);
        }
        for k in 0..3 {
            r.tcp_m[k] = f(14 + k);
            r.force_n[k] = f(17 + k);
        }
        r
    }
}

/// Errors of reading a trace.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The file could not be read.
    #[error("unable to read the trajectory trace {path} since {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The file is not a trace.
    #[error(
        "unable to read the trajectory trace {path} since it does not start with {TRACE_MAGIC:?}"
    )]
    Magic {
        /// File.
        path: PathBuf,
    },
}

/// Reads a trace (a partial last record, from a run cut short, is ignored).
pub fn read_trace(path: &Path) -> Result<Vec<TraceRecord>, TraceError> {
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|source| TraceError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if bytes.len() < 8 || &bytes[..8] != TRACE_MAGIC {
        return Err(TraceError::Magic {
            path: path.to_path_buf(),
        });
    }
    Ok(bytes[8..]
        .chunks_exact(TraceRecord::BYTES)
        .map(TraceRecord::read)
        .collect())
}

/// The cycle hook writing the trace.
pub struct TraceHook {
    out: BufWriter<File>,
    path: PathBuf,
    failed: bool,
}

impl TraceHook {
    /// Creates the file (truncating it) and writes the magic.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mut out = BufWriter::with_capacity(1 << 16, File::create(path)?);
        out.write_all(TRACE_MAGIC)?;
        Ok(Self {
            out,
            path: path.to_path_buf(),
            failed: false,
        })
    }
}

impl CycleHook for TraceHook {
    fn name(&self) -> &str {
        "trace"
    }
    fn on_cycle(&mut self, s: &WorldSnapshot) {
        if self.failed {
            return;
        }
        if let Err(e) =
            TraceRecord::from_snapshot(s, super::net::monotonic_ns()).write(&mut self.out)
        {
            tracing::warn!(
                "unable to write the trajectory trace {} since {e}; stopping it",
                self.path.display()
            );
            self.failed = true;
        }
    }
}

impl Drop for TraceHook {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_and_a_cut_record_is_ignored() {
        let path = std::env::temp_dir().join(format!("tidyarm-trace-{}.bin", std::process::id()));
        {
            let mut h = TraceHook::create(&path).unwrap();
            for k in 0..3u64 {
                let mut s = WorldSnapshot {
                    robot_time_ns: 2_000_000 * k,
                    ..WorldSnapshot::default()
                };
                s.q_msr_rad[3] = 0.1 * k as f64;
                s.qd_radps[6] = -0.5;
                s.ext_wrench_tcp[2] = 12.5;
                h.on_cycle(&s);
            }
        }
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend_from_slice(&[1, 2, 3]);
        std::fs::write(&path, &bytes).unwrap();
        let t = read_trace(&path).unwrap();
        assert_eq!(t.len(), 3);
        assert_eq!(t[2].robot_time_ns, 4_000_000);
        assert!((t[2].q_rad[3] - 0.2).abs() < 1e-15);
        assert_eq!(t[1].qd_radps[6], -0.5);
        assert_eq!(t[0].force_n[2], 12.5);
        assert!(t[0].host_mono_ns > 0 && t[0].host_mono_ns <= t[2].host_mono_ns);
        std::fs::write(&path, b"not a trace").unwrap();
        assert!(matches!(read_trace(&path), Err(TraceError::Magic { .. })));
        let _ = std::fs::remove_file(&path);
    }
}
