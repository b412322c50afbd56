/* The implicit (SDIRK) steps and windows with their banded Newton solve. */
#include "_chain_c.h"
#include "_band_lu.h"

/* ------------------------------------------------------------------ implicit steps */
/* The Newton matrix N = M + G (M the chain's mass matrix at the step's start, G = hγ C +
 * (hγ)² K the springs' K = Dᵀ diag(kb) D and dampers' C = Dᵀ diag(cb) D share: with one
 * η, (hγ η + (hγ)²) K, else Dᵀ diag(gb) D with gb = hγ cb + (hγ)² kb per hinge) without
 * forming the dense M: the hinge-force form gives M⁻¹ = J⁻¹ − Bᵀ A⁻¹ B (A the hinge-force
 * matrix of build_band, B τ the torques' share of its right-hand side, B[hinge k, element
 * i] = kφ_i (−s_i, c_i) for k = i, i+1), so δφ̇ = N⁻¹ (M r2 − g K r1) = (I + M⁻¹ G)⁻¹
 * (r2 − g M⁻¹ K r1) is the e of
 *
 *     A f − B G e          = g B K r1
 *     −Bᵀ f + (I + J⁻¹ G) e = r2 − g J⁻¹ K r1,
 *
 * unknowns ordered per hinge (f_k,x, f_k,y, e_k): a band of NEWTON_KL below and above
 * the diagonal, 3n + 2 rows with a fly, O(n) to factor (_band_lu.h) and to solve,
 * where the dense N was O(n³). */
#define NEWTON_KL GB_KL /* = GB_KU */
#define NEWTON_LDAB GB_LD

typedef struct {
    int N;          /* rows: 2 nh + n */
    double *ab;     /* (NEWTON_LDAB, N) column-major, LAPACK's gb storage */
    int *ipiv;      /* (N,) */
    double *ux, *uy; /* kφ_i (−s_i, c_i) at the step's start (n,) */
    double *kr, *rhs; /* scratch (n,), (N,) */
    double *gb;       /* G's per-hinge coefficients hγ cb + (hγ)² kb (n,), per-hinge damping only */
} newton_t;

static size_t newton_doubles(int n, int nh) {
    size_t N = 2 * (size_t)nh + n;
    return (size_t)NEWTON_LDAB * N + 4 * (size_t)n + N;
}

static void newton_bind(newton_t *nt, const chain_t *ch, double *mem, int *ipiv) {
    nt->N = 2 * ch->nh + ch->n;
    nt->ab = mem;
    nt->ux = nt->ab + (size_t)NEWTON_LDAB * nt->N;
    nt->uy = nt->ux + ch->n;
    nt->kr = nt->uy + ch->n;
    nt->rhs = nt->kr + ch->n;
    nt->gb = nt->rhs + nt->N;
    nt->ipiv = ipiv;
}

static inline int hrow(int k, int a) { return 3 * k + a; } /* hinge k's component a */
static inline int erow(int i) { return 3 * i + 2; }          /* element i's δφ̇ */

static inline void ab_add(newton_t *nt, int r, int c, double v) {
    nt->ab[(size_t)c * NEWTON_LDAB + (2 * NEWTON_KL + r - c)] += v;
}

/* (Dᵀ diag(k) D)[i, j] of the per-hinge k (n,) (tridiagonal, |i − j| <= 1) */
static inline double kmat(const double *k, int n, int i, int j) {
    if (i == j) return k[i] + (i + 1 < n ? k[i + 1] : 0.0);
    if (j == i - 1) return -k[i];
    if (j == i + 1) return -k[j];
    return 0.0;
}

/* Build and factor N's band at the angles phi (n,) for a step's g = hγ (s); dgbtrf's
 * info (> 0: singular). G = cb · (the matrix of kv): cb = hγ η + (hγ)², kv = kb with one η
 * (the operations of the single-η kernel), cb = 1, kv = gb per hinge otherwise. */
