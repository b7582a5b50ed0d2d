"""The falloff of a zone: its weight and its slope, once for the warp, the kernel and the fit.

A zone moves a point inside it with the weight ``f(s)`` of the point's normalised distance
``s`` from the centre (0 at the centre, 1 at the boundary, ``f = 0`` for ``s >= 1``). Every
kind is a polynomial in ``t = 1 - s`` clipped to ``[0, 1]``:

* ``linear``: ``f = t``;
* ``smoothstep``: ``f = t^2 (3 - 2 t)``, ``C1`` at the boundary;
* ``wendland``: ``f = t^4 (4 s + 1)`` (Wendland's ``C2`` function), ``C2`` at the boundary.

:func:`weight_of_t` is the one formula: :func:`falloff_weight` and :func:`weight_and_slope`
(numpy, the warp and the fit) and the compiled loops of :mod:`app.deform._kernel` (numba,
per point) all evaluate it, so the fast kernel and its references agree bit for bit.
"""

from __future__ import annotations

import numpy as np

from app.deform._arrays import unique

FALLOFFS = ("linear", "smoothstep", "wendland")
FALLOFF_CODES = {name: k for k, name in enumerate(FALLOFFS)}
LINEAR, SMOOTHSTEP, WENDLAND = 0, 1, 2


def weight_of_t(code, t):
    """The falloff weight of kind ``code`` (index into :data:`FALLOFFS`) at ``t = 1 - s``.

    ``t`` is a float or an array, already clipped to ``[0, 1]``. Plain arithmetic, so that
    numba compiles the same expression into the kernel's loops.
    """
    if code == LINEAR:
        return t
    if code == SMOOTHSTEP:
        return t * t * (3.0 - 2.0 * t)
    return t**4 * (4.0 * (1.0 - t) + 1.0)


def slope_of_t(code, t: np.ndarray) -> np.ndarray:
    """``df/ds`` of kind ``code`` at ``t = 1 - s`` (an array clipped to ``[0, 1]``; 0 at
    ``t = 0``, i.e. outside the zone)."""
    if code == LINEAR:
        return np.where(t > 0, -1.0, 0.0)
    if code == SMOOTHSTEP:
        return -6.0 * t * (1.0 - t)
    return -20.0 * t**3 * (1.0 - t)


def _code(kind: str) -> int:
    try:
        return FALLOFF_CODES[kind]
    except (KeyError, TypeError):
        raise ValueError(f"unknown falloff {kind!r}; expected one of {FALLOFFS}") from None


def falloff_weight(kind: str, s: np.ndarray) -> np.ndarray:
    """Falloff of the normalised distance ``s`` (0 at the centre, 1 at the boundary).

    Parameters
    ----------
    kind : {"linear", "smoothstep", "wendland"}
    s : (...) float

    Returns
    -------
    (...) float
        The weight, 0 for ``s >= 1``.
    """
    code = _code(kind)
    return weight_of_t(code, np.clip(1.0 - s, 0.0, 1.0))


def falloff_slope(kind: str, s: np.ndarray) -> np.ndarray:
    """The derivative ``df/ds`` of :func:`falloff_weight` (0 for ``s >= 1``), shape of ``s``."""
    code = _code(kind)
    return slope_of_t(code, np.clip(1.0 - s, 0.0, 1.0))


def weight_and_slope(
    codes: np.ndarray, s: np.ndarray, slope: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """Falloff ``f(s)`` and ``df/ds`` of a mix of kinds (``s < 1``; both 0 beyond).

    Parameters
    ----------
    codes : (E,) int
        Kind of each entry (index into :data:`FALLOFFS`).
    s : (E,) float
        Normalised distances.
    slope : bool
        Also compute ``df/ds`` (else ``None`` is returned for it).

    Returns
    -------
    f, df : (E,) float
    """
    t = np.clip(1.0 - s, 0.0, 1.0)
    f = np.empty_like(s)
    df = np.empty_like(s) if slope else None
    for k in unique(codes):
        sel = codes == k
        tk = t[sel]
        f[sel] = weight_of_t(k, tk)
        if df is not None:
            df[sel] = slope_of_t(k, tk)
    return f, df
