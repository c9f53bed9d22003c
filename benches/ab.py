#!/usr/bin/env python
"""Before/after and reference figures of issue 9, side by side, rounds alternating.

    python benches/ab.py --baseline-python /path/to/baseline/venv/bin/python
                         [--rounds R] [--steps S] [--paper-rounds P] [--paper-only]
                         [--columns-only]

Each round runs, one after the other in fresh processes:
  kernel-new / kernel-base   _core.run_batch on the bench case (benches/bench.toml,
                             all 2,000 scenarios, S steps), one call, one core
  kernel-new-avx2            the same with MRSWEEP_ISA=avx2 (8-lane AVX2 variant)
  kernel-new[-avx2]-std-off  both with metrics.standards = "off" (no ISO 2631-1 /
                             ISO 10816 filters: nearer the C reference's work)
  kernel-new[-avx2]-ref3     both with metrics.columns = z2_peak, z2_rms,
                             z2_abs_integral: exactly the C reference's work
  kernel-new-base14          metrics.columns = the baseline's 14 metrics (04a7ed2's
                             METRIC_NAMES), standards off: the baseline's work
  c-ref-1t                   the C reference, one thread (MRSWEEP_PERF_REFERENCE)
  c-ref-avx2-1t              the same source built without AVX-512 (-mno-avx512f:
                             AVX2's 16 ymm registers, as the avx2 variant has;
                             on an AVX2-only CPU the same code as c-ref-1t)
  sweep-j1                   mrsweep.sweep(bench case, jobs=1) end to end (new only)
  sweep-j1-fixed[-cpu]-ms    its fixed costs alone: sweep minus kernel at 10 steps a
                             scenario (median of 5; wall clock, and CPU time)
and, for --paper-rounds of the rounds, `mrsweep run examples/paper.toml -j 2`
with the new and the baseline build (the baseline's own copy of paper.toml
when the baseline tree is given by --baseline-repo, else this one), wall
clock and CPU time (user + system); --paper-only runs only these, P rounds.
  paper-j2-new-base14        the new build on a copy of that paper.toml with
                             [metrics] columns = the baseline's 14, standards
                             off: the baseline's work (by default every one of
                             the 25 metrics, the standards' filters among them)
Medians and per-round ranges are printed with the CPU model and the lane
variant. The baseline is a build of the commit before issue 9 in its own
directory and virtualenv (benches/README.md says how).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

# Each timing is the best of 3 calls after a warm-up, by the wall clock and by
# the calling thread's CPU time (on a shared machine the CPU time is the
# steadier of the two: it does not count the time another process held the core).
KERNEL = r"""
import json, sys, time
sys.path.insert(0, {benches!r})
import peers
top = peers.bench_toml({steps})
if {standards!r} is not None:
    top.setdefault("metrics", {{}})["standards"] = {standards!r}
if {columns!r} is not None:
    top.setdefault("metrics", {{}})["columns"] = {columns!r}
cfg, bc = peers.load_bench({steps}, top)
run = peers.kernel_runner(cfg, cfg.n_scenarios)
run()
wall, cpu = [], []
for _ in range(3):
    t = time.perf_counter(); c = time.thread_time(); run()
    wall.append(time.perf_counter() - t); cpu.append(time.thread_time() - c)
n = cfg.n_scenarios * {steps}
print(json.dumps({{"sps": n / min(wall), "cpu_sps": n / min(cpu)}}))
"""

SWEEP = r"""
import json, statistics, sys, tempfile, time
sys.path.insert(0, {benches!r})
import peers, mrsweep
top = peers.bench_toml({steps})
cfg, bc = peers.load_bench({steps})
run = peers.kernel_runner(cfg, cfg.n_scenarios)
run()
with tempfile.TemporaryDirectory() as d:  # warm-up: imports, first Parquet write
    mrsweep.sweep(top, output=d + "/out", jobs=1, progress=False)
kw, kc, sw, sc = [], [], [], []
for _ in range(2):
    t = time.perf_counter(); c = time.process_time(); run()
    kw.append(time.perf_counter() - t); kc.append(time.process_time() - c)
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter(); c = time.process_time()
        mrsweep.sweep(top, output=d + "/out", jobs=1, progress=False)
        sw.append(time.perf_counter() - t); sc.append(time.process_time() - c)
