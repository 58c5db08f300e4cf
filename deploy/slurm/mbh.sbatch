#!/bin/bash
# MB-HyperNEAT on a Slurm cluster: the master on the job's first node, one
# worker per remaining node (each using all its CPUs), the SQLite file on a
# shared filesystem so a later job can resume the same runs.
#
#   sbatch --nodes=9 deploy/slurm/mbh.sbatch experiments/paper.toml
#
# Variables (export before sbatch, or edit here):
#   MBH_BIN      directory holding the master and worker binaries (shared filesystem)
#   MBH_DB       the SQLite file, on a shared filesystem (resumed if it exists)
#   MBH_PORT     the master's port (default 50051)
#   MBH_TOKEN    file with the bearer token (created if absent, mode 600)
#   MBH_POLL_SECONDS  how often the job checks whether every run is done (30)
#SBATCH --job-name=mbhyperneat
#SBATCH --nodes=5
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive
#SBATCH --time=48:00:00
#SBATCH --output=mbh-%j.out
# Two minutes before the time limit the batch shell gets SIGTERM and passes
# it to the master, which drains (live leases finish) and stores every run
# before Slurm's own SIGTERM and SIGKILL. A later job resumes the runs.
#SBATCH --signal=B:TERM@120
set -euo pipefail

EXPERIMENT=${1:-}
MBH_BIN=${MBH_BIN:-$PWD/target/release}
MBH_DB=${MBH_DB:-$PWD/mbh.sqlite}
MBH_PORT=${MBH_PORT:-50051}
MBH_TOKEN=${MBH_TOKEN:-$PWD/.mbh-token}
MBH_POLL_SECONDS=${MBH_POLL_SECONDS:-30}

if [ ! -s "$MBH_TOKEN" ]; then
    (umask 077; head -c 24 /dev/urandom | base64 > "$MBH_TOKEN")
fi

nodes=($(scontrol show hostnames "$SLURM_JOB_NODELIST"))
master_node=${nodes[0]}
url="http://${master_node}:${MBH_PORT}"
echo "master on ${master_node}, ${#nodes[@]} nodes, db ${MBH_DB}, Slurm job ${SLURM_JOB_ID}"

# The master runs in the batch step itself (on the first node), so signals
# reach it directly: a SIGTERM to srun would cancel its step with SIGKILL,
# giving the master no chance to drain.
"$MBH_BIN/master" serve --listen "0.0.0.0:${MBH_PORT}" --db "$MBH_DB" --token-file "$MBH_TOKEN" &
master_pid=$!
stopping=0
stop() {
    stopping=1
    kill -TERM "$master_pid" 2>/dev/null || true
}
trap stop TERM INT

for _ in $(seq 60); do
    "$MBH_BIN/master" health --addr "$url" >/dev/null 2>&1 && break
    sleep 1
done

if [ -n "$EXPERIMENT" ]; then
    "$MBH_BIN/master" submit "$EXPERIMENT" --addr "$url" --token-file "$MBH_TOKEN"
fi

# Workers: every other node, all its CPUs (or the first node too on a one-node job).
if [ ${#nodes[@]} -gt 1 ]; then
    where=(--nodes="$(( ${#nodes[@]} - 1 ))" --ntasks="$(( ${#nodes[@]} - 1 ))" --exclude="$master_node")
else
    where=(--nodes=1 --ntasks=1 --overlap)
fi
srun "${where[@]}" --ntasks-per-node=1 \
    bash -c "exec \"$MBH_BIN/worker\" connect \"$url\" --slots \"\${SLURM_CPUS_ON_NODE:-\$(nproc)}\" --token-file \"$MBH_TOKEN\"" &

# Until every run is done or cancelled (or this job is told to stop); the
# sleep runs in the background so that a signal's trap runs at once.
while [ "$stopping" = 0 ] && "$MBH_BIN/master" status --addr "$url" 2>/dev/null |
        awk 'NR > 1 && $6 ~ /running|pending|paused/ {busy = 1} END {exit !busy}'; do
    sleep "$MBH_POLL_SECONDS" &
    wait $! || true
done
stop
wait "$master_pid" || true
echo "master stopped (a later job on the same database resumes unfinished runs)"
