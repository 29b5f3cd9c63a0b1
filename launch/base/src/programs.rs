//! The programs of the one `shoal` executable. A run's children are this executable started
//! under another name (`argv[0]`): `shoal-vehicle`, `shoal-coordinator`, the futex floor's
//! processes, the benchmark's baselines. `shoal`'s `main` dispatches on that name
//! ([`Program::of_argv0`]), so one installed file runs every mode and `ps` shows what each
//! process is. [`Programs`] says where each child is started from: this executable, or, for
//! one program, a file given in its place (a test's stand-in for a child that fails before it
//! connects).

use anyhow::{bail, Context, Result};
use std::ffi::OsStr;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::Command;

/// One program of the `shoal` executable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Program {
    /// `shoal` itself: the command line a user types.
    Shoal,
    /// One vehicle of a run.
    Vehicle,
    /// A run's formation coordinator.
    Coordinator,
    /// A process of the futex floor (the placement probe's and the benchmark's).
    Floor,
    /// A process of one of the benchmark's other baselines.
    BenchChild,
}

impl Program {
    /// Every program a child can be.
    pub const CHILDREN: [Program; 4] = [
        Program::Vehicle,
        Program::Coordinator,
        Program::Floor,
        Program::BenchChild,
    ];

    /// The name it runs under (its `argv[0]`).
    pub fn name(self) -> &'static str {
        match self {
            Program::Shoal => "shoal",
            Program::Vehicle => "shoal-vehicle",
            Program::Coordinator => "shoal-coordinator",
            Program::Floor => "shoal-floor",
            Program::BenchChild => "shoal-bench-child",
        }
    }

    /// The program an executable started as `argv0` runs: the child whose name is `argv[0]`'s
    /// file name, else `shoal` (however the file is called).
    pub fn of_argv0(argv0: &OsStr) -> Program {
        let name = Path::new(argv0).file_name().unwrap_or(argv0);
        Self::CHILDREN
            .into_iter()
            .find(|p| OsStr::new(p.name()) == name)
            .unwrap_or(Program::Shoal)
    }
}

/// A program to start, and the file it is started from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProgramPath {
    /// The program (its `argv[0]`).
    pub program: Program,
    /// The file executed.
    pub path: PathBuf,
}

impl ProgramPath {
    /// A command that starts it (add its arguments).
    pub fn command(&self) -> Command {
        let mut cmd = Command::new(&self.path);
        cmd.arg0(self.program.name());
        cmd
    }
}

/// Where a run's children are started from: this executable, but for the programs given
/// another file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Programs {
    stand_ins: Vec<(Program, PathBuf)>,
}

impl Programs {
    /// Every child from this executable.
    pub fn this_executable() -> Self {
        Self::default()
    }

    /// `program` from `path` instead.
    pub fn with_stand_in(mut self, program: Program, path: PathBuf) -> Self {
        self.stand_ins.retain(|(p, _)| *p != program);
        self.stand_ins.push((program, path));
        self
    }

    /// Where `program` is started from; an error names a file that is not there.
    pub fn path(&self, program: Program) -> Result<ProgramPath> {
        let path = match self.stand_ins.iter().find(|(p, _)| *p == program) {
            Some((_, path)) => path.clone(),
            None => std::env::current_exe().context("locating the running shoal executable")?,
        };
        if !path.is_file() {
            bail!("{}: {} not found", program.name(), path.display());
        }
        Ok(ProgramPath { program, path })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_program_is_chosen_by_the_file_name_of_argv0_and_anything_else_is_shoal() {
        for p in Program::CHILDREN {
            assert_eq!(Program::of_argv0(OsStr::new(p.name())), p);
            let path = format!("/usr/local/bin/{}", p.name());
            assert_eq!(Program::of_argv0(OsStr::new(&path)), p);
        }
        for other in ["shoal", "/opt/x/shoal", "my-shoal-vehicle", ""] {
            assert_eq!(
                Program::of_argv0(OsStr::new(other)),
                Program::Shoal,
                "{other}"
            );
        }
    }

    #[test]
    fn a_stand_in_replaces_one_program_and_a_missing_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let fake = dir.path().join("fake-vehicle");
        std::fs::write(&fake, "").unwrap();
        let programs = Programs::this_executable().with_stand_in(Program::Vehicle, fake.clone());
        assert_eq!(programs.path(Program::Vehicle).unwrap().path, fake);
        assert_eq!(
            programs.path(Program::Coordinator).unwrap().path,
            std::env::current_exe().unwrap()
        );
        let gone = programs.with_stand_in(Program::Vehicle, dir.path().join("gone"));
        let e = gone.path(Program::Vehicle).unwrap_err().to_string();
        assert!(
            e.contains("shoal-vehicle") && e.contains("gone not found"),
            "{e}"
        );
        let cmd = gone.path(Program::Coordinator).unwrap().command();
        assert_eq!(cmd.get_program(), std::env::current_exe().unwrap());
    }
}
