/* The fly line's compiled kernels (_chain_c), what their translation units share: the
 * precomputed chain (chain_t), the functions one unit calls in another (castsim_-prefixed,
 * hidden: not exported from the extension) and the hot helpers kept static inline so that
 * they still inline where they are called. Private to services/fly_line/solver/_chain_*.c. */
#ifndef CASTSIM_CHAIN_C_H
#define CASTSIM_CHAIN_C_H

#define PY_SSIZE_T_CLEAN
#define _GNU_SOURCE /* sincos */
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <limits.h>

#include "_kernel_buffers.h"

#define MAX_ELEMENTS (1 << 24)

#ifndef __GLIBC__ /* sincos is glibc's: elsewhere the two calls (the same values) */
#define sincos(x, s, c) (*(s) = sin(x), *(c) = cos(x))
#endif

typedef struct {
    int n, nh, fly, air, bend, clamp_on;
    double g, mf, kfly, clamp;
    double eta; /* the dampers: cb = η kb with this one η (s); < 0: cb per hinge (a leader's own η) */
    double cdx[6], cdy[6]; /* ln Re, ln C_D table (chain._CD_LNRE, _CD_LNCD) */
    /* per element (n,) */
    double *hL, *invm, *kphi, *invJ, *lnkD, *kS, *reR, *kb, *cb, *L, *m, *Jr;
    /* scratch */
    double *c, *s, *hdx, *hdy, *vcx, *vcy, *Gx, *Gy, *tau, *A, *rhs, *ys, *k;
    struct dirk_work *dirk; /* dirk_step's scratch and carry between calls (made at first use) */
} chain_t;

typedef struct {
    double f0x, f0y, pa, pb;
} core_out;

#define CHAIN_CAPSULE "castsim.chain"

/* The capsule's chain (NULL and an exception if cap is not one). */
static inline chain_t *get_chain(PyObject *cap) {
    return (chain_t *)PyCapsule_GetPointer(cap, CHAIN_CAPSULE);
}

/* _chain_dirk.c: frees the implicit steps' scratch (NULL: nothing) */
CASTSIM_HIDDEN void castsim_dirk_work_release(struct dirk_work *w);

/* _chain_rhs.c: the right-hand side and the hinge-force system */
CASTSIM_HIDDEN void castsim_build_band(const chain_t *ch);
CASTSIM_HIDDEN int castsim_band_chol(double *A, int N);
CASTSIM_HIDDEN void castsim_band_solve(const double *A, int N, double *b);
CASTSIM_HIDDEN int castsim_core(chain_t *ch, const double *phi, const double *dphi, double atx, double aty,
                                double vtx, double vty, double *dd, core_out *out);
/* _chain_tip.c: the tip trajectory's velocity and acceleration at t */
CASTSIM_HIDDEN int castsim_tip_eval(const double *tk, int K, const double *c, double ttol, double t, double *v,
                                    double *a);
/* _chain_out.c: energies and velocities */
CASTSIM_HIDDEN void castsim_energies(const chain_t *ch, const double *phi, const double *dphi,
                                     const double *const *cs, double py, double vx, double vy, double *vc,
                                     double *kin, double *pot, double *fv);

/* the module's functions, one unit each (see the method table in _chain_c.c) */
CASTSIM_HIDDEN PyObject *castsim_py_core(PyObject *self, PyObject *args);
CASTSIM_HIDDEN PyObject *castsim_py_tip_solve(PyObject *self, PyObject *args);
CASTSIM_HIDDEN PyObject *castsim_py_rk4_run(PyObject *self, PyObject *args);
CASTSIM_HIDDEN PyObject *castsim_py_rk4_window(PyObject *self, PyObject *args);
CASTSIM_HIDDEN PyObject *castsim_py_outputs(PyObject *self, PyObject *args);
CASTSIM_HIDDEN PyObject *castsim_py_window_outputs(PyObject *self, PyObject *args);
CASTSIM_HIDDEN PyObject *castsim_py_dirk_step(PyObject *self, PyObject *args);
CASTSIM_HIDDEN PyObject *castsim_py_dirk_window(PyObject *self, PyObject *args);
CASTSIM_HIDDEN PyObject *castsim_py_newton_solve(PyObject *self, PyObject *args);
CASTSIM_HIDDEN PyObject *castsim_py_hermite(PyObject *self, PyObject *args);

/* band_solve on two right-hand sides at once: the same operations on each, the two
 * dependent chains side by side. */
static inline void band_solve2(const double *A, int N, double *b, double *d) {
    for (int i = 0; i < N; i++) { /* L z = b */
        const double *Li = A + 4 * i;
        double v = b[i], w = d[i];
        if (i >= 3) {
            v -= Li[1] * b[i - 1]; w -= Li[1] * d[i - 1];
            v -= Li[2] * b[i - 2]; w -= Li[2] * d[i - 2];
            v -= Li[3] * b[i - 3]; w -= Li[3] * d[i - 3];
        } else {
            for (int k = 1; k <= i; k++) { v -= Li[k] * b[i - k]; w -= Li[k] * d[i - k]; }
        }
        b[i] = v;
        d[i] = w;
    }
    for (int i = N - 1; i >= 0; i--) { /* Lᵀ x = D⁻¹ z */
        double v = b[i] * A[4 * i], w = d[i] * A[4 * i];
        if (i + 3 < N) {
            const double l1 = A[4 * (i + 1) + 1], l2 = A[4 * (i + 2) + 2], l3 = A[4 * (i + 3) + 3];
            v -= l1 * b[i + 1]; w -= l1 * d[i + 1];
            v -= l2 * b[i + 2]; w -= l2 * d[i + 2];
            v -= l3 * b[i + 3]; w -= l3 * d[i + 3];
        } else {
            for (int k = 1; i + k < N; k++) { v -= A[4 * (i + k) + k] * b[i + k]; w -= A[4 * (i + k) + k] * d[i + k]; }
        }
        b[i] = v;
        d[i] = w;
    }
}

/* d/dt of y = (φ, φ̇) into k (2n,) */
static inline int deriv(chain_t *ch, const double *y, double atx, double aty, double vtx, double vty, double *k,
                 core_out *o) {
    int n = ch->n;
    memcpy(k, y + n, n * sizeof(double));
    return castsim_core(ch, y, y + n, atx, aty, vtx, vty, k + n, o);
}

#endif
