/* The fits' per-reading sums in one pass over each beacon's readings (see
 * drone/kernels.py, which allocates the outputs and documents each function).
 *
 * Every array is C-contiguous float64; (k, H) arrays hold k beacons (or fit starts) by
 * H readings. Built by setuptools as the extension drone._kernels: a module with these
 * functions taking buffers (numpy arrays) and returning None. Reductions may be
 * reordered by the compiler (-fassociative-math: the loops vectorise); NaN and inf
 * propagate as in numpy (no -ffinite-math-only).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

/* Each loop compiled also for AVX2+FMA and AVX-512 and picked when the module loads
 * (GCC's function multi-versioning, glibc's ifunc): 3-4x the baseline SSE2 here. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define WIDE __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define WIDE
#endif

#define LN10 2.302585092994045684
#define RHO_FLOOR 1e-6

/* -- buffers ------------------------------------------------------------------ */

typedef struct {
    Py_buffer view;
    int held;
} Arg;

static int take(PyObject *obj, Arg *arg, int ndim, int writable, const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    arg->held = 0;
    if (PyObject_GetBuffer(obj, &arg->view, flags) < 0) {
        PyErr_Format(PyExc_TypeError, "%s: a C-contiguous float64 array is needed", name);
        return -1;
    }
    arg->held = 1;
    if (arg->view.ndim != ndim || arg->view.itemsize != 8 || arg->view.format == NULL ||
        strcmp(arg->view.format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s: a float64 array of %d dimensions is needed", name,
                     ndim);
        return -1;
    }
    return 0;
}

static void release(Arg *args, int n) {
    for (int i = 0; i < n; i++) {
        if (args[i].held) PyBuffer_Release(&args[i].view);
    }
}

#define DATA(a) ((double *)(a).view.buf)
#define SHAPE(a, i) ((a).view.shape[i])

static int same_shape(Arg *args, int from, int to, Py_ssize_t k, Py_ssize_t h) {
    for (int i = from; i < to; i++) {
        if (SHAPE(args[i], 0) != k || SHAPE(args[i], 1) != h) {
            PyErr_SetString(PyExc_ValueError, "the (k, H) arrays differ in shape");
            return -1;
        }
    }
    return 0;
}

