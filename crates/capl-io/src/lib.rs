//! Atomic file writes, the one way every capl output (datasets, recordings, model files,
//! figures, reports) reaches the disk.
//!
//! [`AtomicFile::create`] makes a temporary file beside the target, created exclusively
//! (`O_EXCL`: never through a planted symlink) and named `.{target name}.tmp-{pid}-{random}`;
//! the caller writes it; [`AtomicFile::commit`] flushes it to the disk (`fsync`), renames it
//! over the target and syncs the directory. Until then the target keeps its old content, so a
//! crash, an error or a signal never leaves a half-written output. An `AtomicFile` dropped
//! without `commit` removes its temporary file.
//!
//! Temporary files outlive their process only if it is killed before it can clean up:
//! - [`remove_temporary_files`] removes the files of the writes in progress; a program's
//!   SIGINT/SIGTERM handler calls it before exiting;
//! - each [`AtomicFile::create`] first removes the temporary files of earlier writes to the
//!   same target whose process is gone (`kill -9`, a power loss; Linux, where `/proc` says
//!   which processes live).
//!
//! A symlinked target is written through: the link's final target is replaced and the link
//! stays. Errors name the file and say when the disk is full.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use tempfile::NamedTempFile;

/// A failed write.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {step}: {}", describe(source))]
pub struct WriteError {
    /// The target.
    pub path: PathBuf,
    /// What was being done (`"creating a temporary file beside it"`, `"writing"`, ...).
    pub step: &'static str,
    /// The system's error.
    #[source]
    pub source: std::io::Error,
}

impl WriteError {
    /// Whether the write failed because the disk (or the user's quota) is full.
    pub fn is_disk_full(&self) -> bool {
        is_disk_full(&self.source)
    }
}

/// Whether `e` says the disk or the quota is full.
pub fn is_disk_full(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded
    ) || matches!(e.raw_os_error(), Some(28 | 122))
}

/// `e` for a message, naming a full disk as such.
pub fn describe(e: &std::io::Error) -> String {
    if is_disk_full(e) {
        format!("the disk is full ({e}): free some space or write to another disk")
    } else {
        e.to_string()
    }
}

/// A file being written atomically (see the crate docs).
#[derive(Debug)]
pub struct AtomicFile {
    tmp: NamedTempFile,
    target: PathBuf,
    _in_flight: InFlight,
}

impl AtomicFile {
    /// Starts writing `target`: removes stale temporary files of dead processes, creates the
    /// temporary file (same directory and extension as the target's final path, permissions of
    /// an existing target or the default for new files).
    ///
    /// # Errors
    /// [`WriteError`] when the directory is missing or not writable.
    pub fn create(target: impl AsRef<Path>) -> Result<Self, WriteError> {
        let given = target.as_ref();
        // Through a symlink: write beside, and rename over, what it points to.
        let target = std::fs::canonicalize(given)
            .ok()
            .filter(|p| p.is_file())
            .unwrap_or_else(|| given.to_owned());
        let fail = |step, source| WriteError {
            path: given.to_owned(),
            step,
            source,
        };
        remove_stale_temporaries(&target);
        let dir = parent_dir(&target);
        let prefix = temp_prefix(&target);
        let suffix = target
            .extension()
            .map_or_else(String::new, |e| format!(".{}", e.to_string_lossy()));
        let mut builder = tempfile::Builder::new();
        let prefix = format!("{prefix}{}-", std::process::id());
        builder.prefix(&prefix).suffix(&suffix).rand_bytes(6);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&target)
                .map(|m| m.permissions().mode() & 0o7777)
                .unwrap_or(0o666);
            builder.permissions(std::fs::Permissions::from_mode(mode));
        }
        // Created and registered under the registry's lock, so that a signal handler's
        // cleanup either sees the file or runs before it exists (and then refuses it).
        let mut registry = IN_FLIGHT.lock().unwrap_or_else(|p| p.into_inner());
        if EXITING.load(std::sync::atomic::Ordering::SeqCst) {
            return Err(fail(
                "creating a temporary file beside it",
                std::io::Error::new(
                    std::io::ErrorKind::Interrupted,
                    "the program is exiting on a signal",
                ),
            ));
        }
        let tmp = builder
            .tempfile_in(&dir)
            .map_err(|e| fail("creating a temporary file beside it", e))?;
        registry.push(tmp.path().to_owned());
        drop(registry);
        let in_flight = InFlight(tmp.path().to_owned());
        Ok(Self {
            tmp,
            target,
            _in_flight: in_flight,
        })
    }

    /// The temporary file, to write into.
    pub fn file(&mut self) -> &mut File {
        self.tmp.as_file_mut()
    }

    /// The temporary file's path, for writers that open a path themselves (it exists and has
    /// the target's extension).
    pub fn temp_path(&self) -> &Path {
        self.tmp.path()
    }

    /// The file that [`commit`](Self::commit) replaces (a symlink's final target).
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Syncs the temporary file to the disk, renames it over the target and syncs the
    /// directory.
    ///
    /// # Errors
    /// [`WriteError`]; the temporary file is removed and the target keeps its old content.
    pub fn commit(self) -> Result<(), WriteError> {
        let Self {
            tmp,
            target,
            _in_flight,
        } = self;
        let fail = |step, source| WriteError {
            path: target.clone(),
            step,
            source,
        };
        tmp.as_file()
            .sync_all()
            .map_err(|e| fail("flushing it to the disk", e))?;
        tmp.persist(&target)
            .map_err(|e| fail("moving the written file into place", e.error))?;
        // The rename itself is durable once the directory is synced (not possible everywhere).
        if let Ok(d) = File::open(parent_dir(&target)) {
            let _ = d.sync_all();
        }
        Ok(())
    }
}

