#!/usr/bin/env python3
"""Bytes on the wire per evaluation, both directions, early and late in a run.

Starts `master serve` (optionally with --work-compression) and two
`worker connect --slots 1` on loopback, submits one run of DOMAIN 1M at the
paper's population, and samples the kernel's TCP counters of the master's
connections (`ss -ti`: bytes_sent = leases, master to workers;
bytes_received = results, workers to master; TCP payload, so HTTP/2 and gRPC
framing included) together with the run's stored generation and
evaluations. Prints bytes per evaluation over generations [0, 5) and
[LATE, LATE + 5), the master's CPU per evaluation over the whole run, and
how many worker cores one 1 and one 10 Gbit/s link would feed at the
worker speed measured in the run.

    scripts/wire-bytes.py dual_task [--late 200] [--compression zstd] [--bin target/release]
"""

import argparse
import os
import re
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time

WINDOW = 5  # generations per window


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def tcp_bytes(port):
    """(sent, received) summed over the master's established connections."""
    out = subprocess.run(
        ["ss", "-tinH", "state", "established", f"( sport = :{port} )"],
        capture_output=True, text=True, check=True).stdout
    sent = sum(int(v) for v in re.findall(r"bytes_sent:(\d+)", out))
    received = sum(int(v) for v in re.findall(r"bytes_received:(\d+)", out))
    return sent, received


def cpu_seconds(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / 100.0


def progress(db):
    try:
        c = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1)
        row = c.execute("select generation, evaluations, state from runs").fetchone()
        c.close()
        return row
    except sqlite3.Error:
        return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("domain")
    ap.add_argument("--late", type=int, default=200)
    ap.add_argument("--compression", default="none")
    ap.add_argument("--bin", default="target/release")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="mbh-wire-")
    db = os.path.join(tmp, "wire.sqlite")
    toml = os.path.join(tmp, "wire.toml")
    with open(toml, "w") as f:
        f.write(f'name = "wire"\nseed = 3\ndomains = ["{a.domain}"]\nmethods = ["1M"]\n'
                f"runs = 1\ngenerations = {a.late + WINDOW + 1}\npopulation = 300\n")
    port = free_port()
    addr = f"http://127.0.0.1:{port}"
    procs = []
    try:
        master = subprocess.Popen(
            [f"{a.bin}/master", "serve", "--listen", f"127.0.0.1:{port}", "--db", db,
             "--work-compression", a.compression],
            stdout=subprocess.DEVNULL, stderr=open(os.path.join(tmp, "master.log"), "w"))
        procs.append(master)
        for _ in range(200):
            if subprocess.run([f"{a.bin}/master", "health", "--addr", addr],
                              capture_output=True).returncode == 0:
                break
            time.sleep(0.1)
        for i in (1, 2):
            procs.append(subprocess.Popen(
                [f"{a.bin}/worker", "connect", addr, "--slots", "1", "--name", f"w{i}"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(1.5)
        # Before the submit: generation 0's leases go out at once. The
        # submit's own connection closes and leaves the sum.
        start = (0, 0, *tcp_bytes(port), cpu_seconds(master.pid), time.time())
        subprocess.run([f"{a.bin}/master", "submit", toml, "--addr", addr],
                       check=True, capture_output=True)
        marks = {}
        wanted = [WINDOW, a.late, a.late + WINDOW]
        while True:
            p = progress(db)
            if p is not None:
                gen, evals, state = p
                for w in wanted:
                    if gen >= w and w not in marks:
                        marks[w] = (gen, evals, *tcp_bytes(port), cpu_seconds(master.pid), time.time())
                if state != "running" and len(marks) == len(wanted):
                    break
            time.sleep(0.05)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait()

    def per_eval(x, y):
        de = y[1] - x[1]
        return (y[2] - x[2]) / de, (y[3] - x[3]) / de, de

    end = marks[a.late + WINDOW]
    rate = end[1] / (end[5] - start[5])
    cpu = (end[4] - start[4]) * 1e6 / end[1]
    print(f"{a.domain} 1M, population 300, compression {a.compression}, 2 workers x 1 slot")
    for name, x, y in [("generations 0-5", start, marks[WINDOW]),
                       (f"generations {a.late}-{a.late + WINDOW}", marks[a.late], end)]:
        sent, received, de = per_eval(x, y)
        print(f"  {name:<22} {sent:8.0f} B/evaluation to workers, {received:5.0f} B back "
              f"({de} evaluations)")
    sent, received, _ = per_eval(marks[a.late], end)
    per_core = rate / 2  # two workers, one slot each
    for gbit in (1, 10):
        cores = gbit * 1e9 / 8 / ((sent + received) * per_core)
        print(f"  one {gbit:>2} Gbit/s link feeds {cores:8.0f} worker cores "
              f"(at {per_core:.0f} evaluations/s per core, late-run genomes)")
    print(f"  master CPU {cpu:.2f} us per evaluation over the run ({rate:.0f} evaluations/s)")


if __name__ == "__main__":
    sys.exit(main())
