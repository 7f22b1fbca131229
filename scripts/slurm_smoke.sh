#!/usr/bin/env bash
# Cluster smoke test: the README's Slurm recipe ("On a cluster") on a real, throwaway,
# single-node Slurm (called by .ci/run after `cargo test --release`).
#
#   scripts/slurm_smoke.sh [MOIRL]        (MOIRL: the binary, default target/release/moirl)
#
# 1. Checks that the job script in README.md is scripts/slurm/learn.sbatch, verbatim.
# 2. Installs Slurm and munge with apt when `sbatch` (or a daemon) is missing (needs root;
#    `apt-get update` only when the package lists do not know slurm-wlm).
# 3. Writes a single-node configuration (one node with this machine's CPUs) in a temporary
#    folder, starts munged, slurmctld and slurmd there by hand (no systemd) and waits for the
#    node to be idle.
# 4. Simulates a 2 × 2 × 4 dataset and runs it unsharded (the reference), then, through the
#    scheduler (fast settings: --protocol sdpd,sdpi,sipi --algorithm moirl --variant literal --windows 2; 8 cases):
#    a. the recipe: a 4-task array of learn.sbatch into one run folder (two tasks at once),
#       the merge job with --dependency=afterok (waited for by polling squeue); every task and the merge
#       complete, every case is there, no temporary file is left, rmse.csv is byte-identical
#       to the reference;
#    b. the failure paths: task 1 cancelled mid-fit (scancel, after its first case file); the
#       afterok merge job then never runs (DependencyNeverSatisfied); `moirl merge` fails and
#       names exactly the missing cases; task 1 resubmitted alone (--array=1) keeps the case
#       files that were there and fits the rest; the merge job and a merge into a fresh folder
#       give an rmse.csv byte-identical to the reference.
# 5. Cancels its jobs and stops every daemon it started, by PID, also on failure.
#
# SLURM_SMOKE_KEEP=1 keeps the temporary folder (configuration, logs, runs) after a pass too.
#
# Exits 0 only when all of it passed; non-zero (saying why) when Slurm cannot be installed or
# started, or a check fails. It never skips. On failure the daemons' logs and the jobs' outputs
# are printed and the temporary folder is kept.
set -euo pipefail
moirl=""
[ -n "${1:-}" ] && moirl=$(realpath -m -- "$1")
cd "$(dirname "$0")/.."
repo=$PWD
moirl=${moirl:-$repo/target/release/moirl}
job_script=$repo/scripts/slurm/learn.sbatch
start_time=$SECONDS

say() { echo "slurm smoke: $*" >&2; }
fail() {
    say "FAILED: $*"
    exit 1
}

