"""Write rust/testdata/tanh_truth.txt: correctly rounded tanh at 4,002 points,
the independent truth of rust/tanh.rs's accuracy test.

Each line holds x and tanh(x) as the hex bits of two f64: tanh evaluated by
mpmath at 160 bits, then rounded to the nearest f64. The points cover the
whole domain: |x| log-uniform over [1e-12, 25], uniform over [0, 1],
[0.5, 0.75] (around the rational / exp split at 0.625) and [0, 20], with
random signs, and two points where libm's tanh is 2 ulp off.

    python rust/testdata/tanh_truth.py > rust/testdata/tanh_truth.txt   # needs mpmath
"""

import random
import struct

import mpmath as mp
from mpmath.libmp import to_float

mp.mp.prec = 160


def bits(v: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", v))[0]


def nearest(v: mp.mpf) -> float:
    # float(mpf) truncates toward zero; the truth is rounded to nearest.
    return to_float(v._mpf_, rnd="n")


def points(n: int) -> list[float]:
    rng = random.Random(20261216)
    xs = [0.02882323885957513, 0.060776250000000004]
    for i in range(n):
        if i % 4 == 0:
            x = 10 ** rng.uniform(-12, 1.4)
        elif i % 4 == 1:
            x = rng.uniform(0, 1.0)
        elif i % 4 == 2:
            x = rng.uniform(0.5, 0.75)
        else:
            x = rng.uniform(0, 20)
        xs.append(x if rng.random() < 0.5 else -x)
    return xs


if __name__ == "__main__":
    print("# x tanh(x): f64 bits in hex, tanh correctly rounded (mpmath, 160 bits)")
    for x in points(4000):
        print(f"{bits(x):016x} {bits(nearest(mp.tanh(mp.mpf(x)))):016x}")