static int doubles(PyObject *const *objs, double *out, int n) {
    for (int i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(objs[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

static int count(Py_ssize_t nargs, Py_ssize_t want, const char *name) {
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd arguments (%zd given)", name, want, nargs);
        return -1;
    }
    return 0;
}

/* -- distances ------------------------------------------------------------------ */

WIDE static void distances_loop(
    Py_ssize_t k, Py_ssize_t h, Py_ssize_t c, const double *th, const double *x,
    const double *y, const double *z, const double *tau, double *out) {
    for (Py_ssize_t r = 0; r < k; r++) {
        const double px = th[r * c], py = th[r * c + 1];
        const Py_ssize_t o = r * h;
        if (tau == NULL) {
            for (Py_ssize_t i = 0; i < h; i++) {
                const double dx = x[o + i] - px, dy = y[o + i] - py, zz = z[o + i];
                const double rho = dx * dx + dy * dy + zz * zz;
                out[o + i] = rho < RHO_FLOOR ? RHO_FLOOR : rho;
            }
            continue;
        }
        const double vx = th[r * c + 2], vy = th[r * c + 3];
        for (Py_ssize_t i = 0; i < h; i++) {
            const double t = tau[o + i], zz = z[o + i];
            const double dx = x[o + i] - (px + vx * t), dy = y[o + i] - (py + vy * t);
            const double rho = dx * dx + dy * dy + zz * zz;
            out[o + i] = rho < RHO_FLOOR ? RHO_FLOOR : rho;
        }
    }
}

/* distances(theta (k, c), x, y, z, tau or None, out): ρ² from the target at (θ0, θ1)
 * — at (θ0, θ1) + (θ2, θ3)·τ where τ is given — floored. */
static PyObject *distances(PyObject *self, PyObject *const *a, Py_ssize_t n) {
    Arg g[6];
    memset(g, 0, sizeof g);
    if (count(n, 6, "distances") < 0) return NULL;
    const int walk = a[4] != Py_None;
    const char *names[] = {"theta", "x", "y", "z", "tau", "out"};
    for (int i = 0; i < 6; i++) {
        if (i == 4 && !walk) continue;
        if (take(a[i], &g[i], 2, i == 5, names[i]) < 0) goto fail;
    }
    Py_ssize_t k = SHAPE(g[1], 0), h = SHAPE(g[1], 1), c = SHAPE(g[0], 1);
    if (SHAPE(g[0], 0) != k || c < (walk ? 4 : 2) || same_shape(g, 1, 4, k, h) < 0 ||
        (walk && same_shape(g, 4, 5, k, h) < 0) || same_shape(g, 5, 6, k, h) < 0)
        goto shape;
    const double *th = DATA(g[0]), *x = DATA(g[1]), *y = DATA(g[2]), *z = DATA(g[3]);
    const double *tau = walk ? DATA(g[4]) : NULL;
    double *out = DATA(g[5]);
    Py_BEGIN_ALLOW_THREADS
    distances_loop(k, h, c, th, x, y, z, tau, out);
    Py_END_ALLOW_THREADS
    release(g, 6);
    Py_RETURN_NONE;
shape:
    if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "distances: shapes differ");
fail:
    release(g, 6);
    return NULL;
}

/* -- sums ------------------------------------------------------------------------ */

WIDE static void static_sums_loop(
    Py_ssize_t k, Py_ssize_t h, double inv_var, double tx, double eps0, const double *th,
    const double *x, const double *y, const double *p, const double *w, const double *rho,
    const double *lg, double *chi, double *am, double *bm) {
    for (Py_ssize_t r = 0; r < k; r++) {
        const double sx = th[r * 4], sy = th[r * 4 + 1];
        const double level = tx + th[r * 4 + 2], eps = eps0 + th[r * 4 + 3];
        const double cgain = 10.0 * eps / LN10;
        double xx = 0, xy = 0, yy = 0, xe = 0, ye = 0, ee = 0, x1 = 0, y1 = 0, e1 = 0, one = 0;
        double bx = 0, by = 0, b1 = 0, be = 0, q = 0;
        const Py_ssize_t o = r * h;
        for (Py_ssize_t i = 0; i < h; i++) {
            const double l = lg[o + i];
            const double e = p[o + i] - (level - 5.0 * eps * l);
            const double gr = cgain / rho[o + i];
            const double jx = gr * (x[o + i] - sx), jy = gr * (y[o + i] - sy), je = -5.0 * l;
            const double wt = w[o + i] * inv_var;
            const double wx = wt * jx, wy = wt * jy, we = wt * je;
            xx += wx * jx;
            xy += wx * jy;
            yy += wy * jy;
            xe += wx * je;
            ye += wy * je;
            ee += we * je;
            x1 += wx;
            y1 += wy;
            e1 += we;
            one += wt;
            bx += wx * e;
            by += wy * e;
            b1 += wt * e;
            be += we * e;
            q += wt * e * e;
        }
        double *m = am + r * 16;
        m[0] = xx, m[1] = xy, m[2] = x1, m[3] = xe;
        m[4] = xy, m[5] = yy, m[6] = y1, m[7] = ye;
        m[8] = x1, m[9] = y1, m[10] = one, m[11] = e1;
        m[12] = xe, m[13] = ye, m[14] = e1, m[15] = ee;
        bm[r * 4] = bx, bm[r * 4 + 1] = by, bm[r * 4 + 2] = b1, bm[r * 4 + 3] = be;
        chi[r] = q;
    }
}

/* static_sums(theta (k, 4), x, y, p, w, rho, log_rho, inv_var, tx, eps0, chi (k,),
 * a (k, 4, 4), b (k, 4)). */
static PyObject *static_sums(PyObject *self, PyObject *const *a, Py_ssize_t n) {
    Arg g[10];
    double s[3];
    memset(g, 0, sizeof g);
    if (count(n, 13, "static_sums") < 0) return NULL;
    const char *names[] = {"theta", "x", "y", "p", "w", "rho", "log_rho"};
    for (int i = 0; i < 7; i++) {
        if (take(a[i], &g[i], 2, 0, names[i]) < 0) goto fail;
    }
    if (doubles(a + 7, s, 3) < 0) goto fail;
    if (take(a[10], &g[7], 1, 1, "chi") < 0 || take(a[11], &g[8], 3, 1, "a") < 0 ||
        take(a[12], &g[9], 2, 1, "b") < 0)
        goto fail;
    Py_ssize_t k = SHAPE(g[1], 0), h = SHAPE(g[1], 1);
    if (SHAPE(g[0], 0) != k || SHAPE(g[0], 1) != 4 || same_shape(g, 1, 7, k, h) < 0 ||
        SHAPE(g[7], 0) != k || SHAPE(g[8], 0) != k || SHAPE(g[8], 1) != 4 ||
        SHAPE(g[8], 2) != 4 || SHAPE(g[9], 0) != k || SHAPE(g[9], 1) != 4)
        goto shape;
    const double inv_var = s[0], tx = s[1], eps0 = s[2];
    const double *th = DATA(g[0]), *x = DATA(g[1]), *y = DATA(g[2]), *p = DATA(g[3]);
    const double *w = DATA(g[4]), *rho = DATA(g[5]), *lg = DATA(g[6]);
    double *chi = DATA(g[7]), *am = DATA(g[8]), *bm = DATA(g[9]);
    Py_BEGIN_ALLOW_THREADS
    static_sums_loop(k, h, inv_var, tx, eps0, th, x, y, p, w, rho, lg, chi, am, bm);
    Py_END_ALLOW_THREADS
    release(g, 10);
    Py_RETURN_NONE;
shape:
    if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "static_sums: shapes differ");
fail:
    release(g, 10);
    return NULL;
}

WIDE static void walk_sums_loop(
    Py_ssize_t k, Py_ssize_t h, Py_ssize_t c, double tx, double eps, double gain,
    const double *th, const double *x, const double *y, const double *tau, const double *p,
    const double *w, const double *rho, const double *lg, const double *inv_var,
    double *chi, double *out) {
    for (Py_ssize_t r = 0; r < k; r++) {
        const double px = th[r * c], py = th[r * c + 1], vx = th[r * c + 2], vy = th[r * c + 3];
        const double level = tx + (c > 4 ? th[r * c + 4] : 0.0), scale = inv_var[r];
        double xx = 0, xx_t = 0, xx_t2 = 0, xy = 0, xy_t = 0, xy_t2 = 0, yy = 0, yy_t = 0;
        double yy_t2 = 0, x1 = 0, x1_t = 0, y1 = 0, y1_t = 0, one = 0, xe = 0, xe_t = 0;
        double ye = 0, ye_t = 0, e1 = 0, q = 0;
        const Py_ssize_t o = r * h;
        for (Py_ssize_t i = 0; i < h; i++) {
            const double t = tau[o + i], t2 = t * t;
            const double dx = x[o + i] - (px + vx * t), dy = y[o + i] - (py + vy * t);
            const double e = p[o + i] - (level - 5.0 * eps * lg[o + i]);
            const double gr = gain / rho[o + i];
            const double jx = gr * dx, jy = gr * dy;
            const double wt = w[o + i] * scale;
            const double wx = wt * jx, wy = wt * jy, we = wt * e;
            double v = wx * jx;
            xx += v, xx_t += v * t, xx_t2 += v * t2;
            v = wx * jy;
            xy += v, xy_t += v * t, xy_t2 += v * t2;
            v = wy * jy;
            yy += v, yy_t += v * t, yy_t2 += v * t2;
            x1 += wx, x1_t += wx * t;
            y1 += wy, y1_t += wy * t;
            one += wt;
            v = wx * e;
            xe += v, xe_t += v * t;
            v = wy * e;
            ye += v, ye_t += v * t;
            e1 += we;
            q += we * e;
        }
        double *m = out + r * 27;
        memset(m, 0, 27 * sizeof(double));
        m[0] = xx, m[1] = xx_t, m[2] = xx_t2;
        m[3] = xy, m[4] = xy_t, m[5] = xy_t2;
        m[6] = yy, m[7] = yy_t, m[8] = yy_t2;
        m[9] = x1, m[10] = x1_t;
        m[12] = y1, m[13] = y1_t;
        m[15] = one;
        m[18] = xe, m[19] = xe_t;
        m[21] = ye, m[22] = ye_t;
        m[24] = e1;
        chi[r] = q;
    }
}

/* walk_sums(theta (k, c ≥ 4), x, y, tau, p, w, rho, log_rho, tx, eps, gain,
 * inv_var (k,), chi (k,), out (k, 9, 3)). */
static PyObject *walk_sums(PyObject *self, PyObject *const *a, Py_ssize_t n) {
    Arg g[11];
    double s[3];
    memset(g, 0, sizeof g);
    if (count(n, 14, "walk_sums") < 0) return NULL;
    const char *names[] = {"theta", "x", "y", "tau", "p", "w", "rho", "log_rho"};
    for (int i = 0; i < 8; i++) {
        if (take(a[i], &g[i], 2, 0, names[i]) < 0) goto fail;
    }
    if (doubles(a + 8, s, 3) < 0) goto fail;
    if (take(a[11], &g[8], 1, 0, "inv_var") < 0 || take(a[12], &g[9], 1, 1, "chi") < 0 ||
        take(a[13], &g[10], 3, 1, "out") < 0)
        goto fail;
    Py_ssize_t k = SHAPE(g[1], 0), h = SHAPE(g[1], 1), c = SHAPE(g[0], 1);
    if (SHAPE(g[0], 0) != k || c < 4 || same_shape(g, 1, 8, k, h) < 0 ||
        SHAPE(g[8], 0) != k || SHAPE(g[9], 0) != k || SHAPE(g[10], 0) != k ||
        SHAPE(g[10], 1) != 9 || SHAPE(g[10], 2) != 3)
        goto shape;
    const double tx = s[0], eps = s[1], gain = s[2];
    const double *th = DATA(g[0]), *x = DATA(g[1]), *y = DATA(g[2]), *tau = DATA(g[3]);
    const double *p = DATA(g[4]), *w = DATA(g[5]), *rho = DATA(g[6]), *lg = DATA(g[7]);
    const double *inv_var = DATA(g[8]);
    double *chi = DATA(g[9]), *out = DATA(g[10]);
    Py_BEGIN_ALLOW_THREADS
    walk_sums_loop(k, h, c, tx, eps, gain, th, x, y, tau, p, w, rho, lg, inv_var, chi, out);
    Py_END_ALLOW_THREADS
    release(g, 11);
    Py_RETURN_NONE;
shape:
    if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "walk_sums: shapes differ");
fail:
    release(g, 11);
    return NULL;
}

