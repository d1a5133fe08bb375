//! Reading inputs and writing outputs without surprises.
//!
//! Inputs are read only from regular files and never past a size limit, so a FIFO, a device or
//! a huge file cannot hang or exhaust a run. Outputs replace only regular files (or, for a report
//! folder, a folder that holds a previous report), through a temporary beside the target that is
//! renamed into place, so a target appears whole or not at all. Temporaries are named
//! `.NAME.thumbgal-PID.tmp`: an interrupt (SIGINT, SIGTERM) removes this process's, and every
//! [`StagingDir::create`] those beside it of processes that died without cleaning up (SIGKILL).
//! The folders a staging folder's creation made for it go again when the run fails or is
//! interrupted; folders that were there before are never removed.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Write};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::{Component, Path, PathBuf};
use std::sync::Mutex;

/// Exit status after an interrupt: 128 + SIGINT, as shells report it.
pub const INTERRUPTED_EXIT_CODE: i32 = 130;

/// Marker between a temporary's target name and the PID of the process that made it.
const TEMPORARY_TAG: &str = ".thumbgal-";
const TEMPORARY_SUFFIX: &str = ".tmp";

/// Temporaries this process is writing; an interrupt removes them before the process exits.
static IN_PROGRESS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Folders this process created for staging folders not yet committed, deepest first within
/// each staging folder's list; an interrupt removes those that are empty once the temporaries
/// are gone.
static CREATED_FOLDERS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("{}: not a regular file (it is {kind}); thumbgal reads only regular files", path.display())]
    NotRegular { path: PathBuf, kind: &'static str },
    #[error("{}: {size} bytes, more than the limit of {limit} bytes", path.display())]
    TooLarge { path: PathBuf, size: u64, limit: u64 },
}

#[derive(Debug, thiserror::Error)]
pub enum OutputPathError {
    #[error("the output folder {} names no folder of its own (it ends in `.`, `..` or `/`), and the report replaces the folder it names whole; name one, e.g. `out`", .0.display())]
    NoFolderName(PathBuf),
    #[error("the output folder {} is the current folder or holds it, and the report replaces it whole; name a folder inside it, e.g. `out`", .0.display())]
    HoldsCurrentFolder(PathBuf),
}

/// Reads a whole regular file of at most `limit` bytes. The file is opened without blocking (a
/// FIFO would otherwise wait for a writer) and checked before anything is read.
pub fn read_regular(path: &Path, limit: u64) -> Result<Vec<u8>, InputError> {
    let (file, size) = open_regular(path)?;
    if size > limit {
        return Err(InputError::TooLarge { path: path.to_owned(), size, limit });
    }
    read_prefix(file, path, limit)
}

/// Reads at most `limit` bytes of a regular file (a glTF buffer's `byteLength`), however long the
/// file is.
pub fn read_regular_prefix(path: &Path, limit: u64) -> Result<Vec<u8>, InputError> {
    let (file, _) = open_regular(path)?;
    read_prefix(file, path, limit)
}

/// Opens a regular file and returns it with its size; anything else is refused.
fn open_regular(path: &Path) -> Result<(File, u64), InputError> {
    let io_error = |source| InputError::Io { path: path.to_owned(), source };
    let file = OpenOptions::new().read(true).custom_flags(libc::O_NONBLOCK).open(path).map_err(io_error)?;
    let meta = file.metadata().map_err(io_error)?;
    if !meta.is_file() {
        return Err(InputError::NotRegular { path: path.to_owned(), kind: file_kind(&meta.file_type()) });
    }
    Ok((file, meta.len()))
}

fn read_prefix(file: File, path: &Path, limit: u64) -> Result<Vec<u8>, InputError> {
    let mut bytes = Vec::new();
    // The file may grow between the check and the read: `take` holds the limit regardless.
    file.take(limit).read_to_end(&mut bytes).map_err(|source| InputError::Io { path: path.to_owned(), source })?;
    Ok(bytes)
}

fn file_kind(t: &fs::FileType) -> &'static str {
    if t.is_dir() {
        "a folder"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

/// Fails unless `path` is absent or a regular file (a symbolic link counts as what it points
/// to): writing over a device node or FIFO would replace it with a file.
pub fn check_replaceable_file(path: &Path) -> io::Result<()> {
    match fs::metadata(path) {
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
        Ok(meta) if meta.is_file() => Ok(()),
        Ok(meta) => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{} is {}; only a regular file is replaced", path.display(), file_kind(&meta.file_type())),
        )),
    }
}

