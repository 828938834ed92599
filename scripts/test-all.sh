#!/usr/bin/env bash
# Builds everything and runs every test: formatting, lints, the Rust workspace (unit,
# integration, property and doc tests) and the documentation build.
# This is README's test command and what CI runs (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy (all targets, warnings are errors)"
cargo clippy --workspace --all-targets --locked -- -D warnings

echo "== cargo clippy without default features (what an embedding app compiles)"
# steadyhand with default-features = false: core, transport and the sans-IO runtime only —
# no CLI (clap, indicatif, ctrlc), no iceoryx2, no MCAP.
cargo clippy -p steadyhand --no-default-features --lib --locked -- -D warnings
cargo clippy -p steadyhand-runtime --no-default-features --lib --locked -- -D warnings

echo "== cargo test (workspace)"
cargo test --workspace --locked

echo "== cargo doc (warnings are errors)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked

echo "== python bindings (fresh venv, pip install .[test], pytest)"
# The CLI the Python tests compare against (tests/…/test_simulate.py runs `steadyhand sim`).
cargo build --bin steadyhand --locked
target_dir="${CARGO_TARGET_DIR:-$PWD/target}"
# A fresh virtual environment each run, always at the same path (so cargo's cache of the
# extension, which depends on the interpreter's path, stays valid between runs).
venv="$PWD/.venv-test"
rm -rf "$venv"
python3 -m venv "$venv"
# pip builds the wheel with maturin (pyproject.toml's build-system) in release mode.
PIP_DISABLE_PIP_VERSION_CHECK=1 "$venv/bin/python" -m pip install --quiet ".[test]"
STEADYHAND_BIN="$target_dir/debug/steadyhand" "$venv/bin/python" -m pytest python/tests -q

# What the builds so far take (CI once ran out of disk installing cargo-fuzz).
echo "== disk: $(du -sh "$target_dir" | cut -f1) in ${target_dir#"$PWD"/}, $(df -h --output=avail . | tail -1 | tr -d ' ') free"

echo "== fuzzing (every target, short fixed budget)"
# docs/FUZZING.md: installs cargo-fuzz into fuzz/target/tools if missing, builds the targets
# in fuzz/target (never target/) and fuzzes each for 20 s; fails on any crash. 4.5 min on
# 2 cores from a clean checkout (7 min under load), about half of it the install and build.
bash scripts/fuzz.sh 20

echo "== all tests passed"
