"""The hand-written C loop of bench_simulate.py (``hand_loop.c``): its data file, its two builds, a ctypes handle."""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import numpy as np

from sblf_tools.codegen import find_compiler
from sblf_tools.codegen.compiler import FAST_CFLAGS
from sblf_tools.model.vessel import CYBERSHIP_II, PARAMETER_SETS

__all__ = ["HAND_C", "PLAIN_FLAGS", "FAST_FLAGS", "write_hand_data", "HandLoop"]

HAND_C = Path(__file__).resolve().parent / "hand_loop.c"

# plain: what a careful C programmer ships by default (ISO C, -O2, no fast-math; -fPIC for the shared object).
PLAIN_FLAGS = ("-std=c99", "-O2", "-fPIC")
# fast: the same flags as sblf_tools' opt-in fast mode (FAST_CFLAGS, justified in codegen/compiler.py), so that
# c_fast / hand_c_fast compares the two codes, not two flag sets; -DHAND_SIMD_EXP declares libmvec's vector exp.
FAST_FLAGS = ("-std=c99", "-fPIC", *FAST_CFLAGS, "-DHAND_SIMD_EXP")

_DAMPING = ("Xu", "X_absu_u", "Xuuu", "Yv", "Y_absv_v", "Y_absr_v", "Yr", "Y_absv_r", "Y_absr_r",
            "Nv", "N_absv_v", "N_absr_v", "Nr", "N_absv_r", "N_absr_r")


def write_hand_data(path: Path, scenario, centres: np.ndarray, x0: np.ndarray) -> None:
    """The numbers of the scenario in hand_loop.c's format: one record per line, ``name count values...``.

    The same sources as NumpyClosedLoop: the scenario (gains, barrier, NN), the layer's centres, Cybership II's
    coefficients (vessel.CYBERSHIP_II) and M of the scenario's parameter set, inverted by numpy.
    """
    sc = scenario
    M = PARAMETER_SETS[sc.parameter_set]()
    nodes = tuple(int(n) for n in sc.nodes)
    l = max(nodes)
    c = CYBERSHIP_II
    records = [
        ("hand_loop_data_v1", []),
        ("nodes", [l, *nodes]),
        ("centres", np.asarray(centres, float)[:l].ravel()),  # row-major l x 12
        ("width", [sc.width]),
        ("gamma", sc.gamma),
        ("sigma", sc.sigma),
        ("K1", np.asarray(sc.K1, float).ravel()),  # row-major
        ("K2", np.asarray(sc.K2, float).ravel()),
        ("Nb", sc.Nb),
        ("pinv_delta", [sc.pinv_delta]),
        ("Minv", np.linalg.inv(M).ravel()),
        ("M_m11_m22_m23", [M[0, 0], M[1, 1], M[1, 2]]),
        ("damping", [getattr(c, name) for name in _DAMPING]),
        ("x0", x0),
    ]
    lines = [f"{name} {len(vals)} " + " ".join(repr(float(v)) for v in vals) for name, vals in records]
    path.write_text("\n".join(lines) + "\n")


class HandLoop:
    """hand_loop.c compiled with ``flags`` into ``out_dir`` and loaded with the model of ``data_file``."""

    def __init__(self, out_dir: Path, flags, data_file: Path, tag: str):
        cc = find_compiler()
        if cc is None:
            raise RuntimeError("no C compiler")
        so = Path(out_dir) / f"hand_loop_{tag}.so"
        self.command = [*cc.argv, *flags, "-shared", str(HAND_C), "-o", str(so), "-lm"]
        subprocess.run(self.command, check=True, capture_output=True, text=True)
        lib = ctypes.CDLL(str(so))
        lib.hand_load.restype = ctypes.c_void_p
        lib.hand_load.argtypes = [ctypes.c_char_p]
        lib.hand_free.argtypes = [ctypes.c_void_p]
        lib.hand_n_states.argtypes = [ctypes.c_void_p]
        dp = ctypes.POINTER(ctypes.c_double)
        lib.hand_rollout.restype = ctypes.c_longlong
        lib.hand_rollout.argtypes = [ctypes.c_void_p, dp, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_double, dp,
                                     dp]
        lib.hand_rhs.argtypes = [ctypes.c_void_p, ctypes.c_double, dp, dp]
        self.lib = lib
        self.model = lib.hand_load(str(data_file).encode())
        if not self.model:
            raise RuntimeError(f"hand_loop.c could not read {data_file}")
        self.n = lib.hand_n_states(self.model)
        self.max_ratio = np.zeros(3)

    @staticmethod
    def _p(a: np.ndarray):
        return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def rk4(self, x0: np.ndarray, n: int, dt: float, k0: int = 0) -> np.ndarray:
        x0 = np.ascontiguousarray(x0, dtype=np.float64)
        out = np.empty(self.n)
        done = self.lib.hand_rollout(self.model, self._p(x0), k0, n, dt, self._p(out), self._p(self.max_ratio))
        if done != n:
            raise RuntimeError(f"hand loop stopped after {done} of {n} steps (non-finite state)")
        return out

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float64)
        out = np.empty(self.n)
        self.lib.hand_rhs(self.model, float(t), self._p(x), self._p(out))
        return out
