//! Atomic file replacement, the one way bench writes a file a reader may see: the bytes go to
//! `NAME.tmp` beside the target, are synced, and the temporary file is renamed over the target,
//! so a reader sees the old file or the whole new one, never half of one.
//!
//! Two rules keep a write from doing harm: only a regular file (or nothing) is ever replaced, so
//! `--out /dev/full` or a directory is refused before anything is written, and the temporary file
//! is removed on every path that does not end in the rename (an error, a full disk, a panic).

use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Refuses a target that exists and is not a regular file (a device, a directory, a symbolic
/// link, a pipe): renaming over it would replace it.
pub fn check_target(path: &Path) -> io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
        Ok(m) if m.file_type().is_file() => Ok(()),
        Ok(m) => {
            let what = if m.is_dir() {
                "a directory"
            } else if m.file_type().is_symlink() {
                "a symbolic link"
            } else {
                "not a regular file"
            };
            Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("{what}; bench only replaces regular files, name a file path instead"),
            ))
        }
    }
}

/// The temporary file of one atomic write: removed when dropped unless [`TempFile::commit`]
/// renamed it over its target.
#[derive(Debug)]
pub struct TempFile {
    target: PathBuf,
    tmp: PathBuf,
    done: bool,
}

impl TempFile {
    /// Checks `target` ([`check_target`]) and names its temporary file, `TARGET.tmp` (with
    /// `.tmp` after the whole name). Nothing is created yet.
    pub fn for_target(target: &Path) -> io::Result<TempFile> {
        check_target(target)?;
        let mut name = target.file_name().map(|n| n.to_os_string()).unwrap_or_default();
        name.push(".tmp");
        Ok(TempFile { target: target.to_path_buf(), tmp: target.with_file_name(name), done: false })
    }

    /// The temporary file's path.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Renames the temporary file over the target, checking again that the target is still a
    /// regular file or absent.
    pub fn commit(mut self) -> io::Result<()> {
        check_target(&self.target)?;
        std::fs::rename(&self.tmp, &self.target)?;
        self.done = true;
        Ok(())
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically (created with its parent folders where missing). An error
/// names no path: callers add theirs.
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_with(path, |f| f.write_all(bytes))
}

/// Writes `path` atomically with `fill`, which writes the whole content into the open
/// temporary file; the file is synced before the rename.
pub fn write_with(path: &Path, fill: impl FnOnce(&mut std::fs::File) -> io::Result<()>) -> io::Result<()> {
    let tmp = TempFile::for_target(path)?;
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    let mut f = std::fs::File::create(tmp.path())?;
    fill(&mut f)?;
    f.sync_all()?;
    drop(f);
    tmp.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_a_regular_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        write(&p, b"one").unwrap();
        write(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn refuses_a_directory_a_device_and_a_link() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("sub");
        std::fs::create_dir(&sub).unwrap();
        let err = write(&sub, b"x").unwrap_err();
        assert!(err.to_string().contains("a directory"), "{err}");
        assert!(sub.is_dir());
        #[cfg(unix)]
        {
            let err = write(Path::new("/dev/null"), b"x").unwrap_err();
            assert!(err.to_string().contains("not a regular file"), "{err}");
            assert!(!Path::new("/dev/null.tmp").exists());
            let target = dir.path().join("target");
            std::fs::write(&target, b"keep").unwrap();
            let link = dir.path().join("link");
            std::os::unix::fs::symlink(&target, &link).unwrap();
            assert!(write(&link, b"x").unwrap_err().to_string().contains("symbolic link"));
            assert_eq!(std::fs::read(&target).unwrap(), b"keep");
        }
    }

    #[test]
    fn a_failed_fill_removes_the_temporary_and_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        write(&p, b"old").unwrap();
        let err = write_with(&p, |f| {
            f.write_all(b"half")?;
            Err(io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "disk full");
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.bin")]);
    }
}
