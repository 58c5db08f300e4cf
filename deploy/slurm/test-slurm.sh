#!/usr/bin/env bash
# Runs deploy/slurm/mbh.sbatch, unmodified, under a real Slurm cluster on
# this machine, and checks that its histories equal standalone runs'.
#
# 1. builds the release binaries; takes Slurm and MUNGE from the host's
#    Debian packages (slurmctld, slurmd, slurm-client, munge: installed
#    with apt-get when missing and possible);
# 2. builds one image from those binaries and their shared libraries
#    (docker import, nothing pulled) and starts a controller container
#    (munged, slurmctld) and three compute containers (munged, slurmd) on
#    a private network, with a shared directory mounted at the same path
#    in each (the cluster's shared filesystem: binaries, database, token);
# 3. `sbatch --nodes=3 mbh.sbatch exp.toml`: the master on the first node,
#    a worker on each other node; waits for the job and compares every
#    run's history with a standalone `master run` of the same file;
# 4. a second experiment in a new database: the job is cancelled
#    (`scancel`) mid-experiment, a second job resumes it and hits its time
#    limit mid-experiment, a third finishes it; the history again equals
#    standalone.
# It removes every container, network and image it made, even on failure.
# It skips (exit 0, saying SKIPPED and why) without Docker or Slurm.
set -euo pipefail
cd "$(dirname "$0")/../.."
TIME_LIMIT=0
case "${1:-}" in
    --time-limit) TIME_LIMIT=1 ;;
    "") ;;
    *) echo "usage: $0 [--time-limit]" >&2; exit 2 ;;
esac

say() { printf 'test-slurm: %s\n' "$*"; }

if ! docker info >/dev/null 2>&1; then
    say "SKIPPED: docker info failed (no Docker Engine reachable)"
    exit 0
fi
need=(slurmctld slurmd sbatch munged)
missing() { for b in "${need[@]}"; do command -v "$b" >/dev/null 2>&1 || return 0; done; return 1; }
if missing; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        say "installing slurmctld slurmd slurm-client munge (Debian packages)"
        { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
            --no-install-recommends slurmctld slurmd slurm-client munge; } >/dev/null 2>&1 || true
    fi
    if missing; then
        say "SKIPPED: Slurm is not installed and cannot be (needs root and apt-get: slurmctld slurmd slurm-client munge)"
        exit 0
    fi
fi
SLURM_VERSION=$(slurmd -V | awk '{print $2}')

tag="t$$"
net="mbhslurm$$"
work=$(mktemp -d)
shared="/tmp/mbh-slurm-shared-$$"   # the same path inside every container
containers=(ctl node1 node2 node3)
cleanup() {
    local rc=$?
    if [ $rc -ne 0 ]; then
        say "FAILED (exit $rc)"
        for f in "$shared"/mbh-*.out; do [ -f "$f" ] && { say "--- $f"; tail -20 "$f"; }; done
        for c in "${containers[@]}"; do
            say "--- container $c"
            docker logs --tail 10 "$net-$c" 2>&1 || true
        done
        docker exec "$net-ctl" tail -20 /var/log/slurmctld.log 2>/dev/null || true
        docker exec "$net-node1" tail -20 /var/log/slurmd.log 2>/dev/null || true
    fi
    for c in "${containers[@]}"; do docker rm -f "$net-$c" >/dev/null 2>&1 || true; done
    docker network rm "$net" >/dev/null 2>&1 || true
    docker rmi -f "mbh-slurm:$tag" >/dev/null 2>&1 || true
    rm -rf "$work" "$shared"
    exit $rc
}
trap cleanup EXIT
trap 'exit 130' INT TERM   # a signal also runs the cleanup

# scripts/test.sh has built the binaries (MBH_BIN_DIR); building them again
# as `-p master -p worker` would resolve other features and compile tonic,
# proto, master and worker a second time. By hand, they are built here.
BIN=${MBH_BIN_DIR:-target/release}
[ -n "${MBH_BIN_DIR:-}" ] || { say "building release binaries"; cargo build --release --quiet -p master -p worker; }

say "building an image from the host's Slurm $SLURM_VERSION, MUNGE and their libraries"
root="$work/root"
mkdir -p "$root"/{tmp,etc/slurm,etc/munge,var/spool/slurmd,var/spool/slurmctld,var/log/munge,var/lib/munge,run/munge,var/log}
chmod 1777 "$root/tmp"
# Debian's merged /usr: /bin, /lib... are links into /usr, as on the host.
mkdir -p "$root"/usr/{bin,sbin,lib,lib64}
for d in bin sbin lib lib64; do [ -L "/$d" ] && ln -s "usr/$d" "$root/$d"; done
# What the daemons, the job script and its commands run.
tools=(slurmctld slurmd slurmstepd sbatch srun scontrol squeue sinfo scancel
       munged munge bash sh env sleep seq head base64 awk cat nproc mkdir rm
       hostname date ls chmod chown id tail cp mv grep sed cut tr wc sort touch
       timeout mktemp dirname basename tee stat readlink ps true false su echo)
