//! The tray ledger: what lies on the tray, where, and how to grasp it again — the supervisor's
//! only durable state (DESIGN.md §4). Every record is one JSON line appended and fsynced before
//! the robot acts on it, so a restarted supervisor replays the file and knows the tray and what
//! its jaws were doing.
//!
//! Records (`op`):
//! * `picking` — an attempt on the table starts (the jaws are empty);
//! * `in_hand` — the jaws hold an object: a new one from the table (`entry.id` = 0, with the
//!   slot planned for it) or a tray object being unpacked (its ledger id);
//! * `placed` — the object lies in its slot (a new id, or the id it had when put back);
//! * `removed` — it left the tray (`how`: `handed_over` or `cleared` by a person).
//!
//! Durability: the file is opened with an exclusive lock (one writer), its directory is fsynced
//! when the file is created, every append is `fsync`ed, and an append that fails (ENOSPC) is cut
//! off again so the next record never glues onto a torn one. On open, a torn or NUL-filled tail
//! (power loss mid-write) is truncated back to the last complete record and logged; any other bad
//! line is an error naming the line. Non-finite numbers are refused before they are written (JSON
//! has no NaN).

use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// One object on the tray (or in the jaws on its way there).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LedgerEntry {
    /// Running number of the placement (unique in the file; 0 = not yet placed).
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
    /// Where it came from (table frame x, y), for the report.
    pub picked_at_m: [f64; 2],
    /// Robot time of the record, s.
    pub robot_time_s: f64,
    /// The object as modelled when it was planned: its min-area box on the table (table frame,
    /// four corners x, y), m. Absent in records written before it was kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_box_table_m: Option<[f64; 8]>,
    /// Its thumbnail, a crop of the frame it was planned from: a PNG in the ledger's
    /// thumbnail folder ([`Ledger::thumbnails_dir`]), by file name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thumbnail: Option<String>,
}

impl LedgerEntry {
    /// The first non-finite field, if any.
    fn non_finite(&self) -> Option<&'static str> {
        let scalars = [
            ("x_m", self.x_m),
            ("y_m", self.y_m),
            ("w_m", self.w_m),
            ("h_m", self.h_m),
            ("height_m", self.height_m),
            ("grip_width_m", self.grip_width_m),
            ("robot_time_s", self.robot_time_s),
        ];
        scalars
            .iter()
            .find(|(_, v)| !v.is_finite())
            .map(|(k, _)| *k)
            .or_else(|| (!self.place_pose.iter().all(|v| v.is_finite())).then_some("place_pose"))
            .or_else(|| (!self.picked_at_m.iter().all(|v| v.is_finite())).then_some("picked_at_m"))
            .or_else(|| {
                self.model_box_table_m
                    .is_some_and(|b| !b.iter().all(|v| v.is_finite()))
                    .then_some("model_box_table_m")
            })
    }
}

/// The thumbnail folder of the ledger at `path` (`<file name>.thumbs` beside it).
pub fn thumbnails_dir_of(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".thumbs");
    path.with_file_name(name)
}

/// How an object left the tray.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Removal {
    /// A person took it at the handover.
    #[default]
    HandedOver,
    /// A person cleared it from the tray by hand (`confirm-cleared`).
    Cleared,
    /// It slipped out of the jaws on its way to the handover.
    Dropped,
}

/// One journal line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Record {
    /// An attempt on the table starts.
    Picking {
        /// Attempt number in its run.
        attempt: usize,
        /// The grasp (table frame x, y), m.
        at_m: [f64; 2],
        /// Robot time, s.
        robot_time_s: f64,
    },
    /// The jaws hold an object.
    InHand {
        /// The object and the slot it goes to (id 0 = new from the table).
        entry: LedgerEntry,
    },
    /// An object lies in its slot.
    Placed {
        /// The entry.
        entry: LedgerEntry,
    },
    /// An object left the tray.
    Removed {
        /// Its id.
        id: u64,
        /// How.
        #[serde(default)]
        how: Removal,
    },
}

