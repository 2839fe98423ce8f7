#!/usr/bin/env bash
# Builds the fuzz targets in tools/fuzz (cargo-fuzz, nightly) and runs each for a
# bounded time from its committed seed corpus (docs/reliability.md, "Fuzzing").
# FUZZ_SECONDS (default 20) is the time per target, FUZZ_JOBS (default: the cores)
# how many run at once; FUZZ_TARGETS (default: all) names the targets to run. Fails if a target cannot be built or finds a crash; a
# crashing input is kept under tools/fuzz/artifacts/<target>/ and named in the output.
# New inputs found during the run go to a scratch folder: the committed corpus stays
# as it is (`cargo +nightly fuzz cmin`/`run` by hand to grow it).
set -u
cd "$(dirname "$0")/fuzz"

seconds=${FUZZ_SECONDS:-20}
if ! cargo +nightly --version >/dev/null 2>&1; then
    echo "!!! fuzz: the nightly toolchain is missing (rustup toolchain install nightly)"
    exit 1
fi
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    echo "!!! fuzz: cargo-fuzz is missing (cargo install cargo-fuzz --locked)"
    exit 1
fi

# Safe Rust: no sanitizer (faster to build and run); debug assertions and overflow
# checks are on (cargo-fuzz's default), so an arithmetic overflow is a crash too.
build_flags=(-s none)
echo "building the fuzz targets"
cargo +nightly fuzz build "${build_flags[@]}" || { echo "!!! fuzz: the targets do not build"; exit 1; }

targets=${FUZZ_TARGETS:-$(cargo +nightly fuzz list)}
jobs=${FUZZ_JOBS:-$(nproc)}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT

# One target: new inputs to the scratch folder, the committed corpus read only.
fuzz_one() {
    local t=$1
    mkdir -p "$scratch/$t" "artifacts/$t"
    cargo +nightly fuzz run "${build_flags[@]}" "$t" "$scratch/$t" "corpus/$t" -- \
        -max_total_time="$seconds" -print_final_stats=1 -timeout=10 -rss_limit_mb=2048 \
        -artifact_prefix="artifacts/$t/" >"$scratch/$t.log" 2>&1
    echo $? >"$scratch/$t.rc"
}

# FUZZ_JOBS (default: the number of cores) targets at a time, each on one core.
echo "running $(echo $targets | wc -w) targets, ${seconds} s each, $jobs at a time"
running=0
for t in $targets; do
    echo "--- $t"
    fuzz_one "$t" &
    running=$((running + 1))
    if [ $running -ge "$jobs" ]; then
        wait -n
        running=$((running - 1))
    fi
done
wait

failed=0
declare -a results=()
for t in $targets; do
    log="$scratch/$t.log"
    rc=$(cat "$scratch/$t.rc" 2>/dev/null || echo 1)
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    found=$(ls "$scratch/$t" | wc -l)
    if [ "$rc" -eq 0 ]; then
        results+=("ok     $t: ${execs:-?} executions in ${seconds} s, $found new corpus inputs")
    else
        failed=1
        echo
        echo "!!! $t failed (exit $rc):"
        tail -40 "$log"
        crash=$(sed -n 's/.*Test unit written to \(.*\)/\1/p' "$log" | tail -1)
        results+=("CRASH  $t: exit $rc after ${execs:-?} executions; input: tools/fuzz/${crash:-?}")
    fi
done
echo
echo "=== fuzz summary"
printf '  %s\n' "${results[@]}"
exit $failed
