//! # planners — the planners bench compares, and the registry that names them
//!
//! Every planner implements [`harness::Planner`]; a [`Registry`] is the one table of (name,
//! description, factory) that builds one by name, expands a `--planners` value, lists the
//! planners for `--help` and answers an unknown name. [`Registry::builtin`] holds:
//! - the rule baselines (`baselines`): `log-replay` (the calibration row: the log itself),
//!   `constant-velocity`, and `idm` (route following with a leader, stopping for red lights and
//!   stop signs);
//! - `exec:COMMAND`, a planner in another process in any language ([`exec`]);
//! - with the `learned` feature (libtorch, on by default): the learned planners of the SoftCTRL
//!   paper (`all` = `bc-perturb`, `bptt`, `ppo`, `sac`, `sac-exkl`, `sac-imkl`; crate `learned`,
//!   checkpoints from `bench train`) and `torchscript:PATH`, a TorchScript module over the
//!   vectorized observation. Built without it, those names are still known, and asking for one
//!   says which feature it needs.
//!
//! Outside crates add their own planners with [`Registry::with`]:
//!
//! ```
//! let registry = planners::Registry::builtin(&planners::Settings::default())
//!     .unwrap()
//!     .with("my-cv", "constant velocity under another name", || Ok(Box::new(planners::ConstantVelocity)));
//! assert_eq!(registry.expand("baselines,my-cv").unwrap().len(), 4);
//! let p = registry.create("constant-velocity").unwrap();
//! assert_eq!(p.name(), "constant-velocity");
//! ```

mod baselines;
pub mod exec;
mod idm;
#[cfg(feature = "learned")]
mod learned_entries;

pub use baselines::{ConstantVelocity, LogReplay};
pub use idm::{IdmParams, IdmPlanner};

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use harness::{Planner, PlannerError};

/// The rule baselines, in table order; `baselines` names these.
pub const BASELINES: [&str; 3] = ["log-replay", "constant-velocity", "idm"];
/// The learned planners of the paper, in table order; `all` names these.
pub const LEARNED: [&str; 6] = ["bc-perturb", "bptt", "ppo", "sac", "sac-exkl", "sac-imkl"];
/// Prefix of a TorchScript planner's name: `torchscript:PATH`.
pub const TORCHSCRIPT_PREFIX: &str = "torchscript:";

/// What the built-in planners are built with: where the learned planners find their checkpoints
/// and where they run, and how long an `exec:` planner may take.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Checkpoint folder (`bench train --models`).
    pub models: PathBuf,
    /// Training profile whose checkpoints are used.
    pub profile: String,
    /// libtorch device of the learned and TorchScript planners: `cpu`, `cuda` or `cuda:N`.
    pub device: String,
    /// The run's step budget: how long an `exec:` planner may take for one answer, unless
    /// `BENCH_EXEC_TIMEOUT_S` says otherwise ([`exec::answer_wait`]).
    pub step_budget: Duration,
}

impl Default for Settings {
    /// `models/`, the `cpu` profile, on the CPU, the simulator's default step budget.
    fn default() -> Self {
        Settings {
            models: PathBuf::from("models"),
            profile: "cpu".into(),
            device: "cpu".into(),
            step_budget: harness::runner::SimConfig::default().step_budget,
        }
    }
}

/// Settings the built-in planners cannot be built with.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    /// `--profile` names no training profile.
    #[error("{0}")]
    Profile(String),
    /// `--device` names no libtorch device.
    #[error("{0}")]
    Device(String),
}

/// The group a registered planner belongs to: what `baselines` and `all` expand to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Group {
    /// The rule baselines (`baselines`).
    Baseline,
    /// The learned planners of the paper (`all`).
    Learned,
    /// Any other planner: `exec:`, `torchscript:`, or one an outside crate added.
    Other,
}

/// Builds a planner from the whole name it was asked for (for a prefix entry, the part after
/// the prefix is the argument: a command, a path).
type Factory = Arc<dyn Fn(&str) -> Result<Box<dyn Planner>, PlannerError>>;

/// One row of the registry.
#[derive(Clone)]
struct Entry {
    /// The name, or for a prefix entry the prefix (`exec:`).
    name: String,
    /// One line for `--help` and the unknown-name error.
    description: String,
    group: Group,
    /// Whether `name` is a prefix, followed by an argument (`exec:COMMAND`).
    prefix: bool,
    factory: Factory,
}

/// The planners bench can build, by name: one table of (name, description, factory) that gives
/// `--help`, [`expand`](Registry::expand), `all`, `baselines` and the error for an unknown name.
#[derive(Clone, Default)]
pub struct Registry {
    entries: Vec<Entry>,
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.entries.iter().map(|e| &e.name)).finish()
    }
}