/// The temporary that stands in for `target` while it is written: hidden, beside it, so the
/// final rename stays within one file system.
pub fn temporary_for(target: &Path) -> PathBuf {
    let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    target.with_file_name(format!(".{name}{TEMPORARY_TAG}{}{TEMPORARY_SUFFIX}", std::process::id()))
}

/// Writes `bytes` to `path` atomically: into a synced temporary, then renamed over `path`.
/// Anything at `path` that is not a regular file is refused. Stale temporaries beside it go.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    check_replaceable_file(path)?;
    let temporary = temporary_for(path);
    remove_stale_temporaries(folder_of(&temporary));
    register(&temporary);
    let written = write_synced(&temporary, bytes).and_then(|()| fs::rename(&temporary, path));
    if written.is_err() {
        // The error worth reporting is the one that stopped the write.
        let _ = fs::remove_file(&temporary);
    }
    unregister(&temporary);
    written
}

/// The folder `path` names as a report's output folder, which is replaced whole: its `.`
/// components dropped (`DIR/.` is `DIR`). Refused before any work: a path that names no folder
/// of its own (`.`, `..`, `DIR/..`, `/`: no rename can replace it), and the current folder or
/// one that holds it by any name, which the swap would pull from under the running shell.
pub fn output_folder(path: &Path) -> Result<PathBuf, OutputPathError> {
    let folder: PathBuf = path.components().filter(|c| *c != Component::CurDir).collect();
    if !matches!(folder.components().next_back(), Some(Component::Normal(_))) {
        return Err(OutputPathError::NoFolderName(path.to_owned()));
    }
    // Only a folder that exists can hold the current one; one that cannot be resolved is
    // checked again, with its own error, when the report folder is prepared.
    let current = std::env::current_dir().and_then(fs::canonicalize);
    if let (Ok(target), Ok(current)) = (fs::canonicalize(&folder), current) {
        if current.starts_with(target) {
            return Err(OutputPathError::HoldsCurrentFolder(path.to_owned()));
        }
    }
    Ok(folder)
}

/// The folder a path lies in (`.` for a bare name).
pub fn folder_of(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Flushed to disk before any rename, so that a crash cannot leave a renamed but empty file.
pub fn write_synced(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut file = File::create(path)?;
    file.write_all(bytes)?;
    file.sync_all()
}

/// Marks a temporary as this process's: an interrupt removes it.
fn register(temporary: &Path) {
    lock_in_progress().push(temporary.to_owned());
}

/// The temporary is gone or has become its target.
fn unregister(temporary: &Path) {
    lock_in_progress().retain(|p| p != temporary);
}

/// Holds back interrupt clean-up while a temporary becomes its target, so the two never race.
fn lock_in_progress() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    IN_PROGRESS.lock().unwrap_or_else(|p| p.into_inner())
}

fn lock_created_folders() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    CREATED_FOLDERS.lock().unwrap_or_else(|p| p.into_inner())
}

/// Creates `dir` and whichever of its ancestors are missing, and returns those this call
/// created, deepest first (registered for an interrupt). A folder another process made in the
/// meantime is not counted. On failure, what it created is removed again.
fn create_folders(dir: &Path) -> io::Result<Vec<PathBuf>> {
    let missing: Vec<&Path> = dir.ancestors().take_while(|a| !a.as_os_str().is_empty() && !a.exists()).collect();
    let mut created = Vec::new();
    for folder in missing.into_iter().rev() {
        match fs::create_dir(folder) {
            Ok(()) => {
                created.insert(0, folder.to_owned());
                lock_created_folders().insert(0, folder.to_owned());
            }
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists && folder.is_dir() => {}
            Err(e) => {
                remove_created_folders(&created);
                return Err(e);
            }
        }
    }
    Ok(created)
}

/// Removes folders [`create_folders`] made, deepest first, as long as they are empty (what
/// someone else put in one keeps it and its ancestors), and forgets them.
fn remove_created_folders(created: &[PathBuf]) {
    for folder in created {
        if fs::remove_dir(folder).is_err() {
            break;
        }
    }
    forget_created_folders(created);
}

/// The folders hold a committed report: they stay.
fn forget_created_folders(created: &[PathBuf]) {
    lock_created_folders().retain(|f| !created.contains(f));
}