static int newton_factor(newton_t *nt, chain_t *ch, const double *phi, double g) {
    const int n = ch->n, nh = ch->nh, N = nt->N;
    double cb = 1.0;
    const double *kv_of = nt->gb;
    if (ch->eta >= 0.0) {
        cb = g * ch->eta + g * g;
        kv_of = ch->kb;
    } else {
        for (int j = 0; j < n; j++) nt->gb[j] = g * ch->cb[j] + g * g * ch->kb[j];
    }
    for (int i = 0; i < n; i++) {
        ch->c[i] = cos(phi[i]);
        ch->s[i] = sin(phi[i]);
        nt->ux[i] = -ch->kphi[i] * ch->s[i];
        nt->uy[i] = ch->kphi[i] * ch->c[i];
    }
    memset(nt->ab, 0, (size_t)NEWTON_LDAB * N * sizeof(double));
    castsim_build_band(ch); /* A (2nh, 2nh), lower band A[4 r + d] = A[r, r − d] */
    for (int r = 0; r < 2 * nh; r++)
        for (int d = 0; d <= 3 && d <= r; d++) {
            double v = ch->A[4 * r + d];
            if (v == 0.0) continue;
            int q = r - d;
            int R = hrow(r / 2, r % 2), Q = hrow(q / 2, q % 2);
            ab_add(nt, R, Q, v);
            if (d) ab_add(nt, Q, R, v);
        }
    for (int k = 0; k < nh; k++) /* −cb (B K) e: hinge k takes the torques of elements k − 1, k */
        for (int i = k - 1; i <= k; i++) {
            if (i < 0 || i >= n) continue;
            for (int j = i - 1; j <= i + 1; j++) {
                if (j < 0 || j >= n) continue;
                double kv = kmat(kv_of, n, i, j);
                ab_add(nt, hrow(k, 0), erow(j), -cb * nt->ux[i] * kv);
                ab_add(nt, hrow(k, 1), erow(j), -cb * nt->uy[i] * kv);
            }
        }
    for (int i = 0; i < n; i++) {
        for (int k = i; k <= i + 1 && k < nh; k++) { /* −Bᵀ f */
            ab_add(nt, erow(i), hrow(k, 0), -nt->ux[i]);
            ab_add(nt, erow(i), hrow(k, 1), -nt->uy[i]);
        }
        ab_add(nt, erow(i), erow(i), 1.0);
        for (int j = i - 1; j <= i + 1; j++)
            if (j >= 0 && j < n) ab_add(nt, erow(i), erow(j), cb * ch->invJ[i] * kmat(kv_of, n, i, j));
    }
    return gb_factor(nt->ab, N, nt->ipiv);
}

/* dw (n,) = N⁻¹ (M r2 − g K r1) with the factor of newton_factor. */
static void newton_solve(newton_t *nt, const chain_t *ch, double g, const double *r1, const double *r2,
                         double *dw) {
    const int n = ch->n, nh = ch->nh;
    double *kr = nt->kr, *rhs = nt->rhs;
    for (int j = 0; j < n; j++) { /* (K r1)_j */
        double v = ch->kb[j] * (j >= 1 ? r1[j] - r1[j - 1] : r1[0]);
        if (j + 1 < n) v -= ch->kb[j + 1] * (r1[j + 1] - r1[j]);
        kr[j] = v;
    }
    for (int k = 0; k < nh; k++) {
        double bx = 0.0, by = 0.0;
        for (int i = k - 1; i <= k; i++)
            if (i >= 0 && i < n) {
                bx += nt->ux[i] * kr[i];
                by += nt->uy[i] * kr[i];
            }
        rhs[hrow(k, 0)] = g * bx;
        rhs[hrow(k, 1)] = g * by;
    }
    for (int i = 0; i < n; i++) rhs[erow(i)] = r2[i] - g * ch->invJ[i] * kr[i];
    gb_solve(nt->ab, nt->N, nt->ipiv, rhs);
    for (int i = 0; i < n; i++) dw[i] = rhs[erow(i)];
}

/* Scratch of the implicit steps: the Newton band and the stages' vectors, and what a
 * step leaves the next one of its window (the carry): have = 1 when ks holds the last
 * step's stage derivatives (its step h_prev) and nt the Newton matrix factored for a
 * step of h_fact; 0 at a window's start and after a failed step. */
typedef struct dirk_work {
    newton_t nt;
    double *ks, *base, *Y, *F, *r, *dw;
    double *mem;
    int *ipiv;
    int have;
    double h_prev, h_fact;
} dirk_work_t;

