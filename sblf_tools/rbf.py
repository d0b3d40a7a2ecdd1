"""Gaussian RBF network, eqs. (4)-(5): f_j(Z) ~ W_j^T S_j(Z), s_k = exp(-|Z - mu_k|^2 / sigma_k^2)."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["RBFLayer", "make_centres", "build_rbf", "gaussian_basis"]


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
    if kind == "random-box":
        if box is None or np.shape(box) != (n_inputs,):
            raise ValueError(f"random-box centres need {n_inputs} half-ranges, got {box!r}")
        rng = np.random.default_rng(seed)
        return np.asarray(box, dtype=float) * (2.0 * rng.random((n_nodes, n_inputs)) - 1.0)
    if kind == "random-pm1":
        rng = np.random.default_rng(seed)
        return np.where(rng.random((n_nodes, n_inputs)) < 0.5, -1.0, 1.0)
    if kind == "corners-pm1":
        if n_nodes > 2**n_inputs:
            raise ValueError(f"corners-pm1 has only 2^{n_inputs} centres, asked for {n_nodes}")
        k = np.arange(n_nodes)[:, None]
        bits = (k >> np.arange(n_inputs)[None, :]) & 1
        return np.where(bits == 1, 1.0, -1.0)
    raise ValueError(f"centre kind {kind!r}; valid: random-pm1, corners-pm1, random-box")


def build_rbf(nodes, width: float, centres: str, seed: int, n_inputs: int = 12, box=None) -> RBFLayer:
    nodes = tuple(int(n) for n in nodes)
    n_max = max(nodes)
    return RBFLayer(make_centres(centres, n_max, n_inputs, seed, box), np.full(n_max, float(width)), nodes)


def gaussian_basis(layer: RBFLayer, Z: ca.SX, width=None) -> ca.SX:
    """S(Z) of eq. (5) for all l nodes (l x 1), built once and sliced per output.

    ``width`` (a scalar expression, e.g. a runtime parameter) overrides the layer's widths.
    """
    if Z.shape != (layer.n_inputs, 1):
        raise ValueError(f"Z must be {layer.n_inputs}x1, got {Z.shape}")
    diff = ca.repmat(Z.T, layer.n_nodes, 1) - ca.DM(layer.centres)
    sq = ca.sum2(diff * diff)
    if width is not None:
        return ca.exp(-sq / width**2)
    return ca.exp(-sq / ca.DM(layer.widths**2))
