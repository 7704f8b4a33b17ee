#!/usr/bin/env bash
# Fuzzing gtpcl's parsers of outside data with cargo-fuzz (libFuzzer). See fuzz/README.md.
#
#   scripts/fuzz.sh build                 build every target (fuzz/target)
#   scripts/fuzz.sh seeds                 write the seed corpora into fuzz/corpus/<target>/
#   scripts/fuzz.sh run SECONDS [T...]    fuzz each target (default: all) for SECONDS;
#                                         FUZZ_JOBS=N runs N targets at a time (default 1)
#   scripts/fuzz.sh list                  the targets
#   scripts/fuzz.sh ci                    install cargo-fuzz if needed, build, seed, 2 s each
#
# Logs go to fuzz/logs/<target>.log; a crash leaves its input in fuzz/artifacts/<target>/.
# Sanitizer: none. The code is safe Rust; what fuzzing looks for is panics, arithmetic
# overflow (cargo fuzz builds with debug assertions and overflow checks), unbounded
# allocation (-rss_limit_mb, -malloc_limit_mb) and hangs (-timeout). This needs no nightly
# toolchain.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
TARGETS=(cornell_cpos cornell_pcd jacquard_grasps ivalab_annotations regrad_grasps images
         train_config checkpoint torch_checkpoint split service_request)
FUZZ_FLAGS=(-timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=1024 -max_len=1048576)

# 16 codegen units instead of cargo-fuzz's release default of 1: tch's generated bindings
# then compile in parallel (minutes less on 2 cores), at a small cost in executions per second.
# FUZZ_PROFILE=dev (what `ci` uses) builds without optimisation: a third of the build time,
# enough executions for CI's smoke run; long runs should use the default, release.
FUZZ_PROFILE=${FUZZ_PROFILE:-release}
build() {
  if [ "$FUZZ_PROFILE" = dev ]; then cargo fuzz build -s none --dev; else cargo fuzz build -s none --codegen-units 16; fi
}
bin_dir() { if [ "$FUZZ_PROFILE" = dev ]; then echo debug; else echo release; fi; }

seeds() {
  local shared=()
  [ -d ../shared/data ] && shared=(--shared ../shared/data)
  # SEEDS_BIN (what `ci` uses): the binary `cargo test --workspace` has just built; a
  # `cargo run -p gtpcl-fuzzing` would rebuild crates for that package's own features.
  if [ -n "${SEEDS_BIN:-}" ] && [ -x "$SEEDS_BIN" ]; then
    "$SEEDS_BIN" --out fuzz/corpus "${shared[@]}"
  else
    cargo run -q -p gtpcl-fuzzing --bin gtpcl-fuzz-seeds -- --out fuzz/corpus "${shared[@]}"
  fi
}

run_one() { # SECONDS TARGET
  local secs=$1 t=$2 log=fuzz/logs/$2.log
  mkdir -p fuzz/logs fuzz/artifacts/"$t" fuzz/corpus/"$t"
  # The binary from `build`, run directly: editing the sources while a long run goes on
  # then cannot rebuild it under the run's feet.
  local bin=fuzz/target/x86_64-unknown-linux-gnu/$(bin_dir)/$t
  [ -x "$bin" ] || { echo "$t: not built; run scripts/fuzz.sh build" >&2; return 1; }
  if "$bin" fuzz/corpus/"$t" "${FUZZ_FLAGS[@]}" -max_total_time="$secs" \
      -artifact_prefix=fuzz/artifacts/"$t"/ >"$log" 2>&1; then
    echo "$t: $(grep -E '^Done [0-9]+ runs' "$log" | tail -1); $(grep -E '#[0-9]+[[:space:]]+DONE' "$log" | tail -1 | sed -E 's/.*(cov: [0-9]+).*(corp: [^ ]+).*(exec\/s: [0-9]+).*/\1 \2 \3/')"
  else
    echo "$t: FAILED — see $log and fuzz/artifacts/$t/" >&2
    grep -E 'panicked|ERROR|SUMMARY|Test unit written' "$log" | head -5 >&2
    return 1
  fi
}

case "${1:-}" in
  build) build ;;
  seeds) seeds ;;
  list) printf '%s\n' "${TARGETS[@]}" ;;
  run)
    secs=${2:?usage: scripts/fuzz.sh run SECONDS [TARGET...]}
    shift 2
    ts=("$@")
    [ ${#ts[@]} -eq 0 ] && ts=("${TARGETS[@]}")
    export -f run_one bin_dir
    export FUZZ_PROFILE
    export FUZZ_FLAGS_STR="${FUZZ_FLAGS[*]}"
    printf '%s\n' "${ts[@]}" | xargs -P "${FUZZ_JOBS:-1}" -I{} bash -c \
      'FUZZ_FLAGS=($FUZZ_FLAGS_STR); run_one "$0" "$1"' "$secs" {}
    ;;
  ci)
    # A debug build of cargo-fuzz: it only drives cargo, and compiles in half the time.
    command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked --debug --version 0.13.2
    export FUZZ_PROFILE=dev
    build
    SEEDS_BIN=target/debug/gtpcl-fuzz-seeds seeds
    FUZZ_JOBS=2 "$0" run 2
    ;;
  *) sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 2 ;;
esac
