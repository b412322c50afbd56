/* The band LU of the compiled kernels, LAPACK's dgbtf2/dgbtrs for kl = ku = 5 (dgbtrf
 * runs the unblocked dgbtf2 for bands this narrow), written out: LAPACK's own spends a
 * band this narrow in per-column BLAS calls (measured: more than the rest of the fly
 * line's implicit step). Used by castsim.services.rod_fe.solver._beam_c (the rod's Newton
 * step) and castsim.services.fly_line.solver._chain_c (the line's Newton matrix).
 *
 * Storage: column-major (GB_LD, M), ab[j * GB_LD + r] = A[r + j − 10, j] (LAPACK's gb
 * storage with the 5 rows of U's fill on top); piv 0-based (scipy's convention). Needs
 * <math.h> first. */
#ifndef CASTSIM_BAND_LU_H
#define CASTSIM_BAND_LU_H

#define GB_KL 5
#define GB_KU 5
#define GB_LD (2 * GB_KL + GB_KU + 1)

/* Factor in place; info: 0, or j + 1 at the first zero pivot j (LAPACK goes on). */
static int gb_factor(double *ab, int M, int *piv) {
    const int kv = GB_KU + GB_KL, ld = GB_LD;
#define AB(r, j) ab[(size_t)(j) * ld + (r)]
    int info = 0;
    for (int j = GB_KU + 1; j < (kv < M ? kv : M); j++)
        for (int i = kv - j; i < GB_KL; i++) AB(i, j) = 0.0;
    int ju = 0;
    for (int j = 0; j < M; j++) {
        if (j + kv < M)
            for (int i = 0; i < GB_KL; i++) AB(i, j + kv) = 0.0;
        int km = GB_KL < M - j - 1 ? GB_KL : M - j - 1;
        int jp = 0;
        double best = fabs(AB(kv, j));
        for (int i = 1; i <= km; i++)
            if (fabs(AB(kv + i, j)) > best) { best = fabs(AB(kv + i, j)); jp = i; }
        piv[j] = jp + j;
        if (AB(kv + jp, j) != 0.0) {
            int top = j + GB_KU + jp < M - 1 ? j + GB_KU + jp : M - 1;
            if (top > ju) ju = top;
            if (jp != 0)
                for (int t = 0; t <= ju - j; t++) {
                    double tmp = AB(kv + jp - t, j + t);
                    AB(kv + jp - t, j + t) = AB(kv - t, j + t);
                    AB(kv - t, j + t) = tmp;
                }
            if (km > 0) {
                double r = 1.0 / AB(kv, j);
                for (int i = 1; i <= km; i++) AB(kv + i, j) *= r;
                for (int t = 1; t <= ju - j; t++) {
                    double y = -AB(kv - t, j + t);
                    if (y != 0.0)
                        for (int i = 1; i <= km; i++) AB(kv + i - t, j + t) += AB(kv + i, j) * y;
                }
            }
        } else if (info == 0) {
            info = j + 1;
        }
    }
    return info;
}

/* -1 if every pivot is one gb_factor can make (j <= piv[j] <= min(j + GB_KL, M − 1)),
 * else the first j that is not: gb_solve indexes b with them, so a kernel taking
 * pivots from its caller checks them first. */
static inline int gb_bad_pivot(const int *piv, int M) {
    for (int j = 0; j < M; j++) {
        int hi = j + GB_KL < M - 1 ? j + GB_KL : M - 1;
        if (piv[j] < j || piv[j] > hi) return j;
    }
    return -1;
}

/* dgbtrs ('N') on gb_factor's factors: b (M,) overwritten by the solution; piv as
 * gb_factor makes them (gb_bad_pivot). */
static void gb_solve(const double *ab, int M, const int *piv, double *b) {
    const int kd = GB_KU + GB_KL, ld = GB_LD;
    for (int j = 0; j < M - 1; j++) {
        int lm = GB_KL < M - j - 1 ? GB_KL : M - j - 1;
        int l = piv[j];
        if (l != j) { double t = b[l]; b[l] = b[j]; b[j] = t; }
        double y = -b[j];
        for (int i = 1; i <= lm; i++) b[j + i] += AB(kd + i, j) * y;
    }
    for (int j = M - 1; j >= 0; j--) {
        if (b[j] != 0.0) {
            b[j] /= AB(kd, j);
            double t = b[j];
            int lo = j - kd > 0 ? j - kd : 0;
            for (int i = j - 1; i >= lo; i--) b[i] -= t * AB(kd + i - j, j);
        }
    }
#undef AB
}

#endif