/* -- small linear algebra ------------------------------------------------------------ */

#define SMALL 8

/* damped_solve(a (k, n, n), b (k, n), lam (k,), ridge, out (k, n)):
 * (A + λ·diag(A) + ridge·I) x = b by Gaussian elimination with partial pivoting. */
static PyObject *damped_solve(PyObject *self, PyObject *const *a, Py_ssize_t nargs) {
    Arg g[4];
    double ridge;
    memset(g, 0, sizeof g);
    if (count(nargs, 5, "damped_solve") < 0) return NULL;
    if (take(a[0], &g[0], 3, 0, "a") < 0 || take(a[1], &g[1], 2, 0, "b") < 0 ||
        take(a[2], &g[2], 1, 0, "lam") < 0 || doubles(a + 3, &ridge, 1) < 0 ||
        take(a[4], &g[3], 2, 1, "out") < 0)
        goto fail;
    Py_ssize_t k = SHAPE(g[0], 0), n = SHAPE(g[0], 1);
    if (n > SMALL || SHAPE(g[0], 2) != n || SHAPE(g[1], 0) != k || SHAPE(g[1], 1) != n ||
        SHAPE(g[2], 0) != k || SHAPE(g[3], 0) != k || SHAPE(g[3], 1) != n)
        goto shape;
    const double *am = DATA(g[0]), *bm = DATA(g[1]), *lam = DATA(g[2]);
    double *out = DATA(g[3]);
    double m[SMALL][SMALL + 1];
    for (Py_ssize_t r = 0; r < k; r++) {
        const double *ar = am + r * n * n;
        for (Py_ssize_t i = 0; i < n; i++) {
            for (Py_ssize_t j = 0; j < n; j++) m[i][j] = ar[i * n + j];
            m[i][i] += lam[r] * ar[i * n + i] + ridge;
            m[i][n] = bm[r * n + i];
        }
        for (Py_ssize_t col = 0; col < n; col++) {
            Py_ssize_t pivot = col;
            for (Py_ssize_t i = col + 1; i < n; i++) {
                if (fabs(m[i][col]) > fabs(m[pivot][col])) pivot = i;
            }
            if (pivot != col) {
                for (Py_ssize_t j = col; j <= n; j++) {
                    const double swap = m[col][j];
                    m[col][j] = m[pivot][j];
                    m[pivot][j] = swap;
                }
            }
            for (Py_ssize_t i = col + 1; i < n; i++) {
                const double f = m[i][col] / m[col][col];
                for (Py_ssize_t j = col; j <= n; j++) m[i][j] -= f * m[col][j];
            }
        }
        for (Py_ssize_t i = n - 1; i >= 0; i--) {
            double acc = m[i][n];
            for (Py_ssize_t j = i + 1; j < n; j++) acc -= m[i][j] * out[r * n + j];
            out[r * n + i] = acc / m[i][i];
        }
    }
    release(g, 4);
    Py_RETURN_NONE;
shape:
    PyErr_SetString(PyExc_ValueError, "damped_solve: shapes differ (or n > 8)");
fail:
    release(g, 4);
    return NULL;
}