/// Writes `bytes` to `path` atomically.
///
/// # Errors
/// [`WriteError`] naming the path and the step that failed.
pub fn write_file(path: impl AsRef<Path>, bytes: &[u8]) -> Result<(), WriteError> {
    write_with(path, |f| f.write_all(bytes))
}

/// Writes `path` atomically through a buffered writer that `body` fills.
///
/// # Errors
/// [`WriteError`] naming the path; `body`'s error is reported as the writing step.
pub fn write_with(
    path: impl AsRef<Path>,
    body: impl FnOnce(&mut std::io::BufWriter<&mut File>) -> std::io::Result<()>,
) -> Result<(), WriteError> {
    let path = path.as_ref();
    let mut out = AtomicFile::create(path)?;
    let written = {
        let mut w = std::io::BufWriter::new(out.file());
        body(&mut w).and_then(|()| w.flush())
    };
    written.map_err(|source| WriteError {
        path: path.to_owned(),
        step: "writing",
        source,
    })?;
    out.commit()
}

fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

fn temp_prefix(path: &Path) -> String {
    let name = path
        .file_name()
        .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
    format!(".{name}.tmp-")
}

/// Temporary files being written now, for [`remove_temporary_files`].
static IN_FLIGHT: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Registers a temporary file for its lifetime.
#[derive(Debug)]
struct InFlight(PathBuf);

/// Set by [`exit_removing_temporary_files`]: no temporary file is created after it.
static EXITING: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

impl Drop for InFlight {
    fn drop(&mut self) {
        if let Ok(mut v) = IN_FLIGHT.lock() {
            v.retain(|p| p != &self.0);
        }
    }
}

/// Removes the temporary files of the writes in progress (their targets are untouched): what
/// a program's SIGINT/SIGTERM handler calls before exiting, so an interrupted write leaves
/// nothing behind. Safe to call from any thread.
pub fn remove_temporary_files() {
    // A blocking lock: the handlers this is for run on a thread of their own (signal-hook's
    // iterator), never inside the interrupted code, and registration holds it only to create
    // one file.
    let v = IN_FLIGHT.lock().unwrap_or_else(|p| p.into_inner());
    for p in v.iter() {
        let _ = std::fs::remove_file(p);
    }
}

/// What a program's SIGINT/SIGTERM handler (on a thread of its own) calls: removes the
/// temporary files of the writes in progress, makes every later [`AtomicFile::create`] fail
/// (so a write starting while the process exits leaves nothing either), and exits with `code`.
pub fn exit_removing_temporary_files(code: i32) -> ! {
    {
        let v = IN_FLIGHT.lock().unwrap_or_else(|p| p.into_inner());
        EXITING.store(true, std::sync::atomic::Ordering::SeqCst);
        for p in v.iter() {
            let _ = std::fs::remove_file(p);
        }
    }
    std::process::exit(code)
}