impl Record {
    /// The record in a few words (for the status line).
    pub fn describe(&self) -> String {
        match self {
            Record::Picking { attempt, at_m, .. } => format!(
                "picking attempt {} at ({:.3}, {:.3}) m",
                attempt + 1,
                at_m[0],
                at_m[1]
            ),
            Record::InHand { entry } if entry.id == 0 => format!(
                "in hand: {:.0} × {:.0} mm for slot ({:.0}, {:.0}) mm",
                entry.w_m * 1e3,
                entry.h_m * 1e3,
                entry.x_m * 1e3,
                entry.y_m * 1e3
            ),
            Record::InHand { entry } => format!("in hand: tray object {}", entry.id),
            Record::Placed { entry } => format!("placed: tray object {}", entry.id),
            Record::Removed { id, how } => format!(
                "removed: tray object {id} ({})",
                match how {
                    Removal::HandedOver => "handed over",
                    Removal::Cleared => "cleared by hand",
                    Removal::Dropped => "dropped on the way",
                }
            ),
        }
    }
}

/// Errors of the ledger journal.
#[derive(Debug, thiserror::Error)]
pub enum LedgerError {
    /// The file could not be opened, created or locked.
    #[error("unable to open the tray ledger {path} since {source}")]
    Open {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Another process holds the ledger.
    #[error(
        "unable to open the tray ledger {path} since another process holds its lock (one supervisor per tray)"
    )]
    Locked {
        /// File.
        path: PathBuf,
    },
    /// A record could not be written (durably).
    #[error("unable to write the tray ledger {path} since {source}")]
    Write {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A record holds a non-finite number.
    #[error("unable to write the tray ledger {path} since {field} is not a finite number")]
    NonFinite {
        /// File.
        path: PathBuf,
        /// Field.
        field: &'static str,
    },
    /// A complete line is not a record.
    #[error("unable to read the tray ledger {path} at line {line} since {reason}")]
    Corrupt {
        /// File.
        path: PathBuf,
        /// Line (1-based).
        line: usize,
        /// Why.
        reason: String,
    },
}

/// What replaying a journal yields.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Replay {
    /// Objects on the tray, in placement order.
    pub on_tray: Vec<LedgerEntry>,
    /// The object in the jaws per the last records, if any.
    pub in_hand: Option<LedgerEntry>,
    /// Records in the file.
    pub records: usize,
    /// The last record.
    pub last: Option<Record>,
    /// The id the next placement gets.
    pub next_id: u64,
    /// Every placement ever recorded (for the tray picture).
    pub placed_history: Vec<LedgerEntry>,
    /// Bytes of a torn or NUL-filled tail after the last complete record.
    pub torn_bytes: u64,
    /// Length of the file up to the last complete record.
    pub good_len: u64,
}

impl Replay {
    fn apply(&mut self, r: Record) {
        match &r {
            Record::Picking { .. } => self.in_hand = None,
            Record::InHand { entry } => {
                if entry.id != 0 {
                    self.on_tray.retain(|e| e.id != entry.id);
                }
                self.in_hand = Some(entry.clone());
            }
            Record::Placed { entry } => {
                self.next_id = self.next_id.max(entry.id.saturating_add(1));
                self.on_tray.retain(|e| e.id != entry.id);
                self.on_tray.push(entry.clone());
                self.placed_history.push(entry.clone());
                self.in_hand = None;
            }
            Record::Removed { id, .. } => {
                self.on_tray.retain(|e| e.id != *id);
                if self.in_hand.as_ref().is_some_and(|e| e.id == *id) {
                    self.in_hand = None;
                }
            }
        }
        self.records += 1;
        self.last = Some(r);
    }

