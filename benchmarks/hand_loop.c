/* hand_loop.c: a careful hand-written C99 RK4 loop of the paper's adaptive closed loop, the speed anchor of
 * benchmarks/bench_simulate.py (rows hand_c and hand_c_fast).
 *
 * Written from the paper's equations (Zhao, He, Ge, IEEE TCST 22(4), 2014), transcribing the independent numpy
 * implementation benchmarks/_numpy_loop.py (NumpyClosedLoop), never from sblf_tools' symbolic code:
 *   z1 = eta - eta_d, eta_d of eq. (35);
 *   alpha1 = J^T [-(Nb^T Nb - z1^T z1) K1 z1 + eta_d_dot] (12) and its exact time derivative along eta_dot = J v;
 *   z2 = v - alpha1; Z = [eta; v; alpha1; alpha1_dot]; S_k = exp(-|Z - mu_k|^2 / w^2) (5);
 *   tau = -K2 z2 - Lambda^-1 J^T z1 + W^T S - (z2^T)^+ z1^T K1 z1 sum_i Nb_i^2 / (Nb_i^2 - z1_i^2) (20),
 *     (z2^T)^+ = z2 / (|z2|^2 + delta) (the regularised pseudo-inverse);
 *   W_j_dot = -gamma_j (S_j z2_j + sigma_j W_j) (21);
 *   M v_dot = tau - C(v) v - D(v) v (1), Cybership II's C and D (Skjetne et al. 2005), M^-1 given.
 * Every number (centres, widths, gains, barrier, M^-1, hydrodynamic coefficients, node counts, x0) comes from
 * the data file the benchmark writes (write_hand_data in bench_simulate.py), so this file holds no scenario.
 *
 * Semantics of the loop: step k (k = k0+1 .. k0+n) starts at t = (k-1) dt (a global index, as
 * sblf_tools.simulate); classic RK4, four right-hand-side evaluations per step; after each step the barrier
 * ratios |z1_i|/Nb_i are tracked (max) and the state is checked for finiteness (the run stops at a non-finite
 * state), the minimum a fixed-step loop needs. Results agree with the CasADi backend to rounding (~1e-9
 * relative after 1000 steps of the printed law), not bitwise: the summation orders are this file's own.
 *
 * Builds (bench_simulate.py):
 *   plain: cc -std=c99 -O2 -fPIC -shared hand_loop.c -lm                 (no fast-math, glibc scalar exp)
 *   fast:  cc -std=c99 -O3 -march=native <the fast-math subset of sblf_tools.codegen.compiler.FAST_CFLAGS>
 *          -DHAND_SIMD_EXP -fPIC -shared hand_loop.c -lm                  (glibc's libmvec vector exp)
 * With -DHAND_LOOP_MAIN it is a program: hand_loop DATA N_STEPS DT prints us per step and the final state.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime in the optional main */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#ifdef HAND_SIMD_EXP
/* glibc's libmvec exports vector variants of exp (_ZGV?N?v_exp); its headers declare them only under
 * __FAST_MATH__ (which needs -ffinite-math-only, refused: it would blind the finiteness checks), so the
 * declaration is made here. The compiler then calls the vector exp in the vectorised node loop. */
__attribute__((simd("notinbranch"))) extern double exp(double);
#endif

#define HAND_NQ 12 /* NN inputs: Z = [eta; v; alpha1; alpha1_dot] */
#define HAND_B 8   /* nodes per block of the node loops */

typedef struct {
  int l;          /* nodes in the layer (centres); output j uses the first nodes[j] */
  int lp;         /* l rounded up to a multiple of HAND_B */
  int nodes[3];
  int n;          /* states: 6 + sum(nodes) */
  double *ct;     /* centres transposed, HAND_NQ x lp (row j: element j of every centre; zero padding), unit stride */
  double inv_w2;  /* 1 / width^2 */
  double gamma[3], sigma[3];
  double K1[9], K2[9]; /* row-major */
  double Nb2[3], Nb2_sum, delta;
  double Minv[9];      /* row-major */
  double m11, m22, m23;
  double Xu, X_absu_u, Xuuu, Yv, Y_absv_v, Y_absr_v, Yr, Y_absv_r, Y_absr_r;
  double Nv, N_absv_v, N_absr_v, Nr, N_absv_r, N_absr_r;
  double *x0;
  double *work;   /* scratch: sq/S (lp), the state and the RK4 stages (6 n) */
} hand_model;

/* ------------------------------------------------------------------------------------------------ data file */

