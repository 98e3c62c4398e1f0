//! Out-of-process planners: `--planners exec:'COMMAND ARGS'` runs a program in any language that
//! speaks the bench planner protocol on its stdin and stdout (`docs/protocol.md`,
//! `docs/protocol.schema.json`).
//!
//! The command starts (through `sh -c 'exec …'`) at the first batch of a work unit and is asked
//! for its handshake; it then gets a `reset` per batch and a `step` per lockstep frame, and
//! answers each with `ready` / `plans`. A child that exits, answers late (after
//! [`timeout`] per message), writes something that does not decode, or answers with the wrong
//! number of plans fails the scenes of that batch with the reason, is killed and reaped; the next
//! batch starts a fresh child, and the run goes on.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use harness::kinematics::{Action, LocalPose};
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use serde::{Deserialize, Serialize};

/// Protocol version spoken here.
pub const PROTOCOL: u32 = 1;
/// Largest message accepted from a child, bytes (a guard against garbage length prefixes).
pub const MAX_MESSAGE_BYTES: usize = 256 << 20;
/// Registry prefix of out-of-process planners.
pub const PREFIX: &str = "exec:";

/// Environment variable that sets the longest wait for one answer of a child, in seconds.
pub const TIMEOUT_ENV: &str = "BENCH_EXEC_TIMEOUT_S";

/// Longest wait accepted for one answer, s (a day: anything longer is a mistake in the value).
pub const MAX_WAIT_S: f64 = 86_400.0;

/// What went wrong in setting up or talking to a planner in another process.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ExecError {
    /// A wait (the step budget, [`TIMEOUT_ENV`]) that is no number of seconds in range.
    #[error("{what} = {value}: expected a number of seconds above 0 and at most {MAX_WAIT_S}")]
    BadWait {
        /// The setting: a flag or an environment variable.
        what: String,
        /// The value given, as given.
        value: String,
    },
    /// The child could not be started, or its handshake was missing or broke the protocol
    /// (the reason says which, in the protocol's words).
    #[error("{0}")]
    Handshake(String),
    /// A message of the child that is not the one the protocol asks for at that point.
    #[error("{0}")]
    Message(String),
}

/// A wait in seconds as a duration: finite, above 0 and at most [`MAX_WAIT_S`], else an error
/// that says which value of what was wrong.
pub fn wait_from_secs(what: &str, secs: f64) -> Result<Duration, ExecError> {
    if !(secs.is_finite() && secs > 0.0 && secs <= MAX_WAIT_S) {
        return Err(ExecError::BadWait { what: what.into(), value: secs.to_string() });
    }
    Ok(Duration::from_secs_f64(secs))
}

/// Longest wait for one answer of a child: `BENCH_EXEC_TIMEOUT_S` seconds where it is set, else
/// `step_budget` (the runner fails a slower answer anyway). An unreadable or out-of-range value
/// is an error, never a silent fallback.
pub fn answer_wait(step_budget: Duration) -> Result<Duration, ExecError> {
    let bad = |value: String| ExecError::BadWait { what: TIMEOUT_ENV.into(), value };
    match std::env::var(TIMEOUT_ENV) {
        Err(std::env::VarError::NotPresent) => Ok(step_budget),
        Err(std::env::VarError::NotUnicode(v)) => Err(bad(format!("{v:?}"))),
        Ok(v) => {
            let secs = v.trim().parse::<f64>().map_err(|_| bad(format!("{v:?}")))?;
            wait_from_secs(TIMEOUT_ENV, secs)
        }
    }
}

/// How messages after the handshake are framed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "lowercase")]
pub enum Framing {
    /// u32 little-endian length, then a MessagePack map.
    Msgpack,
    /// One JSON object per line.
    Jsonl,
}

/// bench's `hello`: the protocol version and what it offers.
#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "schema", schemars(rename = "hello_bench"))]
struct HelloOut<'a> {
    #[cfg_attr(feature = "schema", schemars(extend("const" = "hello")))]
    r#type: &'a str,
    #[cfg_attr(feature = "schema", schemars(extend("const" = PROTOCOL)))]
    protocol: u32,
    /// The framings the planner may choose from.
    framings: [Framing; 2],
    /// The observations offered (`state`: the simulated world as it is).
    #[cfg_attr(feature = "schema", schemars(extend("items" = {"enum": ["state"]})))]
    observations: [&'a str; 1],
}

