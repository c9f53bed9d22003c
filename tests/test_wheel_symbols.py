"""The built extension's lane kernel keeps its SIMD arithmetic inline.

An intrinsic of `core::arch` (`_mm512_fmadd_pd`, …) is `#[inline]` with a
target feature: it inlines only into code compiled with that feature. When
LLVM leaves a generic helper of the step loop out of line (an iterator
adapter's `fold`, say: `#[inline]`, not always), that helper is compiled
without the lane kernel's features, and every intrinsic it runs becomes a
call. Seen once: the divergence test's `Chain::fold` out of line after an
unrelated change made the step loop bigger, every fused multiply-add a call,
the whole kernel at half speed with the same bits. Nothing but speed shows
it, so this reads the symbol table of the installed `_core` for intrinsics
left out of line.

Allowed: the broadcasts of constants (`_set1_`, `_setzero_`) that the
per-block set-up (`Filters::new`, `LawConsts::gather`, …) calls once a
block, and `_xgetbv` (CPU detection).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from mrsweep import _core

ALLOWED = re.compile(r"_set1_|_setzero_|_xgetbv")


def _symbols(path: Path) -> list[str]:
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm (binutils) not available")
    r = subprocess.run([nm, "--demangle", str(path)], capture_output=True, text=True, check=False)
    if r.returncode != 0 or not r.stdout.strip():
        pytest.skip(f"no symbol table in {path.name} (stripped)")
    return r.stdout.splitlines()


def _has_debug_info(path: Path) -> bool:
    readelf = shutil.which("readelf")
    if readelf is None:
        return False
    r = subprocess.run([readelf, "-S", str(path)], capture_output=True, text=True, check=False)
    return ".debug_info" in r.stdout


def out_of_line_intrinsics(lines: list[str]) -> set[str]:
    """The `core::arch` intrinsics defined as functions of their own, other
    than the allowed set-up ones."""
    names = set()
    for line in lines:
        name = line.split(maxsplit=2)[-1] if line.strip() else ""
        if "core_arch::" in name and not ALLOWED.search(name):
            names.add(name)
    return names


def test_the_rule_finds_an_out_of_line_fused_multiply_add():
    # The rule itself, on nm lines as the half-speed build printed them.
    lines = [
        "00000000008afc30 t core::core_arch::x86::avx512f::_mm512_fmadd_pd",
        "0000000000c1ff0 t core::core_arch::x86::avx512f::_mm512_set1_pd",
        "0000000000c5a540 t core::core_arch::x86::xsave::_xgetbv",
        "00000000008afed0 t <core::iter::adapters::chain::Chain<A,B> as core::iter::traits::iterator::Iterator>::fold",
    ]
    assert out_of_line_intrinsics(lines) == {"core::core_arch::x86::avx512f::_mm512_fmadd_pd"}


def test_no_simd_arithmetic_out_of_line_in_the_installed_core():
    so = Path(_core.__file__)
    if not re.search(r"x86_64|amd64", so.name):
        pytest.skip(f"not an x86-64 build: {so.name}")
    if _has_debug_info(so):
        pytest.skip("a debug build: nothing is inlined there by design")
    bad = out_of_line_intrinsics(_symbols(so))
    assert not bad, (
        "SIMD intrinsics compiled out of line (a helper of the lane kernel "
        f"left uninlined, without its target features): {sorted(bad)}"
    )
