"""Faults around a run: concurrent writers, damaged or foreign parts, signals,
OS errors, huge grids and API edges. Each case checks the exit code, the
message and what the output directory holds afterwards (the final table
against an uninterrupted run, bit for bit)."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from mrsweep import ConfigError, MrsweepWarning, cli, output, read_results, runner, simulate, sweep
from mrsweep.errors import OutputError
from mrsweep.grid import ChunkPlan, plan_chunks

pytestmark = [
    pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals and locks"),
    pytest.mark.filterwarnings("ignore::mrsweep.errors.MrsweepWarning"),
]

#: 12 grid points x {reps} replications of {t_end} s at dt 1e-4, chunks of 4:
#: with the defaults 1,200 scenarios, 300 parts, ~2 s on one core.
CONFIG = """
[run]
name = "faults"
seed = 11
t_end = {t_end}
dt = 1e-4
replications = {reps}
chunk_size = 4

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
kp = {{ geomspace = [1e4, 1e6, 4] }}
kd = {{ geomspace = [1e2, 1e4, 3] }}

[disturbance]
kind = "uniform-random"
amplitude = 0.01
sample_hz = 10.0
"""


def write_config(path: Path, m2: float = 500.0, reps: int = 100, t_end: float = 0.5) -> Path:
    path.write_text(CONFIG.format(m2=m2, reps=reps, t_end=t_end))
    return path


def mrsweep_cmd(*args: object) -> list[str]:
    return [sys.executable, "-m", "mrsweep.cli", *map(str, args)]


def run_cli(*args: object, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        mrsweep_cmd(*args), capture_output=True, text=True, timeout=timeout, check=False, **kw
    )


def in_process(*args: object) -> subprocess.CompletedProcess:
    """``mrsweep ARGS`` through ``cli.main`` in this process (no interpreter start-up);
    the same exit code and output as the command."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([str(a) for a in args])
    return subprocess.CompletedProcess(list(map(str, args)), rc, out.getvalue(), err.getvalue())


def error_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.strip()]


def parts(out: Path) -> list[Path]:
    d = out / "scenarios"
    return sorted(d.glob("part-*.parquet")) if d.is_dir() else []


def manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())


