#!/usr/bin/env bash
# Runs the cargo-fuzz (libFuzzer) targets of fuzz/ (docs/FUZZING.md), each for a fixed time.
#
#   bash scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]
#
#   bash scripts/fuzz.sh 20                  # every target, 20 s each (what CI runs)
#   bash scripts/fuzz.sh 600 packet_decode   # one target, 10 minutes
#
# Environment:
#   FUZZ_RUNS=N    also stop a target after N executions (whichever comes first)
#   FUZZ_FRESH=1   start from the seeds alone, forgetting the corpus grown by earlier runs
#
# Needs only rustup's stable toolchain and a C++ compiler (libfuzzer-sys builds libFuzzer):
# cargo-fuzz is installed into fuzz/target/tools on first use. The targets are built with
# `cargo fuzz build -O -s none`:
# - `-s none`: cargo-fuzz's default sanitizer (AddressSanitizer) needs the nightly-only
#   `-Zsanitizer`, while the coverage instrumentation libFuzzer needs
#   (`-Cpasses=sancov-module`, `-Cllvm-args=-sanitizer-coverage-*`) is stable, so this
#   builds on stable with no RUSTC_BOOTSTRAP. The fuzzed crates have no `unsafe` code, so
#   AddressSanitizer would mostly slow the runs down; panics, aborts, hangs and memory
#   blow-ups are caught without it.
# - `-O`: without cargo-fuzz's global `-Cdebug-assertions`; fuzz/Cargo.toml turns debug
#   assertions and overflow checks back on for the steadyhand crates and the targets, so
#   arithmetic overflow in the code under test is still a crash.
#
# Each target fuzzes a working corpus fuzz/corpus/TARGET (git-ignored), seeded from the
# committed fuzz/seeds/TARGET; crash reproducers land in fuzz/artifacts/TARGET/ and logs in
# fuzz/target/fuzz-logs/. The reproducers of fixed bugs, fuzz/regressions/TARGET/, are
# replayed first. Exits non-zero if any target found a crash, a hang or an OOM, or a
# regression came back.
set -euo pipefail
cd "$(dirname "$0")/.."

ALL_TARGETS=(packet_decode endpoint device_node environment_node shared_node handshake scenario_toml)
CARGO_FUZZ_VERSION=0.13.2
TRIPLE=x86_64-unknown-linux-gnu

seconds="${1:-60}"
if ! [[ "$seconds" =~ ^[0-9]+$ ]] || [ "$seconds" -lt 1 ]; then
    echo "usage: bash scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]" >&2
    exit 2
fi
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=("${ALL_TARGETS[@]}")
fi
for t in "${targets[@]}"; do
    if ! [[ " ${ALL_TARGETS[*]} " == *" $t "* ]]; then
        echo "unknown fuzz target '$t' (targets: ${ALL_TARGETS[*]})" >&2
        exit 2
    fi
done

# Longest input per target (libFuzzer's -max_len): frames are at most 144 bytes, a
# handshake message 105 (1 KB holds a whole attacked session: longer inputs only add
# X25519 operations), the node targets' op streams a few KB (their seeds are up to 3.7 KB),
# and the longest preset scenario is about 20 KB of TOML.
max_len() {
    case "$1" in
        packet_decode | handshake) echo 1024 ;;
        scenario_toml) echo 32768 ;;
        *) echo 4096 ;;
    esac
}

fuzz_dir="$PWD/fuzz"
target_dir="$fuzz_dir/target"
tools="$target_dir/tools"
cargo_fuzz="$tools/bin/cargo-fuzz"
if ! "$cargo_fuzz" --version 2>/dev/null | grep -q " $CARGO_FUZZ_VERSION\$"; then
    echo "== installing cargo-fuzz $CARGO_FUZZ_VERSION into $tools"
    # Its own scratch build dir, beside the tools on the checkout's disk (not /tmp, which may
    # be a small filesystem of its own), never the main workspace's target/ (nor
    # CARGO_TARGET_DIR); removed once installed.
    build_tmp="$target_dir/cargo-fuzz-build"
    rm -rf "$build_tmp"
    cargo install cargo-fuzz --version "$CARGO_FUZZ_VERSION" --locked --quiet \
        --root "$tools" --target-dir "$build_tmp"
    rm -rf "$build_tmp"