/// The planner's `hello`: its name (the one the tables show) and its choices.
#[derive(Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "schema", schemars(rename = "hello_planner"))]
struct HelloIn {
    #[cfg_attr(feature = "schema", schemars(extend("const" = "hello")))]
    r#type: String,
    #[cfg_attr(feature = "schema", schemars(extend("const" = PROTOCOL)))]
    protocol: u32,
    /// Free text; the tables name the planner by it.
    #[serde(default)]
    name: String,
    /// One of the framings bench offered.
    framing: Framing,
    /// One of the observations bench offered.
    #[serde(default = "state")]
    #[cfg_attr(feature = "schema", schemars(extend("enum" = ["state"])))]
    observation: String,
}

fn state() -> String {
    "state".into()
}

/// A lane of a scene's map, as sent in `reset`.
#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct LaneMsg {
    id: u32,
    centerline: Vec<[f64; 2]>,
    successors: Vec<u32>,
    left_neighbours: Vec<u32>,
    right_neighbours: Vec<u32>,
    traffic_control: scenarios::TrafficControl,
    in_junction: bool,
    speed_limit_mps: Option<f64>,
}

#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
struct SceneMsg<'a> {
    slot: usize,
    id: &'a str,
    dt_s: f64,
    ego_length_m: f64,
    ego_width_m: f64,
    lanes: Vec<LaneMsg>,
    crosswalks: Vec<Vec<[f64; 2]>>,
    /// The route's lane ids in order (empty under `--route off`).
    route: Vec<u32>,
    /// The goal (`null` under `--route off`).
    goal: Option<PoseMsg>,
}

#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
struct PoseMsg {
    x: f64,
    y: f64,
    yaw: f64,
    speed: f64,
}

/// A new batch of scenes: their maps, routes and goals.
#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "schema", schemars(rename = "reset"))]
struct ResetMsg<'a> {
    #[cfg_attr(feature = "schema", schemars(extend("const" = "reset")))]
    r#type: &'a str,
    seed: u64,
    scenes: Vec<SceneMsg<'a>>,
}

#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
struct EgoMsg {
    x: f64,
    y: f64,
    yaw: f64,
    speed: f64,
}

#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
struct AgentMsg {
    id: u64,
    kind: scenarios::AgentKind,
    x: f64,
    y: f64,
    yaw: f64,
    length: f64,
    width: f64,
    vx: f64,
    vy: f64,
}

#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
struct LightMsg {
    lane: u32,
    state: scenarios::LightState,
}

#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
struct ViewMsg {
    slot: usize,
    frame: usize,
    ego: EgoMsg,
    agents: Vec<AgentMsg>,
    lights: Vec<LightMsg>,
}

/// One lockstep frame: the view of each scene still running.
#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "schema", schemars(rename = "step"))]
struct StepMsg<'a> {
    #[cfg_attr(feature = "schema", schemars(extend("const" = "step")))]
    r#type: &'a str,
    frame: usize,
    views: Vec<ViewMsg>,
}

/// One plan as a child writes it.
#[derive(Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "snake_case")]
enum PlanMsg {
    Action { accel_mps2: f64, yaw_rate_radps: f64 },
    Trajectory { poses: Vec<[f64; 3]> },
}

/// The planner's answers after the handshake: `ready` to a `reset`, `plans` to a `step` (one
/// plan per view, in order).
#[derive(Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "schema", schemars(rename = "ready_or_plans"))]
struct Reply {
    #[cfg_attr(feature = "schema", schemars(extend("enum" = ["ready", "plans"])))]
    r#type: String,
    #[serde(default)]
    plans: Vec<PlanMsg>,
}

/// The end of a session: the planner exits.
#[derive(Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "schema", schemars(rename = "bye"))]
struct ByeMsg {
    #[cfg_attr(feature = "schema", schemars(extend("const" = "bye")))]
    r#type: &'static str,
}

