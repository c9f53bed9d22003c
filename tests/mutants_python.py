"""Which Python tests catch the eight physics mutations of issue 15?

Not part of the suite (pytest collects only test_*.py): a tool, run by hand as

    python tests/mutants_python.py [--tests tests/test_physics.py ...]

For each mutation it copies the committed tree (``git archive HEAD``) to a
scratch directory, applies the one-line change, builds the extension there
(release without LTO, for a quick incremental build), and runs the chosen
test files against that build (``PYTHONPATH`` puts the copy first). It prints,
per mutation, the tests that failed; a mutation no test catches is reported
as SURVIVED and makes the exit status 1. docs/testing.md records a run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: name -> [(file, old text, new text)]; every old text must occur exactly once.
MUTATIONS: dict[str, list[tuple[str, str, str]]] = {
    "beta1 sign flipped, scalar path only": [
        (
            "rust/model.rs",
            "(self.beta1.mul_add(r1, self.c1 * s1), false)",
            "((-self.beta1).mul_add(r1, self.c1 * s1), false)",
        )
    ],
    "beta1 sign flipped in both paths": [
        (
            "rust/model.rs",
            "            beta1,\n            gravity,\n            contact,",
            "            beta1: -beta1,\n            gravity,\n            contact,",
        ),
    ],
    "PID derivative read after the filter update": [
        (
            "rust/controller.rs",
            "let derivative = self.kd * self.n * dd;\n        self.filter = (h * self.n).mul_add(dd, self.filter);",
            "self.filter = (h * self.n).mul_add(dd, self.filter);\n        let derivative = self.kd * self.n * (e - self.filter);",
        ),
        (
            "rust/lanes.rs",
            "let derivative = c.kdn[l] * dd;\n        filter[l] = c.hn[l].mul_add(dd, filter[l]);",
            "filter[l] = c.hn[l].mul_add(dd, filter[l]);\n        let derivative = c.kdn[l] * (e - filter[l]);",
        ),
    ],
    "z2_rms divides by n - 1": [
        (
            "rust/metrics.rs",
            "let z2_rms = (self.z2_sq / n).sqrt();",
            "let z2_rms = (self.z2_sq / (n - 1.0)).sqrt();",
        ),
    ],
    "z2_abs_integral times (1 + 1/n)": [
        ("rust/metrics.rs", "self.z2_abs * dt,", "self.z2_abs * dt * (1.0 + 1.0 / n),"),
    ],
    "saturation_fraction ignores the lower bound": [
        (
            "rust/scenario.rs",
            "saturated: cmd <= damper.cmd_min || cmd >= damper.cmd_max,",
            "saturated: cmd >= damper.cmd_max,",
        ),
        (
            "rust/lanes.rs",
            "let sat = (cmd[l] <= c.cmd_min[l]) | (cmd[l] >= c.cmd_max[l]);",
            "let sat = cmd[l] >= c.cmd_max[l];",
        ),
    ],
    "energy_dissipated halved": [
        ("rust/metrics.rs", "self.energy * dt,", "0.5 * self.energy * dt,"),
    ],
    "element 2 carries no force after lift-off": [
        ("rust/model.rs", "(self.plant.c2 * self.plant.delta2, 0.0)", "(0.0, 0.0)"),
        ("rust/lanes.rs", "c.f2_off[l] = p.c2 * p.delta2;", "c.f2_off[l] = 0.0;"),
    ],
}

DEFAULT_TESTS = [
    "tests/test_physics.py",
    "tests/test_peers.py",
    "tests/test_frf.py",
    "tests/test_dampers.py",
    "tests/test_semiactive.py",
]


def build(src: Path, target: Path) -> Path:
    env = dict(
        os.environ,
        CARGO_TARGET_DIR=str(target),
        CARGO_PROFILE_RELEASE_LTO="off",
        CARGO_PROFILE_RELEASE_CODEGEN_UNITS="16",
        CARGO_PROFILE_RELEASE_INCREMENTAL="true",
    )
    subprocess.run(
        ["cargo", "build", "--quiet", "--release", "--lib", "--features", "python"],
        cwd=src,
        env=env,
        check=True,
    )
    so = target / "release" / "libmrsweep.so"
    dest = src / "python" / "mrsweep" / f"_core{sysconfig.get_config_var('EXT_SUFFIX')}"
    shutil.copy2(so, dest)
    return dest


def failed_tests(src: Path, tests: list[str]) -> list[str]:
    env = dict(os.environ, PYTHONPATH=str(src / "python"))
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-rf", "-p", "no:cacheprovider", *tests],
        check=False,  # failures are the point
        cwd=src,
        env=env,
        capture_output=True,
        text=True,
    )
    return [line.split()[1] for line in r.stdout.splitlines() if line.startswith("FAILED ")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tests", nargs="+", default=DEFAULT_TESTS)
    ap.add_argument("--only", help="run only the mutations whose name contains this")
    args = ap.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="mrsweep-mutants-"))
    src, target = scratch / "src", scratch / "target"
    src.mkdir()
    archive = subprocess.run(["git", "archive", "HEAD"], cwd=ROOT, capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive.stdout, check=True)
    pristine = {f: (src / f).read_text() for m in MUTATIONS.values() for f, _, _ in m}
    # The unmutated tree must pass, through the same build.
    build(src, target)
    probe = subprocess.run(
        [sys.executable, "-c", "import mrsweep; print(mrsweep.__file__)"],
        env=dict(os.environ, PYTHONPATH=str(src / "python")),
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert probe.startswith(str(src)), f"the copy is not the one imported: {probe}"
    base = failed_tests(src, args.tests)
    if base:
        print("the unmutated tree fails:", *base, sep="\n  ")
        return 2
    survived = 0
    for name, edits in MUTATIONS.items():
        if args.only and args.only not in name:
            continue
        for f, text in pristine.items():
            (src / f).write_text(text)
        for f, old, new in edits:
            text = (src / f).read_text()
            if text.count(old) != 1:
                print(f"{name}: cannot apply to {f} (the code changed); update this script")
                return 2
            (src / f).write_text(text.replace(old, new))
        build(src, target)
        caught = failed_tests(src, args.tests)
        survived += not caught
        print(f"{name}: {'SURVIVED' if not caught else f'caught by {len(caught)}'}", flush=True)
        for t in caught:
            print(f"    {t}", flush=True)
    shutil.rmtree(scratch, ignore_errors=True)
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