impl Registry {
    /// bench's own planners: the rule baselines, `exec:COMMAND`, and the learned planners and
    /// `torchscript:PATH` (whose factories, built without the `learned` feature, say that they
    /// need it). Fails on settings the learned planners cannot use (an unknown profile or device).
    pub fn builtin(settings: &Settings) -> Result<Registry, SettingsError> {
        let mut r = Registry::default()
            .with("log-replay", "the logged ego itself: the calibration row", || Ok(Box::new(LogReplay)))
            .with("constant-velocity", "keeps its speed and heading: no acceleration, no turning", || {
                Ok(Box::new(ConstantVelocity))
            })
            .with("idm", "follows the route with IDM behind a leader, stops for lights and stop signs", || {
                Ok(Box::new(IdmPlanner::new(IdmParams::default())))
            });
        for e in r.entries.iter_mut() {
            e.group = Group::Baseline;
        }
        let step_budget = settings.step_budget;
        r = r.with_prefix(exec::PREFIX, "a planner in another process (docs/protocol.md)", move |name| {
            let wait = exec::answer_wait(step_budget)
                .map_err(|e| PlannerError::Unavailable { name: name.to_string(), reason: e.to_string() })?;
            Ok(Box::new(exec::ExecPlanner::new(name, &name[exec::PREFIX.len()..], wait)))
        });
        r.add_learned(settings)?;
        Ok(r)
    }

    /// The learned planners and `torchscript:` from crate `learned`.
    #[cfg(feature = "learned")]
    fn add_learned(&mut self, settings: &Settings) -> Result<(), SettingsError> {
        for e in learned_entries::entries(settings)? {
            self.insert(e);
        }
        Ok(())
    }

    /// Without the `learned` feature: the learned names, each saying what it needs.
    #[cfg(not(feature = "learned"))]
    fn add_learned(&mut self, _settings: &Settings) -> Result<(), SettingsError> {
        let needs = |name: &str| PlannerError::Unavailable {
            name: name.to_string(),
            reason: "a learned planner: this bench was built without the `learned` feature (libtorch); build it \
                     with `cargo build --features learned` (a default feature)"
                .into(),
        };
        for name in LEARNED {
            self.insert(Entry {
                name: name.into(),
                description: "learned planner of the SoftCTRL paper (needs the `learned` feature)".into(),
                group: Group::Learned,
                prefix: false,
                factory: Arc::new(move |n| Err(needs(n))),
            });
        }
        self.insert(Entry {
            name: TORCHSCRIPT_PREFIX.into(),
            description: "a TorchScript module over the observation (needs the `learned` feature)".into(),
            group: Group::Other,
            prefix: true,
            factory: Arc::new(move |n| Err(needs(n))),
        });
        Ok(())
    }

    /// Adds the planner `name`, made by `make`; it replaces an entry of the same name, in its
    /// place in the table and its group. Outside
    /// crates register their planners this way next to bench's.
    pub fn with(
        mut self,
        name: &str,
        description: &str,
        make: impl Fn() -> Result<Box<dyn Planner>, PlannerError> + 'static,
    ) -> Registry {
        self.insert(Entry {
            name: name.into(),
            description: description.into(),
            group: Group::Other,
            prefix: false,
            factory: Arc::new(move |_| make()),
        });
        self
    }

    /// Adds the planners named `PREFIX…`, made by `make` from the whole name (`exec:COMMAND`).
    pub fn with_prefix(
        mut self,
        prefix: &str,
        description: &str,
        make: impl Fn(&str) -> Result<Box<dyn Planner>, PlannerError> + 'static,
    ) -> Registry {
        self.insert(Entry {
            name: prefix.into(),
            description: description.into(),
            group: Group::Other,
            prefix: true,
            factory: Arc::new(make),
        });
        self
    }

    fn insert(&mut self, entry: Entry) {
        match self.entries.iter_mut().find(|e| e.name == entry.name && e.prefix == entry.prefix) {
            // The new one takes the old one's place and group: a tuned `idm` is still a baseline.
            Some(e) => *e = Entry { group: e.group, ..entry },
            None => self.entries.push(entry),
        }
    }

