"""The bench case's instruction mix per RK4 step, counted, not timed.

On a shared machine a time moves by ±30 % from one run to the next; the
instructions a step executes do not. This runs the bench case's kernel
(`_core.run_batch`, one core) of one or more builds, and the C reference
(`$MRSWEEP_PERF_REFERENCE`'s limit.c), under valgrind's callgrind with
per-instruction counts, and prints per lane-step: every instruction, the
vector arithmetic (add, sub, mul, FMA, compare, blend, bitwise, min/max:
the floating-point pipes' work), the vector moves, loads and broadcasts, and
the scalar rest (loop control, flags, bounds checks, addressing).

    python benches/opcount.py --python PY [--python PY2 ...] [--columns ref3|all]
    python benches/opcount.py --python PY --config examples/paper.toml --chunk I

The second form counts chunk I of a config's run (the chunks `mrsweep run
-j 2` makes; `paper_chunks.py` lists them) instead of the bench case.

It counts only what runs inside the lane kernel's function (`run_<variant>`,
with what it calls) and the C reference's `run_block`, so start-up and Python
do not enter. valgrind emulates AVX2 but not AVX-512, so the kernel runs its
`avx2` variant (8 lanes), like the C reference (8 lanes, AVX2). The counts
are exact and repeat to the instruction; they are not cycles (a 256-bit
operation is two µops on Zen 1, one on a Xeon), so read them with a timed
pairing (`pair_ab.py`) when the machine is quiet.
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from ab import C_REF_STEPS, REFERENCE_COLUMNS  # (the C reference's work)
from peers import C_AVX2_FLAGS, build_c_reference

KERNEL = r"""
import sys
sys.path.insert(0, {benches!r})
import peers
top = peers.bench_toml({steps})
if {columns!r} is not None:
    top.setdefault("metrics", {{}})["columns"] = {columns!r}
