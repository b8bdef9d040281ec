//! The tray ledger: what lies on the tray, where, and how to grasp it again — the supervisor's
//! only durable state (DESIGN.md §4). Each change is one JSON line appended and fsynced before
//! the robot acts on it, so a restarted supervisor replays the file and can still unpack the tray.
//!
//! Lines: `{"op": "placed", "entry": {...}}` and `{"op": "removed", "id": N}`.

use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

/// One object on the tray.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LedgerEntry {
    /// Running number of the placement (unique in the file).
    pub id: u64,
    /// Footprint on the tray (tray frame): minimum corner and size, m.
    pub x_m: f64,
    pub y_m: f64,
    pub w_m: f64,
    pub h_m: f64,
    /// Jaws close along tray x (0) or y (1).
    pub grip_axis: u32,
    /// Object height, m (0 = unknown).
    pub height_m: f64,
    /// Opening of the jaws when they held it, m.
    pub grip_width_m: f64,
    /// TCP pose for putting it down and regrasping it (base frame: xyz, quaternion xyzw).
    pub place_pose: [f64; 7],
    /// Where it came from (table frame x, y) and what the robot did, for the report.
    pub picked_at_m: [f64; 2],
    /// Robot time of the placement, s.
    pub robot_time_s: f64,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "lowercase")]
enum Line {
    Placed { entry: LedgerEntry },
    Removed { id: u64 },
}

/// Errors of the ledger journal.
#[derive(Debug, thiserror::Error)]
pub enum LedgerError {
    #[error("unable to open the tray ledger {path} since {source}")]
    Open {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("unable to write the tray ledger {path} since {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("unable to read the tray ledger {path} at line {line} since {reason}")]
    Corrupt {
        path: PathBuf,
        line: usize,
        reason: String,
    },
}

/// The journal and the entries it describes.
pub struct Ledger {
    path: PathBuf,
    file: File,
    entries: Vec<LedgerEntry>,
    next_id: u64,
}

impl Ledger {
    /// Opens (creating if needed) and replays the journal at `path`. A torn last line (a crash
    /// while writing) is ignored; any other bad line is an error naming the line.
    pub fn open(path: &Path) -> Result<Ledger, LedgerError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| LedgerError::Open {
                path: path.to_path_buf(),
                source,
            })?;
        }
        let mut entries: Vec<LedgerEntry> = Vec::new();
        let mut next_id = 1;
        if path.exists() {
            let f = File::open(path).map_err(|source| LedgerError::Open {
                path: path.to_path_buf(),
                source,
            })?;
            let lines: Vec<String> = BufReader::new(f)
                .lines()
                .collect::<Result<_, _>>()
                .map_err(|source| LedgerError::Open {
                    path: path.to_path_buf(),
                    source,
                })?;
            let n = lines.len();
            for (i, text) in lines.iter().enumerate() {
                if text.trim().is_empty() {
                    continue;
                }
                match serde_json::from_str::<Line>(text) {
                    Ok(Line::Placed { entry }) => {
                        next_id = next_id.max(entry.id + 1);
                        entries.retain(|e| e.id != entry.id);
                        entries.push(entry);
                    }
                    Ok(Line::Removed { id }) => entries.retain(|e| e.id != id),
                    Err(_) if i + 1 == n && !text.ends_with('}') => {}
                    Err(e) => {
                        return Err(LedgerError::Corrupt {
                            path: path.to_path_buf(),
                            line: i + 1,
                            reason: e.to_string(),
                        });
                    }
                }
            }
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|source| LedgerError::Open {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Ledger {
            path: path.to_path_buf(),
            file,
            entries,
            next_id,
        })
    }

    /// Objects on the tray, in placement order.
    pub fn entries(&self) -> &[LedgerEntry] {
        &self.entries
    }

    /// The id the next placement gets.
    pub fn next_id(&self) -> u64 {
        self.next_id
    }

    fn append(&mut self, line: &Line) -> Result<(), LedgerError> {
        let err = |source| LedgerError::Write {
            path: self.path.clone(),
            source,
        };
        let mut text = serde_json::to_string(line).expect("ledger lines serialise");
        text.push('\n');
        self.file.write_all(text.as_bytes()).map_err(err)?;
        self.file.sync_data().map_err(|source| LedgerError::Write {
            path: self.path.clone(),
            source,
        })
    }

    /// Journals a placement (durable when this returns).
    pub fn placed(&mut self, mut entry: LedgerEntry) -> Result<u64, LedgerError> {
        entry.id = self.next_id;
        self.append(&Line::Placed {
            entry: entry.clone(),
        })?;
        self.next_id += 1;
        let id = entry.id;
        self.entries.push(entry);
        Ok(id)
    }

    /// Journals that an object left the tray.
    pub fn removed(&mut self, id: u64) -> Result<(), LedgerError> {
        self.append(&Line::Removed { id })?;
        self.entries.retain(|e| e.id != id);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(x: f64) -> LedgerEntry {
        LedgerEntry {
            id: 0,
            x_m: x,
            y_m: 0.01,
            w_m: 0.1,
            h_m: 0.02,
            grip_axis: 1,
            height_m: 0.02,
            grip_width_m: 0.02,
            place_pose: [0.4, -0.3, 0.005, 1.0, 0.0, 0.0, 0.0],
            picked_at_m: [0.0, 0.1],
            robot_time_s: 3.0,
        }
    }

    fn temp(tag: &str) -> PathBuf {
        let p =
            std::env::temp_dir().join(format!("tidyarm-ledger-{tag}-{}.jsonl", std::process::id()));
        let _ = std::fs::remove_file(&p);
        p
    }

    #[test]
    fn a_reopened_ledger_replays_placements_and_removals() {
        let p = temp("replay");
        {
            let mut l = Ledger::open(&p).unwrap();
            let a = l.placed(entry(0.01)).unwrap();
            l.placed(entry(0.12)).unwrap();
            l.removed(a).unwrap();
            l.placed(entry(0.2)).unwrap();
        }
        let l = Ledger::open(&p).unwrap();
        let xs: Vec<f64> = l.entries().iter().map(|e| e.x_m).collect();
        assert_eq!(xs, vec![0.12, 0.2]);
        assert_eq!(l.next_id(), 4);
        let _ = std::fs::remove_file(&p);
    }

    #[test]
    fn a_torn_last_line_is_ignored_and_a_bad_line_is_named() {
        let p = temp("torn");
        {
            let mut l = Ledger::open(&p).unwrap();
            l.placed(entry(0.01)).unwrap();
        }
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"{\"op\":\"placed\",\"entry\":{\"id\":2,\"x_m\":0.")
            .unwrap();
        drop(f);
        assert_eq!(Ledger::open(&p).unwrap().entries().len(), 1);
        std::fs::write(&p, "{\"op\":\"placed\"}\n{\"op\":\"removed\",\"id\":1}\n").unwrap();
        let e = Ledger::open(&p).err().expect("a corrupt line").to_string();
        assert!(e.contains("line 1"), "{e}");
        assert!(e.contains(&p.display().to_string()), "{e}");
        let _ = std::fs::remove_file(&p);
    }
}
