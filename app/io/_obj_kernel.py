"""The OBJ reader's inner loops, compiled with numba: one pass over the bytes of each kind of
record, no Python object per number.

Numbers are parsed exactly: a decimal is an integer mantissa and a power of ten, and when the
mantissa is below 2**53 and the power within 10**22, one multiplication or division of two
exact doubles is correctly rounded (Clinger's fast path, what ``strtod`` does first), so the
result is the double ``float()`` gives. A number outside that path is flagged and the caller
parses it with ``float()``. Anything unexpected returns the index of its line, and the caller
falls back to the line-by-line reader, which names the problem.
"""

from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a pinned dependency
    numba = None  # type: ignore[assignment]

POW10 = 10.0 ** np.arange(23)


def _jit(fn):
    return numba.njit(cache=True, nogil=True)(fn) if numba is not None else fn


def _jit_inline(fn):
    return numba.njit(cache=True, nogil=True, inline="always")(fn) if numba is not None else fn


@_jit_inline
def _is_space(c):
    return c == 32 or c == 9 or c == 13 or c == 11 or c == 12


@_jit_inline
def _float_at(buf, pos, end, pow10):
    """(value, next position, status): status 0 ok, 1 parse it with float(), 2 not a number,
    3 no number before the end of the line (or a comment)."""
    while pos < end and _is_space(buf[pos]):
        pos += 1
    if pos >= end or buf[pos] == 35:
        return 0.0, pos, 3
    negative = False
    c = buf[pos]
    if c == 45 or c == 43:
        negative = c == 45
        pos += 1
    mantissa = 0
    digits = 0
    any_digit = False
    frac = 0
    seen_dot = False
    status = 0
    while pos < end:
        c = buf[pos]
        if 48 <= c <= 57:
            any_digit = True
            if digits > 0 or c != 48:
                if digits < 18:
                    mantissa = mantissa * 10 + (c - 48)
                    digits += 1
                    if seen_dot:
                        frac += 1
                else:
                    status = 1  # too many significant digits for the fast path
            elif seen_dot:
                frac += 1
            pos += 1
        elif c == 46 and not seen_dot:
            seen_dot = True
            pos += 1
        else:
            break
    if not any_digit:
        return 0.0, pos, 2
    exponent = 0
    if pos < end and (buf[pos] == 101 or buf[pos] == 69):
        pos += 1
        exp_negative = False
        if pos < end and (buf[pos] == 45 or buf[pos] == 43):
            exp_negative = buf[pos] == 45
            pos += 1
        exp_digits = 0
        while pos < end and 48 <= buf[pos] <= 57:
            if exponent < 100000:
                exponent = exponent * 10 + (buf[pos] - 48)
            exp_digits += 1
            pos += 1
        if exp_digits == 0:
            return 0.0, pos, 2
        if exp_negative:
            exponent = -exponent
    if pos < end and not _is_space(buf[pos]) and buf[pos] != 35:
        return 0.0, pos, 2
    power = exponent - frac
    value = float(mantissa)
    if mantissa >= 2**53 or power > 22 or power < -22:
        status = 1
    elif power < 0:
        value = value / pow10[-power]
    else:
        value = value * pow10[power]
    if negative:
        value = -value
    return value, pos, status


@_jit
def parse_float_lines(buf, starts, ends, skip, width, out, slow, pow10):
    """The first ``width`` numbers after the ``skip``-byte key of each line into ``out``
    ((n, width) float64); ``slow`` (n, width) flags those for ``float()``. Returns -1, or the
    index of a line that needs the line-by-line reader."""
    for i in range(len(starts)):
        pos = starts[i] + skip
        end = ends[i]
        for k in range(width):
            value, pos, status = _float_at(buf, pos, end, pow10)
            if status >= 2:
                return i
            out[i, k] = value
            slow[i, k] = status == 1
    return -1


@_jit
def count_corners(buf, starts, ends, counts):
    """Corners per face line (tokens after the ``f`` key, up to a comment)."""
    total = 0
    for i in range(len(starts)):
        pos = starts[i] + 1
        end = ends[i]
        n = 0
        while pos < end:
            while pos < end and _is_space(buf[pos]):
                pos += 1
            if pos >= end or buf[pos] == 35:
                break
            n += 1
            while pos < end and not _is_space(buf[pos]):
                pos += 1
        counts[i] = n
        total += n
    return total


@_jit_inline
def _int_at(buf, pos, end):
    """(value, next position, found): an optionally negative integer at ``pos``."""
    negative = False
    if pos < end and buf[pos] == 45:
        negative = True
        pos += 1
    value = 0
    found = False
    while pos < end and 48 <= buf[pos] <= 57:
        value = value * 10 + (buf[pos] - 48)
        found = True
        pos += 1
    return (-value if negative else value), pos, found


@_jit
def parse_face_lines(buf, starts, ends, v, t, n):
    """Each corner's ``v[/t][/n]`` numbers, as written (0 where absent; OBJ counts from 1,
    negatives are relative). Returns -1, or the index of a line the line-by-line reader must
    handle (a bad token, an index 0, a field too many)."""
    c = 0
    for i in range(len(starts)):
        pos = starts[i] + 1
        end = ends[i]
        while pos < end:
            while pos < end and _is_space(buf[pos]):
                pos += 1
            if pos >= end or buf[pos] == 35:
                break
            value, pos, found = _int_at(buf, pos, end)
            if not found or value == 0:
                return i
            v[c] = value
            t[c] = 0
            n[c] = 0
            if pos < end and buf[pos] == 47:
                pos += 1
                if pos < end and buf[pos] != 47:
                    value, pos, found = _int_at(buf, pos, end)
                    if not found or value == 0:
                        return i
                    t[c] = value
                if pos < end and buf[pos] == 47:
                    pos += 1
                    value, pos, found = _int_at(buf, pos, end)
                    if not found or value == 0:
                        return i
                    n[c] = value
            if pos < end and not _is_space(buf[pos]) and buf[pos] != 35:
                return i
            c += 1
    return -1


# line kinds of :func:`split_lines`
OTHER, V, VT, VN, F, COMMENT, BLANK, INDENTED = 0, 1, 2, 3, 4, 5, 6, 7


@_jit
def split_lines(buf, starts, ends, kinds):
    """The non-empty lines of ``buf`` (start, end without the newline) and their kind:
    ``V``/``VT``/``VN``/``F`` records, ``COMMENT``, ``BLANK`` (only spaces), ``INDENTED``
    (text after leading spaces), ``OTHER``. Returns how many lines were found."""
    size = len(buf)
    pos = 0
    count = 0
    while pos < size:
        s = pos
        while pos < size and buf[pos] != 10:
            pos += 1
        e = pos
        pos += 1
        if e == s:
            continue
        c0 = buf[s]
        c1 = buf[s + 1] if s + 1 < e else 10
        c2 = buf[s + 2] if s + 2 < e else 10
        kind = OTHER
        if c0 == 118:  # v
            if _is_space(c1):
                kind = V
            elif c1 == 116 and _is_space(c2):
                kind = VT
            elif c1 == 110 and _is_space(c2):
                kind = VN
        elif c0 == 102 and _is_space(c1):  # f
            kind = F
        elif c0 == 35:
            kind = COMMENT
        elif _is_space(c0):
            kind = BLANK
            for k in range(s, e):
                if not _is_space(buf[k]):
                    kind = INDENTED
                    break
        starts[count] = s
        ends[count] = e
        kinds[count] = kind
        count += 1
    return count
