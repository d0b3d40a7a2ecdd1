"""Sampling a domain: scrambled Sobol points over the main box, shells and pins."""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from scipy.stats import qmc

from ..util.errors import ClaimError
from .context import Settings
from .domains import DOUBLE_GAP, Band, Domain, Var, as_column
from .precise import PrecisePoint

__all__ = []


def _main_values(var: Var, u: np.ndarray) -> np.ndarray:
    lo, hi = var.typical_bounds()
    if var.log:
        return np.exp(np.log(lo)[:, None] + (np.log(hi) - np.log(lo))[:, None] * u)
    return lo[:, None] + (hi - lo)[:, None] * u


def _band_values(var: Var, band: Band, u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    lo_c, hi_c = var.closed_bounds()
    sign = np.where(rng.random(u.shape) < 0.5, -1.0, 1.0)
    llo, lhi = math.log(band.lo), math.log(band.hi)
    m = np.exp(llo + (lhi - llo) * u)
    if band.kind == "gap":
        c = ((var.hi + var.lo) / 2)[:, None]
        h = ((var.hi - var.lo) / 2)[:, None]
        llo, lhi = math.log(max(band.lo, var.gap, DOUBLE_GAP)), math.log(max(band.hi, var.gap, DOUBLE_GAP))
        g = np.exp(llo + (lhi - llo) * u)
        vals = c + sign * h * np.sqrt(1 - g)
    elif band.kind == "magnitude":
        vals = sign * m
    else:
        raise ClaimError(f"band kind {band.kind!r}; valid: gap, magnitude")
    return np.clip(vals, lo_c[:, None], hi_c[:, None])


def _axes_mask(band: Band, n_comp: int, N: int, rng: np.random.Generator) -> np.ndarray:
    if band.axes == "all":
        return np.ones((n_comp, N), dtype=bool)
    if band.axes == "any":
        mask = rng.random((n_comp, N)) < 0.5
        none = ~mask.any(axis=0)
        mask[rng.integers(0, n_comp, size=N)[none], np.nonzero(none)[0]] = True
        return mask
    mask = np.zeros((n_comp, N), dtype=bool)
    mask[list(band.axes), :] = True
    return mask


def sample_domain(domain: Domain, settings: Settings, log2: int | None = None, seed_offset: int = 0) -> dict:
    """All sample groups: {"main": X, "shell:<name>": X, "pin:<name>": X} (columns are points)."""
    n_x = domain.size
    groups: dict[str, np.ndarray] = {}
    m_main = settings.samples_log2 if log2 is None else log2
    seed = settings.seed + 7919 * seed_offset

    def draw(m: int, s: int) -> np.ndarray:
        return qmc.Sobol(n_x, scramble=True, rng=np.random.default_rng(s)).random_base2(m).T

    def assemble(u: np.ndarray, bands: Mapping[str, Band], rng) -> np.ndarray:
        rows, i = [], 0
        for var in domain.variables:
            ui = u[i : i + var.size]
            vals = _main_values(var, ui)
            if var.name in bands:
                band = bands[var.name]
                mask = _axes_mask(band, var.size, u.shape[1], rng)
                vals = np.where(mask, _band_values(var, band, ui, rng), vals)
            rows.append(vals)
            i += var.size
        return np.vstack(rows)

    groups["main"] = assemble(draw(m_main, seed), {}, None)
    for k, sh in enumerate(domain.shells):
        m = sh.log2 if sh.log2 is not None else min(settings.shell_log2, m_main)
        rng = np.random.default_rng(seed + 101 + k)
        groups[f"shell:{sh.name}"] = assemble(draw(m, seed + 1 + k), sh.bands, rng)
    offsets = {}
    i = 0
    for var in domain.variables:
        offsets[var.name] = (i, var.size)
        i += var.size
    for p in domain.pins:
        if p.gaps:
            continue  # a barrier-near pin: ball arithmetic only (deep_points)
        base = p.base or tuple(groups)
        n = p.n or settings.pin_n
        cols = []
        for b in base:
            key = b if b in groups else f"shell:{b}"
            if key not in groups:
                continue
            cols.append(groups[key][:, :n].copy())
        X = np.hstack(cols) if cols else np.zeros((n_x, 0))
        for name, value in p.values.items():
            j, sz = offsets[name]
            X[j : j + sz, :] = as_column(value, sz, f"pin '{p.name}' value of '{name}'")[:, None]
        groups[f"pin:{p.name}"] = X
    return groups


def unpack_point(domain: Domain, x: np.ndarray) -> dict:
    out, i = {}, 0
    for var in domain.variables:
        vals = x[i : i + var.size]
        out[var.name] = [float(v) for v in vals] if var.size <= 12 else _summarise(vals)
        i += var.size
    return out


def _summarise(vals: np.ndarray) -> dict:
    return {"n": int(vals.size), "norm": float(np.linalg.norm(vals)), "min": float(vals.min()), "max": float(vals.max()),
            "first": [float(v) for v in vals[:4]]}


def deep_points(domain: Domain, groups: dict, n: int, seed: int) -> dict:
    """Barrier-near points beyond double precision: {"deep:<shell>[+pin:<pin>]": [PrecisePoint, ...]}.

    For every shell whose gap band reaches below ``DOUBLE_GAP`` on an open variable, the shell's first ``n``
    double points get, on the band's axes, gap coordinates ``g`` log-uniform in ``[max(gap, band lo),
    DOUBLE_GAP]`` (same side as the double point); then each pin is applied to a copy of them (pins reach
    z2 = 0 exactly, the barrier-near sampler the region 1e-300 <= g < 1e-12: both together reach failures
    that live at z2 = 0 next to the barrier).
    """
    offsets, i = {}, 0
    for var in domain.variables:
        offsets[var.name] = (i, var.size)
        i += var.size
    out: dict = {}
    rng = np.random.default_rng(seed)
    for p in domain.pins:  # barrier-near pins: exact points beyond double precision (e.g. a witness)
        if not p.gaps or "main" not in groups:
            continue
        x = groups["main"][:, 0].copy()
        for name, value in p.values.items():
            j, sz = offsets[name]
            x[j : j + sz] = as_column(value, sz, f"pin '{p.name}' value of '{name}'")
        gaps = {}
        for name, comps in p.gaps.items():
            var = domain[name]
            j0, _ = offsets[name]
            c, h = (var.hi + var.lo) / 2, (var.hi - var.lo) / 2
            for k, g in comps.items():
                gaps[j0 + int(k)] = (1, float(g))
                x[j0 + int(k)] = c[int(k)] + h[int(k)] * math.sqrt(1.0 - float(g))
        out[f"deep:pin:{p.name}"] = [PrecisePoint(x, gaps)]
    for sh in domain.shells:
        X = groups.get(f"shell:{sh.name}")
        if X is None or X.shape[1] == 0:
            continue
        deep_bands = {k: b for k, b in sh.bands.items()
                      if b.kind == "gap" and domain[k].is_open and max(domain[k].gap, b.lo) < DOUBLE_GAP}
        if not deep_bands:
            continue
        m = min(n, X.shape[1])
        pts = []
        for col in range(m):
            x = X[:, col].copy()
            gaps = {}
            for name, band in deep_bands.items():
                var = domain[name]
                j0, sz = offsets[name]
                mask = _axes_mask(band, sz, 1, rng)[:, 0]
                llo, lhi = math.log(max(var.gap, band.lo)), math.log(DOUBLE_GAP)
                c, h = (var.hi + var.lo) / 2, (var.hi - var.lo) / 2
                for k in np.nonzero(mask)[0]:
                    g = float(math.exp(llo + (lhi - llo) * rng.random()))
                    side = 1 if x[j0 + k] >= c[k] else -1
                    gaps[j0 + int(k)] = (side, g)
                    x[j0 + k] = c[k] + side * h[k] * math.sqrt(1.0 - g)
            pts.append(PrecisePoint(x, gaps))
        out[f"deep:{sh.name}"] = pts
        for p in domain.pins:
            if p.gaps or (p.base is not None and sh.name not in p.base):
                continue
            if any(k in deep_bands for k in p.values):
                continue  # a pin on the deep variable itself would undo the gap coordinate
            cp = []
            for q in pts[: max(1, m // 2)]:
                x = q.x.copy()
                for name, value in p.values.items():
                    j, sz = offsets[name]
                    x[j : j + sz] = as_column(value, sz, f"pin '{p.name}' value of '{name}'")
                cp.append(PrecisePoint(x, dict(q.gaps)))
            out[f"deep:{sh.name}+pin:{p.name}"] = cp
    return out
