"""The kernel of :mod:`.numtext`, in the subset of Python that Numba compiles."""

from __future__ import annotations

import math

import numpy as np

_POW10 = np.array([10.0**k for k in range(23)])  # exact in binary64 up to 1e22
_DIGITS = np.frombuffer(b"0123456789", dtype=np.uint8)
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), dtype=np.uint8)  # "00".."99"
_LOG10_2 = 0.30102999566398120


def _exponent_tables():
    """For each biased binary exponent b of a normal double (1..2046): floor(log10(2^(b-1023))),
    one less than or equal to floor(log10(a)) of every a with that exponent, and the power of ten
    above it (correctly rounded) that a reaches when floor(log10(a)) is one more."""
    est = np.zeros(2048, dtype=np.int64)
    above = np.full(2048, np.inf)
    for b in range(1, 2047):
        est[b] = int(math.floor((b - 1023) * _LOG10_2))
        above[b] = float(f"1e{est[b] + 1}")
    return est, above


_EXP_EST, _EXP_ABOVE = _exponent_tables()
_TIE_GUARD = 2.5e-6  # per rounding of the scaled value (at most 1.11e-6 each; module docstring of numtext)


#: Numba's signature of :func:`format_rows`.
SIGNATURE = ("void(float64[:, ::1], int64[::1], uint8[::1], int64[::1], int64[::1], int64[:, ::1], uint8[::1], "
             "int64[::1], boolean[::1])")


_FIXED_1E4 = np.uint64(429_497)  # ceil(2^32 / 1e4)
_LOW32 = np.uint64(0xFFFF_FFFF)
_U32 = np.uint64(32)
_U100 = np.uint64(100)
_U10 = np.uint64(10)

_u = np.uint64  # an index of unsigned type: Numba then leaves out its wraparound of negative indices