fn remove_any(path: &Path) -> io::Result<()> {
    match fs::symlink_metadata(path) {
        Ok(meta) if meta.is_dir() => fs::remove_dir_all(path),
        Ok(_) => fs::remove_file(path),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// Removes a temporary (file or folder) and forgets it.
fn discard(temporary: &Path) -> io::Result<()> {
    let removed = remove_any(temporary);
    unregister(temporary);
    removed
}

/// On SIGINT or SIGTERM: remove this process's temporaries and exit with
/// [`INTERRUPTED_EXIT_CODE`]. Call once, from the binary.
pub fn remove_temporaries_on_interrupt() -> Result<(), ctrlc::Error> {
    ctrlc::set_handler(|| {
        let in_progress = lock_in_progress();
        for temporary in in_progress.iter() {
            // Exiting either way; a temporary that cannot be removed is cleaned by a later run.
            let _ = remove_any(temporary);
        }
        // The staging folders in them are gone now; a folder that still holds anything was
        // filled by someone else meanwhile and stays.
        for folder in lock_created_folders().iter() {
            let _ = fs::remove_dir(folder);
        }
        eprintln!("interrupted: nothing was written");
        // SAFETY: _exit ends the process at once. Unlike `std::process::exit` it runs no atexit
        // handlers or static destructors, which would tear down the Vulkan driver (lavapipe's
        // LLVM and its worker threads) while the analysis threads are still using it and turn
        // the exit into a crash.
        unsafe { libc::_exit(INTERRUPTED_EXIT_CODE) }
    })
}

/// A folder filled beside `target` that then takes its place whole ([`StagingDir::commit`]).
/// Dropped uncommitted, it is removed, with the parent folders its creation made.
pub struct StagingDir {
    path: PathBuf,
    target: PathBuf,
    /// The parent folders [`StagingDir::create`] made, deepest first.
    created: Vec<PathBuf>,
    committed: bool,
}

impl StagingDir {
    /// Creates the staging folder for `target` (and `target`'s parent folders when missing),
    /// after removing the temporaries that dead runs left there.
    pub fn create(target: &Path) -> io::Result<StagingDir> {
        let path = temporary_for(target);
        let parent = folder_of(&path);
        let created = create_folders(parent)?;
        remove_stale_temporaries(parent);
        // One of this PID's own can only be left from an earlier run that had the same PID.
        let made = remove_any(&path).and_then(|()| {
            register(&path);
            fs::create_dir(&path).inspect_err(|_| unregister(&path))
        });
        if let Err(e) = made {
            remove_created_folders(&created);
            return Err(e);
        }
        Ok(StagingDir { path, target: target.to_owned(), created, committed: false })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Puts the staging folder in `target`'s place: a rename onto an absent target, else an
    /// atomic exchange of the two folders, after which the previous one is deleted.
    pub fn commit(mut self) -> io::Result<()> {
        let in_progress = lock_in_progress();
        let target_exists = fs::symlink_metadata(&self.target).is_ok();
        if !target_exists {
            fs::rename(&self.path, &self.target)?;
            drop(in_progress);
            self.committed = true;
            unregister(&self.path);
            forget_created_folders(&self.created);
            return Ok(());
        }
        let previous = match exchange(&self.path, &self.target) {
            Ok(()) => self.path.clone(),
            // File systems without the exchange: move the old folder aside, then the new one in.
            Err(e) if matches!(e.raw_os_error(), Some(libc::EINVAL | libc::ENOSYS)) => {
                let aside = temporary_for(&self.target.with_file_name(format!(
                    "{}-previous",
                    self.target.file_name().map(|n| n.to_string_lossy()).unwrap_or_default()
                )));
                fs::rename(&self.target, &aside)?;
                if let Err(e) = fs::rename(&self.path, &self.target) {
                    // Best effort to put the previous report back; the error to report is `e`.
                    let _ = fs::rename(&aside, &self.target);
                    return Err(e);
                }
                aside
            }
            Err(e) => return Err(e),
        };
        drop(in_progress);
        self.committed = true;
        unregister(&self.path);
        forget_created_folders(&self.created);
        // The previous report, registered until it is gone, so that an interrupt removes it too
        // (one that comes before is cleaned by the next run: its name is a temporary's).
        register(&previous);
        remove_any(&previous)?;
        unregister(&previous);
        Ok(())
    }
}

impl Drop for StagingDir {
    fn drop(&mut self) {
        if !self.committed {
            // Best effort: a staging folder that cannot be removed is stale for the next run
            // (and keeps the folders above it).
            let _ = discard(&self.path);
            remove_created_folders(&self.created);
        }
    }
}

/// Swaps two paths in one step (Linux `renameat2` with `RENAME_EXCHANGE`).
fn exchange(a: &Path, b: &Path) -> io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        std::ffi::CString::new(p.as_os_str().as_bytes()).map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))
    };
    let (a, b) = (c(a)?, c(b)?);
    // SAFETY: both are valid NUL-terminated paths; AT_FDCWD resolves them like open(2).
    let rc = unsafe { libc::renameat2(libc::AT_FDCWD, a.as_ptr(), libc::AT_FDCWD, b.as_ptr(), libc::RENAME_EXCHANGE) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Whether a file name is that of a temporary of one of `targets` (file names) that thumbgal
/// made: `.TARGET.thumbgal-PID.tmp` ([`temporary_for`]), or `.TARGET.PID.tmp` (the report writer
/// of earlier versions). Only these exact shapes count: a user's `.budget.2024.tmp` is no
/// temporary of a report file, and a folder holding it is not thumbgal's to delete.
pub fn is_temporary_of(name: &str, targets: &[&str]) -> bool {
    let Some(rest) = name.strip_prefix('.').and_then(|n| n.strip_suffix(TEMPORARY_SUFFIX)) else {
        return false;
    };
    targets.iter().any(|target| {
        rest.strip_prefix(target)
            .and_then(|tail| tail.strip_prefix(TEMPORARY_TAG).or_else(|| tail.strip_prefix('.')))
            .is_some_and(is_pid)
    })
}

/// Whether `text` is a PID as thumbgal writes one: decimal digits only.
fn is_pid(text: &str) -> bool {
    !text.is_empty() && text.bytes().all(|b| b.is_ascii_digit())
}

/// The PID in a temporary's name made by [`temporary_for`] (with any target name).
fn temporary_owner(name: &str) -> Option<i32> {
    let rest = name.strip_prefix('.')?.strip_suffix(TEMPORARY_SUFFIX)?;
    let (_, pid) = rest.rsplit_once(TEMPORARY_TAG)?;
    pid.parse().ok().filter(|_| is_pid(pid))
}

fn process_alive(pid: i32) -> bool {
    // kill with signal 0 checks for existence only; EPERM means it exists but is not ours.
    // SAFETY: signal 0 delivers nothing.
    pid > 0 && (unsafe { libc::kill(pid, 0) } == 0 || io::Error::last_os_error().raw_os_error() == Some(libc::EPERM))
}

/// Removes the temporaries in `dir` whose process is no longer running. A folder that cannot
/// be listed has nothing to clean, and one that cannot be removed is tried again next time.
fn remove_stale_temporaries(dir: &Path) {
    let Ok(entries) = fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let Some(pid) = temporary_owner(&entry.file_name().to_string_lossy()) else { continue };
        if !process_alive(pid) {
            let _ = remove_any(&entry.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporary_names_carry_their_pid() {
        let t = temporary_for(Path::new("/x/out"));
        assert_eq!(t, PathBuf::from(format!("/x/.out.thumbgal-{}.tmp", std::process::id())));
        assert_eq!(temporary_owner(&t.file_name().unwrap().to_string_lossy()), Some(std::process::id() as i32));
        assert_eq!(temporary_owner(".a.thumbgal-b.thumbgal-42.tmp"), Some(42));
        assert_eq!(temporary_owner("a.thumbgal-42.tmp"), None);
        assert_eq!(temporary_owner(".a.thumbgal-x.tmp"), None);
        assert_eq!(temporary_owner(".a.thumbgal-+42.tmp"), None);
        let report = ["gallery.png", "index.html"];
        assert!(is_temporary_of(".gallery.png.1234.tmp", &report), "an earlier version's temporary");
        assert!(is_temporary_of(".index.html.thumbgal-1234.tmp", &report));
        for foreign in
            [".budget.2024.tmp", "gallery.png", ".gallery.png.tmp", ".gallery.png.12a.tmp", ".notes.thumbgal-7.tmp"]
        {
            assert!(!is_temporary_of(foreign, &report), "{foreign} is not thumbgal's");
        }
        assert!(process_alive(std::process::id() as i32));
    }

    #[test]
    fn fifo_and_device_are_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("x.glb");
        let c = std::ffi::CString::new(fifo.as_os_str().as_encoded_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        assert!(matches!(read_regular(&fifo, 10), Err(InputError::NotRegular { kind: "a FIFO", .. })));
        assert!(matches!(
            read_regular(Path::new("/dev/zero"), 10),
            Err(InputError::NotRegular { kind: "a character device", .. })
        ));
        assert!(check_replaceable_file(Path::new("/dev/null")).is_err());
        assert!(write_atomic(&fifo, b"x").is_err());
        assert!(fs::metadata(&fifo).unwrap().file_type().is_fifo());
    }

    #[test]
    fn limits_hold_before_reading() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("f");
        fs::write(&f, b"0123456789").unwrap();
        assert!(matches!(read_regular(&f, 9), Err(InputError::TooLarge { size: 10, limit: 9, .. })));
        assert_eq!(read_regular(&f, 10).unwrap(), b"0123456789");
        assert_eq!(read_regular_prefix(&f, 4).unwrap(), b"0123");
    }
}
