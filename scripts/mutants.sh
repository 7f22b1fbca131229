#!/usr/bin/env bash
# Mutation testing of one file or folder of moirl with cargo-mutants (not part of .ci/run):
# every mutant of the code in PATH (a function body replaced by a default value, an operator
# swapped, …) is built and the tests are run against it; a mutant no test fails on is "missed".
#
#   scripts/mutants.sh PATH [TEST …]
#
# PATH: a source file or folder, e.g. src/cost/schedule.rs, features/energy.rs, src/study/.
# TEST: integration test targets to run per mutant (`--test NAME`, e.g. schedule features);
#       default: the whole suite (`cargo test --release`), slow on a small machine.
# Environment: MUTANTS_JOBS (parallel builds, default 1), MUTANTS_TIMEOUT (seconds per test
# run, default: cargo-mutants' own, from the unmutated run), MUTANTS_RE (only the mutants whose
# name matches this regex, as listed by MUTANTS_LIST=1), MUTANTS_LIST=1 (list the mutants and
# their number, build nothing), MUTANTS_ARGS (more cargo-mutants options, e.g.
# "--baseline skip" to skip the unmutated run).
#
# Cost: every mutant rebuilds the moirl crate in release mode (several minutes each on a busy
# 2-core machine), so a module of ~90 mutants (features/energy.rs, src/cost/schedule.rs) takes
# hours there; pick a small module, a few TEST targets, or MUTANTS_RE.
#
# Needs `cargo install cargo-mutants` (crates.io). Mutants are built in a copy of the tree (the
# working tree is never modified), in release mode as CI tests; the outcomes go to
# target/mutants/<PATH with / → _>/mutants.out/ (caught.txt, missed.txt, timeout.txt,
# unviable.txt). Prints the counts and the missed mutants; exits 0 whatever they are.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 1 ]; then
    awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"
    exit 2
fi
path=${1%/}
shift
if [ ! -e "$path" ]; then
    echo "mutants.sh: $path: no such file or folder" >&2
    exit 2
fi
if ! cargo mutants --version >/dev/null 2>&1; then
    echo "mutants.sh: cargo-mutants is not installed (cargo install cargo-mutants)" >&2
    exit 2
fi
# the built-in features are compiled through a #[path] module, which cargo-mutants names
# src/cost/../../features/…: match on the path's tail
if [ -d "$path" ]; then
    filter=("--file" "**/$path/**")
else
    filter=("--file" "**/$path")
fi
if [ -n "${MUTANTS_RE:-}" ]; then
    filter+=("--re" "$MUTANTS_RE")
fi
if [ "${MUTANTS_LIST:-0}" = 1 ]; then
    list=$(cargo mutants --list "${filter[@]}")
    echo "$list"
    echo "$path: $(echo "$list" | grep -c .) mutants"
    exit 0
fi
tests=()
for t in "$@"; do
    tests+=("--test" "$t")
done
out="target/mutants/$(echo "$path" | tr '/' '_')"
mkdir -p "$out"
args=("${filter[@]}" "--output" "$out" "--jobs" "${MUTANTS_JOBS:-1}" "--profile" "release"
      "--copy-target=true" "--no-shuffle")
if [ -n "${MUTANTS_ARGS:-}" ]; then
    read -r -a extra <<<"$MUTANTS_ARGS"
    args+=("${extra[@]}")
fi
if [ -n "${MUTANTS_TIMEOUT:-}" ]; then
    args+=("--timeout" "$MUTANTS_TIMEOUT")
fi
echo "cargo mutants ${args[*]} -- ${tests[*]:-}" >&2
status=0
cargo mutants "${args[@]}" -- "${tests[@]}" || status=$?
# cargo-mutants: 0 all caught, 2 some missed, 3 some timed out, 4 the unmutated tree fails
if [ "$status" -ne 0 ] && [ "$status" -ne 2 ] && [ "$status" -ne 3 ]; then
    echo "mutants.sh: cargo mutants failed (exit $status); see $out/mutants.out/" >&2
    exit "$status"
fi
count() {
    local f="$out/mutants.out/$1.txt"
    if [ -f "$f" ]; then grep -c . "$f" || true; else echo 0; fi
}
caught=$(count caught)
missed=$(count missed)
timeout=$(count timeout)
unviable=$(count unviable)
viable=$((caught + missed + timeout))
echo
echo "$path: caught $caught, missed $missed, timeout $timeout, unviable $unviable"
if [ "$viable" -gt 0 ]; then
    # timeouts count as caught (the mutant broke the program), as cargo-mutants treats them
    echo "caught (with timeouts) $(( (caught + timeout) * 100 / viable )) % of $viable viable mutants"
fi
if [ "$missed" -gt 0 ]; then
    echo "missed:"
    sed 's/^/  /' "$out/mutants.out/missed.txt"
fi
