#!/usr/bin/env python3
"""Sizes an experiment to a time budget from a measured `worker bench`.

    scripts/size-experiment.py DOMAIN MINUTES [--cores N] [--generations G]
        [--min-runs R] [--max-runs R] [--efficiency E] [--worker PATH]

Runs `worker bench --profile original` on every method of DOMAIN (one
core, alone: run it on a quiet machine), takes the mean time per
evaluation over the eight methods (an experiment runs as many runs of
each), and prints how many runs of G generations (default 100) fit in
MINUTES on N worker cores (default 2) at the paper's population.

A run of G generations at population P costs P + G x 0.83 P evaluations:
generation 0 evaluates everyone, later the 20% elites keep their
evaluation and the master's 1% audit adds a few (measured: team patrol,
42,230 evaluations per 100-generation run at P = 500). The efficiency E
(default 1.07) is what an experiment measured over this estimate: lone
patrol ran at 1,210 evaluations/s on two workers where the bench's mean
rate predicted 1,130, team patrol at 722 for 652 (evolved genomes are
cheaper than the bench's random ones), two rooms at 3,395 for 3,190
(docs/results/README.md). Runs are filled before generations (the issue's
rule): at least --min-runs (5), at most --max-runs (30, the paper's), and
if even the minimum does not fit, it says so.
"""
import argparse
import json
import subprocess
import sys

METHODS = ["1M", "SPG", "MT", "2M", "3M", "MMP", "MMR", "MMD"]
# The paper's populations (docs/spec/evolution.md section 5).
POPULATION = {"team_patrol": 500, "lone_patrol": 500, "dual_task": 300, "two_rooms": 300}
# Evaluations per generation after the first, as a share of the population
# (measured, see above).
PER_GENERATION = 0.8346


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("domain", choices=sorted(POPULATION))
    ap.add_argument("minutes", type=float)
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--min-runs", type=int, default=5)
    ap.add_argument("--max-runs", type=int, default=30)
    ap.add_argument("--efficiency", type=float, default=1.07)
    ap.add_argument("--genomes", type=int, default=100)
    ap.add_argument("--worker", default="target/release/worker")
    a = ap.parse_args()
    if a.minutes <= 0 or a.cores <= 0 or a.generations <= 0:
        sys.exit("size-experiment: minutes, cores and generations must be positive")
    cmd = [a.worker, "bench", "--domain", a.domain, "--method", ",".join(METHODS),
           "--profile", "original", "--genomes", str(a.genomes), "--json"]
    try:
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        sys.exit(f"size-experiment: {' '.join(cmd)} failed: {e}")
    rates = {}
    for line in out.splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            rates[r["method"]] = r["evaluations_per_second"]
    if sorted(rates) != sorted(METHODS):
        sys.exit(f"size-experiment: the bench printed methods {sorted(rates)}")
    seconds = sum(1.0 / rates[m] for m in METHODS) / len(METHODS)
    rate = a.cores / seconds * a.efficiency
    pop = POPULATION[a.domain]
    per_run = pop + a.generations * PER_GENERATION * pop
    budget = a.minutes * 60 * rate
    runs = int(budget // (per_run * len(METHODS)))
    print(" ".join(f"{m} {rates[m]:.0f}/s" for m in METHODS))
    print(f"mean time per evaluation {seconds * 1e3:.3f} ms; expected {rate:.0f} evaluations/s "
          f"on {a.cores} cores (x {a.efficiency} efficiency)")
    if runs < a.min_runs:
        need = a.min_runs * len(METHODS) * per_run / rate / 60
        print(f"{a.min_runs} runs x {a.generations} generations would take {need:.0f} min, "
              f"more than {a.minutes:.0f}")
        sys.exit(1)
    runs = min(runs, a.max_runs)
    generations = a.generations
    if runs == a.max_runs:
        # Every run fits: spend the rest on generations.
        generations = int((budget / (runs * len(METHODS)) - pop) / (PER_GENERATION * pop))
    total = runs * len(METHODS) * (pop + generations * PER_GENERATION * pop)
    print(f"runs = {runs}\ngenerations = {generations}\n"
          f"# {total / 1e6:.2f} million evaluations, about {total / rate / 60:.0f} min")


if __name__ == "__main__":
    main()