static int dirk_work_new(dirk_work_t *w, const chain_t *ch, int ns) {
    w->have = 0;
    w->h_prev = w->h_fact = 0.0;
    const int n = ch->n, n2 = 2 * n;
    w->mem = (double *)malloc((newton_doubles(n, ch->nh) + (size_t)ns * n2 + 4 * (size_t)n2 + n) * sizeof(double));
    w->ipiv = (int *)malloc((2 * (size_t)ch->nh + n) * sizeof(int));
    if (!w->mem || !w->ipiv) {
        free(w->mem);
        free(w->ipiv);
        return -1;
    }
    newton_bind(&w->nt, ch, w->mem, w->ipiv);
    w->ks = w->mem + newton_doubles(n, ch->nh);
    w->base = w->ks + (size_t)ns * n2;
    w->Y = w->base + n2;
    w->F = w->Y + n2;
    w->r = w->F + n2;
    w->dw = w->r + n2;
    return 0;
}

static void dirk_work_free(dirk_work_t *w) {
    free(w->mem);
    free(w->ipiv);
}

void castsim_dirk_work_release(struct dirk_work *w) {
    if (w) {
        dirk_work_free(w);
        free(w);
    }
}

#define DIRK_MAX_STAGES 8

/* The capsule's own step scratch (for DIRK_MAX_STAGES stages), made at first use. */
static dirk_work_t *chain_dirk(chain_t *ch) {
    if (!ch->dirk) {
        dirk_work_t *w = (dirk_work_t *)calloc(1, sizeof(dirk_work_t));
        if (!w || dirk_work_new(w, ch, DIRK_MAX_STAGES) < 0) {
            free(w);
            return NULL;
        }
        ch->dirk = w;
    }
    return ch->dirk;
}

/* The tableau's c_i = Σ_j A_ij (A (ns, ns), zeros above the diagonal). */
static double c_row(const double *A, int ns, int i) {
    double v = 0.0;
    for (int j = 0; j <= i; j++) v += A[i * ns + j];
    return v;
}

/* newton_solve(cap, phi (n,), g, r1 (n,), r2 (n,), dw (n,)) -> info: the banded Newton
 * solve alone, for the tests (dw = (M + hγ C + (hγ)² K)⁻¹ (M r2 − g K r1) at phi, g = hγ). */
PyObject *castsim_py_newton_solve(PyObject *self, PyObject *args) {
    PyObject *cap, *o[4];
    double g;
    if (!PyArg_ParseTuple(args, "OOdOOO", &cap, &o[0], &g, &o[1], &o[2], &o[3])) return NULL;
    chain_t *ch = get_chain(cap);
    if (!ch) return NULL;
    const int n = ch->n;
    static const char *names[4] = {"phi", "r1", "r2", "dw"};
    Py_buffer bf[4];
    for (int q = 0; q < 4; q++)
        if (get_buf(o[q], &bf[q], n, q == 3, names[q]) < 0) {
            for (int i = 0; i < q; i++) PyBuffer_Release(&bf[i]);
            return NULL;
        }
    dirk_work_t w;
    int info = -1;
    if (dirk_work_new(&w, ch, 1) == 0) {
        info = newton_factor(&w.nt, ch, (const double *)bf[0].buf, g);
        if (info == 0)
            newton_solve(&w.nt, ch, g, (const double *)bf[1].buf, (const double *)bf[2].buf, (double *)bf[3].buf);
        dirk_work_free(&w);
    }
    for (int i = 0; i < 4; i++) PyBuffer_Release(&bf[i]);
    if (info < 0) return PyErr_NoMemory();
    return PyLong_FromLong(info);
}

/* One step of h from (y, works) into (yo, wo) with the tableau (A (ns, ns), bw (ns,)),
 * stage i seeing the tip (tv[2i], ta[2i]); *n_newton counts the iterations. Returns 0,
 * 1 (a stage's Newton iteration failed) or 2 (the Newton matrix is singular). Pure C.
 * With w->have (the window's last step in w): the Newton matrix that step used, if its
 * h is this one's (to 1e-9), else one factored at y; stage values predicted from its
 * stages (stage 0: its last stage derivative; stage i: the line through that and stage
 * i − 1's, at t + c_i h). Without: a fresh factor, the angles moving on with their
 * rates. The iteration stops at the same residual (tol) either way. On return w->have
 * says whether w now carries this step. */
