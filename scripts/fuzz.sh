#!/usr/bin/env bash
# Builds the libFuzzer targets in fuzz/ and runs each for SECONDS (default
# 20), adding what it finds to fuzz/corpus/TARGET. Only the stable
# toolchain exists here: cargo-fuzz's nightly flags are enabled with
# RUSTC_BOOTSTRAP=1, and --sanitizer none (no AddressSanitizer; the code is
# safe Rust). A crash leaves its input in fuzz/artifacts/TARGET/ and fails.
#
#   scripts/fuzz.sh            # 20 s per target (what CI runs)
#   scripts/fuzz.sh 600        # the long variant: 10 minutes per target
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-20}
if ! cargo fuzz --version >/dev/null 2>&1; then
    cargo install cargo-fuzz --locked --quiet
fi
export RUSTC_BOOTSTRAP=1
cargo fuzz build --sanitizer none
for target in genome_json experiment_toml work_messages; do
    echo "fuzzing $target for $seconds s"
    cargo fuzz run --sanitizer none "$target" -- \
        -max_total_time="$seconds" -max_len=8192 -timeout=10 -print_final_stats=1 2>&1 \
        | grep -E "^(#[0-9]+ +DONE|stat::number_of_executed_units|stat::new_units_added|==[0-9]+== ERROR|SUMMARY|thread .* panicked)" || true
    test -z "$(ls -A fuzz/artifacts/"$target" 2>/dev/null)" || {
        echo "fuzz: $target crashed; inputs in fuzz/artifacts/$target" >&2
        exit 1
    }
done
echo "fuzz ok"
