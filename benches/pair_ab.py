"""Paired A/B of two builds on a noisy machine: one long-lived worker process
per build (each imports its own ``mrsweep._core``), the same job sent to
each in turn (A B, then B A, …), and the median of the per-pair ratios.

    python benches/pair_ab.py --a /path/a-venv/bin/python --b /path/b-venv/bin/python \\
        [--pairs 20] [--isa avx2] [--c PY] kernel         # the bench case's kernel (every column; the C reference's 3)
                                                          # (A may be the baseline build: its row only)
    python benches/pair_ab.py --a … --b … [--rounds 5] chunks [examples/paper.toml]   # a config's chunks

Why: on a shared VM the CPU's speed moves by 2× within seconds (seen on the
Zen 1 EPYC of 2026-12-24 with the machine idle by /proc/stat), so a ratio of
two separate runs (benches/ab.py's subprocess per round) scatters by ±30 %.
Pairs of runs a fraction of a second apart see the same machine; an A/A
run (the same build twice) gave 0.994–0.996 with 20 pairs. Times are thread
CPU time. `kernel` prints B's rate over A's (> 1: B is faster); `chunks`
prints A's CPU time over B's per chunk (> 1: B is faster) after one warm-up
pass over every chunk (which builds the base-motion tables).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REFERENCE_WORK = ["z2_peak", "z2_rms", "z2_abs_integral"]


def kernel_worker(steps: int) -> None:
    sys.path.insert(0, str(HERE))
    import peers

    runs = {}
    for name, cols in (("every column", None), ("C reference's 3 columns", REFERENCE_WORK)):
        top = peers.bench_toml(steps)
        if cols:
            top.setdefault("metrics", {})["columns"] = cols
        try:
            cfg, _ = peers.load_bench(steps, top)
        except ValueError:  # a build before metrics.columns (the baseline): not its row
            continue
        runs[name] = (peers.kernel_runner(cfg, cfg.n_scenarios), cfg.n_scenarios)
        runs[name][0]()
    print(json.dumps(list(runs)), flush=True)
    for line in sys.stdin:
        run, n = runs[json.loads(line)]
        t = time.thread_time()
        run()
        print(json.dumps(n * steps / (time.thread_time() - t) / 1e6), flush=True)


def chunks_worker(config: str) -> None:
    sys.path.insert(0, str(HERE))
    from paper_chunks import chunk_runs

    _, runs = chunk_runs(config)
    print(json.dumps([name for name, _, _ in runs]), flush=True)
    for line in sys.stdin:
        run = runs[json.loads(line)][2]
        t = time.thread_time()
        run()
        print(json.dumps(time.thread_time() - t), flush=True)


class Worker:
    def __init__(self, python: str, args: list[str], isa: str | None) -> None:
        env = dict(os.environ)
        if isa:
            env["MRSWEEP_ISA"] = isa
        self.p = subprocess.Popen(
            [python, __file__, "--worker", *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        self.jobs = json.loads(self._line())

    def _line(self) -> str:
        line = self.p.stdout.readline()
        if not line:
            sys.exit(f"worker {self.p.args[0]} ended (exit code {self.p.wait()})")
        return line

    def run(self, job: object) -> float:
        self.p.stdin.write(json.dumps(job) + "\n")
        self.p.stdin.flush()
        return json.loads(self._line())

    def close(self) -> None:
        self.p.stdin.close()
        self.p.wait()


def rounds_of(ws: list[Worker], job: object, n: int) -> list[list[float]]:
    """n runs of each worker, each round in the next of their orders (two
    builds: A B, B A, …; three: the six orders in turn), so every build runs
    first and last equally often."""
    orders = list(itertools.permutations(range(len(ws))))
    out: list[list[float]] = [[] for _ in ws]
    for k in range(n):
        for i in orders[k % len(orders)]:
            out[i].append(ws[i].run(job))
    return out


def spread(r: list[float]) -> str:
    if len(r) < 4:
        return f"[{min(r):.3f}–{max(r):.3f}]"
    q = statistics.quantiles(r, n=4)
    return f"IQR [{q[0]:.3f}–{q[2]:.3f}]"


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--worker":
        if sys.argv[2] == "kernel":
            kernel_worker(int(sys.argv[3]))
        else:
            chunks_worker(sys.argv[3])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", required=True, help="build A's python")
    ap.add_argument("--b", required=True, help="build B's python")
    ap.add_argument("--c", help="kernel: a third build C, in triples with A and B")
    ap.add_argument("--isa", default="avx2", help="MRSWEEP_ISA for both ('' = the best)")
    ap.add_argument("--pairs", type=int, default=20, help="kernel: pairs per row")
    ap.add_argument("--steps", type=int, default=20000, help="kernel: steps per scenario")
    ap.add_argument("--rounds", type=int, default=5, help="chunks: pairs per chunk")
    ap.add_argument("what", choices=["kernel", "chunks"])
    ap.add_argument("config", nargs="?", default=str(HERE.parent / "examples" / "paper.toml"))
    a = ap.parse_args()
    args = ["kernel", str(a.steps)] if a.what == "kernel" else ["chunks", a.config]
    wa, wb = Worker(a.a, args, a.isa or None), Worker(a.b, args, a.isa or None)
    print(f"A = {a.a}\nB = {a.b}\nMRSWEEP_ISA={a.isa or '(best)'}")
    ws = [wa, wb]
    if a.c and a.what == "kernel":
        ws.append(Worker(a.c, args, a.isa or None))
        print(f"C = {a.c}")
    if a.what == "kernel":
        names = "ABC"[: len(ws)]
        for row in [r for r in wa.jobs if all(r in w.jobs for w in ws)]:
            rates = rounds_of(ws, row, a.pairs)
            med = " ".join(f"{n} {statistics.median(v):.1f}" for n, v in zip(names, rates))
            print(f"{row}: {med} M steps/s; {a.pairs} rounds")
            for (i, d), (j, u) in itertools.combinations(enumerate(names), 2):
                r = [y / x for x, y in zip(rates[i], rates[j])]
                print(f"  {u}/{d} {statistics.median(r):.3f} {spread(r)}")
    else:
        for i in range(len(wa.jobs)):  # warm-up: every chunk once (tables)
            wa.run(i)
            wb.run(i)
        ta, tb = [], []
        for i, name in enumerate(wa.jobs):
            xs, ys = rounds_of(ws, i, a.rounds)
            ta.append(xs)
            tb.append(ys)
            r = [x / y for x, y in zip(xs, ys)]
            print(
                f"{i:3d} {name:28s} A {statistics.median(xs):.3f} s, B {statistics.median(ys):.3f} s; "
                f"A/B {statistics.median(r):.3f} {spread(r)}"
            )
        per = [sum(x[k] for x in ta) / sum(y[k] for y in tb) for k in range(a.rounds)]
        print(f"all chunks: A/B {statistics.median(per):.3f} {spread(per)} over {a.rounds} rounds")
    for w in ws:
        w.close()


if __name__ == "__main__":
    main()