/* One record per line: a name, a count, then that many numbers (written with 17 significant digits). */
static int read_record(FILE *f, const char *name, int count, double *out) {
  char got[64];
  int n, i;
  if (fscanf(f, "%63s %d", got, &n) != 2 || strcmp(got, name) != 0 || n != count) return 1;
  for (i = 0; i < n; ++i)
    if (fscanf(f, "%lf", out + i) != 1) return 1;
  return 0;
}

void hand_free(hand_model *m) {
  if (!m) return;
  free(m->ct);
  free(m->x0);
  free(m->work);
  free(m);
}

hand_model *hand_load(const char *path) {
  FILE *f = fopen(path, "r");
  hand_model *m = (hand_model *) calloc(1, sizeof *m);
  double v[16], *centres = 0, w;
  int j, k, ok = 0;
  if (!f || !m) goto done;
  if (read_record(f, "hand_loop_data_v1", 0, v)) goto done;
  if (read_record(f, "nodes", 4, v)) goto done; /* l, nodes[0..2] */
  m->l = (int) v[0];
  for (j = 0; j < 3; ++j) m->nodes[j] = (int) v[1 + j];
  if (m->l < 1 || m->l > 1 << 16) goto done;
  for (j = 0; j < 3; ++j)
    if (m->nodes[j] < 1 || m->nodes[j] > m->l) goto done;
  m->n = 6 + m->nodes[0] + m->nodes[1] + m->nodes[2];
  m->lp = (m->l + HAND_B - 1) / HAND_B * HAND_B;
  centres = (double *) malloc(sizeof(double) * (size_t) m->l * HAND_NQ);
  m->ct = (double *) calloc((size_t) m->lp * HAND_NQ, sizeof(double));
  m->x0 = (double *) malloc(sizeof(double) * (size_t) m->n);
  m->work = (double *) malloc(sizeof(double) * ((size_t) m->lp + 6 * (size_t) m->n));
  if (!centres || !m->ct || !m->x0 || !m->work) goto done;
  if (read_record(f, "centres", m->l * HAND_NQ, centres)) goto done; /* row-major l x 12 */
  for (k = 0; k < m->l; ++k)
    for (j = 0; j < HAND_NQ; ++j) m->ct[j * m->lp + k] = centres[k * HAND_NQ + j];
  if (read_record(f, "width", 1, &w)) goto done;
  m->inv_w2 = 1.0 / (w * w);
  if (read_record(f, "gamma", 3, m->gamma) || read_record(f, "sigma", 3, m->sigma)) goto done;
  if (read_record(f, "K1", 9, m->K1) || read_record(f, "K2", 9, m->K2)) goto done;
  if (read_record(f, "Nb", 3, v)) goto done;
  m->Nb2_sum = 0.0;
  for (j = 0; j < 3; ++j) {
    m->Nb2[j] = v[j] * v[j];
    m->Nb2_sum += m->Nb2[j];
  }
  if (read_record(f, "pinv_delta", 1, &m->delta) || read_record(f, "Minv", 9, m->Minv)) goto done;
  if (read_record(f, "M_m11_m22_m23", 3, v)) goto done;
  m->m11 = v[0]; m->m22 = v[1]; m->m23 = v[2];
  /* Cybership II damping, in this order: Xu X|u|u Xuuu Yv Y|v|v Y|r|v Yr Y|v|r Y|r|r Nv N|v|v N|r|v Nr N|v|r N|r|r */
  if (read_record(f, "damping", 15, v)) goto done;
  m->Xu = v[0]; m->X_absu_u = v[1]; m->Xuuu = v[2];
  m->Yv = v[3]; m->Y_absv_v = v[4]; m->Y_absr_v = v[5]; m->Yr = v[6]; m->Y_absv_r = v[7]; m->Y_absr_r = v[8];
  m->Nv = v[9]; m->N_absv_v = v[10]; m->N_absr_v = v[11]; m->Nr = v[12]; m->N_absv_r = v[13]; m->N_absr_r = v[14];
  if (read_record(f, "x0", m->n, m->x0)) goto done;
  ok = 1;
done:
  if (f) fclose(f);
  free(centres);
  if (!ok) {
    hand_free(m);
    return 0;
  }
  return m;
}

int hand_n_states(const hand_model *m) { return m->n; }

/* ------------------------------------------------------------------------------------------ right-hand side */

static void matvec3(const double *A, const double *x, double *y) {
  int i;
  for (i = 0; i < 3; ++i) y[i] = A[3 * i] * x[0] + A[3 * i + 1] * x[1] + A[3 * i + 2] * x[2];
}

