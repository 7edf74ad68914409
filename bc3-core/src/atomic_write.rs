//! All-or-nothing file writes for every file a run keeps (checkpoints, configs, summaries,
//! plots, exports): the bytes go to a temporary file in the same directory, are flushed to
//! disk, and the file is renamed over the target. A crash or a full disk leaves the previous
//! file intact and no temporary behind. The file gets the mode a plain `File::create` would give
//! it: a new file 0666 less the process's umask (0644 under the usual 022, so a lab sharing a run
//! directory can read it), a replaced file its old mode; not the temporary file's private 0600.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A write that failed, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("writing {path}: {source}")]
pub struct WriteError {
    /// The file that was to be written.
    pub path: PathBuf,
    /// What the OS said.
    pub source: io::Error,
}

/// Writes `bytes` to `path` atomically (see the module docs); creates the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Writes to `path` atomically whatever `write` writes, for large files assembled in pieces.
pub fn write_atomic_with(path: &Path, write: impl FnOnce(&mut fs::File) -> io::Result<()>) -> Result<(), WriteError> {
    let error = |source| WriteError {
        path: path.to_owned(),
        source,
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(error)?;
    let mut builder = tempfile::Builder::new();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        // What `open(O_CREAT, 0666)` gives: the kernel applies the umask to it.
        builder.permissions(fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder
        .prefix(&format!(
            ".{}.",
            path.file_name().and_then(|n| n.to_str()).unwrap_or("out")
        ))
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(error)?;
    // A replaced file keeps its mode, as `File::create` (which truncates in place) would.
    if let Ok(old) = fs::metadata(path) {
        fs::set_permissions(tmp.path(), old.permissions()).map_err(error)?;
    }
    write(tmp.as_file_mut()).map_err(error)?;
    tmp.as_file().sync_all().map_err(error)?;
    tmp.persist(path).map_err(|e| error(e.error))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_whole_files_and_leaves_nothing_behind_on_failure() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/out.json");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"second");
        let failed = write_atomic_with(&path, |w| {
            w.write_all(b"half")?;
            Err(io::Error::other("disk full"))
        });
        let err = failed.unwrap_err().to_string();
        assert!(err.contains("out.json") && err.contains("disk full"), "{err}");
        assert_eq!(
            fs::read(&path).unwrap(),
            b"second",
            "the old file survives a failed write"
        );
        let names: Vec<_> = fs::read_dir(path.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "no temporary left behind: {names:?}");
    }

    /// New files get 0666 less the umask (what `File::create` gives), under 022 and under 077
    /// alike, and a replaced file keeps its mode. The umask is the process's, so both cases run
    /// in this one test and the old mask is restored.
    #[cfg(unix)]
    #[test]
    fn files_get_the_mode_a_plain_create_gives() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;
        for (mask, expected) in [(0o022, 0o644), (0o077, 0o600)] {
            // SAFETY: umask only swaps the process's file-creation mask; it cannot fail.
            let old = unsafe { libc::umask(mask) };
            let path = dir.path().join(format!("new-{mask:o}.json"));
            let written = write_atomic(&path, b"{}");
            let plain = dir.path().join(format!("plain-{mask:o}"));
            let created = fs::File::create(&plain).map(|_| mode(&plain));
            // SAFETY: as above.
            unsafe { libc::umask(old) };
            written.unwrap();
            assert_eq!(mode(&path), expected, "umask {mask:o}");
            assert_eq!(
                mode(&path),
                created.unwrap(),
                "same as File::create under umask {mask:o}"
            );
        }
        let path = dir.path().join("kept.csv");
        write_atomic(&path, b"a").unwrap();
        fs::set_permissions(&path, fs::Permissions::from_mode(0o640)).unwrap();
        write_atomic(&path, b"b").unwrap();
        assert_eq!(mode(&path), 0o640, "a replaced file keeps its mode");
        assert_eq!(fs::read(&path).unwrap(), b"b");
    }
}
