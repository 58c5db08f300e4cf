#!/usr/bin/env python3
"""Compares a report's statistics with the paper's, cell by cell.

    scripts/compare-paper.py REPORT_DIR [DOMAIN]

REPORT_DIR is what `master report --out` wrote (its methods.csv and
tests.csv). DOMAIN defaults to the one domain in methods.csv. Prints, as
Markdown: both worst-to-best orders, both Kruskal-Wallis H, and Table I
pair by pair: the paper's Bonferroni-corrected p, ours, and whether both
fall on the same side of the paper's 0.01 threshold (two rooms also marks
0.05, the paper's italic level). For a pair that both call significant it
also says whether both name the same better method.

The paper's numbers below are copied from the paper's Table I, its Figure
4 keys (the table's columns and rows run worst to best in the same order)
and its Results section (the H statistics): Schrum, Lehman and Risi,
"Using Indirect Encoding of Multiple Brains to Produce Multimodal
Behavior". They are the final generation's values (2000 generations, 30
runs per method; for the dual task, generations needed to reach fitness
1). Standard library only, so the test script needs nothing installed.
"""
import csv
import sys
from pathlib import Path

# Worst to best, as the paper's Figure 4 keys and Table I order them.
PAPER_ORDER = {
    "team_patrol": ["1M", "2M", "SPG", "3M", "MMP", "MMD", "MMR", "MT"],
    "lone_patrol": ["1M", "2M", "3M", "MMP", "MMD", "MMR", "SPG", "MT"],
    "dual_task": ["1M", "MMP", "MMR", "SPG", "2M", "MMD", "3M", "MT"],
    "two_rooms": ["1M", "SPG", "MMR", "2M", "3M", "MMD", "MMP", "MT"],
}

# Kruskal-Wallis H over the eight methods (df = 7, N = 30 per method),
# from the paper's Results subsections.
PAPER_H = {
    "team_patrol": 117.7784,
    "lone_patrol": 162.3146,
    "dual_task": 114.2459,
    "two_rooms": 43.9804,
}

# Table I, the lower triangle row by row: row i (from the second method of
# the order) against the columns before it.
PAPER_TABLE = {
    "team_patrol": [
        [0.00091],
        [6.3e-5, 1.0],
        [3.8e-7, 1.0, 1.0],
        [4.3e-10, 1.0, 1.0, 1.0],
        [1.4e-11, 0.00286, 0.58037, 0.00458, 0.17764],
        [1.4e-11, 0.00039, 0.49246, 0.00458, 0.12076, 1.0],
        [9.5e-16, 2.1e-10, 4.8e-7, 2.6e-11, 7.2e-10, 0.00013, 0.00031],
    ],
    "lone_patrol": [
        [0.002],
        [1.6e-5, 0.861],
        [8.8e-6, 0.767, 1.0],
        [2.9e-6, 0.115, 1.0, 1.0],
        [3.2e-6, 0.162, 1.0, 1.0, 1.0],
        [4.7e-16, 4.7e-16, 4.7e-16, 4.7e-16, 4.7e-16, 9.5e-16],
        [4.7e-16, 4.7e-16, 4.7e-16, 4.7e-16, 4.7e-16, 4.7e-16, 5.6e-12],
    ],
    "dual_task": [
        [0.00104],
        [5.0e-5, 0.98347],
        [7.5e-5, 0.91389, 1.0],
        [4.7e-6, 0.00418, 0.10761, 1.0],
        [3.9e-5, 0.60187, 1.0, 1.0, 0.34905],
        [1.1e-6, 9.1e-6, 0.00012, 0.11535, 1.0, 0.00046],
        [3.6e-8, 5.2e-9, 6.6e-9, 8.7e-6, 0.00308, 8.4e-9, 0.00627],
    ],
    "two_rooms": [
        [0.04858],
        [0.41388, 1.0],
        [0.07329, 1.0, 1.0],
        [0.10012, 1.0, 1.0, 1.0],
        [0.08861, 1.0, 1.0, 1.0, 1.0],
        [0.00217, 1.0, 1.0, 1.0, 1.0, 1.0],
        [7.7e-7, 0.0002, 0.00067, 0.00121, 0.01137, 0.00366, 0.3591],
    ],
}

# The paper's significance levels (Table I caption): bold, and italic
# (two rooms only).
STRONG = 0.01
WEAK = 0.05

