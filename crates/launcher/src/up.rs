//! `evgest up`: one cell's stages as separate processes, supervised as systemd would.
//!
//! Every stage's settings are checked first (`--check-config`), so a broken cell file
//! starts nothing. The stages then start one after the other, each once the one before has
//! said `READY=1` on its notify socket (the launcher speaks systemd's notify protocol, so the
//! stages need nothing of their own for it): acquire, framer, classifier, the bridge when the
//! file has a `[bridge]` section, and the monitor last, in the foreground, because it is
//! what the operator looks at. A stage that fails (a non-zero exit, a signal, a watchdog
//! timeout, no readiness in time) is started again after the back-off of [`crate::policy`];
//! one that fails more often than the start limit is given up on and the cell is stopped
//! with a message that says which stage and its last words. A stage other than the monitor
//! that exits cleanly without being asked also stops the cell (a cell that cannot see must
//! not look as if it could); the monitor exiting cleanly is the operator quitting. Ctrl-C,
//! SIGTERM or `evgest down` stop every stage in reverse order, each with SIGTERM and, after
//! the stop timeout, SIGKILL.
//!
//! Run as root, the stages run as an unprivileged user (`--user`, default `evgest`), never
//! as root. The run folder holds per cell the control socket (`evgest status`, `evgest
//! down`), one notify socket and one log per stage, and the iceoryx2 folder every stage of
//! the run folder shares (`EVGEST_IPC_ROOT`).

use crate::control::{self, Request};
use crate::policy::{Policy, StartLimit, UNITS};
use anyhow::{Context, Result, bail};
use evgest_pipeline::cell::CellFile;
use evgest_pipeline::ipc::IPC_ROOT_ENV;
use evgest_wire::StageName;
use nix::sys::signal::{Signal, kill};
use nix::unistd::{Pid, User};
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::{UnixDatagram, UnixListener, UnixStream};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How the launcher was asked to run a cell.
#[derive(clap::Args, Clone, Debug)]
pub struct UpArgs {
    /// The cell file; the cell is named after it (cell1.toml → cell1).
    pub cell: PathBuf,
    /// Run the stages as this user when started as root.
    #[arg(long, default_value = "evgest", value_name = "USER")]
    pub user: String,
    /// Started as root, run the stages as root too (a development machine without the
    /// package's user; never a cell beside a robot).
    #[arg(long)]
    pub allow_root: bool,
    /// A setting for this run only, as on the stage's command line (overrides the file):
    /// STAGE.KEY=VALUE, e.g. classifier.stride=1 or monitor.plain=true; repeatable.
    #[arg(long = "set", value_name = "STAGE.KEY=VALUE", value_parser = parse_setting)]
    pub set: Vec<Setting>,
    /// Do not start this stage (e.g. bridge, when no robot listens); repeatable.
    #[arg(long, value_name = "STAGE", value_parser = parse_stage)]
    pub skip: Vec<StageName>,
    #[command(flatten)]
    pub run: RunDir,
}

/// One `--set`: the flags it gives one stage.
#[derive(Clone, Debug)]
pub struct Setting {
    stage: StageName,
    flag: Vec<String>,
}

fn parse_stage(name: &str) -> Result<StageName, String> {
    StageName::ALL
        .into_iter()
        .find(|s| s.section() == name)
        .ok_or_else(|| {
            let names: Vec<&str> = StageName::ALL.iter().map(|s| s.section()).collect();
            format!("no stage '{name}': the stages are {}", names.join(", "))
        })
}

fn parse_setting(text: &str) -> Result<Setting, String> {
    let (key, value) = text
        .split_once('=')
        .ok_or_else(|| format!("'{text}': write STAGE.KEY=VALUE"))?;
    let (stage, key) = key
        .split_once('.')
        .ok_or_else(|| format!("'{text}': write STAGE.KEY=VALUE (e.g. classifier.stride=1)"))?;
    let stage = parse_stage(stage)?;
    let flag = format!("--{}", key.replace('_', "-"));
    Ok(Setting {
        stage,
        flag: match value {
            "true" => vec![flag],
            _ => vec![format!("{flag}={value}")],
        },
    })
}

impl UpArgs {
    /// The command-line flags `--set` gives a stage.
    fn flags(&self, stage: StageName) -> Vec<String> {
        self.set
            .iter()
            .filter(|s| s.stage == stage)
            .flat_map(|s| s.flag.clone())
            .collect()
    }
}