    /// The entry that builds `name`, if any: its own row, or the row of its prefix.
    fn entry(&self, name: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| if e.prefix { name.starts_with(&e.name) } else { e.name == name })
    }

    /// The names of a group, in registry order (table order for bench's own).
    pub fn names(&self, group: Group) -> Vec<&str> {
        self.entries.iter().filter(|e| e.group == group && !e.prefix).map(|e| e.name.as_str()).collect()
    }

    /// Expands one `--planners` value (`all`, `baselines`, or names separated by commas) into
    /// registry names. An entry of a prefix planner (`exec:COMMAND`) runs to the end of the value,
    /// since its argument may hold commas: it comes last, and a second one needs a second
    /// `--planners`.
    pub fn expand(&self, spec: &str) -> Result<Vec<String>, PlannerError> {
        let mut out = Vec::new();
        let mut rest = spec;
        while !rest.trim().is_empty() {
            let item = rest.trim_start();
            if let Some(e) = self.entries.iter().find(|e| e.prefix && item.starts_with(&e.name)) {
                let whole = item.trim_end();
                if whole.len() == e.name.len() {
                    return Err(PlannerError::Unavailable {
                        name: whole.to_string(),
                        reason: format!("{} needs an argument after the prefix", e.name),
                    });
                }
                out.push(whole.to_string());
                break;
            }
            let (name, tail) = item.split_once(',').unwrap_or((item, ""));
            rest = tail;
            match name.trim() {
                "" => {}
                "all" => out.extend(self.names(Group::Learned).into_iter().map(String::from)),
                "baselines" => out.extend(self.names(Group::Baseline).into_iter().map(String::from)),
                n if self.entry(n).is_some() => out.push(n.to_string()),
                n => return Err(PlannerError::Unavailable { name: n.to_string(), reason: self.unknown() }),
            }
        }
        let mut seen = std::collections::HashSet::new();
        out.retain(|n| seen.insert(n.clone()));
        Ok(out)
    }

    /// Names each `exec:COMMAND` in `names` by the name its planner gives in its handshake, as
    /// the tables should show it: the planner is started once to ask, then registered under that
    /// name (running `COMMAND`, each answer waited for at most `wait`), and the entry of `names`
    /// is replaced. A planner keeps its `exec:COMMAND` name where the handshake fails (the run
    /// then records its failure as usual), or where its name is empty, is another planner's
    /// (built-in, or a second `exec:` giving the same one) or is not one line of printable text;
    /// the returned notes say which and why.
    pub fn name_exec_planners(&mut self, names: &mut [String], wait: Duration) -> Vec<String> {
        let mut notes = Vec::new();
        let mut given: Vec<Option<String>> = vec![None; names.len()];
        for (i, name) in names.iter().enumerate() {
            let Some(command) = name.strip_prefix(exec::PREFIX) else { continue };
            match exec::handshake_name(command, wait) {
                Ok(said) => given[i] = Some(said),
                Err(e) => notes.push(format!("{name}: keeps its command as its name (handshake: {e})")),
            }
        }
        for i in 0..names.len() {
            let Some(said) = given[i].clone() else { continue };
            let twice = given.iter().enumerate().any(|(j, g)| j != i && g.as_deref() == Some(said.as_str()));
            let why = if said.trim().is_empty() || said.trim() != said || said.chars().any(char::is_control) {
                Some("its handshake name is empty, padded or not printable".to_string())
            } else if twice {
                Some(format!("another exec: planner also calls itself {said:?}"))
            } else if self.entry(&said).is_some() || names.contains(&said) || said == "all" || said == "baselines" {
                Some(format!("{said:?} is already a planner's name"))
            } else {
                None
            };
            if let Some(why) = why {
                notes.push(format!("{}: keeps its command as its name ({why})", names[i]));
                continue;
            }
            let command = names[i][exec::PREFIX.len()..].to_string();
            let label = said.clone();
            let description = format!("{}{command}", exec::PREFIX);
            *self = std::mem::take(self).with(&said, &description, move || {
                Ok(Box::new(exec::ExecPlanner::new(&label, &command, wait)) as Box<dyn Planner>)
            });
            names[i] = said;
        }
        notes
    }

    /// Builds the planner registered as `name`.
    pub fn create(&self, name: &str) -> Result<Box<dyn Planner>, PlannerError> {
        match self.entry(name) {
            Some(e) => (e.factory)(name),
            None => Err(PlannerError::Unavailable { name: name.to_string(), reason: self.unknown() }),
        }
    }

    /// The answer to an unknown name: what is known.
    fn unknown(&self) -> String {
        let names: Vec<String> =
            self.entries.iter().map(|e| if e.prefix { format!("{}…", e.name) } else { e.name.clone() }).collect();
        format!("unknown planner; known: {} (or `all`, `baselines`)", names.join(", "))
    }

    /// One line per planner, name and description, for `--help`.
    pub fn help(&self) -> String {
        let rows: Vec<(String, &str)> = self
            .entries
            .iter()
            .map(|e| {
                let name = if e.prefix { format!("{}…", e.name) } else { e.name.clone() };
                (name, e.description.as_str())
            })
            .collect();
        let width = rows.iter().map(|(n, _)| n.chars().count()).max().unwrap_or(0);
        let mut out = String::from("`baselines`: the rule baselines; `all`: the six learned planners.\n");
        for (name, description) in rows {
            out += &format!("  {name:width$}  {description}\n");
        }
        out
    }
}

