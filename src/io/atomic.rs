//! Files that appear only when complete: written under a temporary name beside the
//! target and renamed into place on success, so an interrupted run never leaves a
//! file that looks finished.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// A buffered file that is renamed to its final name by [`AtomicFile::commit`]
/// and removed if dropped without committing.
pub struct AtomicFile {
    tmp: PathBuf,
    path: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `path` (through `path.partial`).
    pub fn create(path: &Path) -> Result<Self> {
        let mut name = path.file_name().unwrap_or_default().to_os_string();
        name.push(".partial");
        let tmp = path.with_file_name(name);
        let file = File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        Ok(Self {
            tmp,
            path: path.to_path_buf(),
            writer: Some(BufWriter::new(file)),
        })
    }

    /// The writer.
    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.writer.as_mut().expect("AtomicFile used after commit")
    }

    /// Flushes and renames into place; on failure (a full disk shows here, when the buffer is
    /// flushed) the temporary is removed.
    pub fn commit(mut self) -> Result<()> {
        let mut w = self.writer.take().expect("AtomicFile committed twice");
        let flushed = w.flush();
        drop(w);
        let result = flushed.map_err(|e| Error::io(&self.tmp, e)).and_then(|()| {
            std::fs::rename(&self.tmp, &self.path).map_err(|e| Error::io(&self.path, e))
        });
        if result.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        result
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.writer().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.writer().flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `contents` to `path` atomically.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(contents).map_err(|e| Error::io(path, e))?;
    f.commit()
}

/// Refuses `dir` unless it does not exist or is an empty directory (nothing is ever
/// overwritten): the error names `place` and says `message`.
pub fn require_new_or_empty_dir(dir: &Path, place: &str, message: &str) -> Result<()> {
    if dir.exists() {
        let empty = dir.is_dir()
            && std::fs::read_dir(dir)
                .map_err(|e| Error::io(dir, e))?
                .next()
                .is_none();
        if !empty {
            return Err(Error::input(place, message));
        }
    }
    Ok(())
}

/// A directory that appears only when complete: calls `write` on a fresh temporary
/// directory `.NAME.partial-PID` beside `out` and renames it to `out` when `write`
/// succeeds; removes it otherwise. `out` must not exist or be empty
/// ([`require_new_or_empty_dir`]); an empty `out` is replaced.
pub fn write_dir_atomically(out: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    let name = out
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let result = (|| {
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
        }
        std::fs::create_dir(&tmp).map_err(|e| Error::io(&tmp, e))?;
        write(&tmp)?;
        if out.exists() {
            // Empty (checked by the caller); `rename` will not replace a directory everywhere.
            std::fs::remove_dir(out).map_err(|e| Error::io(out, e))?;
        }
        std::fs::rename(&tmp, out).map_err(|e| Error::io(out, e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}
