//! `docs/protocol.schema.json` is the JSON Schema that `planners::exec::protocol_schema` generates
//! from the exec protocol's message types: this test fails when the checked-in file differs, so
//! the document a Python or C++ planner author reads cannot drift from what bench sends and
//! accepts. With `BENCH_WRITE_SCHEMA=1` it writes the file instead of comparing.

use planners::exec::{protocol_schema, PROTOCOL};

#[test]
fn the_checked_in_schema_is_the_one_the_types_give() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/protocol.schema.json");
    let schema = protocol_schema();
    let generated = serde_json::to_string_pretty(&schema).unwrap() + "\n";
    if std::env::var_os("BENCH_WRITE_SCHEMA").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let on_disk = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        on_disk == generated,
        "{} differs from the schema of the message types: run `BENCH_WRITE_SCHEMA=1 cargo test --test protocol_schema` \
         and commit the file",
        path.display()
    );
    let defs = schema["$defs"].as_object().unwrap();
    for name in ["hello_bench", "hello_planner", "reset", "ready_or_plans", "step", "bye", "LaneMsg", "PlanMsg"] {
        assert!(defs.contains_key(name), "{name} in {:?}", defs.keys().collect::<Vec<_>>());
    }
    assert_eq!(defs["reset"]["properties"]["type"]["const"], "reset");
    assert_eq!(defs["hello_bench"]["properties"]["protocol"]["const"], PROTOCOL);
    let kinds = serde_json::to_string(&defs["AgentKind"]).unwrap();
    assert!(kinds.contains("pedestrian") && kinds.contains("cyclist"), "{kinds}");
}