static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* x_dot = F(t, x); sq is scratch of lp entries. Returns nothing: non-finite values propagate to the state. */
static void hand_rhs_impl(const hand_model *m, double t, const double *restrict x, double *restrict xdot,
                          double *restrict sq) {
  const double pi = 3.14159265358979323846;
  const double u = x[3], vv = x[4], r = x[5], psi = x[2];
  const double cp = cos(psi), sp = sin(psi);
  const double s05 = sin(0.5 * t), c05 = cos(0.5 * t), s11 = sin(1.1 * t), c11 = cos(1.1 * t);
  const double s1 = sin(t), c1 = cos(t);
  /* eq. (35): eta_d = (0.5 sin(t/2), 10 cos(1.1 t), pi/2 sin t) and its first three derivatives' use */
  const double ed[3] = {0.5 * s05, 10.0 * c11, 0.5 * pi * s1};
  const double edd[3] = {0.25 * c05, -11.0 * s11, 0.5 * pi * c1};
  const double eddd[3] = {-0.125 * s05, -12.1 * c11, -0.5 * pi * s1};
  double z1[3], eta_dot[3], K1z1[3], g[3], alpha1[3], z1_dot[3], K1z1d[3], g_dot[3], alpha1_dot[3];
  double z2[3], lam[3], Z[HAND_NQ], nn[3], tau[3], Cv[3], Dv[3], rhs3[3], fac, a, pinv_s, bsum, z1Kz1;
  const double *W = x + 6;
  double *Wd = xdot + 6;
  const int lp = m->lp;
  int i, j, k, k0, off;

  z1[0] = x[0] - ed[0]; z1[1] = x[1] - ed[1]; z1[2] = psi - ed[2];
  eta_dot[0] = cp * u - sp * vv; eta_dot[1] = sp * u + cp * vv; eta_dot[2] = r;
  /* eq. (12) */
  fac = m->Nb2_sum - dot3(z1, z1);
  matvec3(m->K1, z1, K1z1);
  for (i = 0; i < 3; ++i) g[i] = -fac * K1z1[i] + edd[i];
  alpha1[0] = cp * g[0] + sp * g[1]; alpha1[1] = -sp * g[0] + cp * g[1]; alpha1[2] = g[2]; /* J^T g */
  /* its exact time derivative: d/dt (J^T g) = r dJ^T/dpsi g + J^T g_dot */
  for (i = 0; i < 3; ++i) z1_dot[i] = eta_dot[i] - edd[i];
  matvec3(m->K1, z1_dot, K1z1d);
  a = 2.0 * dot3(z1, z1_dot);
  for (i = 0; i < 3; ++i) g_dot[i] = a * K1z1[i] - fac * K1z1d[i] + eddd[i];
  alpha1_dot[0] = r * (-sp * g[0] + cp * g[1]) + (cp * g_dot[0] + sp * g_dot[1]);
  alpha1_dot[1] = r * (-cp * g[0] - sp * g[1]) + (-sp * g_dot[0] + cp * g_dot[1]);
  alpha1_dot[2] = g_dot[2];
  z2[0] = u - alpha1[0]; z2[1] = vv - alpha1[1]; z2[2] = r - alpha1[2];
  for (i = 0; i < 3; ++i) lam[i] = m->Nb2[i] - z1[i] * z1[i];

  /* eq. (5): squared distances to every centre, one input at a time over all nodes, in blocks of HAND_B
   * nodes (unit stride, a trip count the vectoriser knows: gcc -O2 vectorises only such loops; the layer is
   * padded to a multiple of HAND_B with centres whose outputs are never used) */
  for (i = 0; i < 6; ++i) Z[i] = x[i];
  for (i = 0; i < 3; ++i) { Z[6 + i] = alpha1[i]; Z[9 + i] = alpha1_dot[i]; }
  for (k0 = 0; k0 < lp; k0 += HAND_B) {
    const double *restrict c = m->ct + k0;
    for (k = 0; k < HAND_B; ++k) { /* the 12 inputs written out: the running sum stays in a register */
      double d, s;
      d = Z[0] - c[k]; s = d * d;
      d = Z[1] - c[lp + k]; s += d * d;
      d = Z[2] - c[2 * lp + k]; s += d * d;
      d = Z[3] - c[3 * lp + k]; s += d * d;
      d = Z[4] - c[4 * lp + k]; s += d * d;
      d = Z[5] - c[5 * lp + k]; s += d * d;
      d = Z[6] - c[6 * lp + k]; s += d * d;
      d = Z[7] - c[7 * lp + k]; s += d * d;
      d = Z[8] - c[8 * lp + k]; s += d * d;
      d = Z[9] - c[9 * lp + k]; s += d * d;
      d = Z[10] - c[10 * lp + k]; s += d * d;
      d = Z[11] - c[11 * lp + k]; s += d * d;
      sq[k0 + k] = s;
    }
  }
  {
    const double s = -m->inv_w2;
#ifdef HAND_SIMD_EXP
#pragma omp simd
#endif
    for (k = 0; k < lp; ++k) sq[k] = exp(s * sq[k]); /* now S */
  }
  /* eqs. (20) NN term and (21), one pass over each output's weights; HAND_B partial sums of W^T S break the
   * dependency chain of one running sum (a different summation order than CasADi's: agreement to rounding) */
  for (j = 0, off = 0; j < 3; off += m->nodes[j], ++j) {
    const double gz = -m->gamma[j] * z2[j], gs = -m->gamma[j] * m->sigma[j];
    const double *restrict Wj = W + off;
    double *restrict Wdj = Wd + off;
    double acc[HAND_B] = {0.0}, total = 0.0;
    const int nj = m->nodes[j], nb = nj - nj % HAND_B;
    for (k0 = 0; k0 < nb; k0 += HAND_B)
      for (k = 0; k < HAND_B; ++k) {
        acc[k] += Wj[k0 + k] * sq[k0 + k];
        Wdj[k0 + k] = gz * sq[k0 + k] + gs * Wj[k0 + k];
      }
    for (k = nb; k < nj; ++k) {
      total += Wj[k] * sq[k];
      Wdj[k] = gz * sq[k] + gs * Wj[k];
    }
    for (k = 0; k < HAND_B; ++k) total += acc[k];
    nn[j] = total;
  }
  /* eq. (20) */
  z1Kz1 = dot3(z1, K1z1);
  bsum = m->Nb2[0] / lam[0] + m->Nb2[1] / lam[1] + m->Nb2[2] / lam[2];
  pinv_s = z1Kz1 * bsum / (dot3(z2, z2) + m->delta);
  {
    double K2z2[3], JTz1[3];
    matvec3(m->K2, z2, K2z2);
    JTz1[0] = cp * z1[0] + sp * z1[1]; JTz1[1] = -sp * z1[0] + cp * z1[1]; JTz1[2] = z1[2];
    for (i = 0; i < 3; ++i) tau[i] = -K2z2[i] - JTz1[i] / lam[i] + nn[i] - z2[i] * pinv_s;
  }
  /* eq. (1): M v_dot = tau - C(v) v - D(v) v */
  {
    const double au = fabs(u), av = fabs(vv), ar = fabs(r);
    Cv[0] = (-m->m22 * vv - m->m23 * r) * r;
    Cv[1] = m->m11 * u * r;
    Cv[2] = (m->m22 * vv + m->m23 * r) * u - m->m11 * u * vv;
    Dv[0] = (-m->Xu - m->X_absu_u * au - m->Xuuu * u * u) * u;
    Dv[1] = (-m->Yv - m->Y_absv_v * av - m->Y_absr_v * ar) * vv + (-m->Yr - m->Y_absv_r * av - m->Y_absr_r * ar) * r;
    Dv[2] = (-m->Nv - m->N_absv_v * av - m->N_absr_v * ar) * vv + (-m->Nr - m->N_absv_r * av - m->N_absr_r * ar) * r;
    for (i = 0; i < 3; ++i) rhs3[i] = tau[i] - Cv[i] - Dv[i];
  }
  xdot[0] = eta_dot[0]; xdot[1] = eta_dot[1]; xdot[2] = eta_dot[2];
  matvec3(m->Minv, rhs3, xdot + 3);
}