static int dirk_one(chain_t *ch, dirk_work_t *w, const double *y, const double *works, double h, const double *A,
                    const double *bw, int ns, const double *tv, const double *ta, double tol,
                    int itmax, double *yo, double *wo, int *n_newton) {
    const int n = ch->n, n2 = 2 * n;
    double *ks = w->ks, *base = w->base, *Y = w->Y, *F = w->F, *r = w->r, *dw = w->dw;
    double pw[8][3];
    const double g = A[0] * h; /* hγ */
    const int bend = ch->bend, have = w->have;
    w->have = 0; /* ks and nt are overwritten from here on */
    if (bend && !(have && fabs(w->h_fact - h) <= 1e-9 * h)) {
        if (newton_factor(&w->nt, ch, y, g) != 0) return 2;
        w->h_fact = h;
    }
    const double *kp = ks + (size_t)(ns - 1) * n2; /* the last step's last stage (stage ns − 1 overwrites it) */
    for (int i = 0; i < ns; i++) {
        memcpy(base, y, n2 * sizeof(double));
        for (int j = 0; j < i; j++) {
            double ah = A[i * ns + j] * h;
            for (int q = 0; q < n2; q++) base[q] += ah * ks[(size_t)j * n2 + q];
        }
        if (i > 0 && have) {
            const double *kl = ks + (size_t)(i - 1) * n2;
            double ci = c_row(A, ns, i), cl = c_row(A, ns, i - 1), cp = c_row(A, ns, ns - 1);
            double rr = (ci - cl) * h / (cl * h + (1.0 - cp) * w->h_prev);
            for (int q = 0; q < n2; q++) Y[q] = base[q] + g * (kl[q] + rr * (kl[q] - kp[q]));
        } else if (i > 0) {
            for (int q = 0; q < n2; q++) Y[q] = base[q] + g * ks[(size_t)(i - 1) * n2 + q];
        } else if (have) {
            for (int q = 0; q < n2; q++) Y[q] = y[q] + g * kp[q];
        } else {
            memcpy(Y, y, n2 * sizeof(double));
            for (int q = 0; q < n; q++) Y[q] += g * y[n + q];
        }
        core_out co = {0, 0, 0, 0};
        int ok = 0;
        for (int it = 0; it <= itmax; it++) {
            if (deriv(ch, Y, ta[2 * i], ta[2 * i + 1], tv[2 * i], tv[2 * i + 1], F, &co)) break;
            double e1 = 0.0, e2 = 0.0;
            for (int q = 0; q < n2; q++) {
                r[q] = base[q] + g * F[q] - Y[q];
                double a = fabs(r[q]);
                if (q < n) { if (a > e1 || a != a) e1 = a; }
                else if (a > e2 || a != a) e2 = a;
            }
            double e2h = h * e2;
            double err = e1 > e2h || e1 != e1 ? e1 : e2h;
            if (e2h != e2h) err = e2h;
            if (!isfinite(err) || (it == itmax && err > tol)) break;
            if (err <= tol) { ok = 1; break; }
            const double *r1 = r, *r2 = r + n;
            if (!bend)
                memcpy(dw, r2, n * sizeof(double));
            else
                newton_solve(&w->nt, ch, g, r1, r2, dw);
            for (int q = 0; q < n; q++) {
                Y[q] += r1[q] + g * dw[q];
                Y[n + q] += dw[q];
            }
            (*n_newton)++;
        }
        if (!ok) return 1;
        memcpy(ks + (size_t)i * n2, F, n2 * sizeof(double));
        pw[i][0] = co.f0x * tv[2 * i] + co.f0y * tv[2 * i + 1];
        pw[i][1] = co.pa;
        pw[i][2] = co.pb;
    }
    memcpy(yo, y, n2 * sizeof(double));
    memcpy(wo, works, 3 * sizeof(double));
    for (int i = 0; i < ns; i++) {
        double bh = bw[i] * h;
        for (int q = 0; q < n2; q++) yo[q] += bh * ks[(size_t)i * n2 + q];
        for (int k = 0; k < 3; k++) wo[k] += bh * pw[i][k];
    }
    w->have = 1;
    w->h_prev = h;
    return 0;
}

static int n_stages(PyObject *b) {
    Py_buffer bb;
    if (PyObject_GetBuffer(b, &bb, PyBUF_C_CONTIGUOUS) < 0) return -1;
    Py_ssize_t st = bb.len / 8;
    PyBuffer_Release(&bb);
    if (st < 1 || st > 8) {
        PyErr_SetString(PyExc_ValueError, "b must hold 1..8 stage weights");
        return -1;
    }
    return (int)st;
}

