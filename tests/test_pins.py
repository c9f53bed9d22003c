"""REGRESSION PINS of the random streams, not truths: the values below were
recorded from the code (commit of issue 15) and only say "nothing changed".
A change to a tag, GAMMA, the hash or the draw formulas silently alters every
published number; if one of these fails on purpose, the change must be
announced (it changes every result) and the pins re-recorded.

One truth sits among them: mix64(GAMMA) is SplitMix64's first output from
state 0, the published reference value 0xE220A8397B1DCDAF, and the seeds
follow the documented formula recomputed here in pure-Python integers.
The Rust streams (ChaCha8 per purpose) are pinned in rust/truth_tests.rs.
"""

from __future__ import annotations

import numpy as np
from mrsweep.grid import DRAW_TAG, GAMMA, SEED_TAG, disturbance_seeds, draw, key_hash, mix64

MASK = (1 << 64) - 1


def splitmix64_finaliser(z: int) -> int:
    """The SplitMix64 finaliser (Steele, Lea & Flood 2014) on Python ints."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def test_mix64_is_splitmix64():
    # Truth: the first output of SplitMix64 seeded with 0 (state 0 + GAMMA).
    assert GAMMA == 0x9E3779B97F4A7C15
    assert int(mix64(GAMMA)[0]) == 0xE220A8397B1DCDAF
    xs = [0, 1, GAMMA, MASK, 0x0123456789ABCDEF]
    assert [int(v) for v in mix64(xs)] == [splitmix64_finaliser(x) for x in xs]


def test_disturbance_seeds_follow_the_documented_formula():
    for run_seed in (0, 1, 2024, MASK):
        base = splitmix64_finaliser(run_seed ^ SEED_TAG)
        want = [splitmix64_finaliser((base + (r + 1) * GAMMA) & MASK) for r in (0, 1, 99)]
        assert [int(v) for v in disturbance_seeds(run_seed, [0, 1, 99])] == want


def test_pinned_tags_and_seeds():
    # PIN: the stream tags and the seeds they give.
    assert SEED_TAG == 0x6D72737765657044 and DRAW_TAG == 0x6D72737765657050
    pinned = {
        0: [0xBB3C8EED90DB034D, 0x5F581FDC3E178389, 0x1866E02414448BAD],
        1: [0x5C1B3C5A6C3C107F, 0xC38EEE25C57FBA01, 0xF70197BE0B080349],
        2024: [0x7569A34DDDBB146B, 0xF8062C8D3F09241A, 0xFBF2698611480387],
    }
    for run_seed, want in pinned.items():
        assert [int(v) for v in disturbance_seeds(run_seed, [0, 1, 99])] == want, run_seed


def test_pinned_parameter_draws():
    # PIN: the key hash and the first uniform and normal draws of two keys.
    assert key_hash("controller.kp") == 0x81CBD8321F17C0EA
    got = draw(1, "controller.kp", "uniform", (0.0, 1.0), [0, 1, 7])
    np.testing.assert_array_equal(got, [0.20995143993274018, 0.098072610299548, 0.6744726062967674])
    got = draw(1, "plant.m2", "normal", (0.0, 1.0), [0, 1, 7])
    np.testing.assert_array_equal(
        got, [0.7570921729704528, -0.9886114383843655, -0.5973339760183174]
    )
