//! Atomic file output: every file odocal writes goes to a temporary file in the target's
//! directory, is flushed and fsynced, and is then renamed into place. A reader never sees a
//! half-written file, a failed write leaves no debris, and an existing file is only replaced
//! when the caller passes `force` (the CLI's `--force`).
//!
//! Every temporary file in flight is listed in a process-wide registry; after
//! [`install_interrupt_cleanup`] a Ctrl-C (SIGINT) or SIGTERM removes them all and exits with
//! 130 or 143, so an interrupted command leaves neither target nor temporary file behind.

use anyhow::{bail, Context, Result};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};

/// Temporary files being written (removed by the interrupt handler).
static IN_FLIGHT: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn in_flight() -> MutexGuard<'static, Vec<PathBuf>> {
    IN_FLIGHT.lock().unwrap_or_else(|p| p.into_inner())
}

fn register(p: &Path) {
    in_flight().push(p.to_path_buf());
}

fn unregister(list: &mut Vec<PathBuf>, p: &Path) {
    if let Some(i) = list.iter().position(|q| q == p) {
        list.swap_remove(i);
    }
}

/// Lists a temporary file that is not an output (a decompressed copy of an input) so that an
/// interrupt removes it too; [`untrack_temp`] when it is gone.
pub fn track_temp(p: &Path) {
    register(p);
}

/// Takes a file listed by [`track_temp`] off the list.
pub fn untrack_temp(p: &Path) {
    unregister(&mut in_flight(), p);
}

/// Exit code after SIGINT (128 + 2).
pub const EXIT_SIGINT: i32 = 130;
/// Exit code after SIGTERM (128 + 15).
pub const EXIT_SIGTERM: i32 = 143;

/// On SIGINT or SIGTERM: removes every temporary file in flight and exits with 130 or 143.
/// A commit that already began finishes first (the registry lock is held across it), so a
/// target is either complete or absent. Call once at program start.
pub fn install_interrupt_cleanup() -> Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
        .context("cannot install the signal handler")?;
    std::thread::Builder::new()
        .name("odocal-signals".into())
        .spawn(move || {
            if let Some(sig) = signals.forever().next() {
                let list = in_flight();
                for p in list.iter() {
                    let _ = std::fs::remove_file(p);
                }
                eprintln!(
                    "interrupted ({}); {} unfinished output file(s) removed",
                    if sig == SIGINT { "SIGINT" } else { "SIGTERM" },
                    list.len()
                );
                std::process::exit(if sig == SIGINT {
                    EXIT_SIGINT
                } else {
                    EXIT_SIGTERM
                });
            }
        })
        .context("cannot start the signal thread")?;
    Ok(())
}

/// Test hook (debug builds only): with `ODOCAL_TEST_STALL_WRITE` set, a writer that has put
/// data into its temporary file stops here until the process is signalled, so tests can
/// interrupt a write deterministically.
pub fn test_stall_point() {
    #[cfg(debug_assertions)]
    if std::env::var_os("ODOCAL_TEST_STALL_WRITE").is_some() {
        eprintln!("stalling for the test (ODOCAL_TEST_STALL_WRITE)");
        loop {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
}

/// Writes `path` atomically: `write` fills a buffered temporary file next to `path`, which is
/// then fsynced and renamed over `path`.
///
/// Refuses (before calling `write`) if `path` exists and `force` is false. On any error the
/// temporary file is removed and `path` is left untouched.
pub fn write_atomic(
    path: &Path,
    force: bool,
    write: impl FnOnce(&mut BufWriter<File>) -> Result<()>,
) -> Result<()> {
    let tmp = TempTarget::new(path, force)?;
    let file = tmp.create_file()?;
    let mut out = BufWriter::new(file);
    write(&mut out).with_context(|| format!("cannot write {}", path.display()))?;
    out.flush()
        .with_context(|| format!("cannot write {}", tmp.path().display()))?;
    test_stall_point();
    let file = out
        .into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("cannot write {}", tmp.path().display()))?;
    file.sync_all()
        .with_context(|| format!("cannot sync {}", tmp.path().display()))?;
    drop(file);
    tmp.commit()
}

/// Fails with a message telling the user about `--force` if `path` exists and `!force`, or if
/// `path` is a directory or its parent directory does not exist.
pub fn check_target(path: &Path, force: bool) -> Result<()> {
    if path.is_dir() {
        bail!("{} is a directory; give a file name", path.display());
    }
    if path.exists() && !force {
        bail!("{} exists; pass --force to overwrite", path.display());
    }
    let dir = parent_dir(path);
    if !dir.is_dir() {
        bail!(
            "cannot write {}: directory {} does not exist; create it first",
            path.display(),
            dir.display()
        );
    }
    Ok(())
}

/// A temporary path next to a target, for writers that must open the file themselves (e.g.
/// the Rerun file sink). Dropping it without [`TempTarget::commit`] deletes the temporary file.
#[derive(Debug)]
pub struct TempTarget {
    tmp: PathBuf,
    target: PathBuf,
    force: bool,
    done: bool,
}

impl TempTarget {
    /// Checks the target (see [`check_target`]) and reserves a unique temporary name in the
    /// same directory (so the final rename never crosses file systems).
    pub fn new(target: &Path, force: bool) -> Result<Self> {
        check_target(target, force)?;
        let tmp = temp_name(target);
        register(&tmp);
        Ok(TempTarget {
            tmp,
            target: target.to_path_buf(),
            force,
            done: false,
        })
    }

    /// The temporary path to write to.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// The final path.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Creates the temporary file (it must not exist yet).
    pub fn create_file(&self) -> Result<File> {
        OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&self.tmp)
            .with_context(|| format!("cannot create {}", self.tmp.display()))
    }

    /// Moves the temporary file into place. Without `force` this never replaces a file that
    /// appeared meanwhile (a hard link is used where the file system supports it).
    pub fn commit(mut self) -> Result<()> {
        let mut list = in_flight();
        unregister(&mut list, &self.tmp);
        if !self.tmp.exists() {
            bail!(
                "cannot write {}: the temporary file {} was not created",
                self.target.display(),
                self.tmp.display()
            );
        }
        if self.force {
            self.rename()?;
        } else {
            self.link_no_clobber()?;
        }
        sync_dir(parent_dir(&self.target));
        self.done = true;
        drop(list);
        Ok(())
    }

    fn rename(&self) -> Result<()> {
        std::fs::rename(&self.tmp, &self.target).with_context(|| {
            format!(
                "cannot move {} to {}",
                self.tmp.display(),
                self.target.display()
            )
        })
    }

    fn link_no_clobber(&self) -> Result<()> {
        match std::fs::hard_link(&self.tmp, &self.target) {
            Ok(()) => {
                // The data now lives under the target name too; dropping the temporary name
                // cannot lose it.
                let _ = std::fs::remove_file(&self.tmp);
                Ok(())
            }
            Err(e) if e.kind() == ErrorKind::AlreadyExists => bail!(
                "{} exists; pass --force to overwrite",
                self.target.display()
            ),
            // File systems without hard links: best effort check, then rename.
            Err(_) => {
                if self.target.exists() {
                    bail!(
                        "{} exists; pass --force to overwrite",
                        self.target.display()
                    );
                }
                self.rename()
            }
        }
    }
}