/// The JSON Schema (draft 2020-12) of every message of the protocol, generated from the types
/// bench writes and reads; `docs/protocol.schema.json` is this, and a test fails when the file
/// differs (`BENCH_WRITE_SCHEMA=1 cargo test --test protocol_schema` writes it anew). Needs the
/// `schema` feature.
#[cfg(feature = "schema")]
pub fn protocol_schema() -> serde_json::Value {
    let mut g = schemars::SchemaGenerator::new(schemars::generate::SchemaSettings::draft2020_12());
    let messages = [
        g.subschema_for::<HelloOut<'static>>(),
        g.subschema_for::<HelloIn>(),
        g.subschema_for::<ResetMsg<'static>>(),
        g.subschema_for::<Reply>(),
        g.subschema_for::<StepMsg<'static>>(),
        g.subschema_for::<ByeMsg>(),
    ];
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": format!("https://bench.invalid/protocol/{PROTOCOL}"),
        "title": format!("bench planner protocol, version {PROTOCOL}"),
        "description": "Every message bench and an exec planner exchange, generated from bench's types \
                        (planners::exec::protocol_schema); docs/protocol.md gives their order and framing.",
        "oneOf": messages.into_iter().map(schemars::Schema::to_value).collect::<Vec<_>>(),
        "$defs": g.take_definitions(true),
    })
}

/// A running child with its reader, writer and stderr threads.
struct Session {
    child: Child,
    framing: Framing,
    to_child: Option<Sender<Vec<u8>>>,
    from_child: Receiver<Result<Vec<u8>, String>>,
    stderr_tail: Arc<Mutex<VecDeque<u8>>>,
}

