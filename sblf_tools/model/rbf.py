"""Gaussian RBF network, eqs. (4)-(5): f_j(Z) ~ W_j^T S_j(Z), s_k = exp(-|Z - mu_k|^2 / sigma_k^2)."""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..util.errors import UsageError
from ..util.validation import check_array, check_choice, check_int, check_number, show

CENTRE_KINDS = ("random-pm1", "corners-pm1", "random-box")

__all__ = ["RBFLayer", "CENTRE_KINDS", "make_centres", "build_rbf", "gaussian_basis"]


@dataclass(frozen=True)
class RBFLayer:
    """Centres (l x q), widths (l,) and per-output node counts (each output j uses the first l_j)."""

    centres: np.ndarray
    widths: np.ndarray
    nodes: tuple[int, ...]

    @property
    def n_inputs(self) -> int:
        return self.centres.shape[1]

    @property
    def n_nodes(self) -> int:
        return self.centres.shape[0]

    @property
    def n_weights(self) -> int:
        return int(sum(self.nodes))


def make_centres(kind: str, n_nodes: int, n_inputs: int, seed: int, box=None) -> np.ndarray:
    """Centres with elements +-1 (Sec. IV: "12 x 512 matrices, whose elements are 1 and -1"), or spread.

    ``random-pm1``: each element +-1 drawn from numpy's PCG64 seeded with ``seed``.
    ``corners-pm1``: centre k is corner k of {-1, 1}^q in binary order (element j = +1 iff bit j of k).
    ``random-box`` (not the paper's): element j uniform in [-box_j, box_j] (PCG64, ``seed``), i.e. centres
    spread over the range of the inputs. With +-1 centres every node sits at distance ~10 from Z and the
    basis is rank one to within 1 % along the paper's trajectory (reports/paper/learning.json).
    """
    check_choice(kind, "centre kind", CENTRE_KINDS)
    check_int(n_nodes, "n_nodes", 1)
    check_int(n_inputs, "n_inputs", 1)
    check_int(seed, "seed", 0)
    if kind == "random-box":
        check_array(box, "box", (n_inputs,), lo=0.0,
                    what=f"random-box centres need {n_inputs} half-ranges, each a finite number > 0")
        rng = np.random.default_rng(seed)
        return np.asarray(box, dtype=float) * (2.0 * rng.random((n_nodes, n_inputs)) - 1.0)
    if kind == "random-pm1":
        rng = np.random.default_rng(seed)
        return np.where(rng.random((n_nodes, n_inputs)) < 0.5, -1.0, 1.0)
    if kind == "corners-pm1":
        if n_nodes > 2**n_inputs:
            raise UsageError(f"n_nodes = {n_nodes} is out of range for corners-pm1 centres; valid: n_nodes <= "
                             f"2^n_inputs = {2**n_inputs} (corners of {{-1, 1}}^{n_inputs})")
        k = np.arange(n_nodes)[:, None]
        bits = (k >> np.arange(n_inputs)[None, :]) & 1
        return np.where(bits == 1, 1.0, -1.0)
    raise AssertionError(kind)  # unreachable: check_choice above


def build_rbf(nodes, width: float, centres: str, seed: int, n_inputs: int = 12, box=None) -> RBFLayer:
    """The layer of eqs. (4)-(5): ``nodes`` per output (each >= 1), width sigma > 0, centres of ``centres`` kind."""
    if (isinstance(nodes, (str, bytes)) or not hasattr(nodes, "__len__") or len(nodes) == 0
            or not all(isinstance(n, numbers.Integral) and not isinstance(n, (bool, np.bool_)) and n >= 1
                       for n in nodes)):
        raise UsageError(f"nodes = {show(nodes)} is out of range; valid: a sequence of integers >= 1, one per output")
    check_number(width, "width", lo=0.0)
    nodes = tuple(int(n) for n in nodes)
    n_max = max(nodes)
    return RBFLayer(make_centres(centres, n_max, n_inputs, seed, box), np.full(n_max, float(width)), nodes)


def _check_layer(layer) -> None:
    if not isinstance(layer, RBFLayer):
        raise UsageError(f"layer = {show(layer)} is not valid; valid: an RBFLayer (build_rbf)")
    c = np.asarray(layer.centres)
    if c.ndim != 2 or c.shape[0] < 1 or c.dtype.kind not in "iuf" or not np.all(np.isfinite(c)):
        raise UsageError(f"layer.centres = {show(c)} is not valid; valid: a finite l x q array, l >= 1")
    check_array(layer.widths, "layer.widths", (c.shape[0],), lo=0.0)
    if not layer.nodes or not all(isinstance(n, numbers.Integral) and 1 <= n <= c.shape[0] for n in layer.nodes):
        raise UsageError(f"layer.nodes = {show(layer.nodes)} is out of range; valid: integers in [1, {c.shape[0]}]")


def gaussian_basis(layer: RBFLayer, Z: ca.SX, width=None) -> ca.SX:
    """S(Z) of eq. (5) for all l nodes (l x 1), built once and sliced per output.

    ``width`` (a scalar expression, e.g. a runtime parameter) overrides the layer's widths.
    """
    _check_layer(layer)
    if not isinstance(Z, (ca.SX, ca.MX)) or Z.shape != (layer.n_inputs, 1):
        raise UsageError(f"Z = {show(Z)} is not valid; valid: a {layer.n_inputs}x1 CasADi SX or MX expression")
    if width is not None:
        if isinstance(width, (ca.SX, ca.MX)):
            if width.shape != (1, 1):
                raise UsageError(f"width = {show(width)} is not valid; valid: None, a number > 0 or a 1x1 expression")
        else:
            check_number(width, "width", lo=0.0)
    diff = ca.repmat(Z.T, layer.n_nodes, 1) - ca.DM(layer.centres)
    sq = ca.sum2(diff * diff)
    if width is not None:
        return ca.exp(-sq / width**2)
    return ca.exp(-sq / ca.DM(layer.widths**2))
