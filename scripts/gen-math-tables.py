#!/usr/bin/env python3
"""Writes common/src/math/tables.rs: the constants of the lane exp and sincos.

    python3 scripts/gen-math-tables.py > common/src/math/tables.rs

Every value is computed with Python's decimal module at 80 significant
digits and rounded to the nearest double (float(Decimal) is correctly
rounded), so the file is reproducible from this script alone; the Rust
tests in common/src/math check the tables against CORE-MATH and against
identities. Splits of ln(2)/64 and pi/64 into a short high part (so that
k * high is exact for the k the lane code allows) plus two full doubles.
"""
from decimal import Decimal as D, getcontext
import struct

getcontext().prec = 80


def bits(x: float) -> str:
    return "0x%016x" % struct.unpack("<Q", struct.pack("<d", x))[0]


def pi() -> D:
    # Machin: pi = 16 atan(1/5) - 4 atan(1/239).
    def atan_inv(n: int) -> D:
        x, total, k, term = D(1) / n, D(0), 0, D(1) / n
        while True:
            t = term / (2 * k + 1) * (-1 if k % 2 else 1)
            if abs(t) < D(10) ** -90:
                return total
            total += t
            term *= x * x
            k += 1
    return 16 * atan_inv(5) - 4 * atan_inv(239)


def sin(x: D) -> D:
    total, term, k = D(0), x, 1
    while abs(term) > D(10) ** -90:
        total += term
        term *= -x * x / ((k + 1) * (k + 2))
        k += 2
    return total


def ln2() -> D:
    return D(2).ln()


def dd(v: D):
    hi = float(v)
    lo = float(v - D(hi))
    return hi, lo


def split(v: D, high_bits: int):
    """v = a + b + c: a with `high_bits` significant bits, b and c doubles."""
    m, e = D(v), 0
    # a = v rounded to high_bits bits.
    import math
    f = float(v)
    _, ex = math.frexp(f)
    scale = D(2) ** (high_bits - ex)
    a = float((m * scale).to_integral_value() / scale)
    b = float(v - D(a))
    c = float(v - D(a) - D(b))
    return a, b, c


P = pi()
L = ln2()
out = []
w = out.append
w("//! Constants of the lane `exp` and `sincos`, written by `scripts/gen-math-tables.py` (do not edit).")
w("//!")
w("//! Each double is given by its bits. `(hi, lo)` pairs are double-doubles:")
w("//! `hi` the nearest double to the value, `lo` the nearest double to the rest.")
w("")
w("/// `(2^(i/64))` as double-doubles, i = 0..64.")
w("pub const EXP2_64THS: [(u64, u64); 64] = [")
for i in range(64):
    hi, lo = dd(D(2) ** (D(i) / 64))
    w(f"    ({bits(hi)}, {bits(lo)}),")
w("];")
a, b, c = split(L / 64, 36)
w("/// ln(2)/64 = LN2_64[0] + LN2_64[1] + LN2_64[2]; the first has 36 significant")
w("/// bits, so `k * LN2_64[0]` is exact for |k| < 2^17.")
w(f"pub const LN2_64: [u64; 3] = [{bits(a)}, {bits(b)}, {bits(c)}];")
w("/// 64/ln(2), rounded.")
w(f"pub const INV_LN2_64: u64 = {bits(float(64 / L))};")
w("")
w("/// `2^(i/1024)` rounded to the nearest double, i = 0..1024 (the f32 kernel's table).")
w("pub const EXP2_1024THS: [u64; 1024] = [")
for i in range(1024):
    w(f"    {bits(float(D(2) ** (D(i) / 1024)))},")
w("];")
h = float(L / 1024)
w("/// ln(2)/1024 rounded, and the rest rounded (the f32 kernel's reduction).")
w(f"pub const LN2_1024_HI: u64 = {bits(h)};")
w("/// See [`LN2_1024_HI`].")
w(f"pub const LN2_1024_LO: u64 = {bits(float(L / 1024 - D(h)))};")
w("/// 1024/ln(2), rounded.")
w(f"pub const INV_LN2_1024: u64 = {bits(float(1024 / L))};")
w("")
w("/// `sin(j*pi/64)` as double-doubles, j = 0..128 (a whole turn; the cosine")
w("/// of j*pi/64 is entry (j + 32) mod 128).")
w("pub const SIN_PI_64THS: [(u64, u64); 128] = [")
for j in range(128):
    hi, lo = dd(sin(P * j / 64)) if j % 64 else (0.0, 0.0)
    w(f"    ({bits(hi)}, {bits(lo)}),")
w("];")
a, b, c = split(P / 64, 42)
w("/// pi/64 = PI_64[0] + PI_64[1] + PI_64[2]; the first has 42 significant bits,")
w("/// so `k * PI_64[0]` is exact for |k| < 2^11.")
w(f"pub const PI_64: [u64; 3] = [{bits(a)}, {bits(b)}, {bits(c)}];")
w("/// 64/pi, rounded.")
w(f"pub const INV_PI_64: u64 = {bits(float(64 / P))};")
print("\n".join(out))