/* dirk_step(cap, y (2n,), works (3,), h, A (s, s), b (s,), tv (s, 2), ta (s, 2), tol,
 *           itmax, y_out (2n,), w_out (3,), carry) -> (status, n_newton):
 * FlyLine._dirk_step with newton_matrix "bending", one step of h without halving: stage
 * i sees the tip (tv[i], ta[i]) at t + c_i h. The Newton matrix M + hγ C + (hγ)² K
 * (bending; banded, see newton_factor) or none (the chain) as there. status 0: done
 * (y_out, w_out; not checked for finiteness); 1: a stage's Newton iteration failed
 * (halve: the caller does); 2: the Newton matrix is singular. carry 1: this step
 * continues the last dirk_step on this line that returned 0 (y is its y_out, the
 * caller's word): its Newton matrix and stages are used as dirk_window's steps use
 * those of the step before (dirk_one); 0: a window's first step. */
PyObject *castsim_py_dirk_step(PyObject *self, PyObject *args) {
    PyObject *cap, *o[8];
    double h, tol;
    int itmax;
    int carry;
    if (!PyArg_ParseTuple(args, "OOOdOOOOdiOOp", &cap, &o[0], &o[1], &h, &o[2], &o[3], &o[4], &o[5],
                          &tol, &itmax, &o[6], &o[7], &carry))
        return NULL;
    chain_t *ch = get_chain(cap);
    if (!ch) return NULL;
    const int n2 = 2 * ch->n, ns = n_stages(o[3]);
    if (ns < 0) return NULL;
    Py_ssize_t lens[8] = {n2, 3, ns * ns, ns, 2 * ns, 2 * ns, n2, 3};
    static const char *names[8] = {"y", "works", "A", "b", "tv", "ta", "y_out", "w_out"};
    Py_buffer bf[8];
    for (int q = 0; q < 8; q++)
        if (get_buf(o[q], &bf[q], lens[q], q >= 6, names[q]) < 0) {
            for (int i = 0; i < q; i++) PyBuffer_Release(&bf[i]);
            return NULL;
        }
    int status = 0, n_newton = 0;
    dirk_work_t *w = chain_dirk(ch);
    if (!w) {
        for (int i = 0; i < 8; i++) PyBuffer_Release(&bf[i]);
        return PyErr_NoMemory();
    }
    if (!carry) w->have = 0;
    PyThreadState *ts = PyEval_SaveThread(); /* pure C: zenoh's callback threads run meanwhile */
    status = dirk_one(ch, w, (const double *)bf[0].buf, (const double *)bf[1].buf, h, (const double *)bf[2].buf,
                      (const double *)bf[3].buf, ns, (const double *)bf[4].buf, (const double *)bf[5].buf, tol,
                      itmax, (double *)bf[6].buf, (double *)bf[7].buf, &n_newton);
    PyEval_RestoreThread(ts);
    for (int i = 0; i < 8; i++) PyBuffer_Release(&bf[i]);
    return Py_BuildValue("ii", status, n_newton);
}

/* The fly's (free end's) velocity at (phi, dphi) with the tip at velocity (vx, vy): the
 * same sums as outputs (_chain_out.c). */
static void fly_velocity(const chain_t *ch, const double *phi, const double *dphi, double vx, double vy,
                         double *fx, double *fy) {
    double ax = vx, ay = vy;
    for (int i = 0; i < ch->n; i++) {
        double ci, si;
        sincos(phi[i], &si, &ci);
        double w = ch->hL[i] * dphi[i];
        double hx = -w * si, hy = w * ci;
        ax += hx + hx;
        ay += hy + hy;
    }
    *fx = ax;
    *fy = ay;
}

/* dirk_window(cap, y (2n,), works (3,), S (m,), E (m,), tk (K,), coef ((K − 1) · 12,), ttol,
 *             A (s, s), b (s,), c (s,), tol, itmax)
 * -> (status, k, n_newton, peak, t_bad): FlyLine._dirk over a planned window, the tip a
 * TipTrajectory evaluated here: step k from S[k] to E[k] as dirk_step, stage i seeing
 * the tip at S + c_i h; peak the largest fly speed (m/s) at the step ends. y and works
 * are updated in place, to the end of the last step done. status 0: done; 1 (a stage's
 * Newton iteration failed), 2 (singular Newton matrix) or 4 (a non-finite state after
 * it): at step k, y its start, n_newton without that step's iterations (the caller
 * retries it step by step, which halves or reports it); 3: the tip asked outside its
 * knots at t_bad. */