fi

echo "== building fuzz targets (cargo fuzz build -O -s none)"
# --target-dir: the fuzz crate's own target dir even when CARGO_TARGET_DIR is set.
build=("$cargo_fuzz" build -O -s none --fuzz-dir "$fuzz_dir" --target-dir "$target_dir")
if [ ${#targets[@]} -eq ${#ALL_TARGETS[@]} ]; then
    "${build[@]}"
else
    for t in "${targets[@]}"; do
        "${build[@]}" "$t"
    done
fi

# The last value of libFuzzer's final statistic `stat::$1` in log `$2`.
final_stat() { sed -n "s/^stat::$1: *//p" "$2" | tail -1; }
# (A run that crashed at once has printed none of these: every lookup may come back empty.)

logs="$target_dir/fuzz-logs"
mkdir -p "$logs"
failed=()
summary=()
for t in "${targets[@]}"; do
    corpus="$fuzz_dir/corpus/$t"
    artifacts="$fuzz_dir/artifacts/$t"
    if [ "${FUZZ_FRESH:-0}" = 1 ]; then
        rm -rf "$corpus"
    fi
    mkdir -p "$corpus" "$artifacts"
    cp "$fuzz_dir/seeds/$t"/* "$corpus/"
    log="$logs/$t.log"
    bin="$target_dir/$TRIPLE/release/$t"
    # Reproducers of bugs found and fixed must stay fixed: each runs once first.
    # (Each is a file of fuzz/regressions/TARGET/, the README.md that explains them aside.)
    mapfile -t regressions < <(find "$fuzz_dir/regressions/$t" -type f ! -name '*.md' 2>/dev/null | sort)
    if [ ${#regressions[@]} -ne 0 ]; then
        echo "== replaying ${#regressions[@]} reproducer(s) of fuzz/regressions/$t"
        if ! "$bin" -rss_limit_mb=2048 -timeout=20 "${regressions[@]}" >"$logs/$t.regressions.log" 2>&1; then
            failed+=("$t (regression)")
            echo "!! a regression of $t is back; the end of its log:" >&2
            tail -n 40 "$logs/$t.regressions.log" >&2
        fi
    fi
    args=(
        -max_total_time="$seconds"
        -max_len="$(max_len "$t")"
        -rss_limit_mb=2048
        -timeout=20
        -print_final_stats=1
        -artifact_prefix="$artifacts/"
    )
    if [ -n "${FUZZ_RUNS:-}" ]; then
        args+=(-runs="$FUZZ_RUNS")
    fi
    echo "== fuzz $t: ${seconds} s${FUZZ_RUNS:+ or $FUZZ_RUNS runs} (log: ${log#"$PWD"/})"
    status=0
    "$bin" "${args[@]}" "$corpus" >"$log" 2>&1 || status=$?
    execs="$(final_stat number_of_executed_units "$log")"
    rate="$(final_stat average_exec_per_sec "$log")"
    took="$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -1)"
    cov="$(grep -o 'cov: [0-9]*' "$log" | tail -1 | cut -d' ' -f2 || true)"
    units="$(find "$corpus" -type f | wc -l)"
    if [ "$status" -ne 0 ]; then
        failed+=("$t")
        echo "!! $t failed (exit $status); the end of its log:" >&2
        tail -n 60 "$log" >&2
        echo "!! reproducers: $(ls "$artifacts" | sed "s|^|${artifacts#"$PWD"/}/|" | tr '\n' ' ')" >&2
    fi
    line="$(printf '%-17s executions %10s in %5s s  %6s exec/s  cov %5s  corpus %5s  %s' \
        "$t" "${execs:-?}" "${took:-?}" "${rate:-?}" "${cov:-?}" "$units" \
        "$([ "$status" -eq 0 ] && echo "no crash" || echo "FAILED (exit $status)")")"
    echo "   $line"
    summary+=("$line")
done

echo "== fuzz summary (${seconds} s per target)"
printf '   %s\n' "${summary[@]}"
if [ ${#failed[@]} -ne 0 ]; then
    echo "!! fuzz targets failed: ${failed[*]}" >&2
    exit 1
fi
