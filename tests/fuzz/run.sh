#!/usr/bin/env bash
# Runs each fuzz target for a bounded time, one after another, on a copy of its seed corpus.
#   tests/fuzz/run.sh BUILD_DIR SECONDS [TARGET...]      (default: every target in BUILD_DIR)
# BUILD_DIR is a build with -DTESSERA_FUZZ=ON. What each run finds stays in
# BUILD_DIR/fuzz-work/<target>/ (corpus/, crash-* files, log). Extra libFuzzer flags: FUZZ_FLAGS.
# Exits non-zero if any target crashed; the others still run.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
build=$(cd "$1" && pwd)
seconds=$2
shift 2
targets=("$@")
if ((${#targets[@]} == 0)); then
  for exe in "$build"/tests/fuzz/fuzz_*; do [ -x "$exe" ] && targets+=("${exe##*/fuzz_}"); done
fi

failed=()
TIMEFORMAT=%U+%S
for target in "${targets[@]}"; do
  exe=$build/tests/fuzz/fuzz_$target
  work=$build/fuzz-work/$target
  mkdir -p "$work/corpus"
  touch "$work/started"  # crash files newer than this are this run's
  cp -n "$here/corpus/$target/"* "$work/corpus/" 2>/dev/null || true
  flags=(-max_total_time="$seconds" -timeout=20 -rss_limit_mb=3072 -print_final_stats=1
         -artifact_prefix="$work/")
  [ -f "$here/dict/$target.dict" ] && flags+=(-dict="$here/dict/$target.dict")
  # shellcheck disable=SC2086  # FUZZ_FLAGS is a list of flags
  cpu=$( { time "$exe" "${flags[@]}" ${FUZZ_FLAGS:-} "$work/corpus" >"$work/log" 2>&1; echo "rc=$?" >>"$work/log"; } 2>&1 )
  rc=$(sed -n 's/^rc=//p' "$work/log" | tail -1)
  # With -fork=N -ignore_crashes=1 libFuzzer exits 0 after crashes: its crash files tell.
  if [ "$rc" = 0 ] && [ -n "$(find "$work" -maxdepth 1 -name 'crash-*' -newer "$work/started" -print -quit)" ]; then rc=crash; fi
  # -fork=N reports its jobs' runs on "#N: cov:" lines; a single process in its final stats.
  runs=$(sed -n 's/^#\([0-9]*\): cov:.*/\1/p' "$work/log" | tail -1)
  [ -n "$runs" ] || runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$work/log" | tail -1)
  cpu_s=$(echo "$cpu" | tail -1 | awk -F+ '{printf "%.1f", $1 + $2}')
  if [ "$rc" = 0 ]; then
    echo "fuzz: $target: ${runs:-?} runs, ${cpu_s}s CPU, no crash"
  else
    failed+=("$target")
    echo "fuzz: $target: CRASH after ${runs:-?} runs (${cpu_s}s CPU); log $work/log" >&2
    grep -m1 -E '^==[0-9]+==ERROR|runtime error|invariant broken|deadly signal|terminate called|out-of-memory|timeout' "$work/log" >&2
    ls "$work"/crash-* "$work"/leak-* "$work"/timeout-* "$work"/oom-* 2>/dev/null >&2
  fi
done
if ((${#failed[@]})); then
  echo "fuzz: crashed: ${failed[*]}" >&2
  exit 1
fi
