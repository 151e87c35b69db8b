#!/bin/sh
# Runs one fuzz target on one worker, niced, with the limits the robustness contract asks for:
#   fuzz/run.sh TARGET [SECONDS] [RUNS]
# It stops after SECONDS (default 180) or RUNS executions (default: no limit), whichever comes
# first. FUZZ_SANITIZER picks cargo-fuzz's sanitizer (default `address`; `none` runs about twice
# as fast on this safe-Rust code). New inputs go to fuzz/corpus/TARGET (ignored by git); the
# committed seeds are read from fuzz/seeds/TARGET. Crashes land in fuzz/artifacts/TARGET.
set -eu
cd "$(dirname "$0")"
t=$1
secs=${2:-180}
runs=${3:--1}
mkdir -p "corpus/$t"
exec nice -n 10 cargo +nightly fuzz run -s "${FUZZ_SANITIZER:-address}" "$t" "corpus/$t" "seeds/$t" -- \
    -rss_limit_mb=2048 -timeout=10 -max_total_time="$secs" -runs="$runs" -print_final_stats=1