/// Where the launcher keeps its sockets and logs.
#[derive(clap::Args, Clone, Debug)]
pub struct RunDir {
    /// The run folder [default: $EVGEST_RUN_DIR, else /run/evgest as root,
    /// $XDG_RUNTIME_DIR/evgest, or /tmp/evgest-UID].
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
}

impl RunDir {
    pub fn path(&self) -> PathBuf {
        if let Some(dir) = &self.run_dir {
            return dir.clone();
        }
        if let Some(dir) = std::env::var_os("EVGEST_RUN_DIR").filter(|d| !d.is_empty()) {
            return dir.into();
        }
        if nix::unistd::geteuid().is_root() {
            return "/run/evgest".into();
        }
        match std::env::var_os("XDG_RUNTIME_DIR").filter(|d| !d.is_empty()) {
            Some(dir) => Path::new(&dir).join("evgest"),
            None => format!("/tmp/evgest-{}", nix::unistd::geteuid()).into(),
        }
    }

    /// The folder of one cell.
    pub fn cell(&self, cell: &str) -> PathBuf {
        self.path().join(cell)
    }
}

/// A cell's name: its file's name without `.toml`, or the name itself, so `evgest up
/// my.cell.toml` and `evgest status my.cell` name the same cell (a stem would have cut
/// `my.cell` to `my`).
pub fn cell_name(cell: &Path) -> String {
    let name = cell.file_name().map_or_else(
        || cell.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    );
    name.strip_suffix(".toml")
        .map_or(name.clone(), str::to_string)
}

/// Where one stage is in its life.
#[derive(Clone, Copy, Debug, PartialEq)]
enum State {
    /// Not started yet (waits for the stages before it).
    Pending,
    /// Started, not ready yet.
    Starting {
        since: Instant,
    },
    /// Ready; `beat` is its last heartbeat.
    Running {
        since: Instant,
        beat: Instant,
    },
    /// Failed; starts again at `at`.
    BackOff {
        at: Instant,
    },
    /// Asked to stop (SIGTERM at `since`).
    Stopping {
        since: Instant,
    },
    /// Aborted by the watchdog (SIGABRT at `since`); SIGKILL if it has not ended after the
    /// stop timeout, as systemd's `TimeoutAbortSec=` (which defaults to `TimeoutStopSec=`).
    Aborting {
        since: Instant,
    },
    Stopped,
}

struct Supervised {
    stage: StageName,
    binary: PathBuf,
    /// From `--set`.
    flags: Vec<String>,
    notify: UnixDatagram,
    log: PathBuf,
    child: Option<Child>,
    state: State,
    limit: StartLimit,
    restarts: u32,
    last_exit: Option<String>,
}

/// What ends a cell, and the launcher's exit status.
#[derive(Clone, Debug)]
enum Ending {
    Asked,
    OperatorQuit,
    GaveUp(String),
    ExitedUnasked(String),
}

impl Ending {
    fn code(&self) -> u8 {
        match self {
            Ending::Asked | Ending::OperatorQuit => 0,
            Ending::ExitedUnasked(_) => 1,
            Ending::GaveUp(_) => 3,
        }
    }
}