    /// Replays journal bytes (`path` names them in errors).
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Replay, LedgerError> {
        let mut r = Replay {
            next_id: 1,
            ..Replay::default()
        };
        // Complete lines end with '\n'; what follows the last one is a torn tail.
        let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        let mut good = 0usize;
        let mut offset = 0usize;
        let lines: Vec<&[u8]> = bytes[..complete].split_inclusive(|&b| b == b'\n').collect();
        for (i, raw) in lines.iter().enumerate() {
            let start = offset;
            offset += raw.len();
            let text = &raw[..raw.len() - 1];
            if text.iter().all(|&b| b == b' ' || b == b'\r' || b == b'\t') {
                good = offset;
                continue;
            }
            if text.contains(&0) {
                // A NUL-filled block (the file system grew the file, the data never came):
                // acceptable only as the tail.
                if lines[i..]
                    .iter()
                    .all(|l| l.iter().all(|&b| b == 0 || b == b'\n'))
                {
                    good = start;
                    break;
                }
                return Err(LedgerError::Corrupt {
                    path: path.to_path_buf(),
                    line: i + 1,
                    reason: "NUL bytes inside the journal".into(),
                });
            }
            let rec: Record = serde_json::from_slice(text).map_err(|e| LedgerError::Corrupt {
                path: path.to_path_buf(),
                line: i + 1,
                reason: e.to_string(),
            })?;
            if let Record::Placed { entry } = &rec
                && entry.id == u64::MAX
            {
                // the next placement would get this id again (and replace this object)
                return Err(LedgerError::Corrupt {
                    path: path.to_path_buf(),
                    line: i + 1,
                    reason: format!("placement id {} leaves no id for the next one", entry.id),
                });
            }
            r.apply(rec);
            good = offset;
        }
        r.good_len = good as u64;
        r.torn_bytes = (bytes.len() - good) as u64;
        Ok(r)
    }

    /// Replays the journal at `path` without opening it for writing (missing = empty).
    pub fn read(path: &Path) -> Result<Replay, LedgerError> {
        match std::fs::read(path) {
            Ok(b) => Self::from_bytes(&b, path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Replay {
                next_id: 1,
                ..Replay::default()
            }),
            Err(source) => Err(LedgerError::Open {
                path: path.to_path_buf(),
                source,
            }),
        }
    }

    /// The JSON `supervisor ledger show --json` prints.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "on_tray": self.on_tray,
            "in_hand": self.in_hand,
            "records": self.records,
            "torn_bytes": self.torn_bytes,
            "last": self.last,
            "next_id": self.next_id,
        })
    }
}

/// The journal, open for appending, and the state it describes.
pub struct Ledger {
    path: PathBuf,
    file: File,
    state: Replay,
}

