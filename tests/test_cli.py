"""The ``mrsweep`` command line: exit codes 0 / 2 / 1 / 130, one-line config
errors with nothing written, validate, simulate, the run summary, warnings,
progress, and the sub-commands other modules implement."""

from __future__ import annotations

import io
import json
import shutil
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pandas as pd
import pytest
from mrsweep import cli, runner
from mrsweep.output import METRIC_NAMES

CONFIG = """
[run]
name = "cli"
seed = 3
t_end = {t_end}
dt = 1e-4
replications = {reps}

[plant]
m1 = {m1}
m2 = 500.0
c1 = 2e6
c2 = 2e5
beta1 = 2e3
equations = "{equations}"

[damper]
beta_min = 200.0
beta_max = 2e4

[controller]
law = "pid"
bias = 1000.0
kp = [1e4, 1e5, 1e6]
kd = {{ geomspace = [1e2, 1e3, 2] }}

[disturbance]
kind = "uniform-random"
amplitude = 0.01
sample_hz = 10.0
"""


def write_config(
    tmp_path: Path,
    name: str = "c.toml",
    *,
    t_end: float = 0.2,
    reps: int = 3,
    m1: float = 50.0,
    equations: str = "newton",
) -> Path:
    p = tmp_path / name
    p.write_text(CONFIG.format(t_end=t_end, reps=reps, m1=m1, equations=equations))
    return p


def mrsweep_cmd(*args: object) -> list[str]:
    return [sys.executable, "-m", "mrsweep.cli", *map(str, args)]


def run_cli(
    *args: object, cwd: Path | None = None, timeout: float = 120
) -> subprocess.CompletedProcess:
    return subprocess.run(
        mrsweep_cmd(*args), check=False, capture_output=True, text=True, cwd=cwd, timeout=timeout
    )


