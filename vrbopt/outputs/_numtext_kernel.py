"""The kernel of :mod:`.numtext`, in the subset of Python that Numba compiles."""

from __future__ import annotations

import math

import numpy as np

_POW10 = np.array([10.0**k for k in range(23)])  # exact in binary64 up to 1e22
_DIGITS = np.frombuffer(b"0123456789", dtype=np.uint8)
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), dtype=np.uint8)  # "00".."99"
_LOG10_2 = 0.30102999566398120
_TIE_GUARD = 2.5e-6  # per rounding of the scaled value (at most 1.11e-6 each; module docstring of numtext)


#: Numba's signature of :func:`format_rows`.
SIGNATURE = ("void(float64[:, ::1], int64[::1], uint8[::1], int64[::1], int64[::1], int64[:, ::1], uint8[::1], "
             "int64[::1], boolean[::1])")


def format_rows(values, layout, pool, label_start, label_len, label_index, out, row_end, failed):
    """Rows of ``values`` (n, k) and labels into ``out``; ``row_end[i]`` is where row i ends and
    ``failed[i]`` marks a row left empty for Python to print (see :func:`.numtext.format_rows`).

    Plain Python, compiled by :func:`.numtext.load_kernel`. One function on purpose: arrays handed
    to a helper cost Numba reference counting per call, which was half the time."""
    digits = np.empty(10, dtype=np.uint8)
    w = 0
    for i in range(values.shape[0]):
        start = w
        ok = True
        for c in range(layout.size):
            if c > 0:
                out[w] = 44  # ','
                w += 1
            j = layout[c]
            if j < 0:
                lab = label_index[-1 - j, i]
                s0 = label_start[lab]
                for b in range(label_len[lab]):
                    out[w + b] = pool[s0 + b]
                w += label_len[lab]
                continue
            x = values[i, j]
            if x == 0.0:
                out[w] = 48
                w += 1
                continue
            a = abs(x)
            if not (2.2250738585072014e-308 <= a <= 1.7976931348623157e308):  # subnormal, NaN, infinite
                ok = False
                break
            # floor(log10(a)) or one less, from the binary exponent (a libm log10 cost 10 ns)
            e = int(math.floor((math.frexp(a)[1] - 1) * _LOG10_2))
            s = 0.0
            roundings = 0
            for _ in range(2):  # s = a 10^(9-e) by exact powers of ten, counting the roundings
                k = 9 - e
                s = a
                roundings = 1
                while k > 22:
                    s *= 1e22
                    k -= 22
                    roundings += 1
                while k < -22:
                    s /= 1e22
                    k += 22
                    roundings += 1
                s = s * _POW10[k] if k >= 0 else s / _POW10[-k]
                if s < 1e10:
                    break
                e += 1
            fl = math.floor(s)
            fr = s - fl
            # each rounding moves s < 1e10 by at most 1e10 * 2^-53 = 1.11e-6
            if s < 1e9 or s >= 1e10 or abs(fr - 0.5) < _TIE_GUARD * roundings:
                ok = False
                break
            m = np.uint64(fl)
            if fr > 0.5:
                m += np.uint64(1)
            if m == np.uint64(10_000_000_000):
                m = np.uint64(1_000_000_000)
                e += 1
            # ten digits as two halves of five: short independent chains of divisions by constants
            hi = np.uint32(m // np.uint64(100_000))
            lo = np.uint32(m - np.uint64(hi) * np.uint64(100_000))
            for o in (0, 5):
                half = hi if o == 0 else lo
                d = half // np.uint32(10_000)
                r = half - d * np.uint32(10_000)
                b2 = 2 * (r // np.uint32(100))
                c2 = 2 * (r % np.uint32(100))
                digits[o] = 48 + d
                digits[o + 1] = _PAIRS[b2]
                digits[o + 2] = _PAIRS[b2 + 1]
                digits[o + 3] = _PAIRS[c2]
                digits[o + 4] = _PAIRS[c2 + 1]
            last = 9  # the last nonzero digit (the first is never zero)
            if lo % np.uint32(10) == 0:
                while digits[last] == 48:
                    last -= 1
            if x < 0:
                out[w] = 45  # '-'
                w += 1
            if 0 <= e < 10:  # fixed notation: the ten digits with the point after digit e, then cut
                for k in range(11):  # a fixed count of byte selects: no branch on e
                    out[w + k] = digits[k] if k <= e else (46 if k == e + 1 else digits[k - 1])
                w += last + 2 if last > e else e + 1
            elif -4 <= e < 0:  # "0.", -e-1 zeros, the digits
                out[w] = 48
                out[w + 1] = 46
                out[w + 2] = 48
                out[w + 3] = 48
                out[w + 4] = 48
                w += 1 - e
                for k in range(10):
                    out[w + k] = digits[k]
                w += last + 1
            else:  # d.ddddddddde+XX
                out[w] = digits[0]
                out[w + 1] = 46
                for k in range(1, 10):
                    out[w + k + 1] = digits[k]
                w += last + 2 if last > 0 else 1
                out[w] = 101  # 'e'
                out[w + 1] = 45 if e < 0 else 43
                e = abs(e)
                w += 2
                if e >= 100:
                    out[w] = _DIGITS[e // 100]
                    w += 1
                out[w] = _DIGITS[(e // 10) % 10]
                out[w + 1] = _DIGITS[e % 10]
                w += 2
        if ok:
            out[w] = 10
            w += 1
        else:
            failed[i] = True
            w = start
        row_end[i] = w