n = cfg.n_scenarios * {steps}
# The sweep's fixed costs beyond its kernel (config, parts, manifest), alone:
# the same sweep and kernel cut to 10 steps a scenario, best of 5 each (ms).
top10 = peers.bench_toml(10)
cfg10, _ = peers.load_bench(10)
run10 = peers.kernel_runner(cfg10, cfg10.n_scenarios)
fw, fc = [], []
for _ in range(5):
    t = time.perf_counter(); c = time.process_time(); run10()
    k = (time.perf_counter() - t, time.process_time() - c)
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter(); c = time.process_time()
        mrsweep.sweep(top10, output=d + "/out", jobs=1, progress=False)
        fw.append(time.perf_counter() - t - k[0]); fc.append(time.process_time() - c - k[1])
print(json.dumps({{"sps": n / min(sw), "kernel_sps": n / min(kw),
                  "cpu_sps": n / min(sc), "kernel_cpu_sps": n / min(kc),
                  "fixed_ms": 1e3 * statistics.median(fw),
                  "fixed_cpu_ms": 1e3 * statistics.median(fc)}}))
"""


def py_json(python: str, code: str, env: dict[str, str] | None = None) -> dict:
    r = subprocess.run(
        [python, "-c", code],
        capture_output=True,
        text=True,
        check=False,
        # numpy's BLAS threads would spin beside the one-core kernel.
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1", **(env or {})},
        cwd=str(REPO),
    )
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return json.loads(r.stdout.strip().splitlines()[-1])


def paper_seconds(python: str, toml: Path) -> tuple[float, float]:
    """(wall, CPU) seconds of one `mrsweep run TOML -j 2` (CPU: user + system
    of the child, which the machine's other load moves far less)."""
    exe = Path(python).with_name("mrsweep")
    with tempfile.TemporaryDirectory() as d:
        cmd = [str(exe), "run", str(toml), "-j", "2", "--no-progress", "-o", d + "/out"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True, check=False)
        el = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {r.stderr[-1500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return el, cpu


def paper_base14(toml: Path, directory: Path) -> Path:
    """A copy of `toml` in `directory` that computes the baseline's 14 metric
    columns with the standards off (the baseline's work, like the
    kernel-new-base14 row). Refused if `toml` has a [metrics] table of its own."""
    import tomllib

    sys.path.insert(0, str(HERE))
    import peers

    text = toml.read_text()
    if "metrics" in tomllib.loads(text):
        raise SystemExit(f"{toml} has a [metrics] table: no like-for-like copy of it")
    cols = ", ".join(f'"{c}"' for c in peers.METRICS)
    # A top-level table after the [[case]] array is valid TOML; the paper
    # names no file, so the copy's directory changes nothing it reads.
    out = directory / "paper-base14.toml"
    out.write_text(f'{text}\n[metrics]\nstandards = "off"\ncolumns = [{cols}]\n')
    return out


def c_reference(flags: list[str] | None = None, name: str = "limit") -> tuple[Path | None, str]:
    """The C reference built as its `run` script does, or with `flags`."""
    sys.path.insert(0, str(HERE))
    import peers

    tmp = Path(tempfile.mkdtemp())
    return peers.build_c_reference(tmp, flags, name)


def c_sps(exe: Path, n: int, steps: int) -> tuple[float, float]:
    """limit.c's own steps/s (wall clock; it runs its own 50,000 steps per
    scenario) and the same by the child's CPU time (user + system)."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run([str(exe), str(n), "0", "1"], capture_output=True, text=True, check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    fields = dict(kv.split("=", 1) for kv in r.stdout.split() if "=" in kv)
    return float(fields["steps_per_s"]), n * C_REF_STEPS / cpu


#: The C reference's metrics (limit.c): its work exactly.
REFERENCE_COLUMNS = ["z2_peak", "z2_rms", "z2_abs_integral"]
#: RK4 steps per scenario of the C reference (limit.c).
C_REF_STEPS = 50_000


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


def lane_variant() -> str:
    """The variant rust/lanes.rs picks on this CPU when none is forced."""
    sys.path.insert(0, str(HERE))
    import peers

    flags = peers.cpu_flags()
    if {"avx512f", "fma"} <= flags:
        return "avx512"
    if {"avx2", "fma"} <= flags:
        return "avx2"
    return "portable"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline-python", required=True)
    ap.add_argument("--baseline-repo", type=Path, default=None)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--paper-rounds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=50_000)  # the bench case: 5 s at 1e-4
    ap.add_argument(
        "--paper-only", action="store_true", help="only the paper.toml rows, --paper-rounds rounds"
    )
    ap.add_argument(
        "--no-standards-off-rows",
        dest="standards_off_rows",
        action="store_false",
        help="skip the rows with metrics.standards = off",
    )
    ap.add_argument(
        "--columns-only",
        action="store_true",
        help="only the like-for-like rows: the kernel with metrics.columns = the C "
        "reference's 3 (default and AVX2) against it, and = the baseline's 14, standards "
        "off, against the baseline (with the standards-off rows and both references)",
    )
    a = ap.parse_args()
    if a.paper_only:
        a.rounds = a.paper_rounds
    new_py = sys.executable
    benches = str(HERE)
    k = KERNEL.format(benches=benches, steps=a.steps, standards=None, columns=None)
    # The same kernel without the standards' filtered metrics (ISO 2631-1,
    # ISO 10816): nearer the C reference's work (z2 peak/RMS/integral only),
    # though still every other metric of the README's table.
    k_off = KERNEL.format(benches=benches, steps=a.steps, standards="off", columns=None)
    # metrics.columns: exactly the C reference's work, and the baseline's.
    k_ref3 = KERNEL.format(
        benches=benches, steps=a.steps, standards=None, columns=REFERENCE_COLUMNS
    )
    # The baseline's metric columns (commit 04a7ed2's METRIC_NAMES): peers.METRICS.
    sys.path.insert(0, benches)
    import peers

    k_b14 = KERNEL.format(benches=benches, steps=a.steps, standards="off", columns=peers.METRICS)
    sw = SWEEP.format(benches=benches, steps=a.steps)
    exe, msg = (None, "") if a.paper_only else c_reference()
    exe_avx2, msg_avx2 = (
        (None, "") if a.paper_only else c_reference(peers.C_AVX2_FLAGS, "limit-avx2")
    )
    for m in (msg, msg_avx2):
        if m:
            print(m)
    base_paper = (a.baseline_repo or REPO) / "examples" / "paper.toml"
    new_paper14 = paper_base14(base_paper, Path(tempfile.mkdtemp()))
    # (The like-for-like run after the baseline's: new, base, new again.)
    paper_runs = (
        ("new", new_py, base_paper),
        ("base", a.baseline_python, base_paper),
        ("new-base14", new_py, new_paper14),
    )
    rows: dict[str, list[float]] = {}

    def add(name: str, v: float) -> None:
        rows.setdefault(name, []).append(v)

    def add_kernel(name: str, out: dict) -> None:
        add(name, out["sps"])
        add(name + "-cpu", out["cpu_sps"])

    for r in range(a.rounds):
        if a.paper_only:
            for name, py, toml in paper_runs:
                wall, cpu = paper_seconds(py, toml)
                add(f"paper-j2-{name}-s", wall)
                add(f"paper-j2-{name}-cpu-s", cpu)
            print(f"round {r + 1}: " + ", ".join(f"{n} {v[-1]:.4g}" for n, v in rows.items()))
            continue
        if not a.columns_only:
            add_kernel("kernel-new", py_json(new_py, k))
        add_kernel("kernel-base", py_json(a.baseline_python, k))
        if not a.columns_only:
            add_kernel("kernel-new-avx2", py_json(new_py, k, {"MRSWEEP_ISA": "avx2"}))
        if a.standards_off_rows:
            add_kernel("kernel-new-std-off", py_json(new_py, k_off))
            add_kernel("kernel-new-avx2-std-off", py_json(new_py, k_off, {"MRSWEEP_ISA": "avx2"}))
        add_kernel("kernel-new-ref3", py_json(new_py, k_ref3))
        add_kernel("kernel-new-avx2-ref3", py_json(new_py, k_ref3, {"MRSWEEP_ISA": "avx2"}))
        add_kernel("kernel-new-base14", py_json(new_py, k_b14))
        if exe is not None:
            wall, cpu = c_sps(exe, 2000, a.steps)
            add("c-ref-1t", wall)
            add("c-ref-1t-cpu", cpu)
        if exe_avx2 is not None:
            wall, cpu = c_sps(exe_avx2, 2000, a.steps)
            add("c-ref-avx2-1t", wall)
            add("c-ref-avx2-1t-cpu", cpu)
        if a.columns_only:
            print(
                f"round {r + 1}: " + ", ".join(f"{n} {v[-1]:.4g}" for n, v in rows.items()),
                flush=True,
            )
            continue
        s = py_json(new_py, sw)
        add("sweep-j1", s["sps"])
        add("sweep-j1-kernel", s["kernel_sps"])
        add("sweep-j1-cpu", s["cpu_sps"])
        add("sweep-j1-kernel-cpu", s["kernel_cpu_sps"])
        add("sweep-j1-fixed-ms", s["fixed_ms"])
        add("sweep-j1-fixed-cpu-ms", s["fixed_cpu_ms"])
        if r < a.paper_rounds:
            for name, py, toml in paper_runs:
                wall, cpu = paper_seconds(py, toml)
                add(f"paper-j2-{name}-s", wall)
                add(f"paper-j2-{name}-cpu-s", cpu)
        print(
            f"round {r + 1}: " + ", ".join(f"{n} {v[-1]:.4g}" for n, v in rows.items()), flush=True
        )

    med = {n: statistics.median(v) for n, v in rows.items()}
    print()
    print(
        f"CPU {cpu_model()}; {os.cpu_count()} CPUs; load {os.getloadavg()}; bench case 2,000 x {a.steps} steps"
    )
    print(
        f"lane variant: {lane_variant()} (kernel-new, sweep, paper); avx2 forced (kernel-new-avx2); "
        "'-cpu' rows: by CPU time"
    )
    print("| figure | median | per-round range |")
    print("|---|---:|---|")
    for n, v in rows.items():
        unit = "s" if n.endswith("-s") else "ms" if n.endswith("-ms") else "M steps/s"
        scale = 1e-6 if unit == "M steps/s" else 1.0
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
    for clock, sfx in (("wall clock", ""), ("CPU time", "-cpu")):
        print(
            f"| bench-case kernel new / before (≥ 0.95), {clock} "
            f"| {ratio('kernel-new' + sfx, 'kernel-base' + sfx)} |"
        )
        print(
            f"| AVX2-forced kernel / C reference 1 thread (≥ 1.0), {clock} "
            f"| {ratio('kernel-new-avx2' + sfx, 'c-ref-1t' + sfx)} |"
        )
        print(
            f"| AVX2-forced kernel, standards off / C reference 1 thread, {clock} "
            f"| {ratio('kernel-new-avx2-std-off' + sfx, 'c-ref-1t' + sfx)} |"
        )
        print(
            f"| kernel, standards off / before, {clock} "
            f"| {ratio('kernel-new-std-off' + sfx, 'kernel-base' + sfx)} |"
        )
        print(
            f"| kernel, columns = the C reference's 3 / C reference 1 thread, {clock} "
            f"| {ratio('kernel-new-ref3' + sfx, 'c-ref-1t' + sfx)} |"
        )
        print(
            f"| AVX2-forced kernel, columns = the C reference's 3 / C reference 1 thread, {clock} "
            f"| {ratio('kernel-new-avx2-ref3' + sfx, 'c-ref-1t' + sfx)} |"
        )
        print(
            f"| AVX2-forced kernel / C reference built without AVX-512, {clock} "
            f"| {ratio('kernel-new-avx2' + sfx, 'c-ref-avx2-1t' + sfx)} |"
        )
        print(
            f"| AVX2-forced kernel, columns = the C reference's 3 / C reference built "
            f"without AVX-512, {clock} "
            f"| {ratio('kernel-new-avx2-ref3' + sfx, 'c-ref-avx2-1t' + sfx)} |"
        )
        print(
            f"| C reference: -march=native / without AVX-512, {clock} "
            f"| {ratio('c-ref-1t' + sfx, 'c-ref-avx2-1t' + sfx)} |"
        )
        print(
            f"| kernel, columns = the baseline's 14, standards off / before, {clock} "
            f"| {ratio('kernel-new-base14' + sfx, 'kernel-base' + sfx)} |"
        )
        print(
            f"| kernel, columns = the C reference's 3 / standards off (every other metric), "
            f"{clock} | {ratio('kernel-new-ref3' + sfx, 'kernel-new-std-off' + sfx)} |"
        )
        print(
            f"| AVX2-forced kernel, columns = the C reference's 3 / standards off, {clock} "
            f"| {ratio('kernel-new-avx2-ref3' + sfx, 'kernel-new-avx2-std-off' + sfx)} |"
        )
        print(
            f"| sweep(jobs=1) / its kernel (≥ 0.95), {clock} "
            f"| {ratio('sweep-j1' + sfx, 'sweep-j1-kernel' + sfx)} |"
        )
    print(
        f"| paper.toml -j 2: before / new time (≥ 8) | {ratio('paper-j2-new-s', 'paper-j2-base-s', invert=True)} |"
    )
    print(
        "| paper.toml -j 2: before / new CPU time "
        f"| {ratio('paper-j2-new-cpu-s', 'paper-j2-base-cpu-s', invert=True)} |"
    )
    print(
        "| paper.toml -j 2, new with the baseline's 14 columns (like-for-like): before / new time "
        f"| {ratio('paper-j2-new-base14-s', 'paper-j2-base-s', invert=True)} |"
    )
    print(
        "| the same, CPU time "
        f"| {ratio('paper-j2-new-base14-cpu-s', 'paper-j2-base-cpu-s', invert=True)} |"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
