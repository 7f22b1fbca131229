#!/usr/bin/env bash
# The report page in a real browser (run by .ci/run): makes a small demo run with the given
# moirl binary, opens its report.html headless in Debian's Chromium driven by playwright-core
# (tests/browser/report.test.mjs) and checks it against the run's recordings; screenshots go to
# target/report-browser/.
#
# 1. Installs chromium with apt when /usr/bin/chromium is missing (needs root; `apt-get update`
#    only when the package lists do not know chromium), and playwright-core with `npm ci`
#    (tests/browser/package-lock.json). Needs node ≥ 18 and npm.
# 2. `moirl demo --subjects 1 --postures 1 --trials 4` into target/report-browser/run: the whole
#    demo pipeline (every protocol, the oracle, intent inference), smaller than the default
#    demo, whose 5 × 5 × 6 trials take 2–14 min on the 2-core CI machine under load; the page
#    is the same code on fewer trials (the default demo's page is 3.6 MB, every knot kept).
# 3. The checks: no console error or network request, the picker lists every trial, the slider
#    puts the drawn arm at the recorded joint angles, Play animates, headers sort, no
#    horizontal overflow at 390 px.
set -euo pipefail
cd "$(dirname "$0")/.."
moirl=${1:?usage: scripts/report_browser.sh PATH/TO/moirl}
moirl=$(realpath "$moirl")
say() { echo "report_browser: $*" >&2; }
fail() { say "FAILED: $*"; exit 1; }
start=$(date +%s)

if [ ! -x /usr/bin/chromium ]; then
    [ "$(id -u)" = 0 ] || fail "chromium is not installed and installing it (apt-get install chromium) needs root"
    command -v apt-get >/dev/null || fail "chromium is not installed and there is no apt-get to install it with"
    if ! apt-cache policy chromium 2>/dev/null | grep -q 'Candidate: [0-9]'; then
        say "apt-get update (the package lists do not know chromium)"
        apt-get update -q >&2 || fail "apt-get update failed: cannot install chromium"
    fi
    say "installing chromium with apt-get"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends chromium >&2 \
        || fail "apt-get install chromium failed"
fi
command -v node >/dev/null && command -v npm >/dev/null || fail "node and npm are needed (Debian: apt-get install nodejs npm)"
(cd tests/browser && npm ci --no-audit --no-fund --loglevel=error >&2) || fail "npm ci in tests/browser failed"

out=target/report-browser
rm -rf "$out"
mkdir -p "$out"
say "moirl demo --subjects 1 --postures 1 --trials 4"
"$moirl" demo --out "$out/run" --subjects 1 --postures 1 --trials 4 --quiet >"$out/demo.log" 2>&1 \
    || { cat "$out/demo.log" >&2; fail "moirl demo failed"; }
[ -f "$out/run/report.html" ] || fail "the demo wrote no report.html"
demo_done=$(date +%s)
node tests/browser/report.test.mjs "$out/run" "$out" || fail "the report page checks failed (screenshots in $out)"
say "passed: demo $((demo_done - start)) s, browser $(( $(date +%s) - demo_done )) s (screenshots in $out)"