impl Session {
    fn start(command: &str, wait: Duration) -> Result<(Session, String), String> {
        let mut cmd = Command::new("sh");
        cmd.arg("-c")
            .arg(format!("exec {command}"))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        // The child leads a process group of its own, so whatever it starts is ended with it.
        #[cfg(unix)]
        std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
        let mut child = cmd.spawn().map_err(|e| format!("cannot start `{command}`: {e}"))?;
        let stdin = child.stdin.take().expect("piped");
        let stdout = child.stdout.take().expect("piped");
        let stderr = child.stderr.take().expect("piped");
        let stderr_tail = Arc::new(Mutex::new(VecDeque::new()));
        let tail = stderr_tail.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            let mut r = stderr;
            while let Ok(n) = r.read(&mut buf) {
                if n == 0 {
                    break;
                }
                let mut t = tail.lock().unwrap_or_else(|p| p.into_inner());
                t.extend(&buf[..n]);
                while t.len() > 2048 {
                    t.pop_front();
                }
            }
        });
        let (to_child, writer_rx) = mpsc::channel::<Vec<u8>>();
        std::thread::spawn(move || write_loop(stdin, writer_rx));
        let (reader_tx, from_child) = mpsc::channel();
        std::thread::spawn(move || read_loop(stdout, reader_tx));
        let hello = HelloOut {
            r#type: "hello",
            protocol: PROTOCOL,
            framings: [Framing::Msgpack, Framing::Jsonl],
            observations: ["state"],
        };
        let mut line = serde_json::to_vec(&hello).expect("plain values serialise");
        line.push(b'\n');
        let mut s = Session { child, framing: Framing::Jsonl, to_child: Some(to_child), from_child, stderr_tail };
        s.send_raw(line)?;
        let bytes = s.receive(wait)?;
        let h: HelloIn = serde_json::from_slice(&bytes).map_err(|e| format!("handshake: not a hello message ({e})"))?;
        if h.r#type != "hello" || h.protocol != PROTOCOL {
            return Err(format!(
                "handshake: expected hello for protocol {PROTOCOL}, got `{}` protocol {}",
                h.r#type, h.protocol
            ));
        }
        if h.observation != "state" {
            return Err(format!(
                "handshake: observation `{}` is not offered by this build (only `state`; the vectorized tensors come with the learned planners)",
                h.observation
            ));
        }
        s.framing = h.framing;
        Ok((s, h.name))
    }

    fn send_raw(&mut self, bytes: Vec<u8>) -> Result<(), String> {
        let tx = self.to_child.as_ref().ok_or("the child's stdin is closed")?;
        tx.send(bytes).map_err(|_| self.died("its stdin closed"))
    }

    fn send<T: Serialize>(&mut self, msg: &T) -> Result<(), String> {
        let bytes = frame_bytes(msg, self.framing);
        self.send_raw(bytes)
    }

    /// The next message, waiting at most `wait`. A child that exits without answering is seen
    /// at once, even where a process it started still holds its stdout open.
    fn receive(&mut self, wait: Duration) -> Result<Vec<u8>, String> {
        let deadline = std::time::Instant::now() + wait;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match self.from_child.recv_timeout(left.min(Duration::from_millis(100))) {
                Ok(Ok(bytes)) => return Ok(bytes),
                Ok(Err(e)) => return Err(self.died(&e)),
                Err(RecvTimeoutError::Disconnected) => return Err(self.died("its stdout closed")),
                Err(RecvTimeoutError::Timeout) if left.is_zero() => {
                    return Err(format!("no answer within {:.1} s", wait.as_secs_f64()))
                }
                Err(RecvTimeoutError::Timeout) => {
                    if let Ok(Some(_)) = self.child.try_wait() {
                        // Whatever it wrote before it exited is read out first.
                        if let Ok(Ok(bytes)) = self.from_child.recv_timeout(Duration::from_millis(50)) {
                            return Ok(bytes);
                        }
                        return Err(self.died("exited without answering"));
                    }
                }
            }
        }
    }

    fn reply(&mut self, wait: Duration, want: &str) -> Result<Reply, String> {
        let bytes = self.receive(wait)?;
        parse_reply(&bytes, self.framing, want)
    }

    /// Why the child stopped: its exit status and the end of its stderr.
    fn died(&mut self, what: &str) -> String {
        std::thread::sleep(Duration::from_millis(50));
        let status = match self.child.try_wait() {
            Ok(Some(s)) => format!("exited with {s}"),
            _ => "still running".into(),
        };
        let tail = self.stderr_tail.lock().unwrap_or_else(|p| p.into_inner());
        let text = String::from_utf8_lossy(&tail.iter().copied().collect::<Vec<_>>()).trim().to_string();
        if text.is_empty() {
            format!("the planner process {what}; it {status}")
        } else {
            format!("the planner process {what}; it {status}; its stderr ends: {text}")
        }
    }

    /// Asks the child to stop, kills it if it does not, reaps it, and ends whatever else is left
    /// in its process group.
    fn stop(mut self) {
        let _ = self.send(&ByeMsg { r#type: "bye" });
        self.to_child = None;
        for _ in 0..20 {
            if let Ok(Some(_)) = self.child.try_wait() {
                kill_group(self.child.id());
                return;
            }
            std::thread::sleep(Duration::from_millis(25));
        }
        self.kill();
    }

    /// Kills the child and its process group, and reaps the child.
    fn kill(&mut self) {
        kill_group(self.child.id());
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Session {
    /// However a session ends (a failed handshake included), its process group goes with it.
    fn drop(&mut self) {
        self.kill();
    }
}

/// Sends SIGKILL to the process group the child `pid` leads (the child and what it started).
#[cfg(unix)]
fn kill_group(pid: u32) {
    unsafe extern "C" {
        fn kill(pid: i32, sig: i32) -> i32;
    }
    const SIGKILL: i32 = 9;
    if let Ok(pid) = i32::try_from(pid) {
        // SAFETY: kill(2) only sends a signal; a negative pid names the group the child leads
        // (set up in `Session::start`), which holds no process of bench itself.
        unsafe {
            kill(-pid, SIGKILL);
        }
    }
}

#[cfg(not(unix))]
fn kill_group(_pid: u32) {}

/// `msg` framed as `framing` asks (a line, or a length and a MessagePack map).
fn frame_bytes<T: Serialize>(msg: &T, framing: Framing) -> Vec<u8> {
    match framing {
        Framing::Jsonl => {
            let mut v = serde_json::to_vec(msg).expect("plain values serialise");
            v.push(b'\n');
            v
        }
        Framing::Msgpack => {
            let body = rmp_serde::to_vec_named(msg).expect("plain values serialise");
            let mut v = (body.len() as u32).to_le_bytes().to_vec();
            v.extend(body);
            v
        }
    }
}

/// Decodes one message body (without its length prefix) that must be of type `want`.
fn parse_reply(bytes: &[u8], framing: Framing, want: &str) -> Result<Reply, String> {
    let reply: Reply = match framing {
        Framing::Jsonl => {
            serde_json::from_slice(bytes).map_err(|e| format!("answer is not valid JSON for `{want}`: {e}"))?
        }
        Framing::Msgpack => {
            rmp_serde::from_slice(bytes).map_err(|e| format!("answer is not valid MessagePack for `{want}`: {e}"))?
        }
    };
    if reply.r#type != want {
        return Err(format!("expected a `{want}` message, got `{}`", reply.r#type));
    }
    Ok(reply)
}

/// The `step` message bench writes for `views`, framed (the harness side of a frame's cost).
pub fn encode_step(views: &[EgoView<'_>], framing: Framing) -> Vec<u8> {
    frame_bytes(&step_msg(views), framing)
}

/// Decodes a `plans` message body into plans (the harness side of an answer's cost).
pub fn decode_plans(bytes: &[u8], framing: Framing) -> Result<Vec<Plan>, ExecError> {
    let reply = parse_reply(bytes, framing, "plans").map_err(ExecError::Message)?;
    Ok(reply.plans.into_iter().map(PlanMsg::into_plan).collect())
}

impl PlanMsg {
    fn into_plan(self) -> Plan {
        match self {
            PlanMsg::Action { accel_mps2, yaw_rate_radps } => Plan::Action(Action { yaw_rate_radps, accel_mps2 }),
            PlanMsg::Trajectory { poses } => {
                Plan::Trajectory(poses.into_iter().map(|[x, y, yaw]| LocalPose { x, y, yaw_rad: yaw }).collect())
            }
        }
    }
}

fn step_msg(views: &[EgoView<'_>]) -> StepMsg<'static> {
    StepMsg {
        r#type: "step",
        frame: views.first().map(|v| v.frame_index()).unwrap_or(0),
        views: views
            .iter()
            .map(|v| ViewMsg {
                slot: v.slot(),
                frame: v.frame_index(),
                ego: EgoMsg {
                    x: v.ego().position.x,
                    y: v.ego().position.y,
                    yaw: v.ego().yaw_rad,
                    speed: v.ego().speed_mps,
                },
                agents: v
                    .agents()
                    .iter()
                    .map(|a| AgentMsg {
                        id: a.track_id,
                        kind: a.kind,
                        x: a.centroid.x,
                        y: a.centroid.y,
                        yaw: a.yaw_rad,
                        length: a.extent.length_m,
                        width: a.extent.width_m,
                        vx: a.velocity_mps.x,
                        vy: a.velocity_mps.y,
                    })
                    .collect(),
                lights: v.traffic_lights().iter().map(|l| LightMsg { lane: l.lane.0, state: l.state }).collect(),
            })
            .collect(),
    }
}

fn write_loop(mut stdin: ChildStdin, rx: Receiver<Vec<u8>>) {
    for bytes in rx {
        if stdin.write_all(&bytes).and_then(|_| stdin.flush()).is_err() {
            break;
        }
    }
}

/// Reads the hello line, then frames of the framing the hello names, until the stream ends.
/// One line of at most `max` bytes (its newline included): `Ok(None)` at the end of the stream,
/// an error for a longer line (read no further than `max` + 1 bytes, so a child that never
/// ends its line cannot make bench buffer without bound).
fn read_line_capped(r: &mut impl BufRead, max: usize) -> Result<Option<Vec<u8>>, String> {
    let mut line = Vec::new();
    match (&mut *r).take(max as u64 + 1).read_until(b'\n', &mut line) {
        Ok(0) => Ok(None),
        Ok(_) if line.len() > max => Err(format!("wrote a line of over {max} bytes")),
        Ok(_) => Ok(Some(line)),
        Err(e) => Err(format!("read failed: {e}")),
    }
}

fn read_loop(stdout: std::process::ChildStdout, tx: Sender<Result<Vec<u8>, String>>) {
    let mut r = BufReader::new(stdout);
    let line = match read_line_capped(&mut r, MAX_MESSAGE_BYTES) {
        Ok(Some(line)) => line,
        Ok(None) => {
            let _ = tx.send(Err("ended before its handshake".into()));
            return;
        }
        Err(e) => {
            let _ = tx.send(Err(format!("handshake: {e}")));
            return;
        }
    };
    let framing = serde_json::from_slice::<serde_json::Value>(&line)
        .ok()
        .and_then(|v| serde_json::from_value::<Framing>(v["framing"].clone()).ok())
        .unwrap_or(Framing::Jsonl);
    if tx.send(Ok(line)).is_err() {
        return;
    }
    loop {
        let frame = match framing {
            Framing::Jsonl => match read_line_capped(&mut r, MAX_MESSAGE_BYTES).transpose() {
                None => return,
                Some(line) => line,
            },
            Framing::Msgpack => {
                let mut len = [0u8; 4];
                match r.read_exact(&mut len) {
                    Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return,
                    Err(e) => Err(format!("read failed: {e}")),
                    Ok(()) => {
                        let n = u32::from_le_bytes(len) as usize;
                        if n > MAX_MESSAGE_BYTES {
                            Err(format!("wrote a frame length of {n} bytes, over {MAX_MESSAGE_BYTES}"))
                        } else {
                            let mut body = vec![0u8; n];
                            r.read_exact(&mut body).map(|_| body).map_err(|e| format!("truncated frame: {e}"))
                        }
                    }
                }
            }
        };
        let failed = frame.is_err();
        if tx.send(frame).is_err() || failed {
            return;
        }
    }
}

/// The name the planner `command` gives in its handshake: it is started, greeted and sent `bye`
/// (each work unit starts it afresh). `bench run` tabulates an `exec:` planner under this name
/// ([`crate::Registry::name_exec_planners`]).
pub fn handshake_name(command: &str, wait: Duration) -> Result<String, ExecError> {
    let (session, name) = Session::start(command, wait).map_err(ExecError::Handshake)?;
    session.stop();
    Ok(name)
}

/// A planner in another process.
pub struct ExecPlanner {
    name: String,
    command: String,
    wait: Duration,
    session: Option<Session>,
    /// The name the child gave in its handshake.
    pub child_name: String,
}

impl ExecPlanner {
    /// A planner that runs `command`; `name` is its registry name (`exec:COMMAND`, or the name
    /// it gave in its handshake).
    pub fn new(name: &str, command: &str, wait: Duration) -> Self {
        ExecPlanner {
            name: name.to_string(),
            command: command.to_string(),
            wait,
            session: None,
            child_name: String::new(),
        }
    }

    fn fail(&mut self, reason: String) -> PlannerError {
        if let Some(mut s) = self.session.take() {
            s.kill();
        }
        PlannerError::Failed { name: self.name.clone(), reason }
    }
}

impl Drop for ExecPlanner {
    fn drop(&mut self) {
        if let Some(s) = self.session.take() {
            s.stop();
        }
    }
}

fn lane_msg(l: &scenarios::Lane) -> LaneMsg {
    let ids = |v: &[scenarios::LaneId]| v.iter().map(|x| x.0).collect::<Vec<_>>();
    LaneMsg {
        id: l.id.0,
        centerline: l.centerline.iter().map(|p| [p.x, p.y]).collect(),
        successors: ids(&l.successors),
        left_neighbours: ids(&l.left_neighbours),
        right_neighbours: ids(&l.right_neighbours),
        traffic_control: l.traffic_control,
        in_junction: l.in_junction,
        speed_limit_mps: l.speed_limit_mps,
    }
}

impl Planner for ExecPlanner {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, scenes: &[SceneInfo], seed: u64) -> Result<(), PlannerError> {
        if self.session.is_none() {
            let (s, child_name) = Session::start(&self.command, self.wait).map_err(|e| self.fail(e))?;
            self.session = Some(s);
            self.child_name = child_name;
        }
        let msg = ResetMsg {
            r#type: "reset",
            seed,
            scenes: scenes
                .iter()
                .enumerate()
                .map(|(slot, s)| SceneMsg {
                    slot,
                    id: &s.id,
                    dt_s: s.dt_s,
                    ego_length_m: s.ego_extent.length_m,
                    ego_width_m: s.ego_extent.width_m,
                    lanes: s.map.lanes().iter().map(lane_msg).collect(),
                    crosswalks: s
                        .map
                        .crosswalks()
                        .iter()
                        .map(|c| c.polygon.iter().map(|p| [p.x, p.y]).collect())
                        .collect(),
                    route: s.route.iter().map(|l| l.0).collect(),
                    goal: s.goal.map(|g| PoseMsg {
                        x: g.position.x,
                        y: g.position.y,
                        yaw: g.yaw_rad,
                        speed: g.speed_mps,
                    }),
                })
                .collect(),
        };
        let wait = self.wait;
        let session = self.session.as_mut().expect("started above");
        let result = session.send(&msg).and_then(|_| session.reply(wait, "ready").map(|_| ()));
        result.map_err(|e| self.fail(format!("reset: {e}")))
    }

    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        let frame = views.first().map(|v| v.frame_index()).unwrap_or(0);
        let msg = step_msg(views);
        let wait = self.wait;
        let Some(session) = self.session.as_mut() else {
            return Err(self.fail("no planner process (its reset failed)".into()));
        };
        let reply = match session.send(&msg).and_then(|_| session.reply(wait, "plans")) {
            Ok(r) => r,
            Err(e) => return Err(self.fail(format!("frame {frame}: {e}"))),
        };
        if reply.plans.len() != views.len() {
            let n = reply.plans.len();
            return Err(self.fail(format!("frame {frame}: {n} plans for {} views", views.len())));
        }
        Ok(reply.plans.into_iter().map(PlanMsg::into_plan).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_are_capped_without_reading_past_the_cap() {
        let mut r = std::io::Cursor::new(b"{\"a\":1}\n0123456789abcdef\nrest".to_vec());
        assert_eq!(read_line_capped(&mut r, 10).unwrap().as_deref(), Some(&b"{\"a\":1}\n"[..]));
        let err = read_line_capped(&mut r, 10).unwrap_err();
        assert!(err.contains("over 10 bytes"), "{err}");
        assert!(r.position() <= 8 + 11, "read {} bytes, past the cap", r.position());
        assert_eq!(read_line_capped(&mut std::io::Cursor::new(Vec::new()), 10).unwrap(), None);
    }

    #[test]
    fn mutated_protocol_messages_are_errors_or_plans_never_panics() {
        let reply = serde_json::json!({
            "type": "plans",
            "plans": [
                {"kind": "action", "accel_mps2": 0.5, "yaw_rate_radps": -0.1},
                {"kind": "trajectory", "poses": [[1.0, 0.0, 0.0], [2.0, 0.1, 0.05]]},
            ],
        });
        let hello = br#"{"type":"hello","protocol":1,"name":"p","framing":"msgpack","observation":"state"}"#.to_vec();
        let inputs = [
            (serde_json::to_vec(&reply).unwrap(), Some(Framing::Jsonl)),
            (rmp_serde::to_vec_named(&reply).unwrap(), Some(Framing::Msgpack)),
            (hello, None),
        ];
        for (bytes, framing) in &inputs {
            if let Some(f) = framing {
                assert_eq!(decode_plans(bytes, *f).unwrap().len(), 2, "the unmutated message decodes");
            }
        }
        let (mut errors, mut valid) = (0, 0);
        let mut rng = scenarios::rng::Rng::new(31);
        for k in 0..3000 {
            let (original, framing) = &inputs[k % 3];
            let mut bytes = original.clone();
            for _ in 0..1 + rng.below(3) {
                let at = rng.below(bytes.len().max(1));
                match rng.below(4) {
                    0 if !bytes.is_empty() => bytes[at] ^= 1 << rng.below(8),
                    1 if !bytes.is_empty() => bytes[at] = [0x00, 0xff, 0xdd, 0xdf, 0xc5, b'9', b'"'][rng.below(7)],
                    2 => bytes.truncate(at),
                    _ => bytes.splice(at..at, [0xdd, 0xff, 0xff, 0xff, 0xff]).for_each(drop),
                }
            }
            let outcome = std::panic::catch_unwind(|| match framing {
                Some(f) => decode_plans(&bytes, *f).map(|_| ()).map_err(|e| e.to_string()),
                None => serde_json::from_slice::<HelloIn>(&bytes).map(|_| ()).map_err(|e| e.to_string()),
            });
            match outcome {
                Ok(Ok(())) => valid += 1,
                Ok(Err(_)) => errors += 1,
                Err(_) => panic!("case {k} panicked on {bytes:?}"),
            }
        }
        eprintln!("exec protocol: 3000 cases, {errors} errors, {valid} valid results, 0 panics");
        assert!(errors > 1000, "most damage is detected");
    }

    #[test]
    fn waits_must_be_finite_positive_and_sane() {
        assert_eq!(wait_from_secs("x", 2.5).unwrap(), Duration::from_millis(2500));
        for bad in [-1.0, 0.0, f64::NAN, f64::INFINITY, 1e30] {
            let err = wait_from_secs("--step-budget-s", bad).unwrap_err().to_string();
            assert!(err.starts_with("--step-budget-s = "), "{err}");
        }
    }
}