/// Expands a `--planners` value with the [`Registry::builtin`] names.
pub fn expand(spec: &str) -> Result<Vec<String>, PlannerError> {
    Registry::builtin(&Settings::default()).expect("the default settings are valid").expand(spec)
}

/// Builds the planner registered as `name`, with the default [`Settings`].
pub fn create(name: &str) -> Result<Box<dyn Planner>, PlannerError> {
    Registry::builtin(&Settings::default()).expect("the default settings are valid").create(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn builtin() -> Registry {
        Registry::builtin(&Settings::default()).unwrap()
    }

    /// An `exec:` command that says hello as `name` and exits.
    #[cfg(unix)]
    fn says(name: &str) -> String {
        format!(
            r#"exec:echo '{{"type":"hello","protocol":1,"name":"{name}","framing":"jsonl","observation":"state"}}'"#
        )
    }

    #[cfg(unix)]
    #[test]
    fn exec_planners_take_their_handshake_names_unless_they_clash() {
        let mut r = builtin();
        let wait = Duration::from_secs(10);
        let mut names: Vec<String> = vec![
            "idm".into(),
            says("alpha"),
            says("beta"),
            says("twin"),
            says("twin"),
            says("idm"),
            "exec:false".into(),
        ];
        let notes = r.name_exec_planners(&mut names, wait);
        assert_eq!(names[..3], ["idm", "alpha", "beta"]);
        assert_eq!(names[3..6], [says("twin"), says("twin"), says("idm")], "clashing names keep their commands");
        assert_eq!(names[6], "exec:false");
        assert_eq!(notes.len(), 4, "{notes:?}");
        assert!(notes.iter().any(|n| n.contains("also calls itself \"twin\"")), "{notes:?}");
        assert!(notes.iter().any(|n| n.starts_with("exec:false") && n.contains("handshake")), "{notes:?}");
        let alpha = r.create("alpha").unwrap();
        assert_eq!(alpha.name(), "alpha");
        assert!(r.help().contains("alpha") && r.help().contains("exec:echo"), "{}", r.help());
        assert!(r.names(Group::Other).contains(&"beta"));
    }

    #[test]
    fn groups_expand_in_table_order() {
        let r = builtin();
        assert_eq!(r.expand("baselines").unwrap(), BASELINES);
        assert_eq!(r.expand("all").unwrap(), LEARNED);
        assert_eq!(r.expand(" idm, baselines ,idm").unwrap(), ["idm", "log-replay", "constant-velocity"]);
    }

    #[test]
    fn a_prefix_planner_takes_the_rest_of_the_value() {
        let r = builtin();
        assert_eq!(r.expand("idm,exec:python3 p.py --a,b").unwrap(), ["idm", "exec:python3 p.py --a,b"]);
        assert!(r.expand("idm,exec:").is_err());
    }

    #[test]
    fn an_unknown_name_lists_what_is_known() {
        let err = builtin().expand("idm,nope").unwrap_err().to_string();
        assert!(err.contains("nope") && err.contains("constant-velocity") && err.contains("exec:"), "{err}");
        assert!(builtin().create("nope").is_err());
    }

    #[test]
    fn an_added_planner_is_built_listed_and_replaces_its_namesake() {
        let r = builtin().with("mine", "my planner", || Ok(Box::new(ConstantVelocity))).with(
            "idm",
            "a replaced idm",
            || Ok(Box::new(LogReplay)),
        );
        assert_eq!(r.expand("baselines,mine").unwrap(), ["log-replay", "constant-velocity", "idm", "mine"]);
        assert_eq!(r.create("mine").unwrap().name(), "constant-velocity");
        assert_eq!(r.create("idm").unwrap().name(), "log-replay");
        assert!(r.help().contains("mine") && r.help().contains("a replaced idm"));
        // Replaced in place: idm keeps its place in the table and its group.
        assert_eq!(r.names(Group::Baseline), BASELINES);
    }

    #[cfg(not(feature = "learned"))]
    #[test]
    fn without_the_learned_feature_a_learned_name_says_what_it_needs() {
        for name in ["bc-perturb", "torchscript:m.pt"] {
            let err = builtin().create(name).err().unwrap().to_string();
            assert!(err.contains("`learned` feature"), "{err}");
        }
    }
}