/// Removes temporary files of earlier writes to `path` whose process is gone. Linux only
/// (it reads `/proc`).
fn remove_stale_temporaries(path: &Path) {
    if !cfg!(target_os = "linux") {
        return;
    }
    let prefix = temp_prefix(path);
    let Ok(entries) = std::fs::read_dir(parent_dir(path)) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name
            .to_str()
            .and_then(|n| n.strip_prefix(&prefix))
            .and_then(|rest| rest.split(['-', '.']).next())
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `remove_temporary_files` removes every write in progress of the process, the other
    /// tests' too: each test holds this lock while it writes.
    static WRITES: std::sync::Mutex<()> = std::sync::Mutex::new(());

    fn writes() -> std::sync::MutexGuard<'static, ()> {
        WRITES
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("capl-io-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_failed_write_keeps_the_old_file_and_leaves_nothing() {
        let _writes = writes();
        let dir = scratch("failed");
        let path = dir.join("out.json");
        write_file(&path, b"old").unwrap();
        let e = write_with(&path, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("boom"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("out.json") && e.to_string().contains("boom"));
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(entries(&dir), ["out.json"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_full_disk_is_named() {
        let _writes = writes();
        let dir = scratch("full");
        let path = dir.join("model.json");
        let e = write_with(&path, |_| Err(std::io::Error::from_raw_os_error(28))).unwrap_err();
        assert!(e.is_disk_full());
        assert!(e.to_string().contains("the disk is full"), "{e}");
        assert!(entries(&dir).is_empty());
        let other = std::io::Error::from_raw_os_error(13);
        assert!(!describe(&other).contains("disk is full"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn temporary_files_of_dead_processes_are_removed_and_live_ones_kept() {
        let _writes = writes();
        let dir = scratch("stale");
        let path = dir.join("fig.png");
        // pid_max is at most 2^22: 4194303 is never alive; this process is.
        let dead = dir.join(".fig.png.tmp-4194303-abcdef.png");
        let old_style = dir.join(".fig.png.tmp-4194302");
        let live = dir.join(format!(".fig.png.tmp-{}-zzzzzz.png", std::process::id()));
        let other = dir.join(".other.png.tmp-4194303-abcdef.png");
        for p in [&dead, &old_style, &live, &other] {
            std::fs::write(p, b"x").unwrap();
        }
        write_file(&path, b"png").unwrap();
        let left = entries(&dir);
        assert!(
            !left
                .iter()
                .any(|n| n.contains("4194303-abcdef.png") && n.starts_with(".fig"))
        );
        assert!(!left.iter().any(|n| n.contains("4194302")));
        assert!(left.contains(&live.file_name().unwrap().to_string_lossy().into_owned()));
        assert!(left.contains(&".other.png.tmp-4194303-abcdef.png".to_owned()));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_temporary_file_has_the_extension_and_goes_on_signal_cleanup() {
        let _writes = writes();
        let dir = scratch("inflight");
        let path = dir.join("fig.svg");
        let out = AtomicFile::create(&path).unwrap();
        let tmp = out.temp_path().to_owned();
        assert_eq!(tmp.extension().unwrap(), "svg");
        assert!(tmp.exists());
        remove_temporary_files();
        assert!(!tmp.exists());
        drop(out);
        assert!(entries(&dir).is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[cfg(unix)]
    #[test]
    fn symlinks_are_written_through_and_permissions_kept() {
        let _writes = writes();
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("link");
        let real = dir.join("real.json");
        let link = dir.join("link.json");
        write_file(&real, b"old").unwrap();
        std::fs::set_permissions(&real, std::fs::Permissions::from_mode(0o640)).unwrap();
        std::os::unix::fs::symlink(&real, &link).unwrap();
        write_file(&link, b"new").unwrap();
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read(&real).unwrap(), b"new");
        let mode = std::fs::metadata(&real).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o640);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_missing_directory_is_named() {
        let _writes = writes();
        let e = write_file("/nonexistent-capl-dir/x.json", b"x").unwrap_err();
        assert!(
            e.to_string().contains("/nonexistent-capl-dir/x.json"),
            "{e}"
        );
    }
}
