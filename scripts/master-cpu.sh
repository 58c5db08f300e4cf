#!/usr/bin/env bash
# The master's CPU per evaluation with real workers: `master serve` plus two
# `worker connect --slots 1` on a dual-task experiment at the paper's
# population (4 methods x 2 runs x 40 generations); the master process's
# utime+stime from /proc divided by the evaluations stored (and the same for
# the two worker processes together). It also prints
# a SHA-256 of every stored generation row (fitness values as IEEE bits), so
# two builds compared side by side are seen to evolve identical histories.
#
#   scripts/master-cpu.sh [repeats]     (about 30 s per repeat on 2 cores)
#   MBH_BIN_DIR=/path/to/other/build scripts/master-cpu.sh   (to compare builds)
#   MBH_CALLGRIND=1 scripts/master-cpu.sh   (the master under callgrind: also
#       its instructions per evaluation after start-up, a figure that does not
#       move with the machine's noise; about 1 minute)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${MBH_BIN_DIR:-target/release}
REPEATS=${1:-1}
[ -x "$BIN/master" ] && [ -x "$BIN/worker" ] || cargo build --release -p master -p worker
TMP=$(mktemp -d)
cleanup() { kill $(jobs -p) 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$TMP"; }
trap cleanup EXIT
cat >"$TMP/cpu.toml" <<'TOML'
name = "master-cpu"
seed = 5
domains = ["dual_task"]
methods = ["1M", "MT", "2M", "MMD"]
runs = 2
generations = 40
population = 300
TOML
cpu() { awk '{print $14 + $15}' "/proc/$1/stat"; }   # USER_HZ ticks (100/s)
for r in $(seq "$REPEATS"); do
  port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
  db="$TMP/r$r.sqlite"
  cg=()
  [ -n "${MBH_CALLGRIND:-}" ] && cg=(valgrind --tool=callgrind --callgrind-out-file="$TMP/cg$r.out")
  "${cg[@]}" "$BIN/master" serve --listen "127.0.0.1:$port" --db "$db" >"$TMP/master$r.log" 2>&1 &
  mpid=$!
  for _ in $(seq 600); do "$BIN/master" health --addr "http://127.0.0.1:$port" >/dev/null 2>&1 && break; sleep 0.1; done
  wpids=()
  for i in 1 2; do
    "$BIN/worker" connect "http://127.0.0.1:$port" --slots 1 --name "w$i" >"$TMP/worker$r-$i.log" 2>&1 &
    wpids+=($!)
  done
  sleep 1
  wcpu() { local s=0; for p in "${wpids[@]}"; do s=$((s + $(cpu "$p"))); done; echo $s; }
  c0=$(cpu $mpid); w0=$(wcpu); t0=$(date +%s.%N)
  "$BIN/master" submit "$TMP/cpu.toml" --addr "http://127.0.0.1:$port" >/dev/null
  until "$BIN/master" status --addr "http://127.0.0.1:$port" | awk 'NR>1 && $0 !~ /done/ {b=1} END {exit b}'; do sleep 0.2; done
  t1=$(date +%s.%N); c1=$(cpu $mpid); w1=$(wcpu)
  evals=$(python3 -c 'import sqlite3,sys; c=sqlite3.connect(sys.argv[1]); print(c.execute("select sum(evaluations) from runs").fetchone()[0] or 0)' "$db")
  kill $(jobs -p) 2>/dev/null || true; wait 2>/dev/null || true
  python3 - "$db" <<'PY'
import hashlib, sqlite3, struct, sys
c = sqlite3.connect(sys.argv[1])
h = hashlib.sha256()
rows = c.execute(
    "select r.domain, r.method, r.replicate, g.* from generations g join runs r on r.id = g.run_id"
    " order by r.domain, r.method, r.replicate, g.generation")
for row in rows:
    for v in row:
        h.update(struct.pack("<d", v).hex().encode() if isinstance(v, float) else str(v).encode())
        h.update(b"|")
print("history", h.hexdigest()[:16])
PY
  python3 - "$evals" "$t0" "$t1" "$c0" "$c1" "$w0" "$w1" <<'PY'
import sys
e, t0, t1, c0, c1, w0, w1 = map(float, sys.argv[1:])
cpu, wcpu = (c1 - c0) / 100, (w1 - w0) / 100
print(f"{e:.0f} evaluations in {t1 - t0:.1f} s ({e / (t1 - t0):.0f}/s); master CPU {cpu:.2f} s = {cpu * 1e6 / e:.2f} us per evaluation; "
      f"the two workers' CPU {wcpu:.2f} s = {wcpu * 1e6 / e:.1f} us per evaluation")
PY
  if [ -n "${MBH_CALLGRIND:-}" ]; then
    # Start-up (opening the store, computing the evaluation fingerprint) is
    # Master::open's inclusive count; the rest is the experiment's.
    total=$(awk '/^summary:/ {print $2}' "$TMP/cg$r.out")
    open=$(callgrind_annotate --inclusive=yes "$TMP/cg$r.out" 2>/dev/null \
      | awk '/master::service::Master::open \[/ && !n {gsub(",", "", $1); print $1; n = 1}' || true)
    python3 -c 'import sys; t, o, e = map(float, sys.argv[1:]); print(f"master instructions per evaluation after start-up: {(t - o) / e:.0f} (total {t:.0f}, start-up {o:.0f})")' \
      "$total" "${open:-0}" "$evals"
  fi
done
