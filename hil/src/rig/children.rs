//! Child processes of a rig run (`lbr-controller`, `lbr-planner run`): started with their output
//! captured to files in the report folder, stopped cleanly.
//!
//! Guarantees: a [`ChildProc`] is always reaped — [`ChildProc::stop`] sends SIGTERM, waits up to
//! its grace period and then sends SIGKILL; dropping a `ChildProc` does the same, so an early
//! return or a panic in the rig never leaves an orphan that keeps a UDP port or an iceoryx2
//! service alive.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopOutcome {
    /// It had already exited by itself before it was asked to stop.
    AlreadyExited(Option<i32>),
    /// It exited within the grace period after SIGTERM (exit code, if any).
    Terminated(Option<i32>),
    /// It ignored SIGTERM and was killed.
    Killed,
}

/// A running child process with captured stdout/stderr.
#[derive(Debug)]
pub struct ChildProc {
    name: String,
    child: Option<Child>,
    grace: Duration,
    stdout: PathBuf,
    stderr: PathBuf,
    /// How it was started, for [`ChildProc::restart`].
    program: PathBuf,
    args: Vec<String>,
    dir: PathBuf,
    /// Restarts so far (each restart logs to `<name>.restart<N>.{stdout,stderr}.log`).
    restarts: u32,
}

fn code(s: ExitStatus) -> Option<i32> {
    s.code()
}

impl ChildProc {
    /// Starts `program` with `args`; stdout and stderr go to `<dir>/<name>.stdout.log` and
    /// `<dir>/<name>.stderr.log`. `grace` is the SIGTERM → SIGKILL wait.
    pub fn spawn(
        name: &str,
        program: &Path,
        args: &[String],
        dir: &Path,
        grace: Duration,
    ) -> Result<Self, ChildError> {
        Self::spawn_with(name, program, args, dir, grace, Stdio::null())
    }

    /// [`spawn`](Self::spawn) with the given stdin.
    fn spawn_with(
        name: &str,
        program: &Path,
        args: &[String],
        dir: &Path,
        grace: Duration,
        stdin: Stdio,
    ) -> Result<Self, ChildError> {
        let (child, stdout, stderr) = start_with(name, program, args, dir, stdin)?;
        Ok(Self {
            name: name.to_string(),
            child: Some(child),
            grace,
            stdout,
            stderr,
            program: program.to_path_buf(),
            args: args.to_vec(),
            dir: dir.to_path_buf(),
            restarts: 0,
        })
    }

    /// [`spawn`](Self::spawn) with the child's stdin a pipe, returned for the caller to write
    /// to (a [`restart`](Self::restart) starts it with stdin closed).
    pub fn spawn_piped(
        name: &str,
        program: &Path,
        args: &[String],
        dir: &Path,
        grace: Duration,
    ) -> Result<(Self, ChildStdin), ChildError> {
        let mut proc = Self::spawn_with(name, program, args, dir, grace, Stdio::piped())?;
        let stdin = proc
            .child
            .as_mut()
            .and_then(|c| c.stdin.take())
            .ok_or_else(|| ChildError::Start {
                program: program.to_path_buf(),
                source: std::io::Error::other("no stdin pipe"),
            })?;
        Ok((proc, stdin))
    }

    /// Sends `signal` (e.g. `libc::SIGSTOP`, `SIGCONT`, `SIGKILL`, `SIGTERM`) to the child;
    /// `false` if it is not running (already reaped) or the signal could not be sent. Used by
    /// fault scenarios; the child stays owned and is still reaped by [`stop`](Self::stop).
    pub fn signal(&mut self, signal: i32) -> bool {
        let Some(child) = self.child.as_mut() else {
            return false;
        };
        if matches!(child.try_wait(), Ok(Some(_))) {
            return false;
        }
        let Ok(pid) = libc::pid_t::try_from(child.id()) else {
            return false;
        };
        // SAFETY: kill(2) on a child we own and have not reaped (checked just above), so the pid
        // cannot have been reused; no memory effects.
        unsafe { libc::kill(pid, signal) == 0 }
    }