NAMES = {"MMP": "MM(P)", "MMR": "MM(R)", "MMD": "MM(D)"}


def name(m):
    return NAMES.get(m, m)


def fmt(p):
    return f"{p:.3g}"


def level(p, domain):
    if p < STRONG:
        return 2
    if domain == "two_rooms" and p < WEAK:
        return 1
    return 0


def fail(msg):
    print(f"compare-paper: {msg}", file=sys.stderr)
    sys.exit(2)


def main():
    if len(sys.argv) not in (2, 3):
        fail("usage: compare-paper.py REPORT_DIR [DOMAIN]")
    out = Path(sys.argv[1])
    try:
        with open(out / "methods.csv", newline="") as f:
            methods = list(csv.DictReader(f))
        with open(out / "tests.csv", newline="") as f:
            tests = list(csv.DictReader(f))
    except OSError as e:
        fail(f"cannot read the report in {out}: {e}")
    domains = sorted({m["domain"] for m in methods})
    domain = sys.argv[2] if len(sys.argv) == 3 else None
    if domain is None:
        if len(domains) != 1:
            fail(f"{out} holds domains {domains}: name one")
        domain = domains[0]
    if domain not in PAPER_ORDER:
        fail(f"unknown domain {domain!r}: one of {sorted(PAPER_ORDER)}")
    if domain not in domains:
        fail(f"{out} has no {domain} results (it holds {', '.join(domains) or 'none'})")
    methods = [m for m in methods if m["domain"] == domain]
    tests = [t for t in tests if t["domain"] == domain]
    ours = [m["method"] for m in sorted(methods, key=lambda m: int(m["rank_worst_first"]))]
    if sorted(ours) != sorted(PAPER_ORDER[domain]):
        fail(f"{domain}: the report has methods {ours}, not the paper's eight")
    mean = {m["method"]: float(m["mean"]) for m in methods}
    runs = {m["method"]: int(m["runs"]) for m in methods}
    # Dual task: fewer generations is better; otherwise higher fitness.
    higher_better = domain != "dual_task"

    kw = [t for t in tests if t["test"] == "kruskal_wallis"]
    pairs = {}
    for t in tests:
        if t["test"] == "mann_whitney":
            pairs[frozenset((t["row"], t["column"]))] = float(t["p_bonferroni"])

    print(f"### {domain}: this report against the paper's final generation\n")
    print(f"Runs per method here: {', '.join(f'{name(m)} {runs[m]}' for m in ours)}.\n")
    print("Worst to best by mean:\n")
    print("```")
    print("ours:   " + " < ".join(name(m) for m in ours))
    print("paper:  " + " < ".join(name(m) for m in PAPER_ORDER[domain]))
    print("```\n")
    if kw:
        h, p = float(kw[0]["statistic"]), float(kw[0]["p"])
        print(f"Kruskal-Wallis: H = {h:.1f} (p = {fmt(p)}); the paper: H = {PAPER_H[domain]}.\n")

    order = PAPER_ORDER[domain]
    rows = []
    same = 0
    for i, row in enumerate(PAPER_TABLE[domain], start=1):
        for j, paper_p in enumerate(row):
            a, b = order[i], order[j]  # the paper: a is better than b
            key = frozenset((a, b))
            if key not in pairs:
                fail(f"{domain}: tests.csv has no Mann-Whitney test of {a} and {b}")
            p = pairs[key]
            agree = level(p, domain) == level(paper_p, domain)
            note = ""
            if level(p, domain) and level(paper_p, domain):
                ours_better = a if (mean[a] > mean[b]) == higher_better else b
                if ours_better != a:
                    agree = False
                    note = f"reversed: here {name(ours_better)} is better"
            same += agree
            rows.append((name(a), name(b), paper_p, p, agree, note))
    total = len(rows)
    levels = "0.01 (and 0.05)" if domain == "two_rooms" else "0.01"
    print(
        f"Table I: {same} of {total} Bonferroni-corrected p-values fall on the "
        f"same side of the paper's {levels} threshold as the paper's"
        " (and, where both are significant, name the same better method).\n"
    )
    print("| pair | paper | ours | same side |")
    print("|---|---:|---:|---|")
    for a, b, paper_p, p, agree, note in rows:
        mark = "yes" if agree else ("**no**" + (f" ({note})" if note else ""))
        print(f"| {a} vs {b} | {fmt(paper_p)} | {fmt(p)} | {mark} |")


if __name__ == "__main__":
    main()
