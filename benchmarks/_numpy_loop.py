"""(c) of bench_simulate.py: the paper's closed loop in numpy, written independently of sblf_tools' symbolic code
(from the paper's equations), vectorised over the RBF nodes; a second implementation to time and to check against."""

from __future__ import annotations

import math

import numpy as np

from sblf_tools.model.vessel import CYBERSHIP_II, PARAMETER_SETS


class NumpyClosedLoop:
    """x_dot = F(t, x) of law (20)-(21) (sblf-nn, printed) with the vessel (1), in numpy.

    Implemented from the paper: z1 = eta - eta_d (35); alpha1 = J^T [-(Nb^T Nb - z1^T z1) K1 z1 +
    eta_d_dot] (12); alpha1_dot by the chain rule along eta_dot = J v, differentiated by hand;
    z2 = v - alpha1; S_k = exp(-|Z - mu_k|^2 / w^2), Z = [eta; v; alpha1; alpha1_dot] (5);
    tau = -K2 z2 - Lambda^-1 J^T z1 + W^T S - (z2^T)^+ z1^T K1 z1 sum_i Nb_i^2/(Nb_i^2 - z1_i^2) (20)
    with (z2^T)^+ = z2 / (|z2|^2 + delta); W_j_dot = -gamma_j (S_j z2_j + sigma_j W_j) (21);
    v_dot = M^-1 (tau - C(v) v - D(v) v) (1) with Cybership II's C, D and M (Skjetne et al. 2005).
    The 3-DOF part is scalar Python (small); the NN part is vectorised over the nodes.
    """

    def __init__(self, scenario, centres: np.ndarray):
        sc = scenario
        for what, value, want in (
            ("pinv.mode", sc.pinv_mode, "regularised"),
            ("disturbance.model", sc.disturbance_model, "none"),
            ("reference.kind", sc.reference_kind, "paper-eq35"),
            ("interpretation.eq20_y_denominator", sc.eq20_y_denominator, "y"),
        ):
            if value != want:
                raise ValueError(f"NumpyClosedLoop implements {what} = {want!r} only, got {value!r}")
        c = CYBERSHIP_II
        M = PARAMETER_SETS[sc.parameter_set]()
        self.Minv = np.linalg.inv(M)
        self.m11, self.m22, self.m23 = M[0, 0], M[1, 1], M[1, 2]
        self.c = c
        self.Nb2 = np.asarray(sc.Nb, float) ** 2
        self.Nb2_sum = float(self.Nb2.sum())
        self.K1 = np.asarray(sc.K1, float)
        self.K2 = np.asarray(sc.K2, float)
        self.delta = float(sc.pinv_delta)
        self.nodes = tuple(int(n) for n in sc.nodes)
        l = max(self.nodes)
        self.mu = np.asarray(centres, float)[:l]
        self.mu_sq = np.einsum("ij,ij->i", self.mu, self.mu)
        self.two_mu = 2.0 * self.mu
        self.inv_w2 = 1.0 / sc.width**2
        self.equal = len(set(self.nodes)) == 1
        self.gamma = np.asarray(sc.gamma, float)
        self.gs = self.gamma * np.asarray(sc.sigma, float)
        self.splits = np.cumsum((0,) + self.nodes)
        self.n = 6 + int(sum(self.nodes))

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        c = self.c
        ex, ey, psi, u, vv, r = (float(a) for a in x[:6])
        W = x[6:]
        cp, sp = math.cos(psi), math.sin(psi)
        # eq. (35) and its derivatives
        s05, c05, s11, c11, s1, c1 = (math.sin(0.5 * t), math.cos(0.5 * t), math.sin(1.1 * t), math.cos(1.1 * t),
                                      math.sin(t), math.cos(t))
        ed = (0.5 * s05, 10.0 * c11, 0.5 * math.pi * s1)
        edd = np.array([0.25 * c05, -11.0 * s11, 0.5 * math.pi * c1])
        eddd = np.array([-0.125 * s05, -12.1 * c11, -0.5 * math.pi * s1])
        z1 = np.array([ex - ed[0], ey - ed[1], psi - ed[2]])
        eta_dot = np.array([cp * u - sp * vv, sp * u + cp * vv, r])
        JT = np.array([[cp, sp, 0.0], [-sp, cp, 0.0], [0.0, 0.0, 1.0]])
        dJT = np.array([[-sp, cp, 0.0], [-cp, -sp, 0.0], [0.0, 0.0, 0.0]])  # d(J^T)/dpsi
        # eq. (12) and its exact time derivative
        fac = self.Nb2_sum - z1 @ z1
        K1z1 = self.K1 @ z1
        g = -fac * K1z1 + edd
        alpha1 = JT @ g
        z1_dot = eta_dot - edd
        g_dot = 2.0 * (z1 @ z1_dot) * K1z1 - fac * (self.K1 @ z1_dot) + eddd
        alpha1_dot = r * (dJT @ g) + JT @ g_dot
        z2 = np.array([u, vv, r]) - alpha1
        lam = self.Nb2 - z1 * z1
        # eq. (5): |Z - mu_k|^2 = |Z|^2 - 2 mu_k.Z + |mu_k|^2, one matrix-vector product
        Z = np.concatenate([x[:6], alpha1, alpha1_dot])
        S = np.exp((self.two_mu @ Z - Z @ Z - self.mu_sq) * self.inv_w2)
        # eqs. (20), (21)
        if self.equal:
            W3 = W.reshape(3, -1)
            nn = W3 @ S
            W_dot = (-(self.gamma * z2)[:, None] * S[None, :] - self.gs[:, None] * W3).ravel()
        else:
            nn = np.array([W[self.splits[j]:self.splits[j + 1]] @ S[: self.nodes[j]] for j in range(3)])
            W_dot = np.concatenate([
                -self.gamma[j] * z2[j] * S[: self.nodes[j]] - self.gs[j] * W[self.splits[j]:self.splits[j + 1]]
                for j in range(3)
            ])
        pinv = z2 / (z2 @ z2 + self.delta)
        tau = -self.K2 @ z2 - (JT @ z1) / lam + nn - pinv * ((z1 @ K1z1) * np.sum(self.Nb2 / lam))
        # eq. (1): M v_dot = tau - C(v) v - D(v) v (g = 0, d = 0)
        au, av, ar = abs(u), abs(vv), abs(r)
        Cv = np.array([(-self.m22 * vv - self.m23 * r) * r, self.m11 * u * r,
                       (self.m22 * vv + self.m23 * r) * u - self.m11 * u * vv])
        Dv = np.array([
            (-c.Xu - c.X_absu_u * au - c.Xuuu * u * u) * u,
            (-c.Yv - c.Y_absv_v * av - c.Y_absr_v * ar) * vv + (-c.Yr - c.Y_absv_r * av - c.Y_absr_r * ar) * r,
            (-c.Nv - c.N_absv_v * av - c.N_absr_v * ar) * vv + (-c.Nr - c.N_absv_r * av - c.N_absr_r * ar) * r,
        ])
        v_dot = self.Minv @ (tau - Cv - Dv)
        out = np.empty(self.n)
        out[:3] = eta_dot
        out[3:6] = v_dot
        out[6:] = W_dot
        return out

    def rk4(self, x: np.ndarray, n: int, dt: float, k0: int = 0) -> np.ndarray:
        """``n`` RK4 steps with t_k = k dt (the global indexing of sblf_tools.sim.simulate)."""
        f = self.rhs
        h = dt
        for k in range(k0 + 1, k0 + n + 1):
            t = (k - 1) * dt
            k1 = f(t, x)
            k2 = f(t + h / 2, x + h / 2 * k1)
            k3 = f(t + h / 2, x + h / 2 * k2)
            k4 = f(t + h, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x


def check_numpy_rhs(nl: NumpyClosedLoop, loop, x0: np.ndarray, rng, n: int = 20) -> float:
    """Max norm-wise relative difference of the numpy RHS against the CasADi RHS at perturbed states."""
    worst = 0.0
    for _ in range(n):
        x = x0.copy()
        x[:6] += rng.normal(0.0, 0.05, 6)
        x[6:] = rng.normal(0.0, 0.5, x.size - 6)
        t = float(rng.uniform(0.0, 10.0))
        a = nl.rhs(t, x)
        b = np.asarray(loop.rhs(t, x)).ravel()
        worst = max(worst, float(np.abs(a - b).max() / np.abs(b).max()))
    return worst


