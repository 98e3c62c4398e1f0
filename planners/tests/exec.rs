//! The exec planner with the Python example (`examples/python/stopper.py`, served by the
//! `bench-planner` package of `python/`, which `scripts/test.sh` installs into `.venv`): both framings give the
//! same drive, and every fault (crash, hang, garbage, wrong batch size) fails only its batch with
//! the reason, kills the child and leaves no zombie. Skipped with a message where python3 is absent.

use std::path::PathBuf;
use std::time::Duration;

use harness::runner::{simulate, SimConfig};
use harness::Planner;
use planners::exec::ExecPlanner;
use scenarios::generated::{generate, Split};
use scenarios::Scene;

/// The command that serves the example: the Python of `BENCH_PYTHON`, else of the repository's
/// `.venv`, running the `bench_planner` package; `None` (the test skips) where it is not installed.
fn example() -> Option<String> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = std::env::var_os("BENCH_PYTHON").map(PathBuf::from).unwrap_or_else(|| root.join(".venv/bin/python"));
    let script = root.join("examples/python/stopper.py");
    match std::process::Command::new(&python).args(["-c", "import bench_planner"]).output() {
        Ok(o) if o.status.success() => Some(format!("{} -m bench_planner {}", python.display(), script.display())),
        _ => {
            eprintln!(
                "skipping: {} has no bench_planner package (scripts/test.sh installs it: pip install ./python)",
                python.display()
            );
            None
        }
    }
}

/// The tests of this file count this process's children, so they run one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn scenes() -> Vec<Scene> {
    (0..2).map(|i| generate(Split::Heldout, i).unwrap()).collect()
}

/// Zombie children of this test process (Linux: state Z in /proc/PID/stat).
fn zombies() -> usize {
    let me = std::process::id().to_string();
    let mut n = 0;
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else { continue };
        // pid (comm) state ppid …; comm may hold spaces, so split after the last ')'.
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r.split_whitespace().collect::<Vec<_>>()) else { continue };
        if rest.len() > 1 && rest[0] == "Z" && rest[1] == me {
            n += 1;
        }
    }
    n
}

fn run(p: &mut dyn Planner, scenes: &[Scene]) -> Vec<harness::runner::SceneRun> {
    let indexed: Vec<(usize, &Scene)> = scenes.iter().enumerate().collect();
    simulate(p, &indexed, 0, &SimConfig::default(), |_| {})
}

#[test]
fn the_python_example_drives_the_same_in_both_framings() {
    let _one_at_a_time = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let Some(cmd) = example() else { return };
    let s = scenes();
    let mut jsonl = ExecPlanner::new("exec:py", &format!("{cmd} --framing jsonl"), Duration::from_secs(30));
    let a = run(&mut jsonl, &s);
    assert_eq!(jsonl.child_name, "python-lane-idm");
    let mut msgpack = ExecPlanner::new("exec:py", &format!("{cmd} --framing msgpack"), Duration::from_secs(30));
    let b = run(&mut msgpack, &s);
    for (x, y) in a.iter().zip(&b) {
        assert!(x.error.is_none() && y.error.is_none(), "{:?} {:?}", x.error, y.error);
        assert_eq!(x.poses, y.poses, "the framing changes nothing");
        assert_eq!(x.poses.len(), s[x.scene_index].frames.len());
    }
    // It drives: it moves, and stays near the log like a lane follower does.
    assert!(
        a.iter().all(|r| r.metrics.progress_m > 10.0),
        "{:?}",
        a.iter().map(|r| r.metrics.progress_m).collect::<Vec<_>>()
    );
    drop(jsonl);
    drop(msgpack);
    assert_eq!(zombies(), 0);
}

#[test]
fn faults_fail_the_batch_kill_the_child_and_leave_no_zombie() {
    let _one_at_a_time = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let Some(cmd) = example() else { return };
    let s = scenes();
    // The zombie count sees an unreaped child.
    let mut unreaped = std::process::Command::new("true").spawn().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(zombies(), 1);
    unreaped.wait().unwrap();
    assert_eq!(zombies(), 0);
    for (fault, want) in [
        ("crash", "crashing on purpose"),
        ("hang", "no answer within 1.0 s"),
        ("garbage", "not valid JSON"),
        ("wrong-batch", "1 plans for 2 views"),
    ] {
        let mut p =
            ExecPlanner::new("exec:faulty", &format!("{cmd} --framing jsonl --fault {fault}"), Duration::from_secs(1));
        let started = std::time::Instant::now();
        let runs = run(&mut p, &s);
        for r in &runs {
            let e = r.error.as_deref().unwrap_or_default();
            assert!(e.contains("frame 5") && e.contains(want), "{fault}: {e}");
            assert_eq!(r.poses.len(), 6, "{fault}: frames 0–5 were simulated before the fault");
        }
        assert!(started.elapsed() < Duration::from_secs(20), "{fault} took {:?}", started.elapsed());
        assert_eq!(zombies(), 0, "{fault} left a zombie");
        // The next batch starts a fresh child (which fails at its frame 5 again).
        let again = run(&mut p, &s);
        assert!(again[0].error.as_deref().unwrap_or_default().contains(want), "{fault}: a fresh child ran");
        drop(p);
        assert_eq!(zombies(), 0, "{fault} left a zombie");
    }
    // A command that is not a planner fails at its handshake.
    let mut p = ExecPlanner::new("exec:true", "true", Duration::from_secs(2));
    let runs = run(&mut p, &s);
    assert!(runs[0].error.as_deref().unwrap_or_default().contains("handshake"), "{:?}", runs[0].error);
}

/// Processes of this machine whose command line is exactly `args`.
fn processes_running(args: &[&str]) -> usize {
    let want: Vec<u8> = args.iter().flat_map(|a| a.bytes().chain([0])).collect();
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| std::fs::read(e.path().join("cmdline")).is_ok_and(|c| c == want))
        .count()
}

#[test]
fn a_planner_that_exits_leaving_a_process_on_its_stdout_fails_at_once_and_its_group_is_ended() {
    let _one_at_a_time = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    if !std::path::Path::new("/proc/self/cmdline").exists() {
        eprintln!("skipping: no /proc to look for the left process in");
        return;
    }
    let s = scenes();
    // A sleep no other test runs, left holding the planner's stdout when the planner exits.
    let secs = format!("{}.5", 300 + std::process::id() % 1000);
    let mut p = ExecPlanner::new("exec:orphan", &format!("sh -c 'sleep {secs} & exit 0'"), Duration::from_secs(20));
    let started = std::time::Instant::now();
    let runs = run(&mut p, &s);
    let took = started.elapsed();
    let e = runs[0].error.as_deref().unwrap_or_default();
    assert!(e.contains("exited without answering"), "{e}");
    assert!(took < Duration::from_secs(5), "waited {took:?} for a planner that had exited");
    drop(p);
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(processes_running(&["sleep", &secs]), 0, "the planner's process group was ended");
}
