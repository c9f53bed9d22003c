"""Where a sweep's compute goes, chunk by chunk: every chunk of a config's run
through the core one after another in this thread, by thread CPU time (the
machine's other load moves it little), with each chunk's rate.

    python benches/paper_chunks.py examples/paper.toml [--jobs 2] [--chunk-size K]

The chunks are those `mrsweep run -j JOBS` makes (default chunk size for
JOBS workers). The first chunk of each replicate set builds its base-motion
tables (shared by every later chunk of the process), so its rate is lower.
"""

from __future__ import annotations

import argparse
import time
import warnings

from mrsweep.config import load_config
from mrsweep.grid import ChunkPlan
from mrsweep.runner import _batch, default_chunk_size


def chunk_runs(config: str, jobs: int = 2, chunk_size: int | None = None):
    """The chunks `mrsweep run -j JOBS` makes of a config: the chunk size and,
    per chunk, (case name, scenarios, run), where run() computes the chunk
    through the core and returns its output."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = load_config(config)
    size = chunk_size or default_chunk_size(cfg, jobs)

    def runner(start: int, stop: int):
        ch = cfg.chunk(start, stop)
        c = ch.case
        return c.name, stop - start, lambda: _batch(
            c.options, c.params, ch.columns, ch.seed, c.arrays or None
        )

    return size, [runner(a, b) for a, b in ChunkPlan.of(cfg.cases, size)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--chunk-size", type=int)
    a = ap.parse_args()
    size, runs = chunk_runs(a.config, a.jobs, a.chunk_size)
    print(f"chunk size {size}, {len(runs)} chunks")
    total, steps = 0.0, 0
    for i, (name, scenarios, run) in enumerate(runs):
        t = time.thread_time()
        out = run()
        took = time.thread_time() - t
        total += took
        steps += int(out["steps"])
        rate = out["steps"] / took / 1e6 if took > 0 else float("nan")
        print(f"{i:4d} {name:28s} {scenarios:6d} scenarios {took:7.3f} s {rate:7.1f} M steps/s")
    print(f"total {total:.2f} s, {steps / total / 1e6:.1f} M steps/s")


if __name__ == "__main__":
    main()
