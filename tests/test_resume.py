"""``mrsweep run --resume`` (the README's Output): a sweep killed with SIGKILL — twice —
resumes to the table of an uninterrupted run; stray temporary files go, broken
parts are recomputed, a different config is refused."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from mrsweep import read_results, sweep

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

#: 40 grid points x 100 replications = 4000 scenarios of 30,000 RK4 steps each:
#: a few seconds on one core, in 160 chunks of 25.
CONFIG = """
[run]
name = "resume"
seed = 5
t_end = 3.0
dt = 1e-4
replications = {reps}
chunk_size = 25
record = {{ scenarios = [3, 79], every = 50 }}

[plant]
m1 = 50.0
m2 = {m2}
c1 = 2e6
c2 = 2e5
beta1 = 2e3

[damper]
beta_min = 200.0
beta_max = 2e4

[controller]
law = "pid"
bias = 1000.0
kp = {{ geomspace = [1e4, 1e6, 8] }}
kd = {{ geomspace = [1e2, 1e4, 5] }}

[disturbance]
kind = "uniform-random"
amplitude = 0.01
sample_hz = 10.0
"""
N_CHUNKS = 160


def write_config(path: Path, m2: float = 500.0, reps: int = 100) -> Path:
    path.write_text(CONFIG.format(m2=m2, reps=reps))
    return path


def mrsweep_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "mrsweep.cli", *map(str, args)]


def parts(out: Path) -> list[Path]:
    d = out / "scenarios"
    return sorted(d.glob("part-*.parquet")) if d.is_dir() else []


def start_and_kill(cmd: list[str], out: Path, at_least: int, timeout: float = 60.0) -> int:
    """Start ``cmd``, SIGKILL it once ``out`` holds ``at_least`` parts; the part count."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + timeout
    try:
        while len(parts(out)) < at_least:
            if proc.poll() is not None:
                raise AssertionError(
                    f"the run ended (rc {proc.returncode}) before it could be killed: "
                    f"{proc.stderr.read().decode()}"
                )
            if time.monotonic() > deadline:
                raise AssertionError("no progress")
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    return len(parts(out))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run (in-process, two threads, the default chunk size)."""
    tmp = tmp_path_factory.mktemp("reference")
    out = sweep(write_config(tmp / "c.toml"), output=tmp / "ref", jobs=2, progress=False)
    return out


def test_resume_after_sigkill_twice(tmp_path, reference):
    cfg = write_config(tmp_path / "resume.toml")
    out = tmp_path / "out"
    run = mrsweep_cmd("run", cfg, "-o", out, "-j", "1", "--no-progress")

    first = start_and_kill(run, out, at_least=8)
    assert 8 <= first < N_CHUNKS
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "running"  # SIGKILL leaves no chance to say otherwise
    (out / "scenarios" / ".part-00077.parquet.tmp").write_bytes(b"half a file")  # a crash mid-write

    second = start_and_kill([*run, "--resume"], out, at_least=first + 8)
    assert first + 8 <= second < N_CHUNKS

    done = subprocess.run(
        [*run, "--resume"], check=False, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert "4000 scenarios (complete)" in done.stdout

    assert len(parts(out)) == N_CHUNKS
    assert not list(out.rglob("*.tmp"))
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "complete" and m["chunks"] == {"total": N_CHUNKS, "done": N_CHUNKS}
    assert m["sessions"] == 3
    pd.testing.assert_frame_equal(read_results(out), read_results(reference), check_exact=True)
    pd.testing.assert_frame_equal(
        pd.read_parquet(out / "traces"), pd.read_parquet(reference / "traces"), check_exact=True
    )


def test_resume_removes_strays_and_recomputes_broken_parts(tmp_path, reference):
    cfg = write_config(tmp_path / "resume.toml")
    out = tmp_path / "out"
    shutil.copytree(reference, out)  # a finished run of the same config
    names = [p.name for p in parts(out)]
    assert len(names) == N_CHUNKS
    scen = out / "scenarios"
    (scen / names[2]).unlink()  # missing
    (scen / names[5]).write_bytes((scen / names[5]).read_bytes()[:1000])  # truncated
    (scen / names[7]).write_bytes(b"not parquet")  # garbage
    (scen / ".part-00002.parquet.tmp").write_bytes(b"stray")
    (scen / names[9]).write_bytes((scen / names[0]).read_bytes())  # right size, wrong scenarios
    (scen / "part-00999.parquet").write_bytes((scen / names[0]).read_bytes())  # not in the plan
    (out / "traces" / ".scenario-0000003.parquet.tmp").write_bytes(b"stray")
    broken = (names[2], names[5], names[7], names[9])
    kept = {n: (scen / n).stat().st_mtime_ns for n in names if n not in broken}

    done = subprocess.run(
        mrsweep_cmd("run", cfg, "-o", out, "--resume", "--no-progress"),
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in scen.iterdir()) == names
    assert {n: (scen / n).stat().st_mtime_ns for n in kept} == kept  # finished parts untouched
    assert not list(out.rglob("*.tmp"))
    pd.testing.assert_frame_equal(read_results(out), read_results(reference), check_exact=True)


def test_resume_refuses_a_different_config(tmp_path):
    cfg = write_config(tmp_path / "a.toml", reps=2)
    out = tmp_path / "out"
    sweep(cfg, output=out, progress=False)
    before = {p.name: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    other = write_config(tmp_path / "b.toml", m2=501.0, reps=2)
    r = subprocess.run(
        mrsweep_cmd("run", other, "-o", out, "--resume"),
        check=False,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert r.stderr.startswith("mrsweep: error: run.output: ") and "a different config" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert {p.name: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before


def test_resume_needs_a_previous_run(tmp_path):
    cfg = write_config(tmp_path / "a.toml")
    for target in (tmp_path / "missing", tmp_path):  # absent; a directory without manifest
        r = subprocess.run(
            mrsweep_cmd("run", cfg, "-o", target, "--resume"),
            check=False,
            capture_output=True,
            text=True,
        )
        assert r.returncode == 2 and "nothing to resume" in r.stderr
    assert not (tmp_path / "missing").exists()


def test_existing_directory_needs_overwrite(tmp_path):
    cfg = write_config(tmp_path / "a.toml", reps=2)  # 80 scenarios
    out = tmp_path / "out"
    sweep(cfg, output=out, progress=False)
    r = subprocess.run(
        mrsweep_cmd("run", cfg, "-o", out), check=False, capture_output=True, text=True
    )
    assert r.returncode == 2 and "--overwrite" in r.stderr and "already exists" in r.stderr
    r = subprocess.run(
        mrsweep_cmd("run", cfg, "-o", out, "--overwrite", "--chunk-size", "40"),
        check=False,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert len(parts(out)) == 2
    assert json.loads((out / "manifest.json").read_text())["sessions"] == 1


def test_resume_after_sigint(tmp_path, reference):
    cfg = write_config(tmp_path / "a.toml")
    out = tmp_path / "out"
    proc = subprocess.Popen(
        mrsweep_cmd("run", cfg, "-o", out, "-j", "2", "--no-progress"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while len(parts(out)) < 6 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "--resume" in err and "Traceback" not in err
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "interrupted"
    assert m["chunks"]["done"] == len(parts(out)) < N_CHUNKS
    r = subprocess.run(
        mrsweep_cmd("run", cfg, "-o", out, "--resume", "--no-progress"),
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(read_results(out), read_results(reference), check_exact=True)


def test_kept_parts_are_valid_after_interrupt(tmp_path):
    """Whatever the moment of the kill, every visible part is complete Parquet."""
    cfg = write_config(tmp_path / "a.toml")
    out = tmp_path / "out"
    start_and_kill(mrsweep_cmd("run", cfg, "-o", out, "-j", "2", "--no-progress"), out, at_least=3)
    import pyarrow.parquet as pq

    for p in parts(out):
        assert pq.read_metadata(p).num_rows == 25
    assert os.path.exists(out / "manifest.json")