    /// Stops the child if it still runs (SIGTERM, grace, SIGKILL) and starts it again with the
    /// same program and arguments; output goes to `<name>.restart<N>.{stdout,stderr}.log`.
    pub fn restart(&mut self) -> Result<Option<StopOutcome>, ChildError> {
        let how = self.stop();
        self.restarts += 1;
        let tag = format!("{}.restart{}", self.name, self.restarts);
        let (child, stdout, stderr) = start(&tag, &self.program, &self.args, &self.dir)?;
        self.child = Some(child);
        self.stdout = stdout;
        self.stderr = stderr;
        Ok(how)
    }

    /// Times [`restart`](Self::restart) was called.
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    /// Waits up to `timeout` for the child to exit by itself; its exit code (`None` inside =
    /// killed by a signal) or `None` if it is still running.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<Option<i32>> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(c) = self.exited() {
                return Some(c);
            }
            if Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Short name ("controller", "planner").
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Process id, if still owned.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// Path of the captured stderr.
    pub fn stderr_path(&self) -> &Path {
        &self.stderr
    }

    /// Path of the captured stdout.
    pub fn stdout_path(&self) -> &Path {
        &self.stdout
    }

    /// `Some(exit code)` if the child has exited (code `None` = killed by a signal).
    pub fn exited(&mut self) -> Option<Option<i32>> {
        let c = self.child.as_mut()?;
        match c.try_wait() {
            Ok(Some(s)) => Some(code(s)),
            _ => None,
        }
    }

    /// The last `n` non-empty lines of the captured stderr (for failure messages).
    pub fn stderr_tail(&self, n: usize) -> String {
        let text = std::fs::read_to_string(&self.stderr).unwrap_or_default();
        let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        let start = lines.len().saturating_sub(n);
        lines.get(start..).unwrap_or_default().join(" | ")
    }

    /// SIGTERM, wait up to the grace period, then SIGKILL; always reaps the child.
    pub fn stop(&mut self) -> Option<StopOutcome> {
        let mut child = self.child.take()?;
        if let Ok(Some(s)) = child.try_wait() {
            return Some(StopOutcome::AlreadyExited(code(s)));
        }
        if let Ok(pid) = libc::pid_t::try_from(child.id()) {
            // SAFETY: kill(2) with a pid we own and have not reaped yet (so it cannot have been
            // reused) and a valid signal number; it has no memory effects.
            let _ = unsafe { libc::kill(pid, libc::SIGTERM) };
        }
        let end = Instant::now() + self.grace;
        while Instant::now() < end {
            match child.try_wait() {
                Ok(Some(s)) => return Some(StopOutcome::Terminated(code(s))),
                Ok(None) => std::thread::sleep(Duration::from_millis(10)),
                Err(_) => break,
            }
        }
        let _ = child.kill();
        let _ = child.wait();
        Some(StopOutcome::Killed)
    }
}

fn start(
    name: &str,
    program: &Path,
    args: &[String],
    dir: &Path,
) -> Result<(Child, PathBuf, PathBuf), ChildError> {
    start_with(name, program, args, dir, Stdio::null())
}

fn start_with(
    name: &str,
    program: &Path,
    args: &[String],
    dir: &Path,
    stdin: Stdio,
) -> Result<(Child, PathBuf, PathBuf), ChildError> {
    let stdout = dir.join(format!("{name}.stdout.log"));
    let stderr = dir.join(format!("{name}.stderr.log"));
    let log = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ChildError::Log { path, source }
    };
    let out = File::create(&stdout).map_err(log(&stdout))?;
    let err = File::create(&stderr).map_err(log(&stderr))?;
    let child = Command::new(program)
        .args(args)
        .stdin(stdin)
        .stdout(Stdio::from(out))
        .stderr(Stdio::from(err))
        .spawn()
        .map_err(|source| ChildError::Start {
            program: program.to_path_buf(),
            source,
        })?;
    Ok((child, stdout, stderr))
}

/// Why a child process could not be started.
#[derive(Debug, thiserror::Error)]
pub enum ChildError {
    /// Its log file could not be created.
    #[error("{}: {source}", path.display())]
    Log {
        /// The log file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The program did not start.
    #[error("cannot start {}: {source}", program.display())]
    Start {
        /// The program.
        program: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

impl Drop for ChildProc {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

/// The first of `children` that has exited, as a failure text with the tail of its stderr.
pub fn first_exit(children: &mut [&mut ChildProc]) -> Option<String> {
    children.iter_mut().find_map(|c| {
        c.exited()
            .map(|code| format!("{} exited (code {code:?}): {}", c.name(), c.stderr_tail(3)))
    })
}
