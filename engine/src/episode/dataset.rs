//! A folder of episodes is a dataset: an index with filters and statistics, and the
//! verification status of each episode.
//!
//! Verification changes never rewrite the media: they go to the sidecar file
//! `verification.json` in the dataset folder (`{"<file name>": {"status": "accepted", "note":
//! "…", "updated_unix_s": …}}`), written atomically (temporary file + rename). The sidecar
//! overrides the status recorded in each episode's metadata; deleting it restores the recorded
//! values. Rejected episodes stay on disk.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::reader::EpisodeInfo;
use super::{EpisodeError, EpisodeReader, Source, Verification};
use crate::tool::ToolCategory;

/// Name of the verification sidecar in a dataset folder.
pub const SIDECAR: &str = "verification.json";

/// One entry of the sidecar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerificationEntry {
    /// The status.
    pub status: Verification,
    /// The reviewer's note.
    #[serde(default)]
    pub note: String,
    /// When it was set (s since the Unix epoch).
    #[serde(default)]
    pub updated_unix_s: u64,
}

/// One episode of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetEntry {
    /// File name inside the folder.
    pub file: String,
    /// What it holds.
    pub info: EpisodeInfo,
    /// Current verification (sidecar, else as recorded).
    pub verification: Verification,
    /// Current note.
    pub note: String,
}

/// An episode that could not be read (kept in the index so nothing goes unnoticed).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BadEpisode {
    /// File name.
    pub file: String,
    /// Why.
    pub error: String,
}

/// Filters for [`Dataset::filter`]; `None` matches everything.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Filter {
    /// Task name.
    pub task: Option<String>,
    /// Tool category.
    pub tool: Option<ToolCategory>,
    /// Source.
    pub source: Option<Source>,
    /// Verification status.
    pub verification: Option<Verification>,
}

/// Counts and durations of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct DatasetStats {
    /// Readable episodes.
    pub episodes: usize,
    /// Unreadable files.
    pub bad_files: usize,
    /// Total duration (s).
    pub total_duration_s: f64,
    /// Episodes per tool category.
    pub per_tool: BTreeMap<String, usize>,
    /// Episodes per source.
    pub per_source: BTreeMap<String, usize>,
    /// Episodes per verification status.
    pub per_verification: BTreeMap<String, usize>,
    /// Per tool category: (rejected, reviewed) — the paper's discard table.
    pub discard_per_tool: BTreeMap<String, (usize, usize)>,
}

/// The serde name of a unit enum value (e.g. `needs_review`).
fn serde_name(value: &impl Serialize) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

/// An indexed folder of episodes.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The folder.
    pub root: PathBuf,
    /// Readable episodes, by file name.
    pub entries: Vec<DatasetEntry>,
    /// Files ending in `.mcap` that could not be read.
    pub bad: Vec<BadEpisode>,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> EpisodeError + '_ {
    move |source| EpisodeError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Reads the sidecar of a folder (empty when absent).
pub fn read_sidecar(root: &Path) -> Result<BTreeMap<String, VerificationEntry>, EpisodeError> {
    let path = root.join(SIDECAR);
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text).map_err(|e| EpisodeError::Metadata {
            path,
            message: e.to_string(),
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(BTreeMap::new()),
        Err(source) => Err(EpisodeError::Io { path, source }),
    }
}

/// Sets the verification of `file` in the dataset folder `root` (sidecar only; the episode
/// file is not touched).
pub fn set_verification(root: &Path, file: &str, status: Verification, note: &str) -> Result<(), EpisodeError> {
    if !root.join(file).is_file() {
        return Err(EpisodeError::Io {
            path: root.join(file),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such episode in the dataset"),
        });
    }
    let mut sidecar = read_sidecar(root)?;
    let updated_unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    sidecar.insert(
        file.to_owned(),
        VerificationEntry {
            status,
            note: note.to_owned(),
            updated_unix_s,
        },
    );
    let path = root.join(SIDECAR);
    let tmp = root.join(format!(".{SIDECAR}.tmp"));
    let text = serde_json::to_string_pretty(&sidecar).map_err(|e| EpisodeError::Metadata {
        path: path.clone(),
        message: e.to_string(),
    })?;
    std::fs::write(&tmp, text).map_err(io(&tmp))?;
    std::fs::rename(&tmp, &path).map_err(io(&path))?;
    Ok(())
}

impl Dataset {
    /// Indexes every `*.mcap` directly inside `root`.
    pub fn open(root: impl AsRef<Path>) -> Result<Self, EpisodeError> {
        let root = root.as_ref().to_owned();
        let sidecar = read_sidecar(&root)?;
        let mut files: Vec<PathBuf> = std::fs::read_dir(&root)
            .map_err(io(&root))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "mcap") && p.is_file())
            .collect();
        files.sort();
        let mut entries = Vec::new();
        let mut bad = Vec::new();
        for path in files {
            let file = path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            match EpisodeReader::open(&path).and_then(|r| r.info()) {
                Ok(info) => {
                    let (verification, note) = match sidecar.get(&file) {
                        Some(v) => (v.status, v.note.clone()),
                        None => (info.meta.verification, info.meta.note.clone()),
                    };
                    entries.push(DatasetEntry {
                        file,
                        info,
                        verification,
                        note,
                    });
                }
                Err(e) => bad.push(BadEpisode {
                    file,
                    error: e.to_string(),
                }),
            }
        }
        Ok(Self { root, entries, bad })
    }

    /// Entries matching `filter`.
    pub fn filter<'a>(&'a self, filter: &'a Filter) -> impl Iterator<Item = &'a DatasetEntry> + 'a {
        self.entries.iter().filter(move |e| {
            filter.task.as_ref().is_none_or(|t| &e.info.meta.task == t)
                && filter.tool.is_none_or(|t| e.info.meta.tool == t)
                && filter.source.is_none_or(|s| e.info.meta.source == s)
                && filter.verification.is_none_or(|v| e.verification == v)
        })
    }

    /// Counts and durations.
    pub fn stats(&self) -> DatasetStats {
        let mut s = DatasetStats {
            episodes: self.entries.len(),
            bad_files: self.bad.len(),
            ..Default::default()
        };
        for e in &self.entries {
            s.total_duration_s += e.info.duration;
            *s.per_tool.entry(e.info.meta.tool.to_string()).or_default() += 1;
            *s.per_source.entry(serde_name(&e.info.meta.source)).or_default() += 1;
            *s.per_verification.entry(serde_name(&e.verification)).or_default() += 1;
            let d = s.discard_per_tool.entry(e.info.meta.tool.to_string()).or_default();
            if e.verification != Verification::NeedsReview {
                d.1 += 1;
            }
            if e.verification == Verification::Rejected {
                d.0 += 1;
            }
        }
        s
    }
}
