#!/usr/bin/env bash
# Coverage-guided fuzzing of rig's parsers (fuzz/, docs/reliability.md) with cargo-fuzz on the
# nightly toolchain the machine carries beside stable; the project itself builds on stable.
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]     default: 10 s each, every target
#
# Installs cargo-fuzz from crates.io when missing. Each target runs from its corpus
# (fuzz/corpus/<target>/, which grows) for the given time on one core; a crash or a hang stops the
# script with libFuzzer's reproducer in fuzz/artifacts/<target>/; copy it to
# fuzz/regressions/<target>/ once fixed, where `cargo test --test fuzz_regressions` replays it on
# stable. Prints one line per target: runs, executions per second, corpus size.
#
# RIG_FUZZ_SANITIZER (default address) is cargo fuzz's --sanitizer. CI sets none: the targets'
# paths are safe Rust but for one flock(2), the build is a minute shorter (223 against 280 s) and
# a 15 s run tries several times more inputs; panics, aborts, hangs and memory blow-ups are
# caught either way (docs/reliability.md).
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=${1:-10}
shift || true
targets=("$@")
if (( ${#targets[@]} == 0 )); then
    targets=(frame_decoder can_decoder dynamixel_decoder rig_config model_params calibration_file csv_import mcap_file)
fi

rustup run nightly rustc --version >/dev/null 2>&1 || rustup toolchain install nightly --profile minimal
command -v cargo-fuzz >/dev/null 2>&1 || cargo install cargo-fuzz --locked

sanitizer=${RIG_FUZZ_SANITIZER:-address}
cd fuzz
cargo +nightly fuzz build -O --sanitizer "$sanitizer"
for t in "${targets[@]}"; do
    # The corpus this run adds to stays out of git: fuzz/corpus/ holds the seeds, the run's
    # finds go to target/ (cargo fuzz's first corpus folder is where new inputs are written).
    work="target/corpus/$t"
    mkdir -p "$work" "artifacts/$t"
    log="target/fuzz-$t.log"
    if ! cargo +nightly fuzz run -O --sanitizer "$sanitizer" "$t" "$work" "corpus/$t" -- \
        -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
        >"$log" 2>&1; then
        echo "fuzz: $t failed; the reproducer is in fuzz/artifacts/$t/:" >&2
        tail -n 40 "$log" >&2
        exit 1
    fi
    runs=$(awk '/stat::number_of_executed_units/ {print $2}' "$log")
    rate=$(awk '/stat::average_exec_per_sec/ {print $2}' "$log")
    units=$(ls "$work" | wc -l)
    printf 'fuzz: %-18s %10s runs in %ss, %8s/s, %5s new inputs, 0 crashes\n' "$t" "$runs" "$seconds" "$rate" "$units"
done