cfg, _ = peers.load_bench({steps}, top)
peers.kernel_runner(cfg, {n})()
"""

CHUNK = r"""
import sys
sys.path.insert(0, {benches!r})
import paper_chunks
_, runs = paper_chunks.chunk_runs({config!r}, 2)
name, scenarios, run = runs[{chunk}]
out = run()
print("STEPS", name, scenarios, int(out["steps"]))
"""

VECTOR_ARITHMETIC = re.compile(
    r"^v(add|sub|mul|div|sqrt|fmadd|fmsub|fnmadd|fnmsub|blendv|pblendvb|cmp|and|or|xor|"
    r"pand|por|pxor|pcmp|max|min|round|test)"
)
VECTOR_MOVE = re.compile(r"^v(mov|broadcast|perm|shuf|insert|extract|unpck|gather)")


def callgrind(cmd: list[str], collect: str, env: dict[str, str]) -> tuple[str, str]:
    """(callgrind's profile of `cmd`, counting inside `collect` only; its stdout)."""
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "callgrind.out"
        r = subprocess.run(
            [
                "valgrind",
                "--tool=callgrind",
                "--dump-instr=yes",
                f"--toggle-collect={collect}",
                f"--callgrind-out-file={out}",
                *cmd,
            ],
            capture_output=True,
            text=True,
            env={**os.environ, **env},
            check=False,
        )
        if r.returncode != 0:
            raise SystemExit(f"valgrind {' '.join(cmd)}: {r.stderr[-1500:]}")
        return out.read_text(), r.stdout


def counts_by_address(profile: str, obj: str) -> collections.Counter[int]:
    """Instructions executed at each address of the object `obj` (callgrind's
    per-instruction lines, their call lines' inclusive costs left out)."""
    counts: collections.Counter[int] = collections.Counter()
    names: dict[str, str] = {}
    ob = ""
    addr = 0
    after_call = False
    for line in profile.splitlines():
        if line.startswith(("ob=", "cob=")):
            # (An object's name is given once, at its first mention, in
            # either kind of line; later mentions give its number alone.)
            m = re.match(r"c?ob=\((\d+)\)(?: (.*))?", line)
            if m:
                if m.group(2):
                    names[m.group(1)] = m.group(2)
                if line.startswith("ob="):
                    ob = names.get(m.group(1), "")
            continue
        if line.startswith("calls="):
            after_call = True
            continue
        if not line or line[0] not in "0123456789+-*":
            continue
        tok = line.split()
        a = tok[0]
        if a.startswith("0x"):
            addr = int(a, 16)
        elif a[0] == "+":
            addr += int(a[1:])
        elif a[0] == "-":
            addr -= int(a[1:])
        if after_call:
            after_call = False
            continue
        if os.path.realpath(ob) == os.path.realpath(obj) and len(tok) >= 3:
            counts[addr] += int(tok[2])
    return counts


def mnemonics(obj: str) -> dict[int, str]:
    dis = subprocess.run(
        ["objdump", "-d", "--no-show-raw-insn", obj], capture_output=True, text=True, check=True
    ).stdout
    out = {}
    for line in dis.splitlines():
        m = re.match(r"\s+([0-9a-f]+):\s+(\S+)", line)
        if m:
            out[int(m.group(1), 16)] = m.group(2)
    return out


def mix(counts: collections.Counter[int], names: dict[int, str], lane_steps: int) -> dict[str, float]:
    kinds = collections.Counter()
    for a, c in counts.items():
        op = names.get(a, "?")
        if VECTOR_ARITHMETIC.match(op):
            kinds["vector arithmetic"] += c
        elif VECTOR_MOVE.match(op):
            kinds["vector moves"] += c
        else:
            kinds["scalar and control"] += c
    row = {k: v / lane_steps for k, v in kinds.items()}
    row["all"] = sum(counts.values()) / lane_steps
    return row


def kernel_counts(python: str, code: str) -> tuple[collections.Counter[int], dict[int, str], str]:
    """`code` run by `python` under callgrind, the avx2 lane kernel counted:
    (instructions per address of mrsweep._core, their mnemonics, stdout)."""
    so = subprocess.run(
        [python, "-c", "import mrsweep._core as c; print(c.__file__)"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    prof, out = callgrind([python, "-c", code], "*lanes*run_avx2*", {"MRSWEEP_ISA": "avx2"})
    return counts_by_address(prof, so), mnemonics(so), out


def kernel_row(python: str, columns: list[str] | None, steps: int, n: int) -> dict[str, float]:
    code = KERNEL.format(benches=str(HERE), steps=steps, columns=columns, n=n)
    counts, names, _ = kernel_counts(python, code)
    return mix(counts, names, n * steps)


def chunk_row(python: str, config: str, chunk: int) -> tuple[str, dict[str, float]]:
    """Chunk `chunk` of `config`'s run: its name and instructions per lane-step."""
    code = CHUNK.format(benches=str(HERE), config=config, chunk=chunk)
    counts, names, out = kernel_counts(python, code)
    name, scenarios, steps = out.split("STEPS", 1)[1].split()
    return f"{name}, {scenarios} scenarios", mix(counts, names, int(steps))


def c_row(n: int) -> dict[str, float] | None:
    """The C reference built as its `run` script builds it, without AVX-512
    (valgrind does not run AVX-512: on an AVX2-only CPU the same build;
    None: not found)."""
    with tempfile.TemporaryDirectory() as d:
        exe, msg = build_c_reference(Path(d), C_AVX2_FLAGS, "limit-avx2")
        if exe is None:
            print(msg, file=sys.stderr)
            return None
        prof, _ = callgrind([str(exe), str(n), "0", "1"], "run_block", {})
        return mix(counts_by_address(prof, str(exe)), mnemonics(str(exe)), n * C_REF_STEPS)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--python", action="append", required=True, help="a build's python (repeat)")
    ap.add_argument(
        "--columns",
        choices=["ref3", "all"],
        default="ref3",
        help="ref3: the C reference's 3 metrics (its work exactly); all: every column",
    )
    ap.add_argument("--steps", type=int, default=20_000, help="steps per scenario")
    ap.add_argument("--scenarios", type=int, default=16, help="two 8-lane blocks")
    ap.add_argument("--config", help="count a chunk of this config's run instead")
    ap.add_argument("--chunk", type=int, default=0, help="with --config: which chunk")
    a = ap.parse_args()
    if shutil.which("valgrind") is None:
        print("valgrind is not installed (apt install valgrind)", file=sys.stderr)
        return 2
    columns = REFERENCE_COLUMNS if a.columns == "ref3" else None
    rows = {}
    what = f"the bench case, columns = {a.columns}"
    for i, py in enumerate(a.python):
        if a.config:
            label, row = chunk_row(py, a.config, a.chunk)
            what = f"{a.config} chunk {a.chunk} ({label})"
        else:
            row = kernel_row(py, columns, a.steps, a.scenarios)
        rows[f"kernel {i + 1} ({py})"] = row
    if not a.config and (c := c_row(a.scenarios)) is not None:
        rows["C reference (limit.c)"] = c
    kinds = ["all", "vector arithmetic", "vector moves", "scalar and control"]
    print(f"instructions per lane-step (x 8 = per 8-lane step); {what}, isa avx2")
    print("| build | " + " | ".join(kinds) + " |")
    print("|---|" + "---|" * len(kinds))
    for name, r in rows.items():
        print(f"| {name} | " + " | ".join(f"{r.get(k, 0.0):.2f}" for k in kinds) + " |")
    first = next(iter(rows.values()))
    for name, r in list(rows.items())[1:]:
        print(
            f"{name} / kernel 1: "
            + ", ".join(f"{k} {r.get(k, 0.0) / max(first.get(k, 0.0), 1e-12):.3f}" for k in kinds)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