int hand_rhs(const hand_model *m, double t, const double *x, double *xdot) {
  hand_rhs_impl(m, t, x, xdot, m->work);
  return 0;
}

/* --------------------------------------------------------------------------------------------------- RK4 loop */

/* n RK4 steps from step k0 (state x0 at t = k0 dt) into x_out; max_ratio[3] (may be NULL) collects max |z1_i|/Nb_i
 * over the steps. Returns the number of steps done (fewer than n if a state turned non-finite). */
long long hand_rollout(hand_model *m, const double *x0, long long k0, long long n, double dt, double *x_out,
                       double *max_ratio) {
  const int nx = m->n, nb = nx - nx % HAND_B; /* the vector loops run in blocks of HAND_B, then the rest */
  double *restrict sq = m->work;
  double *restrict x = sq + m->lp, *restrict k1 = x + nx, *restrict k2 = k1 + nx, *restrict k3 = k2 + nx;
  double *restrict xt = k3 + nx, *restrict k4 = xt + nx;
  const double h = dt, h2 = dt / 2, h6 = dt / 6;
  const double Nb[3] = {sqrt(m->Nb2[0]), sqrt(m->Nb2[1]), sqrt(m->Nb2[2])};
  long long k;
  int i, i0;
  memcpy(x, x0, sizeof(double) * (size_t) nx);
  if (max_ratio) max_ratio[0] = max_ratio[1] = max_ratio[2] = 0.0;
  for (k = k0 + 1; k <= k0 + n; ++k) {
    const double t = (double) (k - 1) * dt;
    int bad = 0;
    hand_rhs_impl(m, t, x, k1, sq);
    for (i0 = 0; i0 < nb; i0 += HAND_B)
      for (i = i0; i < i0 + HAND_B; ++i) xt[i] = x[i] + h2 * k1[i];
    for (i = nb; i < nx; ++i) xt[i] = x[i] + h2 * k1[i];
    hand_rhs_impl(m, t + h2, xt, k2, sq);
    for (i0 = 0; i0 < nb; i0 += HAND_B)
      for (i = i0; i < i0 + HAND_B; ++i) {
        xt[i] = x[i] + h2 * k2[i];
        k1[i] += 2.0 * k2[i]; /* running sum k1 + 2 k2 + 2 k3 + k4 */
      }
    for (i = nb; i < nx; ++i) {
      xt[i] = x[i] + h2 * k2[i];
      k1[i] += 2.0 * k2[i];
    }
    hand_rhs_impl(m, t + h2, xt, k3, sq);
    for (i0 = 0; i0 < nb; i0 += HAND_B)
      for (i = i0; i < i0 + HAND_B; ++i) {
        xt[i] = x[i] + h * k3[i];
        k1[i] += 2.0 * k3[i];
      }
    for (i = nb; i < nx; ++i) {
      xt[i] = x[i] + h * k3[i];
      k1[i] += 2.0 * k3[i];
    }
    hand_rhs_impl(m, t + h, xt, k4, sq);
    for (i0 = 0; i0 < nb; i0 += HAND_B)
      for (i = i0; i < i0 + HAND_B; ++i) x[i] += h6 * (k1[i] + k4[i]);
    for (i = nb; i < nx; ++i) x[i] += h6 * (k1[i] + k4[i]);
    for (i = 0; i < nx; ++i) bad |= !isfinite(x[i]);
    if (bad) {
      memcpy(x_out, x, sizeof(double) * (size_t) nx);
      return k - k0;
    }
    if (max_ratio) {
      /* eq. (35) at t + dt: the barrier ratios of the new state */
      const double tn = (double) k * dt, pi = 3.14159265358979323846;
      const double e[3] = {x[0] - 0.5 * sin(0.5 * tn), x[1] - 10.0 * cos(1.1 * tn), x[2] - 0.5 * pi * sin(tn)};
      for (i = 0; i < 3; ++i) {
        const double q = fabs(e[i]) / Nb[i];
        if (q > max_ratio[i]) max_ratio[i] = q;
      }
    }
  }
  memcpy(x_out, x, sizeof(double) * (size_t) nx);
  return n;
}

