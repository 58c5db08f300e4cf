#!/usr/bin/env bash
# Scaling: the same dual-task experiment against one `master serve` with 1
# and then 2 `worker connect` processes (1 slot each); prints evaluations/s,
# the ratio, and the master's CPU share.
#
#   scripts/scaling.sh            (about a minute on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${MBH_BIN_DIR:-target/release}
[ -x "$BIN/master" ] && [ -x "$BIN/worker" ] || cargo build --release -p master -p worker
TMP=$(mktemp -d)
cleanup() { kill $(jobs -p) 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$TMP"; }
trap cleanup EXIT
cat >"$TMP/scaling.toml" <<'TOML'
name = "scaling"
seed = 11
domains = ["dual_task"]
methods = ["1M", "MT"]
runs = 2
generations = 40
population = 300
TOML
cpu() { awk '{print $14 + $15}' "/proc/$1/stat"; }   # USER_HZ ticks (100/s)
measure() { # workers -> "evals seconds master_ticks"
  local n=$1 port db
  port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
  db="$TMP/w$n.sqlite"
  "$BIN/master" serve --listen "127.0.0.1:$port" --db "$db" >"$TMP/master$n.log" 2>&1 &
  local mpid=$!
  for _ in $(seq 100); do "$BIN/master" health --addr "http://127.0.0.1:$port" >/dev/null 2>&1 && break; sleep 0.1; done
  for i in $(seq "$n"); do
    "$BIN/worker" connect "http://127.0.0.1:$port" --slots 1 --name "w$i" >"$TMP/worker$n-$i.log" 2>&1 &
  done
  sleep 1  # workers compute their fingerprint and connect
  local c0 t0 t1 c1
  c0=$(cpu $mpid); t0=$(date +%s.%N)
  "$BIN/master" submit "$TMP/scaling.toml" --addr "http://127.0.0.1:$port" >/dev/null
  until "$BIN/master" status --addr "http://127.0.0.1:$port" | awk 'NR>1 && $0 !~ /done/ {b=1} END {exit b}'; do sleep 0.2; done
  t1=$(date +%s.%N); c1=$(cpu $mpid)
  local evals
  evals=$(python3 -c 'import sqlite3,sys; c=sqlite3.connect(sys.argv[1]); print(c.execute("select sum(evaluations) from generations").fetchone()[0] or 0)' "$db" 2>/dev/null || echo 0)
  kill $(jobs -p) 2>/dev/null || true; wait 2>/dev/null || true
  echo "$evals $(python3 -c "print($t1 - $t0)") $((c1 - c0))"
}
read -r e1 s1 m1 < <(measure 1)
read -r e2 s2 m2 < <(measure 2)
python3 - "$e1" "$s1" "$m1" "$e2" "$s2" "$m2" <<'PY'
import sys
e1, s1, m1, e2, s2, m2 = map(float, sys.argv[1:])
r1, r2 = e1 / s1, e2 / s2
print(f"1 worker : {e1:.0f} evaluations in {s1:.1f} s = {r1:.0f} evals/s, master CPU {m1 / 100 / s1 * 100:.1f}% of a core")
print(f"2 workers: {e2:.0f} evaluations in {s2:.1f} s = {r2:.0f} evals/s, master CPU {m2 / 100 / s2 * 100:.1f}% of a core")
print(f"ratio {r2 / r1:.2f}")
PY
