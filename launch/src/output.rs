//! The results directory: refused when non-empty (unless forced), and files that appear in it
//! only when complete: each is written under a hidden temporary name and renamed into place.

use anyhow::{bail, Context, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A results directory prepared for a run.
#[derive(Debug, Clone)]
pub struct OutputDir {
    path: PathBuf,
}

/// A file being written; it becomes visible under its final name only on [`AtomicFile::commit`].
pub struct AtomicFile {
    tmp: PathBuf,
    dest: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl OutputDir {
    /// Creates `path` (and parents), refusing a non-empty directory unless `force`; with
    /// `force` the previous results files are removed first so that none is mistaken for new.
    pub fn prepare(path: &Path, force: bool) -> Result<Self> {
        if path.exists() {
            if !path.is_dir() {
                bail!("--out {}: exists and is not a directory", path.display());
            }
            let mut entries =
                std::fs::read_dir(path).with_context(|| format!("reading {}", path.display()))?;
            if entries.next().is_some() {
                if !force {
                    bail!(
                        "--out {}: directory is not empty (use --force to overwrite)",
                        path.display()
                    );
                }
                for e in std::fs::read_dir(path)? {
                    let p = e?.path();
                    if p.is_dir() {
                        std::fs::remove_dir_all(&p)
                    } else {
                        std::fs::remove_file(&p)
                    }
                    .with_context(|| format!("--force: removing {}", p.display()))?;
                }
            }
        }
        std::fs::create_dir_all(path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self {
            path: path.to_owned(),
        })
    }

    /// Wraps an existing directory (e.g. for `shoal plot`).
    pub fn existing(path: &Path) -> Self {
        Self {
            path: path.to_owned(),
        }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `DIR/name`.
    pub fn join(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Starts writing `DIR/name` atomically.
    pub fn create(&self, name: &str) -> Result<AtomicFile> {
        AtomicFile::create(&self.path.join(name))
    }

    /// Writes a whole file atomically.
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<()> {
        let mut f = self.create(name)?;
        f.write_all(bytes)?;
        f.commit()
    }
}

impl AtomicFile {
    /// Starts writing `dest` through a hidden temporary file beside it.
    pub fn create(dest: &Path) -> Result<Self> {
        let name = dest
            .file_name()
            .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
        let tmp = dest.with_file_name(format!(".{name}.partial"));
        let file = File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        Ok(Self {
            tmp,
            dest: dest.to_owned(),
            writer: Some(BufWriter::with_capacity(1 << 20, file)),
        })
    }

    /// Appends bytes.
    pub fn write_all(&mut self, bytes: &[u8]) -> Result<()> {
        match self.writer.as_mut() {
            Some(w) => w
                .write_all(bytes)
                .with_context(|| format!("writing {}", self.tmp.display())),
            None => bail!("{} was already committed", self.dest.display()),
        }
    }

    /// Flushes, syncs and renames the file to its final name.
    pub fn commit(mut self) -> Result<()> {
        let writer = self
            .writer
            .take()
            .with_context(|| format!("{} was already committed", self.dest.display()))?;
        let file = writer
            .into_inner()
            .map_err(|e| e.into_error())
            .context("flushing")?;
        file.sync_all()
            .with_context(|| format!("syncing {}", self.tmp.display()))?;
        std::fs::rename(&self.tmp, &self.dest)
            .with_context(|| format!("renaming {} to {}", self.tmp.display(), self.dest.display()))
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        // Uncommitted: leave nothing that looks like a result.
        if self.tmp.exists() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}