impl Ledger {
    /// Opens (creating if needed) and replays the journal at `path`, truncating a torn tail.
    pub fn open(path: &Path) -> Result<Ledger, LedgerError> {
        let open_err = |source| LedgerError::Open {
            path: path.to_path_buf(),
            source,
        };
        let dir = path
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .map(Path::to_path_buf);
        if let Some(d) = &dir {
            std::fs::create_dir_all(d).map_err(open_err)?;
        }
        let created = !path.exists();
        let mut file = OpenOptions::new()
            .create(true)
            .read(true)
            .write(true)
            .truncate(false)
            .open(path)
            .map_err(open_err)?;
        // SAFETY: flock on our own open descriptor.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let e = std::io::Error::last_os_error();
            return Err(if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
                LedgerError::Locked {
                    path: path.to_path_buf(),
                }
            } else {
                open_err(e)
            });
        }
        if created {
            let d = dir.unwrap_or_else(|| PathBuf::from("."));
            File::open(&d)
                .and_then(|f| f.sync_all())
                .map_err(open_err)?;
        }
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(open_err)?;
        let state = Replay::from_bytes(&bytes, path)?;
        if state.torn_bytes > 0 {
            tracing::warn!(
                ledger = %path.display(),
                torn_bytes = state.torn_bytes,
                "truncating a torn or NUL-filled tail of the tray ledger back to its last complete record"
            );
            file.set_len(state.good_len).map_err(open_err)?;
            file.sync_all().map_err(open_err)?;
        }
        file.seek(SeekFrom::Start(state.good_len))
            .map_err(open_err)?;
        Ok(Ledger {
            path: path.to_path_buf(),
            file,
            state,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The folder of the objects' thumbnails: `<ledger file>.thumbs` beside the journal.
    pub fn thumbnails_dir(&self) -> PathBuf {
        thumbnails_dir_of(&self.path)
    }

    /// Keeps a thumbnail (PNG bytes) as `name` in [`Ledger::thumbnails_dir`], durably (the file
    /// and the folder fsynced, written under a temporary name and renamed), before a record names
    /// it.
    pub fn keep_thumbnail(&self, name: &str, png: &[u8]) -> Result<(), LedgerError> {
        let dir = self.thumbnails_dir();
        let write_err = |source| LedgerError::Write {
            path: dir.join(name),
            source,
        };
        if name.contains('/') || name.starts_with('.') {
            return Err(write_err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "a thumbnail's name is a plain file name",
            )));
        }
        std::fs::create_dir_all(&dir).map_err(write_err)?;
        let tmp = dir.join(format!(".{name}.tmp"));
        let mut f = File::create(&tmp).map_err(write_err)?;
        f.write_all(png)
            .and_then(|_| f.sync_all())
            .map_err(write_err)?;
        std::fs::rename(&tmp, dir.join(name)).map_err(write_err)?;
        File::open(&dir)
            .and_then(|d| d.sync_all())
            .map_err(write_err)?;
        Ok(())
    }

    /// Objects on the tray, in placement order.
    pub fn entries(&self) -> &[LedgerEntry] {
        &self.state.on_tray
    }

    /// What the journal says about the tray and the jaws.
    pub fn replay(&self) -> &Replay {
        &self.state
    }

    /// The id the next placement gets.
    pub fn next_id(&self) -> u64 {
        self.state.next_id
    }

    fn append(&mut self, rec: Record) -> Result<(), LedgerError> {
        let field = match &rec {
            Record::InHand { entry } | Record::Placed { entry } => entry.non_finite(),
            Record::Picking {
                at_m, robot_time_s, ..
            } => (!(at_m.iter().all(|v| v.is_finite()) && robot_time_s.is_finite()))
                .then_some("at_m/robot_time_s"),
            Record::Removed { .. } => None,
        };
        if let Some(field) = field {
            return Err(LedgerError::NonFinite {
                path: self.path.clone(),
                field,
            });
        }
        let mut text = serde_json::to_string(&rec).expect("ledger records serialise");
        text.push('\n');
        let written = self
            .file
            .write_all(text.as_bytes())
            .and_then(|()| self.file.sync_data());
        if let Err(source) = written {
            // Cut the partial record off again, so the next one starts on a fresh line.
            let _ = self.file.set_len(self.state.good_len);
            let _ = self.file.seek(SeekFrom::Start(self.state.good_len));
            let _ = self.file.sync_data();
            return Err(LedgerError::Write {
                path: self.path.clone(),
                source,
            });
        }
        self.state.good_len += text.len() as u64;
        self.state.apply(rec);
        Ok(())
    }

    /// Journals the start of a pick on the table.
    pub fn picking(
        &mut self,
        attempt: usize,
        at_m: [f64; 2],
        robot_time_s: f64,
    ) -> Result<(), LedgerError> {
        self.append(Record::Picking {
            attempt,
            at_m,
            robot_time_s,
        })
    }

    /// Journals that the jaws hold `entry` (id 0: new from the table, else a tray object).
    pub fn in_hand(&mut self, entry: LedgerEntry) -> Result<(), LedgerError> {
        self.append(Record::InHand { entry })
    }

    /// Journals a placement (durable when this returns); a new object (id 0) gets the next id.
    pub fn placed(&mut self, mut entry: LedgerEntry) -> Result<u64, LedgerError> {
        if entry.id == 0 {
            entry.id = self.state.next_id;
        }
        let id = entry.id;
        self.append(Record::Placed { entry })?;
        Ok(id)
    }

    /// Journals that an object left the tray.
    pub fn removed(&mut self, id: u64, how: Removal) -> Result<(), LedgerError> {
        self.append(Record::Removed { id, how })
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
            model_box_table_m: None,
            thumbnail: None,
        }
    }

    fn temp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tidyarm-ledger-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d.join("ledger.jsonl")
    }

    #[test]
    fn a_reopened_ledger_replays_placements_removals_and_the_jaws() {
        let p = temp("replay");
        {
            let mut l = Ledger::open(&p).unwrap();
            l.picking(0, [0.0, 0.1], 1.0).unwrap();
            l.in_hand(entry(0.01)).unwrap();
            let a = l.placed(entry(0.01)).unwrap();
            l.placed(entry(0.12)).unwrap();
            l.removed(a, Removal::HandedOver).unwrap();
            l.picking(2, [0.1, 0.1], 9.0).unwrap();
            l.in_hand(entry(0.2)).unwrap();
        }
        let l = Ledger::open(&p).unwrap();
        let xs: Vec<f64> = l.entries().iter().map(|e| e.x_m).collect();
        assert_eq!(xs, vec![0.12]);
        assert_eq!(l.next_id(), 3);
        assert_eq!(l.replay().in_hand.as_ref().map(|e| e.x_m), Some(0.2));
        assert_eq!(l.replay().records, 7);
        // Unpacking a tray object takes it off the tray into the jaws.
        drop(l);
        let mut l = Ledger::open(&p).unwrap();
        let mut e = l.entries()[0].clone();
        e.robot_time_s = 20.0;
        l.in_hand(e.clone()).unwrap();
        assert!(l.entries().is_empty());
        l.placed(e).unwrap();
        assert_eq!(l.entries().len(), 1, "put back under its own id");
        assert_eq!(l.next_id(), 3);
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }

    #[test]
    fn a_writer_killed_at_any_byte_leaves_the_state_after_its_last_whole_record() {
        // A SIGKILL between any two records, or inside one: the journal cut at every byte
        // replays to what the whole records before the cut say, and opens for the next record.
        let p = temp("cut");
        let mut states: Vec<(usize, Vec<u64>, Option<f64>)> = Vec::new();
        let mut ends: Vec<u64> = Vec::new();
        {
            let mut l = Ledger::open(&p).unwrap();
            let mut note = |l: &Ledger| {
                ends.push(std::fs::metadata(&p).unwrap().len());
                states.push((
                    l.replay().records,
                    l.entries().iter().map(|e| e.id).collect(),
                    l.replay().in_hand.as_ref().map(|e| e.x_m),
                ));
            };
            l.picking(0, [0.0, 0.1], 1.0).unwrap();
            note(&l);
            l.in_hand(entry(0.01)).unwrap();
            note(&l);
            let a = l.placed(entry(0.01)).unwrap();
            note(&l);
            l.picking(1, [0.1, 0.1], 4.0).unwrap();
            note(&l);
            l.in_hand(entry(0.12)).unwrap();
            note(&l);
            l.placed(entry(0.12)).unwrap();
            note(&l);
            l.removed(a, Removal::HandedOver).unwrap();
            note(&l);
        }
        let whole = std::fs::read(&p).unwrap();
        let cut = p.with_file_name("cut.jsonl");
        for n in 0..=whole.len() as u64 {
            std::fs::write(&cut, &whole[..n as usize]).unwrap();
            let k = ends.iter().filter(|e| **e <= n).count();
            let mut l = Ledger::open(&cut).unwrap_or_else(|e| panic!("cut at {n}: {e}"));
            let got = (
                l.replay().records,
                l.entries().iter().map(|e| e.id).collect::<Vec<_>>(),
                l.replay().in_hand.as_ref().map(|e| e.x_m),
            );
            let want = if k == 0 {
                (0, Vec::new(), None)
            } else {
                states[k - 1].clone()
            };
            assert_eq!(got, want, "cut at byte {n}");
            l.picking(9, [0.2, 0.2], 20.0).unwrap();
            drop(l);
            let again = Ledger::open(&cut).unwrap();
            assert_eq!(
                again.replay().records,
                want.0 + 1,
                "cut at byte {n}: appended cleanly"
            );
        }
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }

    #[test]
    fn a_torn_tail_is_cut_off_and_the_next_record_starts_clean() {
        let p = temp("torn");
        {
            let mut l = Ledger::open(&p).unwrap();
            l.placed(entry(0.01)).unwrap();
        }
        let good = std::fs::metadata(&p).unwrap().len();
        let torn = b"{\"op\":\"placed\",\"entry\":{\"id\":2,\"x_m\":0.";
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(torn).unwrap();
        drop(f);
        let r = Replay::read(&p).unwrap();
        assert_eq!(r.torn_bytes, torn.len() as u64);
        {
            let mut l = Ledger::open(&p).unwrap();
            assert_eq!(l.entries().len(), 1);
            assert_eq!(
                std::fs::metadata(&p).unwrap().len(),
                good,
                "truncated on open"
            );
            l.placed(entry(0.2)).unwrap();
        }
        let l = Ledger::open(&p).unwrap();
        assert_eq!(
            l.entries().len(),
            2,
            "the record after the torn one is intact"
        );
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }

    #[test]
    fn a_nul_filled_tail_is_cut_off_but_nuls_inside_are_corruption() {
        let p = temp("nul");
        {
            let mut l = Ledger::open(&p).unwrap();
            l.placed(entry(0.01)).unwrap();
        }
        let mut bytes = std::fs::read(&p).unwrap();
        let good = bytes.len();
        bytes.extend(std::iter::repeat_n(0u8, 4096));
        bytes.push(b'\n');
        bytes.extend(std::iter::repeat_n(0u8, 100));
        std::fs::write(&p, &bytes).unwrap();
        let l = Ledger::open(&p).unwrap();
        assert_eq!(l.entries().len(), 1);
        drop(l);
        assert_eq!(std::fs::metadata(&p).unwrap().len() as usize, good);
        // NULs followed by a real record: not a tail, corruption.
        let mut bytes = std::fs::read(&p).unwrap();
        bytes.extend([0u8, 0, b'\n']);
        bytes.extend(std::fs::read(&p).unwrap());
        std::fs::write(&p, &bytes).unwrap();
        let e = Ledger::open(&p).err().expect("corrupt").to_string();
        assert!(e.contains("line 2") && e.contains("NUL"), "{e}");
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }

    #[test]
    fn a_bad_line_is_named_and_non_finite_values_are_refused() {
        let p = temp("bad");
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, "{\"op\":\"placed\"}\n{\"op\":\"removed\",\"id\":1}\n").unwrap();
        let e = Ledger::open(&p).err().expect("a corrupt line").to_string();
        assert!(e.contains("line 1"), "{e}");
        assert!(e.contains(&p.display().to_string()), "{e}");
        std::fs::remove_file(&p).unwrap();
        let mut l = Ledger::open(&p).unwrap();
        let mut bad = entry(0.01);
        bad.height_m = f64::NAN;
        let e = l.placed(bad).unwrap_err().to_string();
        assert!(e.contains("height_m"), "{e}");
        assert!(l.entries().is_empty());
        assert_eq!(std::fs::metadata(&p).unwrap().len(), 0, "nothing written");
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }

    #[test]
    fn the_largest_placement_ids_neither_overflow_nor_repeat() {
        // found by the ledger_replay fuzz target: `id + 1` overflowed on replay
        let line = |id: u64| {
            let e = LedgerEntry { id, ..entry(0.01) };
            format!(
                "{}\n",
                serde_json::to_string(&Record::Placed { entry: e }).unwrap()
            )
        };
        let r = Replay::from_bytes(line(u64::MAX - 1).as_bytes(), Path::new("l")).unwrap();
        assert_eq!(r.next_id, u64::MAX);
        let Err(e) = Replay::from_bytes(line(u64::MAX).as_bytes(), Path::new("l")) else {
            panic!("a placement id of u64::MAX was accepted");
        };
        let e = e.to_string();
        assert!(
            e.contains("line 1") && e.contains("no id for the next"),
            "{e}"
        );
    }

    #[test]
    fn a_second_writer_is_refused() {
        let p = temp("lock");
        let _a = Ledger::open(&p).unwrap();
        let e = Ledger::open(&p).err().expect("locked");
        assert!(matches!(e, LedgerError::Locked { .. }), "{e}");
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }

    #[test]
    fn a_failed_append_leaves_no_partial_record() {
        // /dev/full fails every write with ENOSPC; a ledger there must report it and keep its
        // state unchanged.
        let p = temp("full");
        let mut l = Ledger::open(&p).unwrap();
        l.placed(entry(0.01)).unwrap();
        let full = OpenOptions::new().write(true).open("/dev/full").unwrap();
        let real = std::mem::replace(&mut l.file, full);
        let e = l.placed(entry(0.2)).unwrap_err().to_string();
        assert!(e.contains("unable to write"), "{e}");
        assert_eq!(l.entries().len(), 1);
        l.file = real;
        l.placed(entry(0.3)).unwrap();
        drop(l);
        let l = Ledger::open(&p).unwrap();
        let xs: Vec<f64> = l.entries().iter().map(|e| e.x_m).collect();
        assert_eq!(xs, vec![0.01, 0.3]);
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }
}