def wait_for_parts(proc: subprocess.Popen, out: Path, n: int, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while len(parts(out)) < n:
        if proc.poll() is not None:
            raise AssertionError(f"the run ended (rc {proc.returncode}) before {n} parts")
        if time.monotonic() > deadline:
            raise AssertionError("no progress")
        time.sleep(0.01)


@contextlib.contextmanager
def stopped(proc: subprocess.Popen):
    """``proc`` stopped (SIGSTOP) for the block and continued after, so it
    cannot finish meanwhile: on a fast CPU the faults config's whole run ends
    ~0.8 s after its second part, about when a second interpreter has
    started (seen on a Zen 5)."""
    os.kill(proc.pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(proc.pid, signal.SIGCONT)


def interrupted_run(cfg: Path, out: Path, n_parts: int, sig: int) -> tuple[int, str]:
    """``mrsweep run -j 1`` in its own process, sent ``sig`` once ``n_parts``
    parts exist: its exit code and standard error."""
    proc = subprocess.Popen(
        mrsweep_cmd("run", cfg, "-o", out, "-j", "1", "--no-progress"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_for_parts(proc, out, n_parts)
    proc.send_signal(sig)
    rc = proc.wait(timeout=60)
    err = proc.stderr.read()
    proc.stderr.close()
    return rc, err


def children(pid: int) -> list[int]:
    """Live processes whose parent is ``pid``."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_dead(pids: list[int], timeout: float = 10) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = [p for p in pids if alive(p)]
        if not left:
            return []
        time.sleep(0.05)
    return [p for p in pids if alive(p)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run of CONFIG and its table."""
    tmp = tmp_path_factory.mktemp("reference")
    cfg = write_config(tmp / "faults.toml")
    out = sweep(cfg, output=tmp / "ref", jobs=2, progress=False)
    return cfg, read_results(out)


def same_table(out: Path, ref: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(read_results(out), ref, check_exact=True)


# ---------------------------------------------------------------- the lock


def test_a_second_writer_is_refused_naming_the_holder(tmp_path, reference):
    cfg, ref = reference
    other = write_config(tmp_path / "other.toml", m2=400.0)
    out = tmp_path / "out"
    first = subprocess.Popen(
        mrsweep_cmd("run", cfg, "-o", out, "-j", "1", "--no-progress"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for_parts(first, out, 2)
        # Stopped, the holder still holds the lock while the others try.
        with stopped(first):
            assert first.poll() is None, "the first run ended before the others could try"
            second = run_cli("run", other, "-o", out, "--overwrite", "--no-progress")
            resumed = run_cli("run", cfg, "-o", out, "--resume", "--no-progress")
        assert first.wait(timeout=120) == 0, first.stderr.read()
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
        first.stderr.close()
    for p in (second, resumed):
        assert p.returncode == 2
        lines = error_lines(p.stderr)
        assert len(lines) == 1 and "Traceback" not in p.stderr
        assert f"being written by another mrsweep (pid {first.pid})" in lines[0]
    assert manifest(out)["status"] == "complete"
    same_table(out, ref)


def test_a_foreign_part_is_refused_by_readers_and_recomputed_on_resume(tmp_path, reference):
    cfg, ref = reference
    out = sweep(cfg, output=tmp_path / "out", jobs=2, progress=False)
    foreign = sweep(
        write_config(tmp_path / "b.toml", m2=400.0), output=tmp_path / "b", jobs=2, progress=False
    )
    victim = parts(out)[5]
    shutil.copyfile(foreign / "scenarios" / victim.name, victim)  # same ids, another config

    with pytest.raises(
        OutputError,
        match=f"{victim.name} does not belong to this run: it belongs to another config",
    ):
        read_results(out)
    rep = in_process("report", out, "--no-frf", "-o", tmp_path / "rep")
    assert rep.returncode == 2 and "another config" in rep.stderr
    assert len(error_lines(rep.stderr)) == 1 and not (tmp_path / "rep").exists()
    ver = in_process("verify", out)
    assert ver.returncode == 1 and f"{victim.name}: it belongs to another config" in ver.stderr

    res = in_process("run", cfg, "-o", out, "--resume", "--no-progress")
    assert res.returncode == 0, res.stderr
    assert (
        f"mrsweep: warning: recomputing {victim.name}: it belongs to another config" in res.stderr
    )
    same_table(out, ref)
    assert in_process("verify", out).returncode == 0


def test_a_partial_run_is_refused_unless_asked_for(tmp_path, reference):
    cfg, ref = reference
    out = tmp_path / "out"
    rc, err = interrupted_run(cfg, out, 3, signal.SIGINT)
    assert rc == 130
    assert "mrsweep: interrupted; " in err and "--resume" in err
    m = manifest(out)
    assert m["status"] == "interrupted"
    n_done = len(parts(out))
    assert 3 <= n_done < m["chunks"]["total"]

    with pytest.raises(OutputError, match=r"the run is 'interrupted': \d+ of 300 chunks"):
        read_results(out)
    with pytest.warns(MrsweepWarning, match="interrupted"):
        part = read_results(out, allow_partial=True)
    assert len(part) == 4 * n_done
    pd.testing.assert_frame_equal(
        part, ref[ref.scenario_id.isin(part.scenario_id)].reset_index(drop=True), check_exact=True
    )
    refused = in_process("report", out, "--no-frf", "-o", tmp_path / "r1")
    assert refused.returncode == 2 and "--resume" in refused.stderr
    assert not (tmp_path / "r1").exists()
    ok = in_process("report", out, "--no-frf", "--allow-partial", "-o", tmp_path / "r2")
    assert ok.returncode == 0, ok.stderr
    first = (tmp_path / "r2" / "summary.md").read_text().splitlines()[0]
    assert first.startswith(f"**partial: {4 * n_done} of 1200 scenarios")
    assert ok.stdout.startswith(f"partial: {4 * n_done} of 1200 scenarios")


# ---------------------------------------------------------------- integrity


def test_a_corrupted_part_is_found_and_recomputed(tmp_path, reference):
    cfg, ref = reference
    out = sweep(cfg, output=tmp_path / "out", jobs=2, progress=False)
    m = manifest(out)
    assert set(m["parts"]) == {p.name for p in parts(out)}
    victim = parts(out)[7]
    assert m["parts"][victim.name] == output.file_digest(victim)
    data = bytearray(victim.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(b ^ 0x5A for b in data[mid : mid + 64])
    victim.write_bytes(bytes(data))

    ver = in_process("verify", out)
    assert ver.returncode == 1
    # The middle of a small part is its footer's statistics or a data page:
    # unreadable, a bad page CRC or (else) a content hash that differs.
    why = r"(it is unreadable|its content hash differs from the manifest's)"
    assert re.search(f"{victim.name}: {why}", ver.stderr), ver.stderr
    with pytest.raises(OutputError, match="damaged|does not belong"):
        read_results(out)

    res = in_process("run", cfg, "-o", out, "--resume", "--no-progress")
    assert res.returncode == 0, res.stderr
    assert re.search(f"warning: recomputing {victim.name}: {why}", res.stderr), res.stderr
    same_table(out, ref)
    ok = in_process("verify", out)
    assert ok.returncode == 0 and "ok — 1200 scenarios in 300 parts" in ok.stdout


def test_page_checksums_are_written_and_verified(tmp_path, reference):
    """Without the manifest's hash to compare (a part written after its last
    update), the Parquet page CRCs alone catch a flipped data byte."""
    cfg, _ = reference
    out = sweep(cfg, output=tmp_path / "out", jobs=1, progress=False, chunk_size=1200)
    (part,) = parts(out)
    import pyarrow.parquet as pq

    meta = pq.read_metadata(part)
    col = meta.row_group(0).column(meta.schema.names.index("z2_rms"))
    data = bytearray(part.read_bytes())
    at = col.data_page_offset + 500  # past the page header (~40 B), inside the values
    data[at] ^= 0xFF
    part.write_bytes(bytes(data))
    assert "unreadable" in output.part_problem(part, 0, 1200, None, deep=True)
    with pytest.raises(OSError, match="CRC"):
        pq.ParquetFile(part, page_checksum_verification=True).read(columns=["z2_rms"])


# ---------------------------------------------------------------- signals


def test_sigterm_with_loky_keeps_chunks_and_stops_the_workers(tmp_path, reference):
    cfg, ref = reference
    out = tmp_path / "out"
    proc = subprocess.Popen(
        mrsweep_cmd("run", cfg, "-o", out, "-j", "2", "--backend", "loky", "--no-progress"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_for_parts(proc, out, 4)
    workers = children(proc.pid)
    assert len(workers) >= 2  # two loky workers (and loky's resource tracker)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 143
    err = proc.stderr.read()
    proc.stderr.close()
    assert "mrsweep: interrupted by SIGTERM; " in err and "Traceback" not in err
    assert wait_dead(workers) == []
    m = manifest(out)
    assert m["status"] == "interrupted" and m["chunks"]["done"] == len(parts(out)) < 300
    res = in_process("run", cfg, "-o", out, "--resume", "--no-progress", "-j", "2")
    assert res.returncode == 0, res.stderr
    same_table(out, ref)


def test_sighup_is_an_interruption_too(tmp_path, reference):
    cfg, ref = reference
    out = tmp_path / "out"
    rc, err = interrupted_run(cfg, out, 2, signal.SIGHUP)
    assert rc == 129
    assert "interrupted by SIGHUP; " in err
    assert manifest(out)["status"] == "interrupted"
    assert in_process("run", cfg, "-o", out, "--resume", "--no-progress").returncode == 0
    same_table(out, ref)


def test_sigkill_of_the_parent_takes_the_loky_workers_down(tmp_path, reference):
    cfg, ref = reference
    out = tmp_path / "out"
    proc = subprocess.Popen(
        mrsweep_cmd("run", cfg, "-o", out, "-j", "2", "--backend", "loky", "--no-progress"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    wait_for_parts(proc, out, 4)
    workers = children(proc.pid)
    assert len(workers) >= 2
    proc.kill()
    proc.wait(timeout=30)
    assert wait_dead(workers, timeout=30) == []  # each worker watches its parent
    assert manifest(out)["status"] == "running"  # SIGKILL leaves no chance to say otherwise
    assert in_process("run", cfg, "-o", out, "--resume", "--no-progress").returncode == 0
    same_table(out, ref)


@pytest.mark.parametrize("backend", ["dask", "loky"])
def test_double_ctrl_c_is_quiet(tmp_path, reference, backend):
    if backend == "dask":
        pytest.importorskip("dask.distributed")
    cfg, ref = reference
    out = tmp_path / "out"
    proc = subprocess.Popen(
        mrsweep_cmd("run", cfg, "-o", out, "-j", "2", "--backend", backend, "--no-progress"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal would make it
    )
    wait_for_parts(proc, out, 4, timeout=120)
    workers = children(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole group, workers included
    time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    err = proc.stderr.read()
    proc.stderr.close()
    assert "Traceback" not in err, err
    assert len(error_lines(err)) <= 3, err
    assert "mrsweep: interrupted; " in err
    assert wait_dead(workers) == []
    assert manifest(out)["status"] == "interrupted"
    assert in_process("run", cfg, "-o", out, "--resume", "--no-progress").returncode == 0
    same_table(out, ref)


def loky_workers(pid: int) -> list[int]:
    out = []
    for c in children(pid):
        with contextlib.suppress(OSError):
            if b"popen_loky_posix" in Path(f"/proc/{c}/cmdline").read_bytes():
                out.append(c)
    return out


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc")
def test_ctrl_c_while_the_loky_workers_start_is_quiet(tmp_path, reference):
    # The moment the workers exist they are still importing joblib: a Ctrl-C to
    # the group then must not make them print KeyboardInterrupt tracebacks.
    cfg, _ = reference
    out = tmp_path / "out"
    proc = subprocess.Popen(
        mrsweep_cmd("run", cfg, "-o", out, "-j", "2", "--backend", "loky", "--no-progress"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while not (workers := loky_workers(proc.pid)):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.0005)
    os.killpg(proc.pid, signal.SIGINT)
    time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    rc = proc.wait(timeout=60)
    err = proc.stderr.read()
    proc.stderr.close()
    assert rc == 130, err
    assert "Traceback" not in err, err
    assert "mrsweep: interrupted" in err
    assert wait_dead(workers) == []


def handlers_installed(pid: int) -> bool:
    """The command has installed its own stop handlers (SIGTERM caught: Python
    catches only SIGINT by default)."""
    with open(f"/proc/{pid}/status") as f:
        caught = next(int(line.split()[1], 16) for line in f if line.startswith("SigCgt"))
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def test_the_command_installs_its_handlers_before_the_heavy_imports():
    # What loads before main() installs the stop handlers is the window in which
    # a Ctrl-C still gives Python's own traceback: the standard library only.
    code = (
        "import sys, mrsweep.cli; "
        "print(sorted(m for m in ('numpy', 'pyarrow', 'pandas', 'joblib', 'mrsweep._core',"
        " 'mrsweep.runner', 'mrsweep.config') if m in sys.modules))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == "[]", p.stdout


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc")
@pytest.mark.parametrize("delay", [0.0, 0.02, 0.05, 0.1, 0.2])
def test_ctrl_c_while_the_command_starts_is_quiet(tmp_path, reference, delay):
    # From the moment its handlers exist, numpy, pyarrow, the core and the
    # config are still loading: a Ctrl-C then is an interruption, not a traceback.
    cfg, _ = reference
    out = tmp_path / "out"
    proc = subprocess.Popen(
        mrsweep_cmd("run", cfg, "-o", out, "-j", "2", "--backend", "loky", "--no-progress"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 30
    while not handlers_installed(proc.pid):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.001)
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGINT)
    rc = proc.wait(timeout=60)
    err = proc.stderr.read()
    proc.stderr.close()
    assert rc == 130, err
    assert "Traceback" not in err, err
    assert "mrsweep: interrupted" in err and len(error_lines(err)) <= 2, err


# ---------------------------------------------------------------- OS errors


def test_output_paths_are_checked_before_simulating(tmp_path, reference):
    cfg, _ = reference
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    cases = [
        ("run", cfg, "-o", blocker / "sub"),
        ("simulate", cfg, "-o", tmp_path / "missing" / "t.csv"),
        ("simulate", cfg, "--plot", tmp_path / "missing" / "t.png"),
        ("tune", cfg, "-o", tmp_path / "missing" / "g.toml", "--budget", "8"),
        ("report", tmp_path, "-o", blocker / "rep"),
        ("frf", cfg, "-o", blocker / "frf"),
    ]
    for args in cases:
        t0 = time.monotonic()
        p = in_process(*args)
        assert p.returncode == 1, (args, p.stderr)  # an OS error, found before simulating
        lines = error_lines(p.stderr)
        assert len(lines) == 1 and lines[0].startswith("mrsweep: error: "), (args, p.stderr)
        assert "Traceback" not in p.stderr
        assert time.monotonic() - t0 < 20
    assert sorted(os.listdir(tmp_path)) == ["file"]


def unmount(d: Path) -> None:
    """Unmount, lazily if something (a worker's last open file) still holds it."""
    if subprocess.run(["umount", str(d)], capture_output=True, check=False).returncode:
        subprocess.run(["umount", "-l", str(d)], capture_output=True, check=False)


def mount_tmpfs(d: Path, options: str) -> bool:
    cmd = ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(d)]
    return subprocess.run(cmd, capture_output=True, check=False).returncode == 0


@pytest.fixture
def read_only_dir(tmp_path):
    """A read-only file system (root ignores permission bits, not this)."""
    d = tmp_path / "ro"
    d.mkdir()
    if not mount_tmpfs(d, "ro,size=1m"):
        pytest.skip("cannot mount a tmpfs here")
    yield d
    unmount(d)


def test_a_read_only_directory_gives_one_line_in_every_writing_command(
    tmp_path, reference, read_only_dir
):
    cfg, _ = reference
    done = sweep(cfg, output=tmp_path / "done", jobs=2, progress=False)
    cases = [
        ("run", cfg, "-o", read_only_dir / "out"),
        ("simulate", cfg, "-o", read_only_dir / "t.csv"),
        ("simulate", cfg, "--plot", read_only_dir / "t.png"),
        ("tune", cfg, "-o", read_only_dir / "g.toml", "--budget", "8"),
        ("report", done, "--no-frf", "-o", read_only_dir / "rep"),
        ("frf", cfg, "-o", read_only_dir / "frf"),
    ]
    for args in cases:
        p = in_process(*args)
        assert p.returncode == 1, (args, p.stderr)  # an OS error, found before simulating
        lines = error_lines(p.stderr)
        assert len(lines) == 1 and "is not writable" in lines[0], (args, p.stderr)
    assert os.listdir(read_only_dir) == []


def test_a_full_disk_fails_in_one_line_and_resumes(tmp_path, reference, monkeypatch, capsys):
    cfg, ref = reference
    out = tmp_path / "out"
    real = runner.write_parquet_atomic
    calls = {"n": 0}

    def full_after_ten(table, path):
        calls["n"] += 1
        if calls["n"] > 10:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(table, path)

    monkeypatch.setattr(runner, "write_parquet_atomic", full_after_ten)
    rc = cli.main(["run", str(cfg), "-o", str(out), "-j", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 1
    lines = error_lines(err)
    assert len(lines) == 1 and "No space left on device" in lines[0] and "--resume" in lines[0]
    m = manifest(out)
    assert m["status"] == "failed" and "No space left on device" in m["error"]
    assert m["chunks"]["done"] == 10 == len(parts(out))
    monkeypatch.setattr(runner, "write_parquet_atomic", real)
    assert cli.main(["run", str(cfg), "-o", str(out), "--resume", "--no-progress"]) == 0
    same_table(out, ref)


def test_a_real_full_tmpfs(tmp_path, reference):
    """A small tmpfs (the run's ~3.6 MB fit), filled while the run goes: exit 1,
    "failed", and --resume completes it once space is freed."""
    cfg, ref = reference
    d = tmp_path / "small"
    d.mkdir()
    if not mount_tmpfs(d, "size=8m"):
        pytest.skip("cannot mount a tmpfs here")
    try:
        out = d / "out"
        proc = subprocess.Popen(
            mrsweep_cmd("run", cfg, "-o", out, "-j", "1", "--no-progress"),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        wait_for_parts(proc, out, 2)
        filler = d / "filler"
        with stopped(proc):
            fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
            try:
                with pytest.raises(OSError, match="No space left"):
                    while True:
                        os.write(fd, b"\0" * 65536)
            finally:
                os.close(fd)
        rc = proc.wait(timeout=60)
        err = proc.stderr.read()
        proc.stderr.close()
        assert rc == 1, err
        lines = error_lines(err)
        assert len(lines) == 1 and "No space left on device" in lines[0], err
        filler.unlink()
        m = manifest(out)
        assert m["status"] == "failed" and "No space left on device" in m["error"]
        res = in_process("run", cfg, "-o", out, "--resume", "--no-progress")
        assert res.returncode == 0, res.stderr
        same_table(out, ref)
    finally:
        unmount(d)


def test_a_broken_pipe_loses_no_file(tmp_path, reference):
    cfg, _ = reference
    trace = tmp_path / "t.csv"
    proc = subprocess.Popen(
        mrsweep_cmd("simulate", cfg, "-o", trace),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    proc.stdout.close()  # `| head -0`: the reader is gone before anything is printed
    rc = proc.wait(timeout=60)
    err = proc.stderr.read()
    proc.stderr.close()
    assert rc == 1
    assert error_lines(err) == [
        "mrsweep: error: stdout was closed (broken pipe); the rest of the printout is lost"
    ]
    assert len(pd.read_csv(trace)) == 5001


# ---------------------------------------------------------------- memory and sizes


def _limited(limit_bytes: int):
    def pre() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    return pre


HUGE = """
[run]
t_end = 1.0
dt = 1e-4
replications = {reps}
[plant]
m1 = 50.0
m2 = 500.0
c1 = 2e6
c2 = 2e5
beta1 = 2e3
[damper]
beta_min = 200.0
beta_max = 2e4
[controller]
law = "pid"
kp = {{ linspace = [1e4, 1e6, {n}] }}
kd = {{ linspace = [1e2, 1e4, {n2}] }}
[disturbance]
kind = "uniform-random"
amplitude = 0.01
sample_hz = 10.0
"""


@pytest.mark.parametrize(
    ("n", "n2", "reps", "named"),
    [
        # the three: two axes of 10^7; 10^7 x 10^3 replications; 10^9 replications
        (10**7, 10**7, 1, "controller.kp (10000000 values) x controller.kd (10000000 values)"),
        (10**7, 1, 1000, "controller.kp: the sweep has 10,000,000,000 scenarios"),
        (1, 1, 10**9, "run.replications (1000000000)"),
    ],
)
def test_a_huge_grid_is_refused_in_flat_memory(tmp_path, n, n2, reps, named):
    cfg = tmp_path / "huge.toml"
    cfg.write_text(HUGE.format(n=n, n2=n2, reps=reps))
    limit = 3 << 30  # address space: a list of every chunk would not fit
    val = run_cli("validate", cfg, preexec_fn=_limited(limit), timeout=60)
    assert val.returncode == 0, val.stderr
    assert "estimated output: at most" in val.stdout and "estimated run time" in val.stdout
    t0 = time.monotonic()
    run = run_cli("run", cfg, "-o", tmp_path / "out", preexec_fn=_limited(limit), timeout=60)
    assert run.returncode == 2, run.stderr
    lines = [ln for ln in error_lines(run.stderr) if not ln.startswith("mrsweep: warning:")]
    assert len(lines) == 1 and named in lines[0], run.stderr
    assert "ceiling" in lines[0] or "free on" in lines[0]
    assert time.monotonic() - t0 < 30
    assert not (tmp_path / "out").exists()


def test_a_table_larger_than_the_free_disk_is_refused_up_front(tmp_path, reference):
    cfg, _ = reference
    d = tmp_path / "tiny"
    d.mkdir()
    if not mount_tmpfs(d, "size=256k"):
        pytest.skip("cannot mount a tmpfs here")
    try:
        p = in_process("run", cfg, "-o", d / "out", "--no-progress")
        assert p.returncode == 2
        (line,) = error_lines(p.stderr)
        assert line.startswith("mrsweep: error: run.output: the sweep's table would take up to")
        assert (
            "controller.kp (4 values) x controller.kd (3 values) x run.replications (100)" in line
        )
        assert "free on" in line
        assert os.listdir(d) == []
    finally:
        unmount(d)


def test_the_chunk_plan_is_computed_not_stored():
    spans = [(0, 10), (10, 0), (10, 7), (17, 1)]

    class C:
        def __init__(self, a, n):
            self.first_id, self.n_scenarios, self.stop_id = a, n, a + n

    cases = [C(a, n) for a, n in spans]
    for size in (1, 3, 4, 100):
        assert list(ChunkPlan(spans, size)) == plan_chunks(cases, size)
    big = ChunkPlan([(0, 10**18)], 5000)
    assert len(big) == 2 * 10**14 and big[-1] == (10**18 - 5000, 10**18)
    assert sys.getsizeof(big.__dict__) < 10_000


def test_a_trace_too_large_is_a_config_error_suggesting_every(tmp_path, reference):
    cfg, _ = reference
    long = tmp_path / "long.toml"
    long.write_text(cfg.read_text().replace("t_end = 0.5", "t_end = 1e5"))
    with pytest.raises(ConfigError, match=r"every: .*96\.0+ GB.*one step in 45 \(--every 45\)"):
        simulate(long, every=1)
    p = run_cli("simulate", long, "-o", tmp_path / "t.parquet", preexec_fn=_limited(3 << 30))
    assert p.returncode == 2 and "--every 45" in p.stderr and "Traceback" not in p.stderr
    rec = tmp_path / "rec.toml"
    rec.write_text(
        long.read_text().replace("chunk_size = 4", "chunk_size = 4\nrecord = { scenarios = [0] }")
    )
    with pytest.raises(ConfigError, match=r"run.record.every: .*\(run.record.every = 45\)"):
        sweep(rec, output=tmp_path / "rec", progress=False)
    assert not (tmp_path / "rec").exists()


# ---------------------------------------------------------------- API edges


def test_simulate_argument_edges(reference):
    cfg, _ = reference
    with pytest.raises(ConfigError, match="scenario: must be an integer scenario id, got '0'"):
        simulate(cfg, scenario="0")
    res = simulate(cfg, scenario=3, every=2**64)
    assert list(res.trace["t"]) == [0.0]


def test_read_results_columns(tmp_path, reference):
    cfg, ref = reference
    out = sweep(cfg, output=tmp_path / "out", jobs=2, progress=False)
    one = read_results(out, columns="z2_rms")
    assert list(one.columns) == ["scenario_id", "z2_rms"]
    assert one["z2_rms"].equals(ref["z2_rms"])
    with pytest.raises(
        ConfigError, match="columns: no column 'z2_rmss' in the table; it has: scenario_id"
    ):
        read_results(out, columns=["z2_rmss"])


def test_a_fifo_recorded_path_is_refused(tmp_path, reference):
    cfg, _ = reference
    fifo = tmp_path / "rec.csv"
    os.mkfifo(fifo)
    c = tmp_path / "rec.toml"
    text = cfg.read_text().split("[disturbance]")[0]
    c.write_text(text + f'[disturbance]\nkind = "recorded"\npath = "{fifo}"\n')
    p = run_cli("validate", c, timeout=30)
    assert p.returncode == 2 and "is not a regular file" in p.stderr


# ---------------------------------------------------------------- newcomer items

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_synopsis_is_the_parser_s():
    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Command line\n\n```\n", 1)[1].split("```", 1)[0]
    assert block.rstrip("\n") == cli.synopsis()
    for option in ("--case", "--seed", "--replications", "--keys", "--no-frf", "--every"):
        assert option in block


def test_every_argument_has_help_and_states_its_default():
    for name in cli.COMMAND_ORDER:
        sub = cli._subparser(cli.build_parser(name), name)
        text = sub.format_help()
        for action in sub._actions:
            if action.dest in ("help", "version"):
                continue
            assert action.help, (name, action.dest)
            if action.option_strings and action.default is not False and action.nargs != 0:
                # stated by argparse's defaults formatter or in the help's own words
                assert "default" in sub._get_formatter()._expand_help(action), (name, action.dest)
        assert "(default: 200)" in text if name == "tune" else True


def test_frf_states_its_amplitude_and_flags_contact_loss(tmp_path):
    p = run_cli(
        "frf",
        ROOT / "examples" / "quick.toml",
        "--points",
        "3",
        "--f-min",
        "1",
        "--f-max",
        "30",
        "-o",
        tmp_path / "frf",
        "--no-progress",
    )
    assert p.returncode == 0, p.stderr
    assert "harmonic base motion of amplitude 10 mm" in p.stdout
    assert "contact lost from" in p.stdout and "lifts off" in p.stdout
    frame = pd.read_parquet(tmp_path / "frf" / "frf.parquet")
    assert set(frame["amplitude"]) == {0.01}
    assert (frame["contact_loss_fraction"] > 0).any()


def _labelled(ax) -> list[str]:
    """The axis labels an axes with data shows (a shared x shows on the last only)."""
    out = []
    for label in (ax.get_xlabel(), ax.get_ylabel()):
        if label:
            out.append(label)
    return out


def test_every_figure_has_units_on_its_axes(tmp_path, reference, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from mrsweep import frf, report

    seen: list[tuple[str, list[str]]] = []
    real = Figure.savefig

    def check(fig, path, *a, **kw):
        labels = []
        for ax in fig.axes:
            labels += _labelled(ax)
        if fig._supylabel is not None:
            labels.append(fig._supylabel.get_text())
        seen.append((Path(path).name, labels))
        return real(fig, path, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", check)
    cfg, _ = reference
    out = sweep(cfg, output=tmp_path / "out", jobs=2, progress=False)
    report.make_report(out, tmp_path / "rep", frf=False)
    cli.plot_trace(simulate(cfg, 0, every=10).trace, tmp_path / "t.png", command_unit="N*s/m")
    frame = frf.frequency_response(cfg, 2.0, 20.0, 3, progress=False)
    frf.plot(frame, tmp_path / "frf.png")
    names = {n for n, _ in seen}
    assert {"t.png", "frf.png"} <= names and any(n.startswith("heatmap") for n in names)
    assert any(n.startswith("distribution") for n in names)
    for name, labels in seen:
        assert labels, name
        for label in labels:
            assert re.search(r"\([^()]*\)|, mm$", label), (name, label)


# ---------------------------------------------------------------- tune

TUNE = CONFIG.replace(
    "kp = { geomspace = [1e4, 1e6, 4] }\nkd = { geomspace = [1e2, 1e4, 3] }",
    "kp = 1e5\nki = 0.0\nkd = 1e3",
)


def write_tune_config(path: Path, reps: int = 1, t_end: float = 0.1) -> Path:
    path.write_text(TUNE.format(m2=500.0, reps=reps, t_end=t_end))
    return path


def tune_cli(capsys, *args: object) -> tuple[int, str]:
    """``mrsweep tune`` in this process (the subprocess start would dominate)."""
    rc = cli.main(["tune", *map(str, args), "--no-progress", "-j", "1"])
    return rc, capsys.readouterr().err


def test_tune_honours_the_budget_exactly(tmp_path, capsys):
    cfg = write_tune_config(tmp_path / "t.toml")
    out = tmp_path / "g.toml"
    rc, err = tune_cli(capsys, cfg, "--budget", "11", "-o", out)
    assert rc == 0, err
    assert "# evaluations: 11" in out.read_text()  # 8 coarse (2 per key) + 3 Nelder-Mead
    rc, err = tune_cli(capsys, cfg, "--budget", "3", "-o", tmp_path / "h.toml")
    assert rc == 2 and not (tmp_path / "h.toml").exists()
    assert error_lines(err) == [
        (
            "mrsweep: error: --budget: must be at least 8 to tune 3 keys (a coarse grid of 2 "
            "values per key), got 3"
        )
    ]


def test_tune_refuses_to_overwrite_without_the_flag(tmp_path, capsys, monkeypatch):
    cfg = write_tune_config(tmp_path / "t.toml")
    out = tmp_path / "g.toml"
    out.write_text("# mine\n")
    rc, err = tune_cli(capsys, cfg, "--budget", "8", "-o", out)
    assert rc == 2 and "already exists; use --overwrite" in err
    assert out.read_text() == "# mine\n"
    monkeypatch.chdir(tmp_path)
    default = tmp_path / "faults-tuned.toml"  # <run.name>-tuned.toml in the current directory
    default.write_text("# mine\n")
    rc, err = tune_cli(capsys, cfg, "--budget", "8")
    assert rc == 2 and "faults-tuned.toml' already exists" in err
    rc, err = tune_cli(capsys, cfg, "--budget", "8", "--overwrite")
    assert rc == 0, err
    assert "# evaluations: 8" in default.read_text()


def test_tune_keeps_its_best_point_on_ctrl_c(tmp_path):
    # t_end = 2 s: Nelder-Mead lasts seconds, even on a fast kernel.
    cfg = write_tune_config(tmp_path / "t.toml", reps=8, t_end=2.0)
    out = tmp_path / "g.toml"
    proc = subprocess.Popen(
        mrsweep_cmd("tune", cfg, "--budget", "400", "-o", out, "-j", "1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    for line in proc.stderr:  # progress lines; Nelder-Mead has started after "coarse best"
        if "coarse best" in line:
            break
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _stdout, rest = proc.communicate(timeout=60)
    assert proc.returncode == 130, rest
    assert "mrsweep: interrupted; the best of" in rest and "Traceback" not in rest
    text = out.read_text()
    assert "(interrupted: the best so far)" in text and "[controller]" in text
    import tomllib

    gains = tomllib.loads(text)["controller"]
    assert set(gains) == {"kp", "ki", "kd"}
    evaluations = int(re.search(r"# evaluations: (\d+)", text)[1])
    assert 27 <= evaluations < 400  # the coarse grid (3 per key) done, stopped in Nelder-Mead


def test_ctrl_c_stops_a_long_simulate_at_once(tmp_path, reference):
    """10^9 steps in one call into the core: SIGINT is handled while it runs."""
    cfg, _ = reference
    long = tmp_path / "long.toml"
    long.write_text(cfg.read_text().replace("t_end = 0.5", "t_end = 1e5"))
    proc = subprocess.Popen(
        mrsweep_cmd("simulate", long, "--every", "0"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(6.0)  # past the start-up (slow on a loaded machine), inside the core
    assert proc.poll() is None
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and error_lines(err) == ["mrsweep: interrupted"]
    assert time.monotonic() - t0 < 5


def test_the_readme_python_snippet_runs_right_after_the_quick_start(tmp_path):
    readme = (ROOT / "README.md").read_text()
    snippet = readme.split("## Python\n\n```python\n", 1)[1].split("```", 1)[0]
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    quick = run_cli("run", "examples/quick.toml", "--no-progress", cwd=tmp_path)
    assert quick.returncode == 0, quick.stderr  # results/quick now exists
    env = {**os.environ, "MPLBACKEND": "Agg"}
    p = subprocess.run(
        [sys.executable, "-c", snippet],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=env,
    )
    assert p.returncode == 0, p.stderr
    assert "controller.kp" in p.stdout
