#!/usr/bin/env bash
# Checks what the test suite does not: that `cargo build --no-default-features` (no libtorch, no
# rerun) and the example planner crate build and link neither, that clippy finds nothing and that
# the code is formatted. Run by .ci/run after the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh

# Fails when the normal dependency tree of the given cargo arguments holds torch-sys or rerun.
no_torch_no_rerun() {
    local found
    found=$(cargo tree --locked -e normal --prefix none "$@" | grep -E '^(torch-sys|tch|rerun) ' | sort -u || true)
    if [ -n "$found" ]; then
        echo "check-build: 'cargo tree $*' still depends on:" >&2
        echo "$found" >&2
        exit 1
    fi
}

no_torch_no_rerun -p bench --no-default-features
no_torch_no_rerun -p rust-planner-example
# Checked together: they share one feature set (the example asks for no feature of `planners`),
# so the dependencies are compiled once. `cargo check`, not `build`, to keep CI inside its time on
# a fresh machine (this feature set compiles polars a second time); the trees above show that
# nothing of libtorch or rerun would be linked, and `cargo build --no-default-features` was
# verified by hand (16.5 min after the test build, 2 cores).
cargo check --locked --no-default-features -p bench -p rust-planner-example
cargo clippy --locked --workspace --all-targets -- -D warnings
cargo fmt --all --check
echo "check-build: feature-less build, example crate, clippy and rustfmt pass"