def listing(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*")}


# ---------------------------------------------------------------- exit 2: config and usage


@pytest.mark.parametrize("command", ["run", "validate", "simulate"])
def test_config_error_is_one_line_and_writes_nothing(tmp_path, command):
    cfg = write_config(tmp_path, m1=-1.0)
    before = listing(tmp_path)
    r = run_cli(command, cfg, cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr == "mrsweep: error: plant.m1: must be > 0, got -1.0\n"
    assert r.stdout == ""
    assert listing(tmp_path) == before  # no results/ directory, nothing else


def test_toml_syntax_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\nt_end = 1\n")
    r = run_cli("run", bad, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("mrsweep: error: TOML syntax error")
    assert "Traceback" not in r.stderr and len(r.stderr.splitlines()) == 1
    missing = run_cli("validate", tmp_path / "nope.toml")
    assert missing.returncode == 2 and "cannot read config file" in missing.stderr


@pytest.mark.parametrize(
    "args",
    [
        ["--resume", "--overwrite"],
        ["--objective", "nonsense"],
        ["-j", "0"],
        ["--chunk-size", "0"],
        ["--backend", "mpi"],
        ["--scheduler", "tcp://127.0.0.1:1"],  # without --backend dask
        ["--resume"],  # nothing to resume
    ],
)
def test_usage_errors_exit_2_and_write_nothing(tmp_path, monkeypatch, capsys, args):
    cfg = write_config(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = listing(tmp_path)
    assert cli.main(["run", str(cfg), *args]) == 2
    err = capsys.readouterr().err
    assert "error" in err and "Traceback" not in err
    assert listing(tmp_path) == before


def test_no_command_is_a_usage_error(capsys):
    assert cli.main([]) == 2
    assert cli.main(["frobnicate"]) == 2
    assert cli.main(["--version"]) == 0
    assert "mrsweep" in capsys.readouterr().out


# ---------------------------------------------------------------- validate, run, summary


def test_validate_prints_and_writes_nothing(tmp_path, monkeypatch, capsys):
    cfg = write_config(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = listing(tmp_path)
    assert cli.main(["validate", str(cfg)]) == 0
    out = capsys.readouterr().out
    assert "18 scenarios" in out
    assert "controller.kp" in out and "controller.kd" in out
    assert listing(tmp_path) == before


def test_run_prints_summary(tmp_path, capsys):
    cfg = write_config(tmp_path)
    out_dir = tmp_path / "out"
    assert cli.main(["run", str(cfg), "-o", str(out_dir), "--no-progress"]) == 0
    out = capsys.readouterr().out
    df = pd.read_parquet(out_dir / "scenarios")
    best = df.loc[df["z2_abs_integral"].idxmin()]
    assert "18 scenarios (complete)" in out
    assert "scenario-steps/s" in out and "0 diverged" in out
    assert f"best by z2_abs_integral: {best['z2_abs_integral']:.6g} m*s" in out
    assert f"scenario {best['scenario_id']}, case 'base'" in out
    assert f"controller.kp = {best['controller.kp']:.6g}" in out
    assert f"controller.kd = {best['controller.kd']:.6g}" in out

    assert (
        cli.main(
            [
                "run",
                str(cfg),
                "-o",
                str(out_dir),
                "--overwrite",
                "--objective",
                "a2_rms",
                "-j",
                "1",
                "--chunk-size",
                "5",
                "--no-progress",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    best = df.loc[df["a2_rms"].idxmin()]
    assert f"best by a2_rms: {best['a2_rms']:.6g} m/s^2" in out
    m = json.loads((out_dir / "manifest.json").read_text())
    assert m["jobs"] == 1 and m["chunk_size"] == 5


def test_run_subprocess_progress_silent_without_tty(tmp_path):
    cfg = write_config(tmp_path)
    r = run_cli("run", cfg, "-o", tmp_path / "out")  # stderr is a pipe: no bar
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert "18 scenarios (complete)" in r.stdout


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_on_a_terminal(tmp_path, monkeypatch, capsys):
    cfg = write_config(tmp_path)
    fake = _Tty()
    monkeypatch.setattr(sys, "stderr", fake)
    assert cli.main(["run", str(cfg), "-o", str(tmp_path / "a"), "--chunk-size", "3"]) == 0
    bar = fake.getvalue()
    assert "18/18" in bar and "100%" in bar and "scenarios/s" in bar
    fake.seek(0)
    fake.truncate()
    assert cli.main(["run", str(cfg), "-o", str(tmp_path / "b"), "--no-progress"]) == 0
    assert fake.getvalue() == ""


@pytest.mark.skipif(sys.platform == "win32", reason="needs a pty")
def test_progress_bar_on_a_real_terminal(tmp_path):
    """Under a pseudo-terminal `mrsweep run` draws the bar (done, rate, ETA) on stderr."""
    import fcntl
    import os
    import pty
    import struct
    import termios

    cfg = write_config(tmp_path, reps=50)  # 300 scenarios
    pid, fd = pty.fork()
    if pid == 0:  # the child: a 100-column terminal, then mrsweep
        try:
            fcntl.ioctl(1, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
            argv = mrsweep_cmd("run", cfg, "-o", tmp_path / "out", "--chunk-size", "10")
            os.execv(sys.executable, argv)
        finally:
            os._exit(99)
    chunks = []
    while True:
        try:
            data = os.read(fd, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    _, status = os.waitpid(pid, 0)
    text = b"".join(chunks).decode(errors="replace")
    assert os.waitstatus_to_exitcode(status) == 0, text
    assert "mrsweep: 100%|" in text and "300/300" in text and "scenarios/s" in text
    assert "300 scenarios (complete)" in text


def test_warnings_printed_once(tmp_path, monkeypatch, capsys):
    cfg = write_config(tmp_path, equations="as-printed")
    monkeypatch.setattr(runner, "LARGE_GRID", 10)
    assert cli.main(["run", str(cfg), "-o", str(tmp_path / "out"), "--no-progress"]) == 0
    err = capsys.readouterr().err.splitlines()
    printed = [line for line in err if "as-printed" in line]
    assert len(printed) == 1 and printed[0].startswith("mrsweep: warning: ")
    large = [line for line in err if "18 scenarios" in line]
    assert len(large) == 1 and large[0].startswith("mrsweep: warning: the sweep has 18 scenarios")
    m = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert len(m["warnings"]) == 2


# ---------------------------------------------------------------- exit 1 and 130


def test_failing_chunk_exits_1_and_keeps_finished_parts(tmp_path, monkeypatch, capsys):
    cfg = write_config(tmp_path)
    real = runner._batch

    def batch(options, params, columns, seeds, arrays):
        if columns["controller.kp"][0] == 1e6:
            raise RuntimeError("injected failure")
        return real(options, params, columns, seeds, arrays)

    monkeypatch.setattr(runner, "_batch", batch)
    out = tmp_path / "out"
    assert (
        cli.main(["run", str(cfg), "-o", str(out), "-j", "1", "--chunk-size", "6", "--no-progress"])
        == 1
    )
    err = capsys.readouterr().err
    assert err.startswith(
        "mrsweep: error: chunk 2 (scenarios 12..17) failed: RuntimeError: injected failure"
    )
    assert "Traceback" not in err
    assert sorted(p.name for p in (out / "scenarios").iterdir()) == [
        "part-00000.parquet",
        "part-00001.parquet",
    ]
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "failed" and m["chunks"]["done"] == 2
    monkeypatch.setattr(runner, "_batch", real)
    assert cli.main(["run", str(cfg), "-o", str(out), "--resume", "--no-progress"]) == 0
    assert len(pd.read_parquet(out / "scenarios")) == 18


def test_sigint_exits_130_and_keeps_finished_parts(tmp_path):
    cfg = write_config(tmp_path, t_end=1.0, reps=1000)  # 6000 scenarios x 10^4 steps
    out = tmp_path / "out"
    proc = subprocess.Popen(
        mrsweep_cmd("run", cfg, "-o", out, "-j", "2", "--chunk-size", "20"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while len(list(out.glob("scenarios/part-*.parquet"))) < 3:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "mrsweep: interrupted;" in stderr and "Traceback" not in stderr
    kept = list((out / "scenarios").glob("part-*.parquet"))
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "interrupted" and m["chunks"]["done"] == len(kept) >= 3
    assert len(kept) < 300
    assert not list(out.rglob("*.tmp"))


# ---------------------------------------------------------------- simulate


def test_simulate_prints_metrics_and_writes_traces(tmp_path, capsys):
    cfg = write_config(tmp_path)
    csv, parquet, png = tmp_path / "t.csv", tmp_path / "t.parquet", tmp_path / "t.png"
    r = run_cli("simulate", cfg, "--scenario", 4, "-o", csv, "--every", 10, "--plot", png)
    assert r.returncode == 0, r.stderr
    for name in METRIC_NAMES:
        assert name in r.stdout
    assert "scenario 4 (case 'base', controller.kp = 10000, controller.kd = 1000): ok" in r.stdout
    frame = pd.read_csv(csv)
    assert len(frame) == 2000 // 10 + 1
    assert {"t", "z0", "z1", "z2", "cmd"} <= set(frame.columns)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"

    r = run_cli("simulate", cfg, "--scenario", 4, "-o", parquet, "--every", 10)
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(pd.read_parquet(parquet), frame, check_exact=False, rtol=1e-12)

    capsys.readouterr()
    for bad in (["-o", tmp_path / "t.xlsx"], ["--scenario", 18], ["--plot", tmp_path / "p.txt"]):
        assert cli.main(["simulate", str(cfg), *map(str, bad)]) == 2, bad
        err = capsys.readouterr().err
        assert err.startswith("mrsweep: error: ") and len(err.splitlines()) == 1, err
    assert not (tmp_path / "t.xlsx").exists()


# ---------------------------------------------------------------- delegated sub-commands


@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (
            ["report", "DIR", "-o", "rep"],
            # No --objective: the report picks z2_abs_integral, or the run's
            # first metric column when metrics.columns left it out.
            {"dir": "DIR", "output": "rep", "objective": None},
        ),
        (
            ["tune", "c.toml", "--objective", "z2_rms", "--budget", "40"],
            {"config": "c.toml", "objective": "z2_rms", "budget": 40},
        ),
        (
            ["frf", "c.toml", "--f-min", "0.5", "--f-max", "50", "--points", "30", "-o", "frf.csv"],
            {"config": "c.toml", "f_min": 0.5, "f_max": 50.0, "points": 30, "output": "frf.csv"},
        ),
    ],
)
def test_delegated_commands(monkeypatch, argv, expect):
    seen = {}

    def main(args):
        seen.update(vars(args))
        return 0

    name = argv[0]
    monkeypatch.setitem(sys.modules, f"mrsweep.{name}", types.SimpleNamespace(main=main))
    assert cli.main(argv) == 0
    assert seen["command"] == name
    for k, v in expect.items():
        assert seen[k] == v


def test_delegated_command_adds_its_options(monkeypatch):
    seen = {}

    def add_arguments(parser):
        parser.add_argument("--method", default="nelder-mead")

    module = types.SimpleNamespace(
        main=lambda args: seen.update(vars(args)) or 3, add_arguments=add_arguments
    )
    monkeypatch.setitem(sys.modules, "mrsweep.tune", module)
    assert cli.main(["tune", "c.toml", "--method", "cma"]) == 3  # its exit code passes through
    assert seen["method"] == "cma"


def test_console_script():
    exe = shutil.which("mrsweep")
    if exe is None:
        pytest.skip("the mrsweep console script is not on PATH")
    r = subprocess.run([exe, "--version"], check=False, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("mrsweep ")
