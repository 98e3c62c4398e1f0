#!/usr/bin/env bash
# Makes this machine ready to build and test bench. Safe to run again: it only installs what is
# missing. Sourced by scripts/main.sh and scripts/test.sh.
set -euo pipefail

need_rust="1.95"
if ! command -v cargo >/dev/null 2>&1; then
    if [ -x "$HOME/.cargo/bin/cargo" ]; then
        export PATH="$HOME/.cargo/bin:$PATH"
    else
        echo "bench needs a Rust toolchain (rustc >= $need_rust) with cargo." >&2
        echo "Install it with rustup (https://rustup.rs), then run this command again." >&2
        exit 1
    fi
fi
have=$(rustc --version | awk '{print $2}')
if [ "$(printf '%s\n%s\n' "$need_rust" "$have" | sort -V | head -n1)" != "$need_rust" ]; then
    echo "rustc $have is older than $need_rust; run 'rustup update' and try again." >&2
    exit 1
fi
