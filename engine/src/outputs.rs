//! Where commands write their results, so that every command can be run again.
//!
//! - [`new_run_folder`] makes a fresh `run_<UTC date>-<time>` folder for a command's default
//!   output (a second run in the same second gets `-2`, `-3`, …): reruns never collide.
//! - [`claim`] checks, before any work starts, which of the files a run would write already
//!   exist: it refuses with the list ([`OutputError::WouldOverwrite`]) or, when the user allowed
//!   it, removes them. A long run therefore never fails at its end on a file that was there
//!   before it began.
//! - [`write_atomic`] writes a report through a temporary file and a rename, so a crash leaves
//!   the old report or the new one, never half of one.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Errors of this module; each names the path.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A file or folder could not be created, written or removed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The run would overwrite files that exist already.
    #[error("{}", would_overwrite_message(existing))]
    WouldOverwrite {
        /// The files that exist, in the order the run would write them.
        existing: Vec<PathBuf>,
    },
}

fn would_overwrite_message(existing: &[PathBuf]) -> String {
    const SHOWN: usize = 3;
    let mut names: Vec<String> = existing.iter().take(SHOWN).map(|p| p.display().to_string()).collect();
    if existing.len() > SHOWN {
        names.push(format!("and {} more", existing.len() - SHOWN));
    }
    format!(
        "would overwrite {} existing file{}: {}",
        existing.len(),
        if existing.len() == 1 { "" } else { "s" },
        names.join(", ")
    )
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_owned(),
        source,
    }
}

/// What to do with files a run would write that exist already.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Overwrite {
    /// Refuse to start ([`OutputError::WouldOverwrite`]); the default.
    #[default]
    Refuse,
    /// Remove them before the run starts (the user asked for it).
    Replace,
}

impl Overwrite {
    /// `Replace` when `allowed`, else `Refuse` (the CLI's `--overwrite` flag).
    pub fn allowed(allowed: bool) -> Self {
        if allowed { Self::Replace } else { Self::Refuse }
    }
}

/// The name of a run folder started at `now`: `run_YYYYMMDD-HHMMSS` in UTC, which sorts by time.
pub fn run_name(now: jiff::Timestamp) -> String {
    stamped_name("run", now)
}

/// `<prefix>_YYYYMMDD-HHMMSS` in UTC.
fn stamped_name(prefix: &str, now: jiff::Timestamp) -> String {
    format!("{prefix}_{}", now.strftime("%Y%m%d-%H%M%S"))
}

/// Creates a new, empty run folder inside `parent` (created when missing) named by the current
/// time ([`run_name`]); when that name is taken, `-2`, `-3`, … is appended. Never reuses a folder.
pub fn new_run_folder(parent: &Path) -> Result<PathBuf, OutputError> {
    new_stamped_folder(parent, "run")
}

/// [`new_run_folder`] with another prefix than `run` (e.g. `bench_<date-time>`).
pub fn new_stamped_folder(parent: &Path, prefix: &str) -> Result<PathBuf, OutputError> {
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    let base = stamped_name(prefix, jiff::Timestamp::now());
    for n in 1..10_000u32 {
        let name = if n == 1 { base.clone() } else { format!("{base}-{n}") };
        let path = parent.join(name);
        match std::fs::create_dir(&path) {
            Ok(()) => return Ok(path),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(source) => return Err(OutputError::Io { path, source }),
        }
    }
    Err(OutputError::Io {
        path: parent.join(base),
        source: std::io::Error::new(std::io::ErrorKind::AlreadyExists, "no free run folder name"),
    })
}

/// The files of `planned` that exist already, in order.
pub fn existing(planned: &[PathBuf]) -> Vec<PathBuf> {
    planned
        .iter()
        .filter(|p| p.symlink_metadata().is_ok())
        .cloned()
        .collect()
}

/// Makes sure a run may write `planned`: with [`Overwrite::Refuse`] it fails, listing them, when
/// any exists; with [`Overwrite::Replace`] it removes the existing ones (files only: a folder in
/// the way is an error). Call it before the work starts.
pub fn claim(planned: &[PathBuf], overwrite: Overwrite) -> Result<(), OutputError> {
    let existing = existing(planned);
    if existing.is_empty() {
        return Ok(());
    }
    match overwrite {
        Overwrite::Refuse => Err(OutputError::WouldOverwrite { existing }),
        Overwrite::Replace => {
            for path in &existing {
                std::fs::remove_file(path).map_err(io(path))?;
            }
            Ok(())
        }
    }
}

/// Writes `bytes` to `path` atomically: into a temporary file in the same folder, flushed, then
/// renamed over `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut file = tempfile::NamedTempFile::new_in(dir).map_err(io(dir))?;
    file.write_all(bytes).map_err(io(path))?;
    file.as_file().sync_all().map_err(io(path))?;
    file.persist(path).map_err(|e| OutputError::Io {
        path: path.to_owned(),
        source: e.error,
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_names_sort_by_time() {
        let a = run_name("2026-12-17T03:05:09Z".parse().unwrap());
        let b = run_name("2026-12-17T13:00:00Z".parse().unwrap());
        assert_eq!(a, "run_20261217-030509");
        assert!(a < b);
    }

    #[test]
    fn run_folders_are_never_reused() {
        let dir = tempfile::tempdir().unwrap();
        let parent = dir.path().join("eval");
        let folders: Vec<PathBuf> = (0..3).map(|_| new_run_folder(&parent).unwrap()).collect();
        for (i, f) in folders.iter().enumerate() {
            assert!(f.is_dir());
            assert!(f.file_name().unwrap().to_string_lossy().starts_with("run_"));
            for g in &folders[i + 1..] {
                assert_ne!(f, g);
            }
        }
    }

    #[test]
    fn claim_refuses_or_replaces_existing_files() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
        std::fs::write(&b, "recorded").unwrap();
        let planned = vec![a.clone(), b.clone()];
        match claim(&planned, Overwrite::Refuse) {
            Err(OutputError::WouldOverwrite { existing }) => assert_eq!(existing, vec![b.clone()]),
            other => panic!("expected WouldOverwrite, got {other:?}"),
        }
        assert!(b.exists(), "refusing must not touch the file");
        let message = claim(&planned, Overwrite::Refuse).unwrap_err().to_string();
        assert!(
            message.contains("b.mcap") && message.contains("1 existing file"),
            "{message}"
        );
        claim(&planned, Overwrite::Replace).unwrap();
        assert!(!b.exists());
        claim(&planned, Overwrite::Refuse).unwrap();
    }

    #[test]
    fn the_message_lists_a_few_and_counts_the_rest() {
        let existing: Vec<PathBuf> = (0..5).map(|i| PathBuf::from(format!("f{i}"))).collect();
        let message = OutputError::WouldOverwrite { existing }.to_string();
        assert!(message.contains("5 existing files") && message.contains("f2") && message.contains("and 2 more"));
        assert!(!message.contains("f3"), "{message}");
    }

    #[test]
    fn atomic_writes_replace_whole_files() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("report.json");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "second");
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary file left"
        );
        let err = write_atomic(&dir.path().join("missing/report.json"), b"x").unwrap_err();
        assert!(err.to_string().contains("missing"), "{err}");
    }
}