impl Drop for TempTarget {
    fn drop(&mut self) {
        if !self.done {
            let mut list = in_flight();
            let _ = std::fs::remove_file(&self.tmp);
            unregister(&mut list, &self.tmp);
        }
    }
}

fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// `.<name>.<pid>.<n>.tmp` in the target's directory.
fn temp_name(target: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = target
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    parent_dir(target).join(format!(".{name}.{}.{n}.tmp", std::process::id()))
}

/// Makes the rename durable where the platform allows opening a directory (best effort).
fn sync_dir(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

/// `path` with the recording `rec`'s file stem before its extension (`ddc.yaml` for
/// `a/run1.mcap` → `ddc.run1.yaml`): one output per recording when there are several.
pub fn suffixed(path: &Path, rec: &str) -> std::path::PathBuf {
    let stem = Path::new(rec)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("rec");
    let mut p = path.to_path_buf();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("yaml")
        .to_string();
    p.set_extension(format!("{stem}.{ext}"));
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
    }

    fn entries(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn writes_and_leaves_no_temp() {
        let d = dir();
        let p = d.path().join("a.txt");
        write_atomic(&p, false, |w| Ok(w.write_all(b"hello")?)).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "hello");
        assert_eq!(entries(d.path()), vec!["a.txt"]);
    }

    #[test]
    fn refuses_existing_without_force() {
        let d = dir();
        let p = d.path().join("a.txt");
        std::fs::write(&p, "old").unwrap();
        let mut called = false;
        let err = write_atomic(&p, false, |_| {
            called = true;
            Ok(())
        })
        .unwrap_err();
        assert!(!called);
        let msg = format!("{err:#}");
        assert!(msg.contains("exists; pass --force to overwrite"), "{msg}");
        assert!(msg.contains("a.txt"), "{msg}");
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        write_atomic(&p, true, |w| Ok(w.write_all(b"new")?)).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        assert_eq!(entries(d.path()), vec!["a.txt"]);
    }

    #[test]
    fn cleans_up_on_error() {
        let d = dir();
        let p = d.path().join("b.txt");
        std::fs::write(&p, "old").unwrap();
        let err = write_atomic(&p, true, |w| {
            w.write_all(b"partial")?;
            bail!("boom")
        })
        .unwrap_err();
        assert!(format!("{err:#}").contains("boom"));
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(entries(d.path()), vec!["b.txt"]);
    }

    #[test]
    fn missing_directory_and_directory_target() {
        let d = dir();
        let err = write_atomic(&d.path().join("no/such/x.txt"), false, |_| Ok(())).unwrap_err();
        assert!(format!("{err:#}").contains("does not exist"));
        let err = write_atomic(d.path(), true, |_| Ok(())).unwrap_err();
        assert!(format!("{err:#}").contains("is a directory"));
    }

    #[test]
    fn temp_files_in_flight_are_registered_until_committed_or_dropped() {
        let d = dir();
        let p = d.path().join("r.txt");
        let listed = |t: &Path| in_flight().iter().any(|q| q == t);
        let t = TempTarget::new(&p, false).unwrap();
        let tmp = t.path().to_path_buf();
        assert!(listed(&tmp));
        drop(t);
        assert!(!listed(&tmp));
        let t = TempTarget::new(&p, false).unwrap();
        let tmp = t.path().to_path_buf();
        t.create_file().unwrap();
        t.commit().unwrap();
        assert!(!listed(&tmp) && p.exists());
    }

    #[test]
    fn temp_target_dropped_removes_file() {
        let d = dir();
        let p = d.path().join("c.rrd");
        {
            let t = TempTarget::new(&p, false).unwrap();
            t.create_file().unwrap();
            assert!(t.path().exists());
        }
        assert!(entries(d.path()).is_empty());
    }
}
