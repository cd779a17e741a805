//! Support for the root crate's integration tests: each test file says `mod common;`
//! and compiles its own copy, so helpers that only some files use carry
//! `#[allow(dead_code)]`. The helpers both crates need (temp dirs, running a binary,
//! reading a STATUSTEXT) are the sitl crate's test support, included by path: written
//! once for both crates.

#[path = "../../sitl/tests/common/process.rs"]
mod process;
pub mod relay;
#[path = "../../sitl/tests/common/statustext.rs"]
mod statustext;
#[path = "../../sitl/tests/common/temp.rs"]
mod temp;

use std::future::Future;
use std::io::{self, BufRead, BufReader, Lines, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use driftguard::link::transport::{Link, LinkOptions, SigningKey};
use driftguard::link::vocab::Identity;
use driftguard::link::{MavMessage, dialect};

#[allow(unused_imports)]
pub use process::{Out, output, output_with_stdin, output_within};
#[allow(unused_imports)]
pub use statustext::text_of;
#[allow(unused_imports)]
pub use temp::TempDir;

/// A UDP port free on loopback now (bound, then released for the code under test).
#[allow(dead_code)]
pub fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The decision logs (`*.jsonl`) in `dir` with their text, by name (the tlogs beside
/// them hold wall-clock times, so runs are compared on these).
#[allow(dead_code)]
pub fn decision_logs(dir: &Path) -> Vec<(String, String)> {
    let mut v: Vec<(String, String)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".jsonl"))
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read_to_string(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

/// `fixtures/<rel>` in the repository.
#[allow(dead_code)]
pub fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(rel)
}

/// The shared third-party data (`DRIFTGUARD_DATA`, else `../shared/data` beside the
/// repository), or `None` after one line saying the test skips.
#[allow(dead_code)]
pub fn shared_data(rel: &str) -> Option<PathBuf> {
    let root = std::env::var_os("DRIFTGUARD_DATA").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data"),
        PathBuf::from,
    );
    let path = root.join(rel);
    if path.exists() {
        Some(path)
    } else {
        eprintln!("skipped: {} absent (set DRIFTGUARD_DATA)", path.display());
        None
    }
}

/// The `driftguard` binary cargo built for these tests, with `XDG_STATE_HOME` set to a
/// directory of its own under the system temp dir: `monitor` keeps its state file
/// under `$XDG_STATE_HOME` by default, and a test must neither write into the real home
/// nor share a latched alarm with another test's monitor. A test that needs the
/// directory sets `XDG_STATE_HOME` itself (a later `.env` wins).
#[allow(dead_code)]
pub fn driftguard() -> Command {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let state =
        std::env::temp_dir().join(format!("driftguard-test-state-{}-{n}", std::process::id()));
    let mut c = Command::new(env!("CARGO_BIN_EXE_driftguard"));
    c.env("XDG_STATE_HOME", state);
    c
}

/// `f`, failing the test if it has not finished within `limit` (the bound on a whole
/// exchange; each receive has its own, shorter one).
#[allow(dead_code)]
pub async fn within<T>(limit: Duration, f: impl Future<Output = T>) -> T {
    tokio::time::timeout(limit, f).await.expect("test deadline")
}

/// An in-memory writer whose clones share one buffer: hand one to the code under
/// test, read what it wrote through another.
#[allow(dead_code)]
#[derive(Clone, Default)]
pub struct Shared(Arc<Mutex<Vec<u8>>>);

impl Write for Shared {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[allow(dead_code)]
impl Shared {
    pub fn bytes(&self) -> Vec<u8> {
        self.0.lock().unwrap().clone()
    }
    pub fn text(&self) -> String {
        String::from_utf8(self.bytes()).unwrap()
    }
}

/// Link options for a test endpoint: its identity, an optional signing key and the
/// bound on each receive.
#[allow(dead_code)]
pub fn link_options(
    identity: Identity,
    key: Option<&SigningKey>,
    recv_timeout: Duration,
) -> LinkOptions {
    LinkOptions {
        recv_timeout,
        signing: key.cloned(),
        ..LinkOptions::new(identity)
    }
}

/// A `udpin` link on an ephemeral loopback port (`127.0.0.1:0`), and its address.
#[allow(dead_code)]
pub async fn udpin(options: LinkOptions) -> (Link, SocketAddr) {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = socket.local_addr().unwrap();
    let link = Link::from_udp_socket(socket, true, options).await.unwrap();
    (link, addr)
}

/// A `udpout` link to `addr`.
#[allow(dead_code)]
pub async fn udpout(addr: SocketAddr, options: LinkOptions) -> Link {
    Link::connect(&format!("udpout:{addr}"), options)
        .await
        .unwrap()
}

/// The text of a message that must be a STATUSTEXT.
#[allow(dead_code)]
#[track_caller]
pub fn expect_text(m: &MavMessage) -> String {
    text_of(m).unwrap_or_else(|| panic!("expected STATUSTEXT, got {m:?}"))
}

/// The vehicle's (system 1's) COMMAND_ACK of `command` with `result`, addressed to
/// the companion (1, 191): for any MAV_CMD the monitor sends, where
/// [`driftguard::link::peer::SyntheticAutopilot::command_ack`] knows only the
/// vocabulary's commands.
#[allow(dead_code)]
pub fn autopilot_ack(command: dialect::MavCmd, result: dialect::MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: 1,
        target_component: 191,
    })
}

/// Two pseudo-terminals bridged back to back by `tests/support/pty_pair.py`
/// (standard library Python): `a` and `b` are the paths of their slave ends. The
/// helper is stopped and reaped when this is dropped.
#[allow(dead_code)]
pub struct PtyPair {
    child: Child,
    _stdout: Lines<BufReader<ChildStdout>>,
    pub a: String,
    pub b: String,
}

#[allow(dead_code)]
impl PtyPair {
    /// The pair, or `None` (after saying so) when `python3` is absent: the caller
    /// skips its test then.
    pub fn spawn() -> Option<Self> {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/support/pty_pair.py");
        let mut child = match Command::new("python3")
            .arg(script)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
        {
            Ok(c) => c,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                eprintln!("skipped: python3 not found");
                return None;
            }
            Err(e) => panic!("spawning the pty helper: {e}"),
        };
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let a = lines.next().unwrap().unwrap();
        let b = lines.next().unwrap().unwrap();
        Some(Self {
            child,
            _stdout: lines,
            a,
            b,
        })
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        drop(self.child.stdin.take()); // the helper exits when its stdin closes
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
