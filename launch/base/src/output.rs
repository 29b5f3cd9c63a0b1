//! The results directory: refused when non-empty (unless forced), and files that appear in it
//! only when complete: each is written under a hidden temporary name (`tempfile`) and renamed
//! into place.

use anyhow::{bail, Context, Result};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A results directory prepared for a run.
#[derive(Debug, Clone)]
pub struct OutputDir {
    path: PathBuf,
}

/// A file being written; it becomes visible under its final name only on [`AtomicFile::commit`].
/// It is written as a hidden temporary file beside its destination (`tempfile`), removed if
/// dropped uncommitted.
pub struct AtomicFile {
    dest: PathBuf,
    writer: Option<BufWriter<tempfile::NamedTempFile>>,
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
                if path.join(".parts").is_dir() {
                    if !force {
                        bail!(
                            "--out {}: holds the parts of a run whose launcher died: `shoal recover {}` turns them into results (--force discards them)",
                            path.display(),
                            path.display()
                        );
                    }
                    tracing::warn!(dir = %path.display(), "--force: discarding the parts of a run whose launcher died");
                }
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
        let dir = match dest.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let name = dest
            .file_name()
            .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
        let file = tempfile::Builder::new()
            .prefix(&format!(".{name}."))
            .suffix(".partial")
            // As `File::create` would: the umask decides (tempfile's own default is 0600).
            .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666))
            .tempfile_in(dir)
            .with_context(|| format!("creating a temporary file for {}", dest.display()))?;
        Ok(Self {
            dest: dest.to_owned(),
            writer: Some(BufWriter::with_capacity(1 << 20, file)),
        })
    }

    /// Appends bytes.
    pub fn write_all(&mut self, bytes: &[u8]) -> Result<()> {
        match self.writer.as_mut() {
            Some(w) => w
                .write_all(bytes)
                .with_context(|| format!("writing {}", self.dest.display())),
            None => bail!("{} was already committed", self.dest.display()),
        }
    }

    /// The writer itself, for a format that seeks back into what it wrote (MCAP's
    /// summary offsets); the file is still committed with [`AtomicFile::commit`].
    pub fn seekable(&mut self) -> Result<&mut BufWriter<tempfile::NamedTempFile>> {
        match self.writer.as_mut() {
            Some(w) => Ok(w),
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
            .with_context(|| format!("flushing {}", self.dest.display()))?;
        file.as_file()
            .sync_all()
            .with_context(|| format!("syncing {}", self.dest.display()))?;
        file.persist(&self.dest)
            .map_err(|e| e.error)
            .with_context(|| format!("renaming the temporary file to {}", self.dest.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_appears_only_when_committed_and_an_abandoned_one_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = OutputDir::prepare(&dir.path().join("run"), false).unwrap();
        let mut f = out.create("trajectory.csv").unwrap();
        f.write_all(b"t,id\n").unwrap();
        let listed = |d: &Path| std::fs::read_dir(d).unwrap().count();
        assert!(!out.join("trajectory.csv").exists());
        assert_eq!(listed(out.path()), 1, "only the hidden temporary file");
        f.commit().unwrap();
        assert_eq!(
            std::fs::read(out.join("trajectory.csv")).unwrap(),
            b"t,id\n"
        );
        let plain = dir.path().join("plain");
        std::fs::File::create(&plain).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions();
        assert_eq!(
            mode(&out.join("trajectory.csv")),
            mode(&plain),
            "the permissions of a file created plainly (the umask's), not tempfile's 0600"
        );
        let mut g = out.create("formation.csv").unwrap();
        g.write_all(b"half").unwrap();
        drop(g);
        assert_eq!(listed(out.path()), 1, "an uncommitted file leaves nothing");
        assert!(OutputDir::prepare(out.path(), false).is_err(), "not empty");
        OutputDir::prepare(out.path(), true).unwrap();
        assert_eq!(listed(out.path()), 0, "--force clears the old results");
    }
}
