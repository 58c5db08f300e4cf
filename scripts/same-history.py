#!/usr/bin/env python3
"""Exits 0 if two databases hold the same history, else 1; says which.

    scripts/same-history.py CLUSTER.sqlite STANDALONE.sqlite LABEL

Same history: every run's generations (matched by domain, method and
replicate) with the same champion fitness, best and mean fitness, species
count and champion genome. Used by the deployment tests
(deploy/test-compose.sh, deploy/slurm/test-slurm.sh).
"""
import sqlite3
import sys

QUERY = """SELECT r.domain, r.method, r.replicate, g.generation, g.champion_fitness,
                  g.best_fitness, g.mean_fitness, g.species, g.champion_genome
           FROM generations g JOIN runs r ON r.id = g.run_id
           ORDER BY r.domain, r.method, r.replicate, g.generation"""

a_path, b_path, label = sys.argv[1:4]
a, b = (sqlite3.connect(p).execute(QUERY).fetchall() for p in (a_path, b_path))
if a != b or not a:
    print(f"{label}: histories differ ({len(a)} vs {len(b)} generations)")
    sys.exit(1)
runs = len({r[:3] for r in a})
print(f"{label}: {runs} runs, {len(a)} generations: history == standalone history")