def format_rows(values, layout, pool, label_start, label_len, label_index, out, row_end, failed):
    """Rows of ``values`` (n, k) and labels into ``out``; ``row_end[i]`` is where row i ends and
    ``failed[i]`` marks a row left empty for Python to print (see :func:`.numtext.format_rows`).

    Plain Python, compiled by :func:`.numtext.load_kernel`. One function on purpose: arrays handed
    to a helper cost Numba reference counting per call, which was half the time."""
    bits = values.view(np.uint64)
    # each number's bits, place and length in the row before (slot 1 - cur) and this row (cur):
    # a number equal to the one above it (the time, the VRB's yaw, shared heights) is copied
    seen_bits = np.empty((2, layout.size), dtype=np.uint64)
    seen_at = np.empty((2, layout.size), dtype=np.int64)
    seen_len = np.empty((2, layout.size), dtype=np.int64)
    cur = 0
    above = False  # whether the row before was printed here
    w = 0
    for i in range(values.shape[0]):
        start = w
        ok = True
        before = 1 - cur
        for c in range(layout.size):
            if c > 0:
                out[_u(w)] = 44  # ','
                w += 1
            j = layout[_u(c)]
            if j < 0:
                lab = label_index[_u(-1 - j), _u(i)]
                s0 = label_start[_u(lab)]
                for b in range(label_len[_u(lab)]):
                    out[_u(w + b)] = pool[_u(s0 + b)]
                w += label_len[_u(lab)]
                continue
            x = values[_u(i), _u(j)]
            xb = bits[_u(i), _u(j)]
            seen_bits[_u(cur), _u(c)] = xb
            seen_at[_u(cur), _u(c)] = w
            if above and xb == seen_bits[_u(before), _u(c)]:
                # always 17 bytes (a number's room): read before they can be overwritten
                src_at = seen_at[_u(before), _u(c)]
                for k in range(17):
                    out[_u(w + k)] = out[_u(src_at + k)]
                w += seen_len[_u(before), _u(c)]
                seen_len[_u(cur), _u(c)] = seen_len[_u(before), _u(c)]
                continue
            if x == 0.0:
                out[_u(w)] = 48
                w += 1
                seen_len[_u(cur), _u(c)] = 1
                continue
            a = abs(x)
            be = (xb >> np.uint64(52)) & np.uint64(0x7FF)
            if be == 0 or be == 2047:  # subnormal, NaN, infinite
                ok = False
                break
            # floor(log10(a)): a table's estimate from the binary exponent, or one more (a select);
            # where the table's power of ten is inexact, one step up or down after the scaling
            e = _EXP_EST[_u(be)] + (1 if a >= _EXP_ABOVE[_u(be)] else 0)
            s = 0.0
            roundings = 1
            for _ in range(2):  # s = a 10^(9-e) by exact powers of ten, counting the roundings
                k = 9 - e
                roundings = 1
                if 0 <= k <= 22:
                    s = a * _POW10[_u(k)]
                elif -22 <= k < 0:
                    s = a / _POW10[_u(-k)]
                else:
                    s = a
                    while k > 22:
                        s *= 1e22
                        k -= 22
                        roundings += 1
                    while k < -22:
                        s /= 1e22
                        k += 22
                        roundings += 1
                    s = s * _POW10[_u(k)] if k >= 0 else s / _POW10[_u(-k)]
                if s >= 1e10:
                    e += 1
                elif s < 1e9:
                    e -= 1
                else:
                    break
            fl = math.floor(s)
            fr = s - fl
            # each rounding moves s < 1e10 by at most 1e10 * 2^-53 = 1.11e-6
            if s < 1e9 or s >= 1e10 or abs(fr - 0.5) < _TIE_GUARD * roundings:
                ok = False
                break
            m = np.uint64(np.int64(fl))
            if fr > 0.5:
                m += np.uint64(1)
            if m == np.uint64(10_000_000_000):
                m = np.uint64(1_000_000_000)
                e += 1
            out[_u(w)] = 45  # '-', kept only for a negative x: a branch on the sign mispredicts
            w += np.int64(xb >> np.uint64(63))
            # the ten digits go after "0." and -e-1 zeros for -4 <= e < 0, otherwise one byte on
            # (the first p + 1 then move back a byte to make room for the point); "0.000" is
            # written either way, and overwritten by the digits where it does not belong
            small = -4 <= e < 0
            p = e if 0 <= e < 10 else 0
            out[_u(w)] = 48
            out[_u(w + 1)] = 46
            out[_u(w + 2)] = 48
            out[_u(w + 3)] = 48
            out[_u(w + 4)] = 48
            at = w + 1 - (e if small else 0)
            # two halves of five digits, each by fixed-point fractions: h * ceil(2^32 / 1e4) / 2^32
            # is h / 1e4 with a fraction exact enough for two more pairs (every h < 1e5 is tested);
            # written out twice: a loop over the halves was slower
            hi = m // np.uint64(100_000)
            lo = m - hi * np.uint64(100_000)
            y = hi * _FIXED_1E4
            d = _u(at + 0)
            out[d] = np.uint8(48 + (y >> _U32))
            y = (y & _LOW32) * _U100
            pair = _u(2) * (y >> _U32)
            out[d + _u(1)] = _PAIRS[pair]
            out[d + _u(2)] = _PAIRS[pair + _u(1)]
            y = (y & _LOW32) * _U100
            pair = _u(2) * (y >> _U32)
            out[d + _u(3)] = _PAIRS[pair]
            out[d + _u(4)] = _PAIRS[pair + _u(1)]
            y = lo * _FIXED_1E4
            d = _u(at + 5)
            out[d] = np.uint8(48 + (y >> _U32))
            y = (y & _LOW32) * _U100
            pair = _u(2) * (y >> _U32)
            out[d + _u(1)] = _PAIRS[pair]
            out[d + _u(2)] = _PAIRS[pair + _u(1)]
            y = (y & _LOW32) * _U100
            pair = _u(2) * (y >> _U32)
            out[d + _u(3)] = _PAIRS[pair]
            out[d + _u(4)] = _PAIRS[pair + _u(1)]
            last = 9  # the last nonzero digit (the first is never zero)
            if lo % _U10 == _u(0):
                while out[_u(at + last)] == 48:
                    last -= 1
            if small:
                w = at + last + 1
            else:
                for k in range(p + 1):
                    out[_u(w + k)] = out[_u(w + k + 1)]
                out[_u(w + p + 1)] = 46  # '.'
                w += last + 2 if last > p else p + 1
                if not 0 <= e < 10:  # d.ddddddddde+XX
                    out[_u(w)] = 101  # 'e'
                    out[_u(w + 1)] = 45 if e < 0 else 43
                    e = abs(e)
                    w += 2
                    if e >= 100:
                        out[_u(w)] = _DIGITS[_u(e // 100)]
                        w += 1
                    out[_u(w)] = _DIGITS[_u((e // 10) % 10)]
                    out[_u(w + 1)] = _DIGITS[_u(e % 10)]
                    w += 2
            seen_len[_u(cur), _u(c)] = w - seen_at[_u(cur), _u(c)]
        if ok:
            out[_u(w)] = 10
            w += 1
            above = True
            cur = before
        else:
            failed[_u(i)] = True
            w = start
        row_end[_u(i)] = w