#ifdef HAND_LOOP_MAIN
int main(int argc, char **argv) {
  hand_model *m;
  double *x, dt, us, ratio[3];
  long long n, done;
  struct timespec a, b;
  int i;
  if (argc != 4) {
    fprintf(stderr, "usage: %s DATA N_STEPS DT\n", argv[0]);
    return 2;
  }
  m = hand_load(argv[1]);
  if (!m) {
    fprintf(stderr, "%s: cannot read %s\n", argv[0], argv[1]);
    return 2;
  }
  n = atoll(argv[2]);
  dt = atof(argv[3]);
  x = (double *) malloc(sizeof(double) * (size_t) m->n);
  if (!x) return 2;
  clock_gettime(CLOCK_MONOTONIC, &a);
  done = hand_rollout(m, m->x0, 0, n, dt, x, ratio);
  clock_gettime(CLOCK_MONOTONIC, &b);
  us = ((double) (b.tv_sec - a.tv_sec) * 1e9 + (double) (b.tv_nsec - a.tv_nsec)) / 1e3 / (double) (done ? done : 1);
  printf("steps %lld us_per_step %.3f max_ratio %.17g %.17g %.17g\n", done, us, ratio[0], ratio[1], ratio[2]);
  for (i = 0; i < m->n; ++i) printf("%.17g\n", x[i]);
  free(x);
  hand_free(m);
  return 0;
}
#endif