plugins=/usr/lib/x86_64-linux-gnu/slurm-wlm
files=()
for t in "${tools[@]}"; do
    p=$(type -P "$t" || true)
    [ -n "$p" ] || p=$(ls /usr/sbin/"$t" /usr/lib/x86_64-linux-gnu/slurm-wlm/"$t" 2>/dev/null | head -1 || true)
    [ -n "$p" ] || { say "missing $t"; exit 1; }
    files+=("$(readlink -f "$p")" "$p")
done
# Every plugin but PMIx's (its library is not installed: it only logs errors).
files+=($(ls "$plugins"/*.so | grep -v '/mpi_pmix'))
for f in "${files[@]}" "$BIN"/master "$BIN"/worker; do
    # The project's binaries live on the shared directory; only their
    # libraries go into the image.
    case "$f" in "$BIN"/*) ;; *) cp --parents -L "$f" "$root/" ;; esac   # links (Debian alternatives) become files
    # Each file's libraries; plugins whose libraries are absent are never loaded.
    for lib in $(ldd "$f" 2>/dev/null | awk '/=> \// {print $3} /^[ \t]*\/lib/ {print $1}'); do
        [ -e "$root$lib" ] || cp --parents -L "$lib" "$root/"
    done
done
# glibc's name service modules (getpwuid and host lookups).
cp --parents -L /lib/x86_64-linux-gnu/libnss_files.so.2 /lib/x86_64-linux-gnu/libnss_dns.so.2 "$root/" 2>/dev/null || true
cat >"$root/etc/passwd" <<'EOF'
root:x:0:0:root:/root:/bin/bash
munge:x:103:112:munge:/nonexistent:/usr/sbin/nologin
slurm:x:64030:64030:slurm:/nonexistent:/usr/sbin/nologin
EOF
printf 'root:x:0:\nmunge:x:112:\nslurm:x:64030:\n' >"$root/etc/group"
printf 'passwd: files\ngroup: files\nhosts: files dns\n' >"$root/etc/nsswitch.conf"
mkdir -p "$root/root"
tar -C "$root" -c . | docker import - "mbh-slurm:$tag" >/dev/null

say "configuring a cluster of one controller and three nodes"
mkdir -p "$shared/bin"
cp "$BIN"/master "$BIN"/worker "$shared/bin/"
cp deploy/slurm/mbh.sbatch "$shared/"
cores=$(nproc)
cat >"$shared/slurm.conf" <<EOF
ClusterName=mbhtest
SlurmctldHost=ctl
AuthType=auth/munge
CredType=cred/munge
SlurmUser=root
SlurmdUser=root
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
KillWait=10
MinJobAge=3600
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurmctld.log
SlurmdLogFile=/var/log/slurmd.log
NodeName=node[1-3] CPUs=$cores State=UNKNOWN
PartitionName=main Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
dd if=/dev/urandom of="$shared/munge.key" bs=1024 count=1 status=none
cat >"$shared/start.sh" <<'EOF'
#!/bin/bash
# A container's entry point: MUNGE, then the Slurm daemon named by $1.
set -e
cp /tmp/mbh-shared/munge.key /etc/munge/munge.key
chmod 400 /etc/munge/munge.key
cp /tmp/mbh-shared/slurm.conf /etc/slurm/slurm.conf
munged --force
exec "$1" -D
EOF
sed -i "s|/tmp/mbh-shared|$shared|g" "$shared/start.sh"
chmod +x "$shared/start.sh"
docker network create "$net" >/dev/null
for c in "${containers[@]}"; do
    daemon=slurmd
    [ "$c" = ctl ] && daemon=slurmctld
    docker run -d --name "$net-$c" --hostname "$c" --network "$net" --network-alias "$c" \
        -v "$shared:$shared" "mbh-slurm:$tag" "$shared/start.sh" "$daemon" >/dev/null
done
ctl() { docker exec -w "$shared" "$net-ctl" "$@"; }
for _ in $(seq 60); do
    [ "$(ctl sinfo -h -o '%T' 2>/dev/null | sort -u)" = idle ] && break
    sleep 1
done
[ "$(ctl sinfo -h -o '%T' | sort -u)" = idle ] || { say "nodes not idle: $(ctl sinfo -h 2>&1)"; exit 1; }
say "cluster up: $(ctl sinfo -h -o '%D nodes %T, %c CPUs each')"
M="$BIN"/master
# Submits mbh.sbatch (the repository's file, unmodified) with extra sbatch
# options; prints the job id.
submit() {
    local db=$1; shift
    ctl sbatch --parsable --chdir="$shared" \
        --export="ALL,MBH_BIN=$shared/bin,MBH_DB=$shared/$db,MBH_POLL_SECONDS=2" \
        "$@" | cut -d';' -f1
}
job_state() { ctl scontrol show job "$1" | grep -o 'JobState=[A-Z_]*' | cut -d= -f2; }
wait_job() {   # job, limit in seconds; prints the final state
    local s
    for _ in $(seq "$2"); do
        s=$(job_state "$1")
        case "$s" in PENDING|RUNNING|CONFIGURING|COMPLETING|SUSPENDED) sleep 1 ;; *) echo "$s"; return ;; esac
    done
    say "job $1 still $s after $2 s" >&2; exit 1
}
sql() { python3 -c 'import sqlite3, sys; print(sqlite3.connect(sys.argv[1]).execute(sys.argv[2]).fetchone()[0])' "$@"; }
compare() {   # cluster db, standalone db, what
    python3 scripts/same-history.py "$1" "$2" "test-slurm: $3"
}

say "1. sbatch --nodes=3: a short experiment, to its end"
cat >"$shared/short.toml" <<'EOF'
name = "slurm-short"
seed = 11
domains = ["dual_task"]
methods = ["1M", "MT"]
runs = 2
generations = 8
population = 60
EOF
job=$(submit short.sqlite --nodes=3 "$shared/mbh.sbatch" "$shared/short.toml")
state=$(wait_job "$job" 180)
[ "$state" = COMPLETED ] || { say "job $job ended $state"; exit 1; }
for n in node2 node3; do
    grep -q "worker connected.* name=$n-" "$shared/mbh-$job.out" || { say "no worker from $n"; exit 1; }
done
$M run "$shared/short.toml" --db "$work/short-standalone.sqlite" --out "$work/out1" >/dev/null 2>&1
compare "$shared/short.sqlite" "$work/short-standalone.sqlite" "job $job, completed"

if [ "$TIME_LIMIT" = 1 ]; then
    say "2. one database across jobs: scancel, then the time limit, then to the end"
else
    say "2. one database across jobs: scancel, then to the end (--time-limit adds a job that hits its limit)"
fi
# Sized from the short job's speed: with --time-limit the run must outlast a 40 s job.
elapsed=$(awk '/worker connected/ && !s {s = $1} /run done/ {t = $1} END {print s, t}' "$shared/mbh-$job.out" |
    python3 -c 'import sys, datetime as d; a, b = (d.datetime.fromisoformat(x.rstrip("Z")) for x in sys.stdin.read().split()); print(max((b - a).total_seconds(), 0.1))')
long_generations=$(python3 -c "print(max(60, int(8 / $elapsed * (12 if $TIME_LIMIT == 0 else 90))))")
cat >"$shared/long.toml" <<EOF
name = "slurm-long"
seed = 12
domains = ["dual_task"]
methods = ["1M", "MT"]
runs = 2
generations = $long_generations
population = 60
EOF
say "the short job ran 8 generations in $elapsed s; the long experiment has $long_generations"
gen() { sql "$shared/long.sqlite" "SELECT coalesce(max(generation), 0) FROM generations" 2>/dev/null || echo 0; }
job=$(submit long.sqlite --nodes=3 "$shared/mbh.sbatch" "$shared/long.toml")
for _ in $(seq 240); do [ "$(gen)" -ge 3 ] && break; sleep 0.25; done
ctl scancel "$job"
state=$(wait_job "$job" 60)
g1=$(gen)
grep -q "master stopped" "$shared/mbh-$job.out" || { say "the master did not drain after scancel"; exit 1; }
[ "$g1" -lt "$long_generations" ] || { say "the experiment ended before scancel"; exit 1; }
say "job $job: $state at generation $g1; the master drained"
if [ "$TIME_LIMIT" = 1 ]; then
    # The resumed job gets 40 s and is told to stop 15 s before its limit
    # (sbatch options on the command line override the script's #SBATCH lines).
    job=$(submit long.sqlite --nodes=3 --time=0:40 --signal=B:TERM@15 "$shared/mbh.sbatch")
    state=$(wait_job "$job" 150)
    g2=$(gen)
    case "$state" in TIMEOUT|COMPLETED) ;; *) say "job $job ended $state, expected its time limit"; exit 1 ;; esac
    grep -q "master stopped" "$shared/mbh-$job.out" || { say "the master did not drain before the time limit"; exit 1; }
    [ "$g2" -gt "$g1" ] && [ "$g2" -lt "$long_generations" ] ||
        { say "job $job: generation $g1 -> $g2, expected progress short of the end"; exit 1; }
    say "job $job: $state at generation $g2 (resumed at $g1); the master drained before the limit"
fi
job=$(submit long.sqlite --nodes=3 "$shared/mbh.sbatch")
state=$(wait_job "$job" 900)
[ "$state" = COMPLETED ] || { say "job $job ended $state"; exit 1; }
[ "$(sql "$shared/long.sqlite" "SELECT count(*) FROM runs WHERE state = 'done'")" = 4 ] || { say "not every run is done"; exit 1; }
$M run "$shared/long.toml" --db "$work/long-standalone.sqlite" --out "$work/out2" >/dev/null 2>&1
compare "$shared/long.sqlite" "$work/long-standalone.sqlite" "interrupted and resumed to the end"
say "PASSED (Slurm $SLURM_VERSION, one slurmctld and 3 slurmd containers)"
