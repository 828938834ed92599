#!/usr/bin/env bash
# Builds everything and runs every test: formatting, lints, the Rust workspace (unit,
# integration, property and doc tests) and the documentation build.
# This is README's test command and what CI runs (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."

# CI's disk is small (a clean run once ran out of it): no incremental caches, which a
# one-off build never reuses and which are as large as the build itself.
export CARGO_INCREMENTAL=0
target_dir="${CARGO_TARGET_DIR:-$PWD/target}"
disk() {
    echo "== disk after $1: $(du -sh "$target_dir" 2>/dev/null | cut -f1) in ${target_dir#"$PWD"/}, $(df -h --output=avail . | tail -1 | tr -d ' ') free"
}

echo "== cargo fmt --check"
cargo fmt --all -- --check

# Zenoh (`--transport zenoh`) is a cargo feature, off in the default build and on here.
features="steadyhand/zenoh"

echo "== cargo clippy (all targets, Zenoh on, warnings are errors)"
cargo clippy --workspace --all-targets --locked --features "$features" -- -D warnings

echo "== cargo clippy of the default build (the program without Zenoh)"
cargo clippy -p steadyhand --bins --locked -- -D warnings

echo "== cargo clippy without default features (what an embedding app compiles)"
# steadyhand with default-features = false: core, transport and the sans-IO runtime only —
# no CLI (clap, indicatif, ctrlc), no iceoryx2, no MCAP.
cargo clippy -p steadyhand --no-default-features --lib --locked -- -D warnings
cargo clippy -p steadyhand-runtime --no-default-features --lib --locked -- -D warnings

disk "clippy"

echo "== cargo test (workspace)"
cargo test --workspace --locked --features "$features"
disk "cargo test"

echo "== cargo doc (warnings are errors)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked --features "$features"
disk "cargo doc"

# The CLI the Python tests compare against (python/tests/test_simulate.py runs `steadyhand
# sim`): the one `cargo test` built for the integration tests (a separate `cargo build` would
# resolve other features for shared dependencies and rebuild a gigabyte of them).
cli="$target_dir/debug/steadyhand"
test -x "$cli" || { echo "cargo test built no $cli" >&2; exit 1; }

# On a small disk (CI's), the debug build's intermediates go once its tests have run: the
# Python extension (release) and the fuzz targets are separate builds of their own.
free_gb() { df -BG --output=avail . | tail -1 | tr -dc '0-9'; }
if [ "$(free_gb)" -lt 8 ]; then
    echo "== low on disk ($(free_gb) GB free): removing target/debug but the CLI, and target/doc"
    keep="$(mktemp -d)"
    cp "$cli" "$keep/"
    rm -rf "$target_dir/debug" "$target_dir/doc"
    mkdir -p "$target_dir/debug"
    mv "$keep/steadyhand" "$cli"
    rmdir "$keep"
fi

echo "== python bindings (fresh venv, pip install .[test], pytest)"
# A fresh virtual environment each run, always at the same path (so cargo's cache of the
# extension, which depends on the interpreter's path, stays valid between runs).
venv="$PWD/.venv-test"
rm -rf "$venv"
python3 -m venv "$venv"
# pip builds the wheel with maturin (pyproject.toml's build-system) in release mode.
PIP_DISABLE_PIP_VERSION_CHECK=1 "$venv/bin/python" -m pip install --quiet ".[test]"
STEADYHAND_BIN="$cli" "$venv/bin/python" -m pytest python/tests -q
disk "python"
if [ "$(free_gb)" -lt 8 ]; then
    echo "== low on disk ($(free_gb) GB free): removing target/release (the extension's build)"
    rm -rf "$target_dir/release"
fi

echo "== fuzzing (every target, short fixed budget)"
# docs/FUZZING.md: installs cargo-fuzz into fuzz/target/tools if missing, builds the targets
# in fuzz/target (never target/) and fuzzes each for 20 s; fails on any crash. 4.5 min on
# 2 cores from a clean checkout (7 min under load), about half of it the install and build.
bash scripts/fuzz.sh 20
disk "fuzzing"

echo "== all tests passed"
