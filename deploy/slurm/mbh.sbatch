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
#SBATCH --job-name=mbhyperneat
#SBATCH --nodes=5
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive
#SBATCH --time=48:00:00
#SBATCH --output=mbh-%j.out
set -euo pipefail

EXPERIMENT=${1:-}
MBH_BIN=${MBH_BIN:-$PWD/target/release}
MBH_DB=${MBH_DB:-$PWD/mbh.sqlite}
MBH_PORT=${MBH_PORT:-50051}
MBH_TOKEN=${MBH_TOKEN:-$PWD/.mbh-token}

if [ ! -s "$MBH_TOKEN" ]; then
    (umask 077; head -c 24 /dev/urandom | base64 > "$MBH_TOKEN")
fi

nodes=($(scontrol show hostnames "$SLURM_JOB_NODELIST"))
master_node=${nodes[0]}
url="http://${master_node}:${MBH_PORT}"
echo "master on ${master_node}, ${#nodes[@]} nodes, db ${MBH_DB}"

# The master: first node. SIGTERM (job end, scancel) drains and checkpoints.
srun --nodes=1 --ntasks=1 --nodelist="$master_node" --exclusive \
    "$MBH_BIN/master" serve --listen "0.0.0.0:${MBH_PORT}" --db "$MBH_DB" --token-file "$MBH_TOKEN" &
master_pid=$!

for _ in $(seq 60); do
    "$MBH_BIN/master" health --addr "$url" >/dev/null 2>&1 && break
    sleep 1
done

if [ -n "$EXPERIMENT" ]; then
    "$MBH_BIN/master" submit "$EXPERIMENT" --addr "$url" --token-file "$MBH_TOKEN"
fi

# Workers: every other node, all its CPUs (or the first node too on a one-node job).
workers=$(( ${#nodes[@]} > 1 ? ${#nodes[@]} - 1 : 1 ))
srun --nodes="$workers" --ntasks="$workers" --ntasks-per-node=1 --exclude="$( [ ${#nodes[@]} -gt 1 ] && echo "$master_node" || true)" \
    bash -c "exec \"$MBH_BIN/worker\" connect \"$url\" --slots \"\${SLURM_CPUS_ON_NODE:-\$(nproc)}\" --token-file \"$MBH_TOKEN\"" &

# Wait until every run is done or cancelled, then stop.
while "$MBH_BIN/master" status --addr "$url" 2>/dev/null | awk 'NR > 1 && $6 ~ /running|pending|paused/ {busy = 1} END {exit !busy}'; do
    sleep 60
done
kill -TERM "$master_pid"
wait "$master_pid" || true
