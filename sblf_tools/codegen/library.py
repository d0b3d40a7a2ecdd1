"""Loading a compiled library (ABI checks) and calling its generated functions with the checks ``external`` lacks."""

from __future__ import annotations

import ctypes
from pathlib import Path

import casadi as ca
import numpy as np

from .compiler import LIB_NAME

__all__ = ["CompiledLibrary", "CheckedFunction"]


_VOIDP = ctypes.c_void_p


_LL = ctypes.c_longlong


_ROLLOUT_ARGTYPES = [
    _VOIDP, _VOIDP, _LL, _LL, ctypes.c_double, _LL, ctypes.c_int, ctypes.c_double,
    _LL, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP,
    _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP,
]  # fmt: skip
# sblf_rollout_sampled: the same, then noise, n_noise, sample_every, Tc
_ROLLOUT_SAMPLED_ARGTYPES = _ROLLOUT_ARGTYPES + [_VOIDP, _LL, _LL, ctypes.c_double]
# sblf_rollout_batch(n_runs, n_threads, x0s, ps, noises, n_noise, sample_every, Tc, n_steps, dt, store_every,
#   stop_on_barrier, limit, capacity, k_store, x_store, ratio_store, tau_store, n_stored, x_last, k_last,
#   max_ratio, max_ratio_k, max_abs_tau, first_violation_k, flag, flag_index, rc)
_ROLLOUT_BATCH_ARGTYPES = [
    _LL, ctypes.c_int, _VOIDP, _VOIDP, _VOIDP, _LL, _LL, ctypes.c_double, _LL, ctypes.c_double, _LL, ctypes.c_int,
    ctypes.c_double, _LL, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP,
    _VOIDP, _VOIDP, _VOIDP,
]  # fmt: skip


ROLLOUT_ERRORS = {
    1: "an argument is out of range",
    2: "x0 or p is not finite",
    3: "out of memory",
    4: "a generated function reported failure",
    5: "more rows to store than the buffer holds",
}


def as_pointer(a: np.ndarray) -> int:
    return a.ctypes.data


class CompiledLibrary:
    """A loaded build: ``path`` (cache entry), ``manifest``, ``built`` (compiled in this call).

    Loading refuses a library whose ``casadi_real`` is not an 8-byte double or whose
    ``casadi_int`` is not 8 bytes (CasADi's ``external`` would load it and return garbage), or
    whose state dimension disagrees with the manifest.
    """

    def __init__(self, path: Path, manifest: dict, built: bool = False):
        self.path = Path(path)
        self.manifest = manifest
        self.built = built
        self.key = manifest["hash"]
        self.so_path = self.path / manifest["library"]
        self.program = self.path / manifest["program"]
        self.dll = ctypes.CDLL(str(self.so_path))
        self._check_abi()
        self.rollout = self.dll.sblf_rollout
        self.rollout.argtypes = _ROLLOUT_ARGTYPES
        self.rollout.restype = ctypes.c_int
        self.rollout_sampled = self.dll.sblf_rollout_sampled
        self.rollout_sampled.argtypes = _ROLLOUT_SAMPLED_ARGTYPES
        self.rollout_sampled.restype = ctypes.c_int
        self.rollout_batch = self.dll.sblf_rollout_batch
        self.rollout_batch.argtypes = _ROLLOUT_BATCH_ARGTYPES
        self.rollout_batch.restype = ctypes.c_int
        self._functions: dict[str, CheckedFunction] = {}

    def _check_abi(self) -> None:
        def int_symbol(name: str) -> int:
            fn = getattr(self.dll, name)
            fn.argtypes = []
            fn.restype = ctypes.c_int
            return int(fn())

        real = int_symbol(f"{LIB_NAME}_casadi_real_size")
        if real != 8:
            raise RuntimeError(
                f"{self.so_path}: casadi_real is {real} bytes, expected 8 (double); refusing to load it "
                f"(its functions would read and write doubles as another type and return garbage)"
            )
        integer = int_symbol(f"{LIB_NAME}_casadi_int_size")
        if integer != ctypes.sizeof(ctypes.c_longlong):
            raise RuntimeError(
                f"{self.so_path}: casadi_int is {integer} bytes, expected 8 (long long); refusing to load it"
            )
        n = int_symbol("sblf_n_states")
        if n != self.manifest["model"]["n_states"]:
            want = self.manifest["model"]["n_states"]
            raise RuntimeError(f"{self.so_path}: {n} states, but its manifest says {want}")

    @property
    def n_states(self) -> int:
        return int(self.manifest["model"]["n_states"])

    @property
    def n_p(self) -> int:
        return int(self.manifest["model"]["n_p"])

    def function_names(self) -> list[str]:
        return [n for n, f in self.manifest["functions"].items() if f["kind"] == "casadi"]

    def function(self, name: str) -> "CheckedFunction":
        """A generated Function by name, loaded with ``casadi.external`` behind input checks."""
        if name not in self._functions:
            spec = self.manifest["functions"].get(name)
            if spec is None or spec["kind"] != "casadi":
                valid = ", ".join(self.function_names())
                raise KeyError(f"{name!r} is not a generated function of {self.so_path}; valid: {valid}")
            self._functions[name] = CheckedFunction(name, self.so_path, spec)
        return self._functions[name]


