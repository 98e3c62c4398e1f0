//! The layers of `learned`: each module names only modules of a lower layer (ARCHITECTURE.md
//! draws them). A module that is added without a layer, or that reaches up, fails here.

use std::collections::BTreeSet;
use std::path::Path;

/// The modules, lowest layer first; a module may use the modules of lower layers only.
const LAYERS: &[(&str, &[&str])] = &[
    ("observation", &["observation"]),
    ("samples and losses", &["samples", "rl_losses"]),
    ("network", &["model"]),
    ("decoding", &["decode"]),
    ("profiles", &["profile"]),
    ("closed-loop validation", &["validation"]),
    ("data", &["data"]),
    ("checkpoint storage", &["checkpoint"]),
    ("trainers", &["train", "rl"]),
    ("planners and perf", &["planner", "torchscript", "perf"]),
    ("jobs", &["jobs"]),
];

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|(_, modules)| modules.contains(&module))
}

/// The source without comments and without the unit tests at its end (`#[cfg(test)]`).
fn code_of(text: &str) -> String {
    let body = text.split("#[cfg(test)]").next().unwrap_or("");
    body.lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n")
}

/// The crate modules a source names: `crate::m…` and the `m` of each `crate::{m…, …}`.
fn modules_named(code: &str) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            for item in group[..end].split(',') {
                let head: String = item.trim().chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                found.insert(head);
            }
        } else {
            found.insert(rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect());
        }
    }
    // Items of the crate root (`crate::TrainError`, `crate::Method`) are not modules.
    found.retain(|m| m.chars().next().is_some_and(|c| c.is_ascii_lowercase()));
    found
}

/// Each source file of the crate and the module it belongs to (`rl/sac.rs` is part of `rl`).
fn sources() -> Vec<(String, String)> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    let mut dirs = vec![src.clone()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                dirs.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(&src).unwrap();
                let module = rel.iter().next().unwrap().to_str().unwrap().trim_end_matches(".rs").to_string();
                files.push((module, std::fs::read_to_string(&path).unwrap()));
            }
        }
    }
    files.sort();
    files
}

#[test]
fn every_module_names_only_modules_below_it() {
    let files = sources();
    assert!(files.len() > 10, "found the sources");
    let mut wrong = Vec::new();
    for (module, text) in &files {
        if module == "lib" {
            continue;
        }
        let Some(own) = layer_of(module) else {
            wrong.push(format!("{module} has no layer in LAYERS (tests/layering.rs, ARCHITECTURE.md)"));
            continue;
        };
        for named in modules_named(&code_of(text)) {
            if named == *module {
                continue;
            }
            match layer_of(&named) {
                Some(l) if l < own => {}
                Some(l) => wrong.push(format!(
                    "{module} (layer {}) names {named} (layer {}): {}",
                    LAYERS[own].0,
                    LAYERS[l].0,
                    if l == own { "the same layer" } else { "a higher layer" }
                )),
                None => wrong.push(format!("{module} names {named}, which has no layer")),
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn the_scanner_finds_what_a_module_names() {
    let code = code_of(
        "use crate::model::Backbone;\nuse crate::{profile::Method, TrainError, data};\n// crate::jobs\nlet x = crate::rl::train();\n#[cfg(test)]\nmod tests { use crate::jobs; }",
    );
    let found: Vec<String> = modules_named(&code).into_iter().collect();
    assert_eq!(found, ["data", "model", "profile", "rl"]);
    assert!(layer_of("jobs") > layer_of("checkpoint"));
}
