#!/usr/bin/env python
"""Before/after and reference figures of issue 9, side by side, rounds alternating.

    python benches/ab.py --baseline-python /path/to/baseline/venv/bin/python
                         [--rounds R] [--steps S] [--paper-rounds P]

Each round runs, one after the other in fresh processes:
  kernel-new / kernel-base   _core.run_batch on the bench case (benches/bench.toml,
                             all 2,000 scenarios, S steps), one call, one core
  kernel-new-avx2            the same with MRSWEEP_ISA=avx2 (8-lane AVX2 variant)
  c-ref-1t                   the C reference, one thread (MRSWEEP_PERF_REFERENCE)
  sweep-j1                   mrsweep.sweep(bench case, jobs=1) end to end (new only)
and, for --paper-rounds of the rounds, `mrsweep run examples/paper.toml -j 2`
with the new and the baseline build (the baseline's own copy of paper.toml
when the baseline tree is given by --baseline-repo, else this one).
Medians and per-round ranges are printed with the CPU model and the lane
variant. The baseline is a build of the commit before issue 9 in its own
directory and virtualenv (benches/README.md says how).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

KERNEL = r"""
import json, sys, time
sys.path.insert(0, {benches!r})
import peers
cfg, bc = peers.load_bench({steps})
run = peers.kernel_runner(cfg, cfg.n_scenarios)
run()
t = time.perf_counter(); run(); el = time.perf_counter() - t
print(json.dumps({{"sps": cfg.n_scenarios * {steps} / el}}))
"""

SWEEP = r"""
import json, sys, tempfile, time
sys.path.insert(0, {benches!r})
import peers, mrsweep
top = peers.bench_toml({steps})
cfg, bc = peers.load_bench({steps})
run = peers.kernel_runner(cfg, cfg.n_scenarios)
run()
t = time.perf_counter(); run(); k = time.perf_counter() - t
with tempfile.TemporaryDirectory() as d:
    t = time.perf_counter()
    mrsweep.sweep(top, output=d + "/out", jobs=1, progress=False)
    s = time.perf_counter() - t
n = cfg.n_scenarios * {steps}
print(json.dumps({{"sps": n / s, "kernel_sps": n / k}}))
"""


def py_json(python: str, code: str, env: dict[str, str] | None = None) -> dict:
    r = subprocess.run(
        [python, "-c", code],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, **(env or {})},
        cwd=str(REPO),
    )
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return json.loads(r.stdout.strip().splitlines()[-1])


def paper_seconds(python: str, toml: Path) -> float:
    exe = Path(python).with_name("mrsweep")
    with tempfile.TemporaryDirectory() as d:
        cmd = [str(exe), "run", str(toml), "-j", "2", "--no-progress", "-o", d + "/out"]
        t = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True, check=False)
        el = time.perf_counter() - t
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {r.stderr[-1500:]}")
    return el


def c_reference(steps: int) -> tuple[Path | None, str]:
    sys.path.insert(0, str(HERE))
    import peers

    tmp = Path(tempfile.mkdtemp())
    exe, msg = peers.build_c_reference(tmp)
    return exe, msg


def c_sps(exe: Path, n: int, steps: int) -> float:
    # limit.c runs its own step count (50,000); steps/s is per RK4 step.
    r = subprocess.run([str(exe), str(n), "0", "1"], capture_output=True, text=True, check=True)
    fields = dict(kv.split("=", 1) for kv in r.stdout.split() if "=" in kv)
    return float(fields["steps_per_s"])


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline-python", required=True)
    ap.add_argument("--baseline-repo", type=Path, default=None)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--paper-rounds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=20_000)
    a = ap.parse_args()
    new_py = sys.executable
    benches = str(HERE)
    k = KERNEL.format(benches=benches, steps=a.steps)
    sw = SWEEP.format(benches=benches, steps=a.steps)
    exe, msg = c_reference(a.steps)
    if exe is None:
        print(msg)
    base_paper = (a.baseline_repo or REPO) / "examples" / "paper.toml"
    rows: dict[str, list[float]] = {}

    def add(name: str, v: float) -> None:
        rows.setdefault(name, []).append(v)

    for r in range(a.rounds):
        add("kernel-new", py_json(new_py, k)["sps"])
        add("kernel-base", py_json(a.baseline_python, k)["sps"])
        add("kernel-new-avx2", py_json(new_py, k, {"MRSWEEP_ISA": "avx2"})["sps"])
        if exe is not None:
            add("c-ref-1t", c_sps(exe, 2000, a.steps))
        s = py_json(new_py, sw)
        add("sweep-j1", s["sps"])
        add("sweep-j1-kernel", s["kernel_sps"])
        if r < a.paper_rounds:
            add("paper-j2-new-s", paper_seconds(new_py, base_paper))
            add("paper-j2-base-s", paper_seconds(a.baseline_python, base_paper))
        print(
            f"round {r + 1}: " + ", ".join(f"{n} {v[-1]:.4g}" for n, v in rows.items()), flush=True
        )

    med = {n: statistics.median(v) for n, v in rows.items()}
    print()
    print(
        f"CPU {cpu_model()}; {os.cpu_count()} CPUs; load {os.getloadavg()}; bench case 2,000 x {a.steps} steps"
    )
    print("| figure | median | per-round range |")
    print("|---|---:|---|")
    for n, v in rows.items():
        unit = "s" if n.endswith("-s") else "M steps/s"
        scale = 1.0 if unit == "s" else 1e-6
        print(f"| {n} | {med[n] * scale:.3g} {unit} | {min(v) * scale:.3g}–{max(v) * scale:.3g} |")

    def ratio(num: str, den: str, invert: bool = False) -> str:
        if num not in rows or den not in rows:
            return "n/a"
        pairs = list(zip(rows[num], rows[den], strict=False))
        rs = [(d / n_) if invert else (n_ / d) for n_, d in pairs]
        return f"{statistics.median(rs):.2f} [{min(rs):.2f}–{max(rs):.2f}]"

    print()
    print("| target | ratio (median of per-round ratios [range]) |")
    print("|---|---|")
    print(f"| bench-case kernel new / before (≥ 0.95) | {ratio('kernel-new', 'kernel-base')} |")
    print(
        f"| AVX2-forced kernel / C reference 1 thread (≥ 1.0) | {ratio('kernel-new-avx2', 'c-ref-1t')} |"
    )
    print(f"| sweep(jobs=1) / its kernel (≥ 0.95) | {ratio('sweep-j1', 'sweep-j1-kernel')} |")
    print(
        f"| paper.toml -j 2: before / new time (≥ 8) | {ratio('paper-j2-new-s', 'paper-j2-base-s', invert=True)} |"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
