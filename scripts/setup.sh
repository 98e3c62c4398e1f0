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

# libtorch, for the learned planners (tch 0.26 links libtorch 2.13). The only libtorch on the
# package registry is the torch==2.13.0 Python wheel; without its CUDA dependencies it is a
# CPU libtorch of about 1.25 GB. Two small CUDA runtime wheels are still needed because
# libtorch_cpu.so links libcudart.so.13 and libcupti.so.13 even when no GPU is used. It goes into
# the project-local .venv, and .venv/libtorch points at it; .cargo/config.toml gives cargo that
# path as LIBTORCH (a LIBTORCH set by the user, e.g. a full CUDA wheel, wins).
torch_version="2.13.0"
if [ -z "${LIBTORCH:-}" ]; then
    root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
    venv="$root/.venv"
    if [ ! -e "$venv/libtorch/lib/libtorch_cpu.so" ]; then
        echo "setup: installing libtorch $torch_version (torch wheel, CPU part only) into $venv ..." >&2
        command -v python3 >/dev/null 2>&1 || { echo "setup: python3 is needed to install libtorch" >&2; exit 1; }
        [ -x "$venv/bin/pip" ] || python3 -m venv "$venv"
        "$venv/bin/pip" install --quiet --disable-pip-version-check --no-deps "torch==$torch_version"
        "$venv/bin/pip" install --quiet --disable-pip-version-check --no-deps \
            "nvidia-cuda-runtime==13.0.96.*" "nvidia-cuda-cupti==13.0.85.*"
        site="$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
        ln -sfn "${site#"$venv"/}/torch" "$venv/libtorch"
    fi
fi
