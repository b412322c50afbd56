/* Compiled kernels of the fly line (castsim.services.fly_line.solver._chain_c).
 *
 * The same equations as chain.py's banded (Newton–Euler) form, written out in C:
 * FlyLine._core (kinematics, air forces with C_D(Re), bending springs and dampers,
 * the fly's drag, the block-tridiagonal hinge-force system by a banded Cholesky),
 * FlyLine._rk4's steps (four right-hand sides, the update and the work integrals per
 * step; a window's steps in one call) and the hinge-force solve of
 * FlyLine.tip_jacobian. chain.py stays the reference;
 * tests/unit/fly_line/test_kernels_line.py compares the two.
 *
 * Plain C + the CPython API only (arrays in and out through the buffer protocol,
 * C-contiguous float64): no numpy headers are needed to build it. Units and shapes are
 * those of chain.py; 2-vectors are (x, y) pairs.
 *
 * One extension, a translation unit per idea (setup.py lists them; _chain_c.h is what
 * they share): this file the chain object and the method table; _chain_rhs.c the
 * right-hand side and the hinge-force solves; _chain_rk4.c the explicit windows;
 * _chain_dirk.c the implicit steps and windows; _chain_out.c a window's outputs;
 * _chain_tip.c the tip trajectory.
 */
#include "_chain_c.h"

static void chain_free(PyObject *cap) {
    chain_t *ch = (chain_t *)PyCapsule_GetPointer(cap, CHAIN_CAPSULE);
    if (ch) {
        castsim_dirk_work_release(ch->dirk);
        free(ch->hL);
        free(ch->c);
        free(ch);
    }
}

/* new_chain(n, fly, air, bend, clamp_on, clamp, g, mf, kfly, eta, cdx(6), cdy(6),
 *           L, m, reR, lnkD, kS, kb, cb) -> capsule; eta the one η of cb = η kb, or < 0
 *           when cb is per hinge (the Newton matrix then takes cb itself) */
