#!/usr/bin/env bash
# Mutation testing of one file or folder of moirl with cargo-mutants (not part of .ci/run):
# every mutant of the code in PATH (a function body replaced by a default value, an operator
# swapped, …) is built and the tests are run against it; a mutant no test fails on is "missed".
#
#   scripts/mutants.sh PATH [TEST …]
#
# PATH: a source file or folder, e.g. src/cost/schedule.rs, features/energy.rs, src/study/.
# TEST: test targets to run per mutant: `lib` (the unit tests in src/), or the name of an
#       integration test (`--test NAME`, e.g. schedule features); `all`: the whole suite
#       (library, binary and every integration test), slow on a small machine. Default: the
#       targets chosen for PATH's module (the table below, also in the README's "Mutation
#       testing"; a file inside a listed folder takes the folder's), else the whole suite.
# Environment:
#   MUTANTS_SAMPLE=K   test a seeded uniform random sample of K of PATH's mutants (without
#                      replacement) and print the estimated caught rate of the whole module with
#                      a 95 % (Wilson) interval; MUTANTS_SEED (default 1) chooses the sample.
#   MUTANTS_RE         only the mutants whose name matches this regex (as MUTANTS_LIST=1 shows).
#   MUTANTS_LIST=1     list the mutants (or the sample) and their number, build nothing.
#   MUTANTS_TAG        a suffix for the output folder (e.g. "after" for a re-run).
#   MUTANTS_TIMEOUT    seconds per test run (default: cargo-mutants' own, 5× the unmutated run
#                      with a floor of 20 s).
#   MUTANTS_JOBS       parallel builds (default 1; more: in cargo-mutants' own copies of the
#                      tree and of target/, not incremental from one run to the next).
#   MUTANTS_ARGS       more cargo-mutants options, e.g. "--baseline skip" (no unmutated run).
#
# Set-up (chosen by measurement, see the README's "Mutation testing"): the tree (without
# target/ and .git) is copied to target/mutants-tree/ (only the files that changed since the
# last run) and mutated in place there, so the working tree is never modified and each mutant
# is an incremental rebuild of the one before; builds use the `mutants` profile of Cargo.toml
# (release code generation, incremental, no debug info, 256 codegen units) in the shared
# target/ directory, so the dependencies are built once (≈ 10 min). Measured on the 2-core
# machine shared by four builders: 13 s–3.5 min to build a viable mutant (by the module, the
# targets — `lib` compiles the crate twice — and the load), plus its tests' run (under 15 s,
# but 40 s–3 min for src/study/'s targets); 3–7 s for an unviable one.
#
# Needs `cargo install cargo-mutants` (crates.io) and python3 (for MUTANTS_SAMPLE and
# MUTANTS_RE, which the script applies to the listed names itself: cargo-mutants 27.1 applies
# no regex to its "delete field" mutants). The outcomes go to
# target/mutants/<PATH with / → _>[.sample<K>.seed<S>][.<TAG>]/ (chosen.txt, the chosen names;
# mutants.out/ with caught.txt, missed.txt, timeout.txt, unviable.txt, outcomes.json, log/).
# Prints the counts (of the chosen mutants only) and the missed mutants; exits 0 whatever they
# are.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
if [ $# -lt 1 ]; then
    awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"
    exit 2
fi
path=${1%/}
shift
if [ $# -eq 0 ]; then
    # the targets that exercise each module (chosen by what reads it: e.g. the sensitivities
    # read evaluation's feature gradients, the study's n-joint check a demonstration's joints)
    case "$path" in
    src/cost/schedule.rs) set -- lib schedule ;;
    features | features/*) set -- features custom_feature ocp_evaluation ;;
    src/ocp/evaluation.rs) set -- ocp_evaluation solver_ddp solver_sqp sensitivity ;;
    src/data/pipeline.rs) set -- data_loaders data_signal data_errors study_config ;;
    src/study | src/study/*) set -- lib study_tables study_protocols study_config irl_errors study_runs calibration ;;
    src/irl | src/irl/*)
        set -- lib irl_basis irl_subproblem irl_errors moirl_fit bilevel gradient_irl moirl_robust
        ;;
    *) set -- all ;;
    esac
    echo "mutants.sh: test targets: $*" >&2
fi
[ "$*" = all ] && set --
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
all=$(cargo mutants --list "${filter[@]}")
total=$(echo "$all" | grep -c . || true)
sample=${MUTANTS_SAMPLE:-}
if [ -n "$sample" ] || [ -n "${MUTANTS_RE:-}" ]; then
    # the chosen names (those matching MUTANTS_RE, then a seeded uniform sample of K of them)
    # are passed back as one anchored alternation of the names (escaped for Rust's regex
    # syntax) and, since cargo-mutants 27.1 applies no regex to its "delete field" mutants,
    # also as a diff touching only the chosen lines (--in-diff)
    diff_file=$(mktemp /tmp/moirl-mutants.XXXXXX)
    re=$(echo "$all" | python3 -c '
import difflib, random, re, sys
k, seed, pattern, diff_file = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
names = [l.rstrip("\n") for l in sys.stdin if l.strip()]
if pattern:
    names = [n for n in names if re.search(pattern, n)]
chosen = random.Random(seed).sample(names, min(int(k), len(names))) if k else names
if not chosen:
    sys.exit("mutants.sh: no mutant matches")
meta = set("\\.+*?()|[]{}^$#&-~")
esc = lambda s: "".join("\\" + c if c in meta else c for c in s)
lines = {}
for n in chosen:
    f, line = n.split(":")[:2]
    lines.setdefault(f, set()).add(int(line))
with open(diff_file, "w") as out:
    for f, ls in sorted(lines.items()):
        new = open(f).read().splitlines(keepends=True)
        old = [l.rstrip("\n") + " //\n" if i + 1 in ls else l for i, l in enumerate(new)]
        out.writelines(difflib.unified_diff(old, new, "a/" + f, "b/" + f, n=0))
with open(diff_file + ".names", "w") as out:
    out.writelines(n + "\n" for n in chosen)
print("^(" + "|".join(esc(n) for n in chosen) + ")$")
' "$sample" "${MUTANTS_SEED:-1}" "${MUTANTS_RE:-}" "$diff_file")
    filter+=("--re" "$re" "--in-diff" "$diff_file")
    chosen="$diff_file.names"
fi
if [ "${MUTANTS_LIST:-0}" = 1 ]; then
    list=$(cargo mutants --list "${filter[@]}")
    # the diff can let in a "delete field" mutant on the line before a chosen one: drop it
    if [ -n "${chosen:-}" ]; then list=$(echo "$list" | grep -Fx -f "$chosen"); rm "$chosen" "$diff_file"; fi
    echo "$list"
    echo "$path: $(echo "$list" | grep -c .) of $total mutants"
    exit 0
fi
# the targets go to every cargo invocation (--cargo-arg), so that the build of a mutant builds
# only them (cargo-mutants builds with `cargo test --no-run`, which otherwise builds every test
# target and example)
tests=()
for t in "$@"; do
    if [ "$t" = lib ]; then tests+=("--cargo-arg=--lib"); else tests+=("--cargo-arg=--test=$t"); fi
done
name=$(echo "$path" | tr '/' '_')
out="$root/target/mutants/$name"
[ -n "$sample" ] && out="$out.sample$sample.seed${MUTANTS_SEED:-1}"
out="$out${MUTANTS_TAG:+.$MUTANTS_TAG}"
mkdir -p "$out"
# only the chosen mutants count (see above); their names are kept in $out/chosen.txt
if [ -n "${chosen:-}" ]; then
    mv "$chosen" "$out/chosen.txt"
    mv "$diff_file" "$out/chosen.diff"
    chosen="$out/chosen.txt"
    filter=("${filter[@]/#$diff_file/$out/chosen.diff}")
fi
# the copy that is mutated: only the files that differ from the working tree are copied (with a
# new modification time, so that cargo rebuilds what a previous run's last mutant left built)
tree="$root/target/mutants-tree"
mkdir -p "$tree"
while IFS= read -r -d '' f; do
    if ! cmp -s "$f" "$tree/$f"; then
        mkdir -p "$tree/$(dirname "$f")"
        cp "$f" "$tree/$f"
    fi
done < <(find . \( -path ./target -o -path ./.git -o -path ./moirl-out \) -prune -o -type f -print0)
while IFS= read -r -d '' f; do
    [ -e "$f" ] || rm "$tree/$f"
done < <(cd "$tree" && find . -type f -print0)
args=("${filter[@]}" "--output" "$out" "--profile" "mutants" "--no-shuffle")
jobs=${MUTANTS_JOBS:-1}
if [ "$jobs" -gt 1 ]; then
    # cargo-mutants' own copies of the tree, one per job, each with a copy of target/
    args+=("--jobs" "$jobs" "--copy-target=true")
    target_dir=$tree/target
else
    args+=("--in-place")
    target_dir=$root/target
fi
if [ -n "${MUTANTS_ARGS:-}" ]; then
    read -r -a extra <<<"$MUTANTS_ARGS"
    args+=("${extra[@]}")
fi
if [ -n "${MUTANTS_TIMEOUT:-}" ]; then
    args+=("--timeout" "$MUTANTS_TIMEOUT")
fi
args+=("${tests[@]}")
echo "cargo mutants ${args[*]}" >&2
status=0
(cd "$tree" && CARGO_TARGET_DIR="$target_dir" cargo mutants "${args[@]}") || status=$?
# cargo-mutants: 0 all caught, 2 some missed, 3 some timed out, 4 the unmutated tree fails
if [ "$status" -ne 0 ] && [ "$status" -ne 2 ] && [ "$status" -ne 3 ]; then
    echo "mutants.sh: cargo mutants failed (exit $status); see $out/mutants.out/" >&2
    exit "$status"
fi
count() {
    local f="$out/mutants.out/$1.txt"
    if [ ! -f "$f" ]; then
        echo 0
    elif [ -n "${chosen:-}" ]; then
        grep -c -Fx -f "$out/chosen.txt" "$f" || true
    else
        grep -c . "$f" || true
    fi
}
caught=$(count caught)
missed=$(count missed)
timeout=$(count timeout)
unviable=$(count unviable)
viable=$((caught + missed + timeout))
echo
tested=$((viable + unviable))
echo "$path: $tested of $total mutants tested: caught $caught, missed $missed, timeout $timeout," \
    "unviable $unviable"
if [ "$viable" -gt 0 ]; then
    # timeouts count as caught (the mutant broke the program), as cargo-mutants treats them;
    # 95 % Wilson score interval of the caught fraction of the viable mutants
    python3 -c '
import math, sys
c, n, sample = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] != ""
p, z = c / n, 1.959964
centre = (p + z * z / (2 * n)) / (1 + z * z / n)
half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
what = "estimated caught rate of the module" if sample else "caught"
print(f"{what} (timeouts as caught): {100 * p:.0f} % of {n} viable mutants"
      + (f", 95 % interval {100 * (centre - half):.0f}–{100 * (centre + half):.0f} %" if sample else ""))
' "$((caught + timeout))" "$viable" "$sample"
fi
if [ "$missed" -gt 0 ]; then
    echo "missed:"
    if [ -n "${chosen:-}" ]; then
        grep -Fx -f "$out/chosen.txt" "$out/mutants.out/missed.txt" | sed 's/^/  /'
    else
        sed 's/^/  /' "$out/mutants.out/missed.txt"
    fi
fi
