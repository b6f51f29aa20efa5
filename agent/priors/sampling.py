"""Fast draws for the priors, from a `numpy.random.Generator`'s raw 64-bit words.

NumPy's own uniform and normal samplers cost about 3 and 9 ns per value on the 2-core machines
this runs on; at D=400, H=20 that is 75 and 220 us per update, more than the rest of the update.
These compiled loops turn raw words into values in vectorised code instead. They draw from the
caller's generator, so seeds stay explicit and runs reproducible.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_TWO32 = 4294967296.0
_LN2 = 0.6931471805599453
_HALF_PI = 1.5707963267948966


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _uniform_from_bits(raw, half_width, out):
    # Each 64-bit word gives two 32-bit uniforms: 2**-32 resolution is far below any speed
    # that matters, and drawing half as many words halves the cost.
    o = out.reshape(-1)
    scale = 2.0 * half_width / _TWO32
    for i in range(raw.shape[0]):
        r = np.int64(raw[i] >> np.uint64(1))  # 63 bits, so the conversion stays signed
        hi = r >> 31
        lo = r & 0x7FFFFFFF
        o[2 * i] = hi * scale - half_width
        o[2 * i + 1] = lo * (2.0 * scale) - half_width
    return out


def _draw(kernel, rng: np.random.Generator, param: float, shape: tuple[int, ...]) -> np.ndarray:
    """Run a two-values-per-word kernel on enough raw words for ``shape`` (odd sizes too)."""
    out = np.empty(shape)
    n = out.size
    raw = rng.bit_generator.random_raw((n + 1) // 2)
    if n % 2:
        tmp = np.empty(n + 1)
        kernel(raw, param, tmp)
        out.reshape(-1)[:] = tmp[:n]
        return out
    return kernel(raw, param, out)


def uniform(rng: np.random.Generator, half_width: float, shape: tuple[int, ...]) -> np.ndarray:
    """Uniform draws in [-half_width, half_width) of the given shape (float64, C order)."""
    return _draw(_uniform_from_bits, rng, half_width, shape)


@nb.njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def _normal_from_bits(raw, sigma, out):
    """Box-Muller: each raw word gives two independent N(0, sigma^2) draws.

    The high 32 bits give the radius (u in (0, 1), so the tails reach 6.66 sigma), the low 32 the
    angle. log and sin/cos are polynomials, exact to about 1e-12, so the loop vectorises.
    """
    n = raw.shape[0]
    o = out.reshape(-1)
    u = np.empty(n)
    v = np.empty(n)
    for i in range(n):
        r = np.int64(raw[i] >> np.uint64(1))
        u[i] = ((r >> 31) + 0.5) * (1.0 / _TWO32)
        v[i] = (r & 0x7FFFFFFF) * (2.0 / _TWO32)
    bits = u.view(np.int64)
    e = np.empty(n)
    for i in range(n):  # u = m * 2**e with m in [1, 2)
        b = bits[i]
        e[i] = ((b >> 52) & 0x7FF) - 1023
        bits[i] = (b & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000
    m = bits.view(np.float64)
    for i in range(n):
        mi = m[i]
        ei = e[i]
        big = mi > 1.4142135623730951
        mi = mi * 0.5 if big else mi
        ei = ei + 1.0 if big else ei
        s = (mi - 1.0) / (mi + 1.0)  # log m = 2 atanh(s), |s| <= 0.172
        s2 = s * s
        p = 1.0 / 13.0
        p = p * s2 + 1.0 / 11.0
        p = p * s2 + 1.0 / 9.0
        p = p * s2 + 1.0 / 7.0
        p = p * s2 + 1.0 / 5.0
        p = p * s2 + 1.0 / 3.0
        p = p * s2 + 1.0
        log_u = 2.0 * s * p + ei * _LN2
        radius = sigma * np.sqrt(-2.0 * log_u)
        # angle 2 pi v = quadrant * pi/2 + phi, phi in [0, pi/2)
        q = v[i] * 4.0
        quad = np.int64(q)
        phi = (q - quad) * _HALF_PI
        f2 = phi * phi
        sn = -1.0 / 6227020800.0
        sn = sn * f2 + 1.0 / 39916800.0
        sn = sn * f2 - 1.0 / 362880.0
        sn = sn * f2 + 1.0 / 5040.0
        sn = sn * f2 - 1.0 / 120.0
        sn = sn * f2 + 1.0 / 6.0
        sn = phi - phi * f2 * sn
        cs = 1.0 / 87178291200.0
        cs = cs * f2 - 1.0 / 479001600.0
        cs = cs * f2 + 1.0 / 3628800.0
        cs = cs * f2 - 1.0 / 40320.0
        cs = cs * f2 + 1.0 / 720.0
        cs = cs * f2 - 1.0 / 24.0
        cs = cs * f2 + 0.5
        cs = 1.0 - f2 * cs
        # rotate (cos phi, sin phi) by quad * 90 degrees
        x = cs if quad == 0 else (-sn if quad == 1 else (-cs if quad == 2 else sn))
        y = sn if quad == 0 else (cs if quad == 1 else (-sn if quad == 2 else -cs))
        o[2 * i] = radius * x
        o[2 * i + 1] = radius * y
    return out


def normal(rng: np.random.Generator, sigma: float, shape: tuple[int, ...]) -> np.ndarray:
    """N(0, sigma^2) draws of the given shape (float64, C order)."""
    return _draw(_normal_from_bits, rng, sigma, shape)