static PyObject *new_chain(PyObject *self, PyObject *args) {
    int n, fly, air, bend, clamp_on;
    double clamp, g, mf, kfly, eta;
    PyObject *o[9];
    if (!PyArg_ParseTuple(args, "iiiiiddddd" "OOOOOOOOO", &n, &fly, &air, &bend, &clamp_on, &clamp, &g, &mf,
                          &kfly, &eta, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &o[8]))
        return NULL;
    if (n < 1 || n > MAX_ELEMENTS) { /* 2 (n + 1) + n Newton rows stay ints */
        PyErr_Format(PyExc_ValueError, "n must be in [1, %d], got %d", MAX_ELEMENTS, n);
        return NULL;
    }
    static const char *names[9] = {"cdx", "cdy", "L", "m", "reR", "lnkD", "kS", "kb", "cb"};
    Py_buffer b[9];
    int got = 0;
    for (; got < 9; got++)
        if (get_buf(o[got], &b[got], got < 2 ? 6 : n, 0, names[got]) < 0) goto fail;
    chain_t *ch = (chain_t *)calloc(1, sizeof(chain_t));
    if (!ch) goto nomem;
    ch->n = n;
    ch->nh = fly ? n + 1 : n;
    ch->fly = fly; ch->air = air; ch->bend = bend; ch->clamp_on = clamp_on;
    ch->clamp = clamp; ch->g = g; ch->mf = mf; ch->kfly = kfly; ch->eta = eta;
    memcpy(ch->cdx, b[0].buf, 6 * sizeof(double));
    memcpy(ch->cdy, b[1].buf, 6 * sizeof(double));
    ch->hL = (double *)malloc(12 * (size_t)n * sizeof(double));
    size_t N = 2 * (size_t)ch->nh;
    /* c s hdx hdy vcx vcy Gx Gy tau (9n) | A (4N) rhs (N) | ys (2n) k (8n: RK4's k1..k4) */
    ch->c = (double *)malloc((9 * (size_t)n + 5 * N + 10 * (size_t)n) * sizeof(double));
    if (!ch->hL || !ch->c) {
        free(ch->hL); free(ch->c); free(ch);
        goto nomem;
    }
    double **per[11] = {&ch->invm, &ch->kphi, &ch->invJ, &ch->lnkD, &ch->kS, &ch->reR, &ch->kb, &ch->cb,
                        &ch->L, &ch->m, &ch->Jr};
    for (int i = 0; i < 11; i++) *per[i] = ch->hL + (size_t)(i + 1) * n;
    const double *L = (const double *)b[2].buf, *m = (const double *)b[3].buf;
    for (int i = 0; i < n; i++) {
        ch->hL[i] = 0.5 * L[i];
        ch->invm[i] = 1.0 / m[i];
        ch->kphi[i] = 6.0 / (m[i] * L[i]);
        ch->invJ[i] = 12.0 / (m[i] * L[i] * L[i]);
        ch->L[i] = L[i];
        ch->m[i] = m[i];
        ch->Jr[i] = m[i] * L[i] * L[i] / 12.0;
    }
    memcpy(ch->reR, b[4].buf, n * sizeof(double));
    memcpy(ch->lnkD, b[5].buf, n * sizeof(double));
    memcpy(ch->kS, b[6].buf, n * sizeof(double));
    memcpy(ch->kb, b[7].buf, n * sizeof(double));
    memcpy(ch->cb, b[8].buf, n * sizeof(double));
    double *p = ch->c;
    double **scr[9] = {&ch->c, &ch->s, &ch->hdx, &ch->hdy, &ch->vcx, &ch->vcy, &ch->Gx, &ch->Gy, &ch->tau};
    for (int i = 0; i < 9; i++) *scr[i] = p + (size_t)i * n;
    ch->A = p + 9 * (size_t)n;
    ch->rhs = ch->A + 4 * N;
    ch->ys = ch->rhs + N;
    ch->k = ch->ys + 2 * (size_t)n;
    for (int i = 0; i < 9; i++) PyBuffer_Release(&b[i]);
    PyObject *cap = PyCapsule_New(ch, CHAIN_CAPSULE, chain_free);
    if (!cap) {
        free(ch->hL); free(ch->c); free(ch);
    }
    return cap;
nomem:
    PyErr_NoMemory();
fail:
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return NULL;
}

static PyMethodDef methods[] = {
    {"new_chain", new_chain, METH_VARARGS, "Precomputed line data (a capsule)."},
    {"core", castsim_py_core, METH_VARARGS, "FlyLine._core (banded): (info, f0x, f0y, p_air, p_bend)."},
    {"rk4_window", castsim_py_rk4_window, METH_VARARGS, "A planned RK4 window with a TipTrajectory tip."},
    {"rk4_run", castsim_py_rk4_run, METH_VARARGS, "m RK4 steps in a row: (status, k, info)."},
    {"outputs", castsim_py_outputs, METH_VARARGS, "Energies, centre and fly velocities: (kinetic, potential, vfx, vfy)."},
    {"window_outputs", castsim_py_window_outputs, METH_VARARGS, "A window's outputs (force, Jacobian, energies, velocities, tensions, nodes): info."},
    {"dirk_window", castsim_py_dirk_window, METH_VARARGS, "A planned SDIRK window with a TipTrajectory tip: (status, k, n_newton, peak, t_bad)."},
    {"dirk_step", castsim_py_dirk_step, METH_VARARGS, "One implicit (SDIRK) step, Newton matrix 'bending': (status, n_newton)."},
    {"newton_solve", castsim_py_newton_solve, METH_VARARGS, "The banded Newton solve of dirk_step alone: info."},
    {"hermite", castsim_py_hermite, METH_VARARGS, "TipTrajectory.from_samples' coefficients: ok."},
    {"tip_solve", castsim_py_tip_solve, METH_VARARGS, "First 2x2 block of the hinge-force matrix's inverse."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_chain_c", "Compiled fly-line kernels.", -1, methods};

PyMODINIT_FUNC PyInit__chain_c(void) { return PyModule_Create(&module); }