PyObject *castsim_py_dirk_window(PyObject *self, PyObject *args) {
    PyObject *cap, *o[9];
    double ttol, tol;
    int itmax;
    if (!PyArg_ParseTuple(args, "OOOOOOOdOOOdi", &cap, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &ttol, &o[6],
                          &o[7], &o[8], &tol, &itmax))
        return NULL;
    chain_t *ch = get_chain(cap);
    if (!ch) return NULL;
    const int n = ch->n, n2 = 2 * n, ns = n_stages(o[7]);
    if (ns < 0) return NULL;
    Py_ssize_t m, K;
    {
        Py_buffer t1, t2;
        if (PyObject_GetBuffer(o[2], &t1, PyBUF_C_CONTIGUOUS) < 0) return NULL;
        m = t1.len / 8;
        PyBuffer_Release(&t1);
        if (PyObject_GetBuffer(o[4], &t2, PyBUF_C_CONTIGUOUS) < 0) return NULL;
        K = t2.len / 8;
        PyBuffer_Release(&t2);
    }
    if (K < 2 || K > INT_MAX / 12) { /* tip_eval takes K as an int */
        PyErr_SetString(PyExc_ValueError, "tk must hold 2 to INT_MAX / 12 knots");
        return NULL;
    }
    Py_ssize_t lens[9] = {n2, 3, m, m, K, 12 * (K - 1), ns * ns, ns, ns};
    static const char *names[9] = {"y", "works", "S", "E", "tk", "coef", "A", "b", "c"};
    Py_buffer bf[9];
    for (int q = 0; q < 9; q++)
        if (get_buf(o[q], &bf[q], lens[q], q < 2, names[q]) < 0) {
            for (int i = 0; i < q; i++) PyBuffer_Release(&bf[i]);
            return NULL;
        }
    double *y = (double *)bf[0].buf, *works = (double *)bf[1].buf;
    const double *S = (const double *)bf[2].buf, *E = (const double *)bf[3].buf;
    const double *tk = (const double *)bf[4].buf, *cf = (const double *)bf[5].buf;
    const double *A = (const double *)bf[6].buf, *bw = (const double *)bf[7].buf, *cc = (const double *)bf[8].buf;
    dirk_work_t *w = chain_dirk(ch);
    double *yo = (double *)malloc((size_t)n2 * sizeof(double));
    if (!yo || !w) {
        free(yo);
        for (int i = 0; i < 9; i++) PyBuffer_Release(&bf[i]);
        return PyErr_NoMemory();
    }
    int status = 0, n_newton = 0;
    Py_ssize_t k = 0;
    double peak = 0.0, t_bad = 0.0, wo[3], tv[16], ta[16];
    w->have = 0; /* the window's first step: nothing carried in */
    PyThreadState *ts = PyEval_SaveThread(); /* pure C: zenoh's callback threads run meanwhile */
    for (; k < m; k++) {
        double h = E[k] - S[k];
        int before = n_newton; /* a failed step's iterations: counted by the caller's retry */
        for (int i = 0; i < ns && !status; i++) {
            double t = S[k] + cc[i] * h;
            if (castsim_tip_eval(tk, (int)K, cf, ttol, t, tv + 2 * i, ta + 2 * i)) { status = 3; t_bad = t; }
        }
        if (status) break;
        status = dirk_one(ch, w, y, works, h, A, bw, ns, tv, ta, tol, itmax, yo, wo, &n_newton);
        if (status) { n_newton = before; break; }
        int finite = 1;
        for (int q = 0; q < n2; q++)
            if (!isfinite(yo[q])) { finite = 0; break; }
        if (!finite) { status = 4; n_newton = before; w->have = 0; break; }
        memcpy(y, yo, n2 * sizeof(double));
        memcpy(works, wo, 3 * sizeof(double));
        double v[2], a[2], fx, fy;
        if (castsim_tip_eval(tk, (int)K, cf, ttol, E[k], v, a)) { status = 3; t_bad = E[k]; k++; break; }
        fly_velocity(ch, y, y + n, v[0], v[1], &fx, &fy);
        double sp = hypot(fx, fy);
        if (sp > peak) peak = sp; /* as max(): a NaN speed is not a peak */
    }
    PyEval_RestoreThread(ts);
    free(yo);
    for (int i = 0; i < 9; i++) PyBuffer_Release(&bf[i]);
    return Py_BuildValue("inidd", status, k, n_newton, peak, t_bad);
}
