#!/usr/bin/env bash
# Instruction counts of the evaluation hot path, per robot-step, with the
# split between decoding, sensing, brain activation and moving/colliding.
#
#   scripts/callgrind.sh [GENOMES] [PROFILE]     (defaults: 8 corrected)
#
# Runs `worker bench` under `valgrind --tool=callgrind` once per component,
# collecting only inside that component's function (--toggle-collect), so the
# counts are inclusive (a component's sin, cos and exp calls count in it) and
# stable across runs on a noisy machine. Prints a Markdown table. Needs
# valgrind and a release build of the worker (built here if missing).
set -euo pipefail
cd "$(dirname "$0")/.."
GENOMES=${1:-8}
PROFILE=${2:-corrected}
WORKER=${MBH_BIN_DIR:-target/release}/worker
[ -x "$WORKER" ] || cargo build --release -p worker
command -v valgrind >/dev/null || { echo "valgrind is needed (apt-get install valgrind)" >&2; exit 1; }
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

# component name -> function pattern (see the #[inline(never)] markers).
COMPONENTS=(
  "decode=common::evaluate::build_minds*"
  "simulate=common::evaluate::simulate*"
  "sense=*Robot::sense"
  "brain=common::brain::Brain<*>::activate"
  "move=common::domain::Body::advance"
)

count() { # domain method pattern -> instructions collected
  valgrind --tool=callgrind --callgrind-out-file="$TMP/out" --toggle-collect="$3" \
    "$WORKER" bench --domain "$1" --method "$2" --profile "$PROFILE" --genomes "$GENOMES" --json \
    >"$TMP/json" 2>"$TMP/log"
  grep -o 'Collected : [0-9]*' "$TMP/log" | awk '{print $3}'
}

echo "| domain | method | robot-steps | instr/robot-step | decode | sensing | brain | move+collide | other |"
echo "|---|---|---:|---:|---:|---:|---:|---:|---:|"
for dm in ${MBH_CALLGRIND_CASES:-team_patrol:1M team_patrol:3M lone_patrol:1M lone_patrol:3M dual_task:1M dual_task:3M two_rooms:1M two_rooms:3M}; do
  d=${dm%%:*}; m=${dm##*:}
  declare -A c=()
  for kv in "${COMPONENTS[@]}"; do
    c[${kv%%=*}]=$(count "$d" "$m" "${kv#*=}")
  done
  steps=$(python3 -c 'import json,sys; print(json.loads(open(sys.argv[1]).readline())["robot_steps"])' "$TMP/json")
  python3 - "$d" "$m" "$steps" "${c[decode]}" "${c[simulate]}" "${c[sense]}" "${c[brain]}" "${c[move]}" <<'EOF'
import sys
d, m, steps, decode, simulate, sense, brain, move = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:])
total = decode + simulate
other = simulate - sense - brain - move
pct = lambda x: f"{100 * x / total:.1f}%"
print(f"| {d} | {m} | {steps} | {total / steps:.0f} | {pct(decode)} | {pct(sense)} | {pct(brain)} | {pct(move)} | {pct(other)} |")
EOF
  unset c
done