# --- 1. the README's job script is scripts/slurm/learn.sbatch ---------------------------------
readme_script=$(awk '
    /^<!-- begin scripts\/slurm\/learn.sbatch/ { inside = 1; next }
    /^<!-- end scripts\/slurm\/learn.sbatch/ { inside = 0 }
    inside && !/^```/ { print }' README.md)
[ -n "$readme_script" ] || fail "README.md has no job script between '<!-- begin scripts/slurm/learn.sbatch' and '<!-- end scripts/slurm/learn.sbatch' markers"
if ! diff <(printf '%s\n' "$readme_script") "$job_script" >&2; then
    fail "the job script in README.md ('On a cluster', < above) differs from $job_script (> above)"
fi
[ -x "$moirl" ] || fail "$moirl is not an executable: build it first (cargo test --release or cargo build --release)"
moirl_dir=$(cd "$(dirname "$moirl")" && pwd)
[ "$(basename "$moirl")" = moirl ] || fail "$moirl: the job script calls 'moirl', so the binary must be named moirl"

# --- 2. Slurm and munge -------------------------------------------------------------------------
have_slurm() {
    command -v sbatch && command -v slurmctld && command -v slurmd && command -v munged &&
        command -v munge
} >/dev/null 2>&1
made_policy=""
cleanup_policy() {
    if [ -n "$made_policy" ]; then
        rm -f /usr/sbin/policy-rc.d
        made_policy=""
    fi
}
if ! have_slurm; then
    [ "$(id -u)" = 0 ] || fail "Slurm is not installed and installing it (apt-get install slurm-wlm munge) needs root"
    command -v apt-get >/dev/null || fail "Slurm is not installed and there is no apt-get to install it with"
    export DEBIAN_FRONTEND=noninteractive
    candidates=$(apt-cache policy slurm-wlm munge 2>/dev/null | grep -c 'Candidate: [0-9]' || true)
    if [ "$candidates" != 2 ]; then
        say "apt-get update (the package lists do not know slurm-wlm or munge)"
        apt-get update -q >&2 || fail "apt-get update failed: cannot install Slurm"
    fi
    # The packages' maintainer scripts must not start system daemons: deny it for the install.
    trap cleanup_policy EXIT
    if [ ! -e /usr/sbin/policy-rc.d ]; then
        printf '#!/bin/sh\nexit 101\n' >/usr/sbin/policy-rc.d
        chmod 755 /usr/sbin/policy-rc.d
        made_policy=yes
    fi
    say "installing slurm-wlm and munge with apt-get"
    if ! apt-get install -y -q --no-install-recommends slurm-wlm munge >&2; then
        cleanup_policy
        fail "apt-get install slurm-wlm munge failed: cannot run the cluster smoke test"
    fi
    cleanup_policy
    have_slurm || fail "slurm-wlm and munge are installed but sbatch, slurmctld, slurmd, munged or munge is still missing"
fi

# --- 3. a throwaway single-node Slurm --------------------------------------------------------------
work=$(mktemp -d "${TMPDIR:-/tmp}/moirl-slurm.XXXXXX")
# munged wants its socket's folder searchable by everyone
chmod 755 "$work"
pids=()   # the daemons, in start order: munged slurmctld slurmd
names=()
ok=""

show_logs() {
    local f
    for f in "$work"/*.log "$work"/jobs/*.out; do
        [ -f "$f" ] || continue
        echo "----- $f (last 30 lines)" >&2
        tail -n 30 "$f" >&2
    done
}

cleanup() {
    local rc=$? i pid
    trap - EXIT INT TERM
    cleanup_policy
    # our jobs first, while the controller is up (slurmd ends their processes)
    if [ "${#pids[@]}" -ge 2 ] && kill -0 "${pids[1]}" 2>/dev/null; then
        local jobs
        jobs=$(squeue -h -o %A 2>/dev/null || true)
        if [ -n "$jobs" ]; then
            # shellcheck disable=SC2086
            scancel $jobs 2>/dev/null || true
            for _ in $(seq 100); do
                [ -z "$(squeue -h -o %A 2>/dev/null)" ] && break
                sleep 0.2
            done
        fi
    fi
    # then the daemons, by PID, the last started first
    for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
        pid=${pids[i]}
        kill -0 "$pid" 2>/dev/null || continue
        kill "$pid" 2>/dev/null || true
        for _ in $(seq 50); do
            kill -0 "$pid" 2>/dev/null || break
            sleep 0.2
        done
        if kill -0 "$pid" 2>/dev/null; then
            say "${names[i]} (pid $pid) ignored SIGTERM for 10 s: SIGKILL"
            kill -9 "$pid" 2>/dev/null || true
        fi
        wait "$pid" 2>/dev/null || true
    done
    if [ "$rc" = 0 ] && [ -n "$ok" ]; then
        if [ -n "${SLURM_SMOKE_KEEP:-}" ]; then
            say "passed in $((SECONDS - start_time)) s; kept $work (SLURM_SMOKE_KEEP)"
        else
            rm -rf "$work"
            say "passed in $((SECONDS - start_time)) s"
        fi
    else
        show_logs
        say "FAILED (exit $rc); daemons stopped; logs and runs kept in $work"
        [ "$rc" = 0 ] && rc=1
    fi
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# free TCP ports for slurmctld and slurmd: none listening on them
listening=$(awk 'FNR > 1 && $4 == "0A" { split($2, a, ":"); print a[2] }' /proc/net/tcp /proc/net/tcp6 2>/dev/null || true)
free_port() {
    local p
    for ((p = $1; p < $1 + 500; p++)); do
        grep -qx "$(printf '%04X' "$p")" <<<"$listening" || {
            echo "$p"
            return
        }
    done
    fail "no free TCP port in $1-$(($1 + 499))"
}
ctld_port=$(free_port 16817)
listening+=$'\n'$(printf '%04X' "$ctld_port")
slurmd_port=$(free_port $((ctld_port + 1)))

# still-running daemon?
alive() { kill -0 "$1" 2>/dev/null; }
# wait_for SECONDS WHAT COMMAND…: polls COMMAND every 0.2 s until it succeeds
wait_for() {
    local limit=$1 what=$2 t0=$SECONDS
    shift 2
    until "$@"; do
        if ((SECONDS - t0 >= limit)); then
            fail "timed out after ${limit} s waiting for $what"
        fi
        sleep 0.2
    done
}

# munged, with its own key, socket and files
if command -v mungekey >/dev/null; then
    mungekey --create --keyfile="$work/munge.key" >&2 || fail "mungekey could not create a key"
else
    dd if=/dev/urandom of="$work/munge.key" bs=1 count=1024 2>/dev/null
fi
chmod 600 "$work/munge.key"
munge_socket=$work/munge.socket
munged --foreground --socket="$munge_socket" --key-file="$work/munge.key" \
    --pid-file="$work/munged.pid" --seed-file="$work/munged.seed" >"$work/munged.log" 2>&1 &
pids+=($!)
names+=(munged)
munge_ready() {
    alive "${pids[0]}" || fail "munged exited at start-up (log: $work/munged.log)"
    munge --socket="$munge_socket" --no-input 2>/dev/null | unmunge --socket="$munge_socket" >/dev/null 2>&1
}
wait_for 20 "munged to answer on $munge_socket" munge_ready

# slurm.conf: one node with this machine's CPUs (as slurmd detects them), loopback only
node=$(uname -n | cut -d. -f1)
topology=$(slurmd -C 2>/dev/null | head -n 1 | grep -o 'CPUs=[0-9]* .*ThreadsPerCore=[0-9]*' || true)
[ -n "$topology" ] || topology="CPUs=$(nproc)"
cpus=$(grep -o 'CPUs=[0-9]*' <<<"$topology" | cut -d= -f2)
mkdir -p "$work/state" "$work/spool" "$work/jobs"
export SLURM_CONF=$work/slurm.conf
cat >"$SLURM_CONF" <<EOF
# throwaway single-node Slurm of scripts/slurm_smoke.sh
ClusterName=moirlsmoke
SlurmctldHost=$node(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$munge_socket
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
ReturnToService=2
# array tasks start at once, not at the next 30-s backfill pass
SchedulerParameters=sched_interval=1,bf_interval=1
MinJobAge=600
KillWait=5
MailProg=/bin/true
NodeName=$node NodeAddr=127.0.0.1 $topology State=UNKNOWN
PartitionName=smoke Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF

slurmctld -D -f "$SLURM_CONF" >"$work/slurmctld.out" 2>&1 &
pids+=($!)
names+=(slurmctld)
ctld_ready() {
    alive "${pids[1]}" || fail "slurmctld exited at start-up (log: $work/slurmctld.log)"
    scontrol ping 2>/dev/null | grep -q 'is UP'
}
wait_for 30 "slurmctld to answer (scontrol ping)" ctld_ready

slurmd -D -f "$SLURM_CONF" >"$work/slurmd.out" 2>&1 &
pids+=($!)
names+=(slurmd)
node_ready() {
    alive "${pids[2]}" || fail "slurmd exited at start-up (log: $work/slurmd.log)"
    local state
    state=$(sinfo -h -n "$node" -o %T 2>/dev/null || true)
    case $state in
    idle) return 0 ;;
    *drain* | *inval* | *fail*)
        scontrol show node "$node" >&2 || true
        fail "node $node is '$state' instead of idle"
        ;;
    esac
    return 1
}
wait_for 60 "node $node to be idle (sinfo)" node_ready
say "Slurm $(sinfo -V | cut -d' ' -f2) up: node $node with $cpus CPUs (${topology}), slurmctld :$ctld_port, slurmd :$slurmd_port ($((SECONDS - start_time)) s)"

# --- 4. the runs ------------------------------------------------------------------------------------
export PATH=$moirl_dir:$PATH
cd "$work/jobs"
moirl simulate --out data --subjects 2 --postures 2 --trials 4 --seed 1 --quiet >/dev/null ||
    fail "moirl simulate failed"
opts=(--dataset data --protocol "sdpd,sdpi,sipi" --algorithm moirl --variant literal --windows 2)
moirl learn "${opts[@]}" --out reference --jobs 2 --quiet >reference.log 2>&1 ||
    fail "the unsharded reference run failed (reference.log)"
[ -f reference/rmse.csv ] || fail "the unsharded run wrote no rmse.csv"
mapfile -t cases < <(grep -o '"id": *"[^"]*"' reference/run.json | cut -d'"' -f4)
n_cases=$(find reference/cases -name '*.json' | wc -l)
if [ "${#cases[@]}" != "$n_cases" ] || [ "$n_cases" -lt 8 ]; then
    fail "reference/run.json: read ${#cases[@]} case ids, but the run has $n_cases case files"
fi
say "reference (unsharded, --jobs 2): $n_cases cases ($((SECONDS - start_time)) s)"
case_file() { echo "$1/cases/${2//\//--}.json"; }
shards=4

# job_field JOB FIELD: a field of `scontrol show job` (JobState, Reason, ExitCode), one per task
job_field() { scontrol -o show job "$1" 2>/dev/null | grep -o " $2=[^ ]*" | cut -d= -f2; }
# array_done JOB: none of its tasks is pending or running
array_done() { [ -z "$(squeue -h -j "$1" -o %i 2>/dev/null)" ]; }
# expect_completed JOB WHAT: every task of JOB COMPLETED with exit code 0
expect_completed() {
    local states codes
    states=$(job_field "$1" JobState | sort -u | tr '\n' ' ')
    codes=$(job_field "$1" ExitCode | sort -u | tr '\n' ' ')
    if [ "$states" != "COMPLETED " ] || [ "$codes" != "0:0 " ]; then
        fail "$2 (job $1): states '$states', exit codes '$codes' instead of COMPLETED, 0:0"
    fi
}
# all_cases DIR: every planned case has its file
all_cases() {
    local c
    for c in "${cases[@]}"; do
        [ -f "$(case_file "$1" "$c")" ] || fail "$1: case $c has no file"
    done
}
same_rmse() {
    cmp "$1/rmse.csv" reference/rmse.csv >&2 ||
        fail "$1/rmse.csv differs from the unsharded run's (diff below)$(diff "$1/rmse.csv" reference/rmse.csv | head -n 20 | sed 's/^/\n  /')"
}
# submit_merge RUN JOB: the README's merge job, after JOB succeeded. (Jobs are waited for by
# polling squeue: `sbatch --wait` polls after 2, 8, 32 s…, up to half a minute late.)
submit_merge() {
    sbatch --parsable --dependency="afterok:$2" --job-name=moirl-merge \
        --output="moirl-merge-%j.out" --wrap "moirl merge $1 --out $1"
}

# a. the recipe: the array into one folder, the merge job after it
say "a. the recipe: sbatch --array=1-$shards of scripts/slurm/learn.sbatch, merge job afterok"
array_a=$(sbatch --parsable --array=1-$shards --cpus-per-task=1 "$job_script" $shards "${opts[@]}" --out run) ||
    fail "sbatch of the job array failed"
merge_a=$(submit_merge run "$array_a") || fail "sbatch of the merge job failed"
most=0
t0=$SECONDS
until array_done "$array_a" && array_done "$merge_a"; do
    running=$(squeue -h -j "$array_a" -t RUNNING -o %i 2>/dev/null | wc -l)
    ((running > most)) && most=$running
    # a failed task leaves the merge job pending for ever: stop at once
    array_done "$array_a" && expect_completed "$array_a" "the job array"
    ((SECONDS - t0 < 240)) || fail "timed out after 240 s waiting for job array $array_a and merge job $merge_a"
    sleep 0.1
done
expect_completed "$array_a" "the job array"
expect_completed "$merge_a" "the merge job"
if ((cpus >= 2 && most < 2)); then
    fail "two array tasks never ran at once (at most $most running): nothing checked concurrent writes"
fi
all_cases run
leftovers=$(find run -name '.*.tmp-*')
[ -z "$leftovers" ] || fail "temporary files left in the run folder: $leftovers"
same_rmse run
say "a. passed: $shards tasks (up to $most at once) into one folder, merged, rmse.csv identical ($((SECONDS - start_time)) s)"

# b. failure paths: task 1 cancelled mid-fit, merge refuses naming the missing cases,
#    task 1 resubmitted resumes
say "b. task 1 cancelled mid-fit, merge before the end, task 1 resubmitted"
array_b=$(sbatch --parsable --array=1-$shards --cpus-per-task=1 "$job_script" $shards "${opts[@]}" --out runb) ||
    fail "sbatch of the job array failed"
merge_b=$(submit_merge runb "$array_b") || fail "sbatch of the merge job failed"
# shard 1's cases: planned cases 0, n, 2n, … (round robin)
mine=()
for ((k = 0; k < ${#cases[@]}; k += shards)); do mine+=("${cases[k]}"); done
((${#mine[@]} >= 2)) || fail "shard 1 has fewer than two cases: cannot cancel it between two"
first_done() {
    local c
    array_done "$array_b" && fail "the job array ended before task 1 had a case file"
    [ "$(job_field "${array_b}_1" JobState)" = RUNNING ] || return 1
    for c in "${mine[@]}"; do
        [ -f "$(case_file runb "$c")" ] && return 0
    done
    return 1
}
wait_for 120 "task 1 to finish its first case" first_done
scancel "${array_b}_1" || fail "scancel ${array_b}_1 failed"
cancelled() { [ "$(job_field "${array_b}_1" JobState)" = CANCELLED ]; }
wait_for 60 "task 1 to be cancelled" cancelled
done_before=()
missing=()
for c in "${mine[@]}"; do
    if [ -f "$(case_file runb "$c")" ]; then done_before+=("$c"); else missing+=("$c"); fi
done
((${#missing[@]} > 0)) || fail "task 1 finished all its cases before the cancel reached it: not cancelled mid-fit"
wait_for 240 "the other tasks of job array $array_b" array_done "$array_b"
for t in $(seq 2 $shards); do
    expect_completed "${array_b}_$t" "task $t"
done
# the scheduler marks the merge job's dependency as failed at its next pass
never_satisfied() {
    local state
    state=$(job_field "$merge_b" JobState)
    [ "$state" = PENDING ] || fail "the merge job after the cancelled task is $state, not PENDING"
    [ "$(job_field "$merge_b" Reason)" = DependencyNeverSatisfied ]
}
wait_for 30 "the merge job $merge_b to be pending with reason DependencyNeverSatisfied" never_satisfied
scancel "$merge_b"
# merge now: refused, naming exactly the missing cases
if moirl merge runb --out runb --quiet >merge_early.out 2>&1; then
    fail "moirl merge of an unfinished run succeeded"
fi
message=$(cat merge_early.out)
for c in "${missing[@]}"; do
    grep -qF -- "$c" <<<"$message" || fail "moirl merge before the end does not name the missing case $c: $message"
done
for c in "${cases[@]}"; do
    if [ -f "$(case_file runb "$c")" ] && grep -qw -- "$c" <<<"$message"; then
        fail "moirl merge before the end names $c, which is finished: $message"
    fi
done
[ ! -e runb/rmse.csv ] || fail "runb/rmse.csv exists although the run is not finished"
say "b. merge before the end: $message"
# resubmit task 1 (same script, same shard count); it keeps the finished case file(s)
declare -A before
for c in "${done_before[@]}"; do before[$c]=$(stat -c '%i %Y' "$(case_file runb "$c")"); done
resubmit=$(sbatch --parsable --array=1 --cpus-per-task=1 "$job_script" $shards "${opts[@]}" --out runb) ||
    fail "sbatch of task 1 again failed"
wait_for 240 "the resubmitted task 1 (job $resubmit)" array_done "$resubmit"
expect_completed "$resubmit" "the resubmitted task 1"
for c in "${done_before[@]}"; do
    [ "$(stat -c '%i %Y' "$(case_file runb "$c")")" = "${before[$c]}" ] ||
        fail "the resubmitted task 1 rewrote $c, finished before the cancel: it did not resume"
done
all_cases runb
merge_b2=$(submit_merge runb "$resubmit") || fail "sbatch of the merge job after the resubmission failed"
wait_for 120 "the merge job after the resubmission (job $merge_b2)" array_done "$merge_b2"
expect_completed "$merge_b2" "the merge job after the resubmission"
same_rmse runb
moirl merge runb --out merged --quiet >/dev/null 2>merge_fresh.err || fail "moirl merge runb --out merged failed: $(cat merge_fresh.err)"
same_rmse merged
say "b. passed: task 1 cancelled with ${#done_before[@]} of ${#mine[@]} cases done, resumed, merged, rmse.csv identical ($((SECONDS - start_time)) s)"
ok=yes
