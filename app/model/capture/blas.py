"""A switch of numpy's OpenBLAS to one thread in the calling thread (through ctypes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class SingleThreadBlas:
    """Run numpy's OpenBLAS on one thread in this thread, for the duration of a ``with``.

    The fit's dense algebra is small (a few hundred unknowns): with several BLAS threads it
    gains nothing on an idle machine and on a busy one the threads wait for each other, which
    made a 230 x 230 solve 20 times slower than on one thread. ``openblas_set_num_threads_local``
    (OpenBLAS >= 0.3.27) changes the calling thread only, so a UI thread is not affected; when
    the library or the symbol is not there, this does nothing (what threadpoolctl does, without
    the dependency).
    """

    _fn = None
    _looked = False

    @classmethod
    def _function(cls):
        if not cls._looked:
            cls._looked = True
            try:
                import ctypes

                libs = Path(np.__file__).resolve().parent.parent / "numpy.libs"
                for lib in sorted(libs.glob("libscipy_openblas*.so*")):
                    fn = getattr(ctypes.CDLL(str(lib)), "openblas_set_num_threads_local", None)
                    if fn is not None:
                        fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
                        cls._fn = fn
                        break
            except OSError:
                cls._fn = None
        return cls._fn

    def __enter__(self):
        fn = self._function()
        self._old = fn(1) if fn is not None else None
        return self

    def __exit__(self, *exc):
        fn = self._function()
        if fn is not None and self._old is not None:
            fn(max(int(self._old), 1))
        return False