/// Runs a cell until it is stopped; the exit status says why it ended.
pub fn run(args: UpArgs) -> Result<u8> {
    let policy = UNITS;
    let cell_path = std::fs::canonicalize(&args.cell)
        .with_context(|| format!("{}: cannot read the cell file", args.cell.display()))?;
    let file = CellFile::read(&cell_path)?;
    let name = cell_name(&cell_path);
    let stages: Vec<StageName> = StageName::ALL
        .into_iter()
        .filter(|s| *s != StageName::Bridge || file.has_section(s.section()))
        .filter(|s| !args.skip.contains(s))
        .collect();
    let binaries = Binaries::beside_this_one()?;
    let user = run_as(&args.user, args.allow_root)?;
    check_settings(&args, &stages, &binaries, &cell_path, user.as_ref())?;

    let dir = args.run.cell(&name);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    // iceoryx2's folder: the file's `ipc_root`, else the run folder's.
    let ipc_root = file
        .path_setting(evgest_wire::COMMON_SECTION, "ipc_root")
        .unwrap_or_else(|| args.run.path().join("iceoryx2"));
    std::fs::create_dir_all(&ipc_root)?;
    if let Some(u) = &user {
        chown(&ipc_root, u)?;
    }
    let control_path = dir.join("control.sock");
    let control = listen_for_control(&control_path, &name)?;
    let mut supervised = Vec::new();
    for stage in &stages {
        supervised.push(Supervised::new(
            *stage,
            binaries.of(*stage),
            args.flags(*stage),
            &dir,
            user.as_ref(),
        )?);
    }

    let stop_signal = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop_signal))?;
    }
    say(&format!(
        "cell {name} ({}): starting {}; logs in {}",
        cell_path.display(),
        stages
            .iter()
            .map(|s| s.binary())
            .collect::<Vec<_>>()
            .join(", "),
        dir.display()
    ));
    let launched = Instant::now();
    let mut waiters: Vec<UnixStream> = Vec::new();
    let mut ending: Option<Ending> = None;
    let mut announced = false;
    let env = Launch {
        cell: &cell_path,
        ipc_root: &ipc_root,
        user: user.as_ref(),
        notify_dir: &dir,
    };

    while ending.is_none() {
        let now = Instant::now();
        if stop_signal.load(Ordering::Relaxed) {
            ending = Some(Ending::Asked);
            break;
        }
        // Control requests.
        while let Ok((stream, _)) = control.accept() {
            match control::read_request(&stream) {
                Some(Request::Status) => {
                    let text = status_text(&name, &cell_path, launched, &supervised, &ipc_root);
                    let _ = (&stream).write_all(text.as_bytes());
                }
                Some(Request::Down) => {
                    ending = Some(Ending::Asked);
                    waiters.push(stream);
                }
                None => {}
            }
        }
        // Notifications, exits, timeouts, starts; each stage starts once the one before
        // it is ready.
        let mut previous_ready = true;
        for s in supervised.iter_mut() {
            s.read_notifications(now);
            if let Some(e) = s.reap(now, &policy) {
                ending = Some(e);
            }
            s.advance(now, previous_ready, &env, &policy)?;
            previous_ready = matches!(s.state, State::Running { .. });
            if ending.is_some() {
                break;
            }
        }
        if !announced
            && supervised
                .iter()
                .all(|s| matches!(s.state, State::Running { .. }))
        {
            announced = true;
            say(&format!(
                "cell {name}: ready ({} stages running)",
                supervised.len()
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }

    let ending = ending.unwrap_or(Ending::Asked);
    match &ending {
        Ending::GaveUp(m) | Ending::ExitedUnasked(m) => say(m),
        Ending::Asked | Ending::OperatorQuit => say(&format!("stopping cell {name}")),
    }
    stop_all(&mut supervised, &policy);
    for mut w in waiters {
        let _ = writeln!(w, "cell {name} stopped");
    }
    let _ = std::fs::remove_file(&control_path);
    for s in &supervised {
        let _ = std::fs::remove_file(dir.join(format!("{}.notify", s.stage.section())));
    }
    say(&format!("cell {name} stopped"));
    Ok(ending.code())
}

/// Where the stages' executables are: beside this one (an installed or built tree), else
/// found on the `PATH`.
struct Binaries {
    dir: PathBuf,
}

impl Binaries {
    fn beside_this_one() -> Result<Binaries> {
        Ok(Binaries {
            dir: std::env::current_exe()?
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_default(),
        })
    }

    fn of(&self, s: StageName) -> PathBuf {
        let beside = self.dir.join(s.binary());
        if beside.exists() {
            beside
        } else {
            PathBuf::from(s.binary())
        }
    }
}

/// Every stage's settings first (`--check-config`): a broken file starts nothing.
fn check_settings(
    args: &UpArgs,
    stages: &[StageName],
    binaries: &Binaries,
    cell_path: &Path,
    user: Option<&User>,
) -> Result<()> {
    for stage in stages {
        let binary = binaries.of(*stage);
        let out = as_user(Command::new(&binary), user)
            .arg("--config")
            .arg(cell_path)
            .arg("--check-config")
            .args(args.flags(*stage))
            .stdin(Stdio::null())
            .output()
            .with_context(|| format!("starting {} --check-config", binary.display()))?;
        if !out.status.success() {
            bail!(
                "{} refuses the cell file; nothing was started:\n{}",
                stage.binary(),
                String::from_utf8_lossy(&out.stderr).trim_end()
            );
        }
    }
    Ok(())
}

/// The launcher's control socket (`evgest status` / `evgest down`), refused when a
/// launcher of the cell already answers on it.
fn listen_for_control(path: &Path, name: &str) -> Result<UnixListener> {
    if UnixStream::connect(path).is_ok() {
        bail!(
            "cell {name} is already up (its launcher answers on {}); `evgest down {name}` first",
            path.display()
        );
    }
    let _ = std::fs::remove_file(path);
    let control =
        UnixListener::bind(path).with_context(|| format!("listening on {}", path.display()))?;
    control.set_nonblocking(true)?;
    Ok(control)
}

/// What every stage of the cell is started with.
struct Launch<'a> {
    cell: &'a Path,
    ipc_root: &'a Path,
    user: Option<&'a User>,
    notify_dir: &'a Path,
}

impl Supervised {
    /// A stage not started yet, with its notification socket bound in `dir`.
    fn new(
        stage: StageName,
        binary: PathBuf,
        flags: Vec<String>,
        dir: &Path,
        user: Option<&User>,
    ) -> Result<Supervised> {
        let path = dir.join(format!("{}.notify", stage.section()));
        let _ = std::fs::remove_file(&path);
        let notify = UnixDatagram::bind(&path)?;
        notify.set_nonblocking(true)?;
        if let Some(u) = user {
            chown(&path, u)?;
        }
        Ok(Supervised {
            stage,
            binary,
            flags,
            notify,
            log: dir.join(format!("{}.log", stage.section())),
            child: None,
            state: State::Pending,
            limit: StartLimit::default(),
            restarts: 0,
            last_exit: None,
        })
    }

    /// If the stage's process ended: a clean exit ends the cell (the monitor's is the
    /// operator quitting), a failure is started again after a pause, until the start limit
    /// is spent and the cell gives up.
    fn reap(&mut self, now: Instant, policy: &Policy) -> Option<Ending> {
        let status = self.child.as_mut()?.try_wait().ok().flatten()?;
        self.child = None;
        let what = describe_exit(status);
        self.last_exit = Some(what.clone());
        if status.success() {
            self.state = State::Stopped;
            return Some(if self.stage == StageName::Monitor {
                Ending::OperatorQuit
            } else {
                Ending::ExitedUnasked(format!(
                    "{} {what} without being asked to stop; stopping the cell",
                    self.stage.binary()
                ))
            });
        }
        if self.limit.try_start(now + policy.restart_after, policy) {
            self.state = State::BackOff {
                at: now + policy.restart_after,
            };
            say(&format!(
                "{} {what}; starting it again in {} s (start {} of at most {} within {} s){}",
                self.stage.binary(),
                policy.restart_after.as_secs(),
                self.limit.recent(),
                policy.start_limit_burst,
                policy.start_limit_interval.as_secs(),
                last_words(&self.log, 1)
                    .map(|w| format!("; the last line of its log: {w}"))
                    .unwrap_or_default()
            ));
            return None;
        }
        self.state = State::Stopped;
        Some(Ending::GaveUp(format!(
            "{} failed {} times within {} s ({what}); giving up on it and stopping the \
             cell. Its last words (log {}):\n{}",
            self.stage.binary(),
            policy.start_limit_burst,
            policy.start_limit_interval.as_secs(),
            self.log.display(),
            last_words(&self.log, 5).unwrap_or_else(|| "(nothing)".into())
        )))
    }

    /// What time asks of the stage now: a start not ready in time is killed, a silent
    /// watchdog aborts it, an abort that does not end is killed, a pending stage starts
    /// when the one before is ready, a backed-off one when its pause is over.
    fn advance(
        &mut self,
        now: Instant,
        previous_ready: bool,
        env: &Launch,
        policy: &Policy,
    ) -> Result<()> {
        match self.state {
            State::Starting { since } if now - since > policy.start_timeout => {
                say(&format!(
                    "{} not ready after {} s: killing it",
                    self.stage.binary(),
                    policy.start_timeout.as_secs()
                ));
                self.signal(Signal::SIGKILL);
            }
            State::Running { beat, .. } if now - beat > policy.watchdog => {
                say(&format!(
                    "{}: no watchdog heartbeat for {} s: aborting it (SIGABRT)",
                    self.stage.binary(),
                    policy.watchdog.as_secs()
                ));
                self.signal(Signal::SIGABRT);
                self.state = State::Aborting { since: now };
            }
            State::Aborting { since } if now - since > policy.stop_timeout => {
                say(&format!(
                    "{} did not end {} s after SIGABRT: killing it (SIGKILL)",
                    self.stage.binary(),
                    policy.stop_timeout.as_secs()
                ));
                self.signal(Signal::SIGKILL);
                self.state = State::Aborting { since: now };
            }
            State::Pending if previous_ready && self.limit.try_start(now, policy) => {
                self.start(env, policy)?;
            }
            State::BackOff { at } if now >= at => {
                self.restarts += 1;
                self.start(env, policy)?;
            }
            _ => {}
        }
        Ok(())
    }
    fn start(&mut self, env: &Launch<'_>, policy: &Policy) -> Result<()> {
        let log = File::options()
            .create(true)
            .append(true)
            .open(&self.log)
            .with_context(|| format!("opening {}", self.log.display()))?;
        let notify = env
            .notify_dir
            .join(format!("{}.notify", self.stage.section()));
        let mut command = as_user(Command::new(&self.binary), env.user);
        command
            .arg("--config")
            .arg(env.cell)
            .args(&self.flags)
            .env("NOTIFY_SOCKET", &notify)
            .env("WATCHDOG_USEC", policy.watchdog.as_micros().to_string())
            .env(IPC_ROOT_ENV, env.ipc_root)
            .stdin(Stdio::null());
        if self.stage == StageName::Monitor {
            // The operator's view: the launcher's terminal, and its process group, so the
            // terminal view reads its keys; its messages (the summary) go to the terminal
            // and to its log.
            command
                .stdin(Stdio::inherit())
                .stdout(Stdio::inherit())
                .stderr(Stdio::piped());
        } else {
            // Its own process group: Ctrl-C reaches the launcher, which stops the stages in order.
            command
                .stdout(log.try_clone()?)
                .stderr(log.try_clone()?)
                .process_group(0);
        }
        // A launcher that dies (kill -9) takes its stages with it: each gets SIGTERM, stops
        // cleanly, and no orphaned cell goes on unsupervised.
        // SAFETY: prctl is async-signal-safe and touches nothing of the parent's.
        unsafe {
            command.pre_exec(|| {
                nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).map_err(std::io::Error::from)
            });
        }
        let mut child = command
            .spawn()
            .with_context(|| format!("starting {}", self.binary.display()))?;
        if let Some(stderr) = child.stderr.take() {
            std::thread::spawn(move || {
                let mut log = log;
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    eprintln!("{line}");
                    let _ = writeln!(log, "{line}");
                }
            });
        }
        self.child = Some(child);
        self.state = State::Starting {
            since: Instant::now(),
        };
        Ok(())
    }

    fn read_notifications(&mut self, now: Instant) {
        let mut buf = [0u8; 4096];
        while let Ok(n) = self.notify.recv(&mut buf) {
            let text = String::from_utf8_lossy(&buf[..n]);
            for line in text.lines() {
                match (line, self.state) {
                    ("READY=1", State::Starting { .. }) => {
                        self.state = State::Running {
                            since: now,
                            beat: now,
                        };
                        say(&format!("{} ready", self.stage.binary()));
                    }
                    ("WATCHDOG=1", State::Running { since, .. }) => {
                        self.state = State::Running { since, beat: now };
                    }
                    _ => {}
                }
            }
        }
    }

    fn signal(&self, signal: Signal) {
        if let Some(child) = &self.child {
            let _ = kill(Pid::from_raw(child.id() as i32), signal);
        }
    }
}