/* ridge_inverse(a (k, n, n), ridge, out (k, n, n)): (A + ridge·I)⁻¹ by Gauss–Jordan
 * elimination with partial pivoting. */
static PyObject *ridge_inverse(PyObject *self, PyObject *const *a, Py_ssize_t nargs) {
    Arg g[2];
    double ridge;
    memset(g, 0, sizeof g);
    if (count(nargs, 3, "ridge_inverse") < 0) return NULL;
    if (take(a[0], &g[0], 3, 0, "a") < 0 || doubles(a + 1, &ridge, 1) < 0 ||
        take(a[2], &g[1], 3, 1, "out") < 0)
        goto fail;
    Py_ssize_t k = SHAPE(g[0], 0), n = SHAPE(g[0], 1);
    if (n > SMALL || SHAPE(g[0], 2) != n || SHAPE(g[1], 0) != k || SHAPE(g[1], 1) != n ||
        SHAPE(g[1], 2) != n)
        goto shape;
    const double *am = DATA(g[0]);
    double *out = DATA(g[1]);
    double m[SMALL][2 * SMALL];
    for (Py_ssize_t r = 0; r < k; r++) {
        const double *ar = am + r * n * n;
        for (Py_ssize_t i = 0; i < n; i++) {
            for (Py_ssize_t j = 0; j < n; j++) {
                m[i][j] = ar[i * n + j];
                m[i][n + j] = i == j ? 1.0 : 0.0;
            }
            m[i][i] += ridge;
        }
        for (Py_ssize_t col = 0; col < n; col++) {
            Py_ssize_t pivot = col;
            for (Py_ssize_t i = col + 1; i < n; i++) {
                if (fabs(m[i][col]) > fabs(m[pivot][col])) pivot = i;
            }
            if (pivot != col) {
                for (Py_ssize_t j = 0; j < 2 * n; j++) {
                    const double swap = m[col][j];
                    m[col][j] = m[pivot][j];
                    m[pivot][j] = swap;
                }
            }
            const double scale = 1.0 / m[col][col];
            for (Py_ssize_t j = 0; j < 2 * n; j++) m[col][j] *= scale;
            for (Py_ssize_t i = 0; i < n; i++) {
                if (i == col) continue;
                const double f = m[i][col];
                for (Py_ssize_t j = 0; j < 2 * n; j++) m[i][j] -= f * m[col][j];
            }
        }
        for (Py_ssize_t i = 0; i < n; i++) {
            for (Py_ssize_t j = 0; j < n; j++) out[r * n * n + i * n + j] = m[i][n + j];
        }
    }
    release(g, 2);
    Py_RETURN_NONE;
shape:
    PyErr_SetString(PyExc_ValueError, "ridge_inverse: shapes differ (or n > 8)");
fail:
    release(g, 2);
    return NULL;
}