class CheckedFunction:
    """A generated Function called through ``casadi.external`` with the checks it lacks.

    Each input must have exactly its port's shape (a column ``(n, 1)`` also accepts ``(n,)``, a
    scalar also ``()``): no broadcasting of scalars, no row vectors. Every input must be finite.
    Outputs are dense numpy arrays (columns as 1-D); a tuple when there are several.
    """

    def __init__(self, name: str, so_path: Path, spec: dict):
        self.name = name
        self.spec = spec
        self.ext = ca.external(name, str(so_path))
        self.in_names = [p["name"] for p in spec["inputs"]]
        self.out_names = [p["name"] for p in spec["outputs"]]
        got = [self.ext.name_in(i) for i in range(self.ext.n_in())]
        if got != self.in_names:
            raise RuntimeError(f"{name} in {so_path}: inputs {got} but the manifest says {self.in_names}")

    def _check(self, port: dict, value) -> ca.DM:
        rows, cols = port["shape"]
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"{self.name}: input '{port['name']}' must be numeric, got {value!r}") from None
        ok = arr.shape == (rows, cols) or (cols == 1 and arr.shape == (rows,)) or (rows * cols == 1 and arr.shape == ())
        if not ok:
            want = f"({rows},) or ({rows}, 1)" if cols == 1 else f"({rows}, {cols})"
            raise ValueError(
                f"{self.name}: input '{port['name']}' must have shape {want}, got {arr.shape} "
                f"(casadi.external would broadcast a scalar or accept a transposed vector silently)"
            )
        finite = np.isfinite(arr).ravel(order="F")
        if not finite.all():
            i = int(np.argmin(finite))
            raise ValueError(
                f"{self.name}: input '{port['name']}'[{i}] = {float(arr.ravel(order='F')[i])!r} is not finite; "
                f"valid: finite numbers (the generated code would propagate it silently)"
            )
        return ca.DM(arr.reshape(rows, cols, order="F"))

    def __call__(self, *args):
        if len(args) != len(self.in_names):
            ports = ", ".join(self.in_names)
            raise TypeError(f"{self.name} takes {len(self.in_names)} inputs ({ports}), got {len(args)}")
        dms = [self._check(port, a) for port, a in zip(self.spec["inputs"], args)]
        outs = self.ext.call(dms)
        res = []
        for port, o in zip(self.spec["outputs"], outs):
            arr = np.asarray(ca.densify(o).full(), dtype=float)
            res.append(arr[:, 0].copy() if port["shape"][1] == 1 else arr)
        return res[0] if len(res) == 1 else tuple(res)