/// SIGTERM to every running stage, the last started first; SIGKILL after the stop timeout.
fn stop_all(supervised: &mut [Supervised], policy: &Policy) {
    for s in supervised.iter_mut().rev() {
        let Some(child) = s.child.as_mut() else {
            s.state = State::Stopped;
            continue;
        };
        let since = Instant::now();
        s.state = State::Stopping { since };
        let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
        loop {
            match child.try_wait() {
                Ok(Some(_)) | Err(_) => break,
                Ok(None) if since.elapsed() > policy.stop_timeout => {
                    say(&format!(
                        "{} did not stop within {} s: killing it",
                        s.stage.binary(),
                        policy.stop_timeout.as_secs()
                    ));
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
        s.child = None;
        s.state = State::Stopped;
    }
}

/// The user the stages run as: none (this process's own) unless started as root.
fn run_as(name: &str, allow_root: bool) -> Result<Option<User>> {
    let me = nix::unistd::geteuid();
    if !me.is_root() {
        return Ok(None);
    }
    if allow_root {
        say("warning: --allow-root: the stages run as root (a development machine only)");
        return Ok(None);
    }
    let user = User::from_name(name)?.with_context(|| {
        format!(
            "started as root, the stages run as the user '{name}', which does not exist: \
             install the package (it creates 'evgest'), `adduser --system --group {name}`, \
             name another with --user, or (a development machine) --allow-root"
        )
    })?;
    if user.uid.is_root() {
        bail!("--user {name} is root: the stages never run as root; name an unprivileged user");
    }
    Ok(Some(user))
}

fn as_user(mut command: Command, user: Option<&User>) -> Command {
    if let Some(u) = user {
        command.uid(u.uid.as_raw()).gid(u.gid.as_raw());
        if let Some(home) = u.dir.to_str() {
            command.env("HOME", home);
        }
    }
    command
}

fn chown(path: &Path, user: &User) -> Result<()> {
    std::os::unix::fs::chown(path, Some(user.uid.as_raw()), Some(user.gid.as_raw()))
        .with_context(|| format!("giving {} to {}", path.display(), user.name))
}

fn describe_exit(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exited with status {code}"),
        (None, Some(sig)) => format!(
            "was killed by {}",
            Signal::try_from(sig).map_or_else(|_| format!("signal {sig}"), |s| s.to_string())
        ),
        _ => "ended".into(),
    }
}

/// The last `n` non-empty lines of a stage's log.
fn last_words(log: &Path, n: usize) -> Option<String> {
    let file = File::open(log).ok()?;
    let lines: Vec<String> = BufReader::new(file)
        .lines()
        .map_while(Result::ok)
        .filter(|l| !l.trim().is_empty())
        .collect();
    let tail = &lines[lines.len().saturating_sub(n)..];
    (!tail.is_empty()).then(|| tail.join("\n"))
}

fn status_text(
    name: &str,
    cell: &Path,
    launched: Instant,
    supervised: &[Supervised],
    ipc_root: &Path,
) -> String {
    let now = Instant::now();
    let mut out = format!(
        "cell {name} ({}), launcher pid {}, up {} s; attach with {IPC_ROOT_ENV}={}\n",
        cell.display(),
        std::process::id(),
        launched.elapsed().as_secs(),
        ipc_root.display()
    );
    for s in supervised {
        let pid = s
            .child
            .as_ref()
            .map_or_else(|| "-".to_string(), |c| c.id().to_string());
        // The state's word (the column `evgest status --wait` reads), then what it adds.
        let (word, detail) = match s.state {
            State::Pending => ("pending", None),
            State::Starting { since } => {
                ("starting", Some(format!("({} s)", (now - since).as_secs())))
            }
            State::Running { since, .. } => (
                "running",
                Some(format!("(up {} s)", (now - since).as_secs())),
            ),
            State::BackOff { at } => (
                "failed,",
                Some(format!(
                    "starting again in {:.1} s",
                    at.saturating_duration_since(now).as_secs_f64()
                )),
            ),
            State::Stopping { .. } => ("stopping", None),
            State::Aborting { .. } => ("aborting", None),
            State::Stopped => ("stopped", None),
        };
        let notes: Vec<String> = detail
            .into_iter()
            .chain(s.last_exit.as_ref().map(|e| format!("last {e}")))
            .collect();
        let notes = if notes.is_empty() {
            String::new()
        } else {
            format!("  {}", notes.join("; "))
        };
        out.push_str(&format!(
            "{:<18} {word:<8} pid {pid:<8} restarts {}{notes}\n",
            s.stage.binary(),
            s.restarts,
        ));
    }
    out
}

/// A line of the launcher's own, on stderr.
fn say(message: &str) {
    eprintln!("evgest up: {message}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_is_named_by_its_file_without_toml_whatever_dots_it_has() {
        for (given, name) in [
            ("/etc/evgest/cell1.toml", "cell1"),
            ("cell1", "cell1"),
            ("/tmp/x/my.cell.toml", "my.cell"),
            ("my.cell", "my.cell"),
            ("line-2.cell_3.toml", "line-2.cell_3"),
        ] {
            assert_eq!(cell_name(Path::new(given)), name, "{given}");
        }
    }
}
