#!/usr/bin/env python3
"""Two builds side by side, alternating run by run (ABAB, the order flipped
every round), so that a noisy host's drift falls on both alike.

  bench: `worker bench` pinned to core 1; the ratio of evaluations/s.
      scripts/side-by-side.py bench OLD/worker NEW/worker two_rooms 1M --genomes 1600 --rounds 15

  run: `master run --local-workers 1 --slots 1` of one run at population
      300, the whole process's CPU time (user + system, every thread) per
      evaluation, with start-up removed: the median CPU of runs of SHORT
      generations is subtracted from each run of LONG generations. This is
      how issue 15 compared against the original experiment code.
      scripts/side-by-side.py run OLD/master NEW/master dual_task 1M --short 5 --long 65 --rounds 9

Prints each round and the median of the per-round ratios (old over new for
time, new over old for speed: above 1 means the new build is faster), and
checks that both builds computed the same mean fitness (bench).
"""
import argparse
import json
import os
import shutil
import statistics
import subprocess
import tempfile

POPULATION = 300  # written into the experiment, so the division below is right by construction


def bench(binary, a):
    out = subprocess.run(
        ["taskset", "-c", "1", binary, "bench", "--domain", a.domain, "--method", a.method,
         "--profile", a.profile, "--genomes", str(a.genomes), "--json"],
        capture_output=True, text=True, check=True).stdout
    row = json.loads(out)
    row = row[0] if isinstance(row, list) else row
    return row["evaluations_per_second"], row["mean_fitness"]


def run_cpu(binary, a, generations):
    d = tempfile.mkdtemp()
    try:
        exp = os.path.join(d, "e.toml")
        with open(exp, "w") as f:
            f.write(f'name = "side-by-side"\nseed = {a.seed}\ndomains = ["{a.domain}"]\n'
                    f'methods = ["{a.method}"]\nruns = 1\ngenerations = {generations}\n'
                    f'population = {POPULATION}\nprofile = "{a.profile}"\n')
        p = subprocess.Popen([binary, "run", "--local-workers", "1", "--slots", "1",
                              "--db", os.path.join(d, "x.sqlite"), exp],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _, status, ru = os.wait4(p.pid, 0)
        if status != 0:
            raise SystemExit(f"{binary} run failed (status {status})")
        return ru.ru_utime + ru.ru_stime
    finally:
        shutil.rmtree(d, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", choices=["bench", "run"])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("domain")
    ap.add_argument("method")
    ap.add_argument("--profile", default="original")
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--genomes", type=int, default=1600, help="bench: genomes per run")
    ap.add_argument("--short", type=int, default=5, help="run: generations of the start-up runs")
    ap.add_argument("--long", type=int, default=45, help="run: generations of the measured runs")
    ap.add_argument("--seed", type=int, default=7, help="run: the experiment's seed")
    a = ap.parse_args()
    if a.mode == "run" and a.long <= a.short:
        ap.error("--long must exceed --short")
    ratios = []
    if a.mode == "bench":
        fitness = {a.old: set(), a.new: set()}
        for r in range(a.rounds):
            res = {}
            for b in ([a.old, a.new] if r % 2 == 0 else [a.new, a.old]):
                res[b] = bench(b, a)
                fitness[b].add(res[b][1])
            ratios.append(res[a.new][0] / res[a.old][0])
            print(f"round {r}: old {res[a.old][0]:.1f}/s new {res[a.new][0]:.1f}/s "
                  f"ratio {ratios[-1]:.3f}", flush=True)
        same = fitness[a.old] == fitness[a.new] and len(fitness[a.old]) == 1
        print(f"{a.domain} {a.method} {a.profile} bench: median ratio {statistics.median(ratios):.3f} "
              f"over {a.rounds} rounds (min {min(ratios):.3f}, max {max(ratios):.3f}); "
              f"mean fitness {'identical' if same else 'DIFFERS: ' + str(fitness)}")
        if not same:
            raise SystemExit(1)
        return
    short, long_ = {a.old: [], a.new: []}, {a.old: [], a.new: []}
    for r in range(a.rounds):
        for b in ([a.old, a.new] if r % 2 == 0 else [a.new, a.old]):
            long_[b].append(run_cpu(b, a, a.long))
            short[b].append(run_cpu(b, a, a.short))
        print(f"round {r}: {a.long} generations old {long_[a.old][-1]:.2f} s new {long_[a.new][-1]:.2f} s; "
              f"{a.short} generations old {short[a.old][-1]:.2f} s new {short[a.new][-1]:.2f} s", flush=True)
    base = {b: statistics.median(v) for b, v in short.items()}
    evaluations = POPULATION * (a.long - a.short)
    per = {b: [(x - base[b]) / evaluations * 1e6 for x in v] for b, v in long_.items()}
    ratios = [o / n for o, n in zip(per[a.old], per[a.new])]
    print(f"{a.domain} {a.method} {a.profile} run: CPU per evaluation old {statistics.median(per[a.old]):.1f} us, "
          f"new {statistics.median(per[a.new]):.1f} us; median ratio {statistics.median(ratios):.3f} "
          f"over {a.rounds} rounds (min {min(ratios):.3f}, max {max(ratios):.3f})")


if __name__ == "__main__":
    main()