/* lm_take(theta (k, p), trial, cost (k,), t_cost, chi (k,), t_chi, a (k, p, p), t_a,
 * b (k, p), t_b, lam (k,)), in place: where the trial's cost is finite and no higher,
 * θ, cost, χ², a and b become the trial's and λ shrinks 3×; elsewhere λ grows 4×; λ is
 * kept in [1e-7, 1e7]. */
static PyObject *lm_take(PyObject *self, PyObject *const *a, Py_ssize_t nargs) {
    Arg g[11];
    memset(g, 0, sizeof g);
    if (count(nargs, 11, "lm_take") < 0) return NULL;
    const int dims[] = {2, 2, 1, 1, 1, 1, 3, 3, 2, 2, 1};
    const int out[] = {1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1};
    const char *names[] = {"theta", "trial", "cost", "t_cost", "chi", "t_chi",
                           "a", "t_a", "b", "t_b", "lam"};
    for (int i = 0; i < 11; i++) {
        if (take(a[i], &g[i], dims[i], out[i], names[i]) < 0) goto fail;
    }
    Py_ssize_t k = SHAPE(g[0], 0), p = SHAPE(g[0], 1);
    for (int i = 0; i < 11; i++) {
        if (SHAPE(g[i], 0) != k) goto shape;
    }
    if (SHAPE(g[1], 1) != p || SHAPE(g[6], 1) != p || SHAPE(g[6], 2) != p ||
        SHAPE(g[7], 1) != p || SHAPE(g[7], 2) != p || SHAPE(g[8], 1) != p ||
        SHAPE(g[9], 1) != p)
        goto shape;
    double *theta = DATA(g[0]), *cost = DATA(g[2]), *chi = DATA(g[4]), *am = DATA(g[6]);
    double *bm = DATA(g[8]), *lam = DATA(g[10]);
    const double *trial = DATA(g[1]), *t_cost = DATA(g[3]), *t_chi = DATA(g[5]);
    const double *t_a = DATA(g[7]), *t_b = DATA(g[9]);
    for (Py_ssize_t r = 0; r < k; r++) {
        const int better = isfinite(t_cost[r]) && t_cost[r] <= cost[r];
        double next = better ? lam[r] / 3.0 : lam[r] * 4.0;
        lam[r] = next < 1e-7 ? 1e-7 : (next > 1e7 ? 1e7 : next);
        if (!better) continue;
        memcpy(theta + r * p, trial + r * p, p * sizeof(double));
        memcpy(am + r * p * p, t_a + r * p * p, p * p * sizeof(double));
        memcpy(bm + r * p, t_b + r * p, p * sizeof(double));
        cost[r] = t_cost[r];
        chi[r] = t_chi[r];
    }
    release(g, 11);
    Py_RETURN_NONE;
shape:
    PyErr_SetString(PyExc_ValueError, "lm_take: shapes differ");
fail:
    release(g, 11);
    return NULL;
}

/* -- the module ------------------------------------------------------------------------ */

static PyMethodDef methods[] = {
    {"distances", (PyCFunction)(void (*)(void))distances, METH_FASTCALL, NULL},
    {"static_sums", (PyCFunction)(void (*)(void))static_sums, METH_FASTCALL, NULL},
    {"walk_sums", (PyCFunction)(void (*)(void))walk_sums, METH_FASTCALL, NULL},
    {"damped_solve", (PyCFunction)(void (*)(void))damped_solve, METH_FASTCALL, NULL},
    {"ridge_inverse", (PyCFunction)(void (*)(void))ridge_inverse, METH_FASTCALL, NULL},
    {"lm_take", (PyCFunction)(void (*)(void))lm_take, METH_FASTCALL, NULL},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernels", "The fits' per-reading sums (drone/kernels.py).", -1,
    methods,
};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
