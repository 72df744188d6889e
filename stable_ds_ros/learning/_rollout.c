/* RK4 rollouts of ELM fields (Eq. 3) in float64, with the GIL released: one folded field
 * (rk4) or the rows of several models (rk4_stacked).
 *
 * The compiled form of stable_ds_ros.learning.metrics.rollout for the closure of
 * StableDS.velocity_function: v(x) = tanh(x inner + shift) outer + offset with the same step
 * rule and the same order of the RK4 sums. It equals the numpy loop to rounding, not bit for
 * bit: libm's tanh differs from numpy's SIMD tanh by up to 3 ulp, and BLAS sums the products
 * in another order (measured: 2e-15 relative on paths). A rollout of a few starts calls the
 * field thousands
 * of times on a handful of points: in numpy each call costs microseconds of interpreter, and
 * holds the GIL that the certificate beside it (learn_job) needs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* v[i, :] for the n points x[i, :] (d each); a: scratch of R */
static void field(const double *inner, const double *shift, const double *outer,
                  const double *offset, Py_ssize_t d, Py_ssize_t R, const double *x,
                  Py_ssize_t n, double *v, double *a)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *xi = x + i * d;
        for (Py_ssize_t r = 0; r < R; r++)
            a[r] = 0.0;
        for (Py_ssize_t k = 0; k < d; k++)
            for (Py_ssize_t r = 0; r < R; r++)
                a[r] += xi[k] * inner[k * R + r];
        for (Py_ssize_t r = 0; r < R; r++)
            a[r] = tanh(a[r] + shift[r]);
        for (Py_ssize_t j = 0; j < d; j++) {
            double s = 0.0;
            for (Py_ssize_t r = 0; r < R; r++)
                s += a[r] * outer[r * d + j];
            v[i * d + j] = s + offset[j];
        }
    }
}

/* numpy's minimum and maximum: a NaN operand gives NaN */
static double nan_min(double a, double b) { return (a != a || b != b) ? NAN : (a < b ? a : b); }
static double nan_max(double a, double b) { return (a != a || b != b) ? NAN : (a > b ? a : b); }

/* The rows' fields of a tune task (tune_tasks.StackedField): row i follows the model
 * owner[i], v = (f(((x - offset) scale) W + b) readout) speed with the exact Fermi function
 * of logistic.expit (its argument clipped at 708). */
typedef struct {
    const double *offset, *scale, *weights, *biases, *readout, *speed;
    const long long *owner;
} Stacked;

static void stacked_field(const Stacked *m, Py_ssize_t d, Py_ssize_t R, const double *x,
                          Py_ssize_t n, double *v, double *a)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        long long k = m->owner[i];
        const double *xi = x + i * d, *off = m->offset + k * d, *sc = m->scale + k * d;
        const double *W = m->weights + k * d * R, *b = m->biases + k * R;
        const double *out = m->readout + k * R * d;
        for (Py_ssize_t r = 0; r < R; r++)
            a[r] = 0.0;
        for (Py_ssize_t j = 0; j < d; j++) {
            double u = (xi[j] - off[j]) * sc[j];
            for (Py_ssize_t r = 0; r < R; r++)
                a[r] += u * W[j * R + r];
        }
        for (Py_ssize_t r = 0; r < R; r++) {
            double e = -(a[r] + b[r]);
            e = (e != e || e < 708.0) ? e : 708.0;  /* np.minimum(e, 708): NaN stays NaN */
            a[r] = 1.0 / (1.0 + exp(e));
        }
        for (Py_ssize_t j = 0; j < d; j++) {
            double s = 0.0;
            for (Py_ssize_t r = 0; r < R; r++)
                s += a[r] * out[r * d + j];
            v[i * d + j] = s * m->speed[k];
        }
    }
}

typedef struct {
    const double *inner, *shift, *outer, *offset;
} Folded;

static void folded_field(const Folded *f, Py_ssize_t d, Py_ssize_t R, const double *x,
                         Py_ssize_t n, double *v, double *a)
{
    field(f->inner, f->shift, f->outer, f->offset, d, R, x, n, v, a);
}

/* one field of either kind */
typedef struct {
    const Folded *folded;
    const Stacked *stacked;
} Field;

static void eval(const Field *f, Py_ssize_t d, Py_ssize_t R, const double *x, Py_ssize_t n,
                 double *v, double *a)
{
    if (f->folded)
        folded_field(f->folded, d, R, x, n, v, a);
    else
        stacked_field(f->stacked, d, R, x, n, v, a);
}

static void rk4(const Field *f, Py_ssize_t d, Py_ssize_t R, const double *dt,
                const double *max_step, Py_ssize_t n, Py_ssize_t steps, double *path,
                double *work)
{
    double *k1 = work, *k2 = k1 + n * d, *k3 = k2 + n * d, *k4 = k3 + n * d;
    double *y = k4 + n * d, *h = y + n * d, *a = h + n;
    for (Py_ssize_t i = 0; i < n; i++)
        h[i] = dt[i];
    for (Py_ssize_t s = 0; s < steps; s++) {
        const double *x = path + s * n * d;
        double *next = path + (s + 1) * n * d;
        eval(f, d, R, x, n, k1, a);
        if (max_step) {
            for (Py_ssize_t i = 0; i < n; i++) {
                double q = 0.0;
                for (Py_ssize_t j = 0; j < d; j++)
                    q += k1[i * d + j] * k1[i * d + j];
                h[i] = nan_min(dt[i], max_step[i] / nan_max(sqrt(q), 1e-300));
            }
        }
        for (Py_ssize_t i = 0; i < n * d; i++)
            y[i] = x[i] + 0.5 * h[i / d] * k1[i];
        eval(f, d, R, y, n, k2, a);
        for (Py_ssize_t i = 0; i < n * d; i++)
            y[i] = x[i] + 0.5 * h[i / d] * k2[i];
        eval(f, d, R, y, n, k3, a);
        for (Py_ssize_t i = 0; i < n * d; i++)
            y[i] = x[i] + h[i / d] * k3[i];
        eval(f, d, R, y, n, k4, a);
        for (Py_ssize_t i = 0; i < n * d; i++)
            next[i] = x[i] + h[i / d] / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

/* Dormand-Prince 5(4), as metrics._DP_A, _DP_B, _DP_E (E = B - B*, zero entries skipped) */
static const double DP_A[7][6] = {
    {0},
    {1.0 / 5},
    {3.0 / 40, 9.0 / 40},
    {44.0 / 45, -56.0 / 15, 32.0 / 9},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656},
    {35.0 / 384, 0.0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84},
};
static const double DP_B[7] = {35.0 / 384, 0.0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784,
                               11.0 / 84, 0.0};
static double DP_E[7];

static void dp_init(void)
{
    static const double star[7] = {5179.0 / 57600, 0.0, 7571.0 / 16695, 393.0 / 640,
                                   -92097.0 / 339200, 187.0 / 2100, 1.0 / 40};
    for (int j = 0; j < 7; j++)
        DP_E[j] = DP_B[j] - star[j];
}

/* metrics._combine: sum_j c[j] ks[j] over the nonzero c, in their order, component j */
static double combine_at(const double *c, int count, const double *ks, Py_ssize_t d,
                         Py_ssize_t j)
{
    double out = 0.0;
    int first = 1;
    for (int s = 0; s < count; s++) {
        if (c[s] == 0.0)
            continue;
        out = first ? c[s] * ks[s * d + j] : out + c[s] * ks[s * d + j];
        first = 0;
    }
    return out;
}

static int finite_all(const double *v, Py_ssize_t d)
{
    for (Py_ssize_t j = 0; j < d; j++)
        if (!isfinite(v[j]))
            return 0;
    return 1;
}

/* metrics.integrate for one start (index i of the rows): its states at times, into out
 * (T, n, d) (left as they are, inf, where the start did not reach a time) */
static void dopri_start(const Stacked *m, Py_ssize_t i, Py_ssize_t d, Py_ssize_t R,
                        const double *x0, const double *times, Py_ssize_t T, double rtol,
                        double atol, const double *escape, long long max_steps, double *out,
                        Py_ssize_t n, double *work)
{
    Stacked one = *m;
    one.owner = m->owner + i;
    Field f = {NULL, &one};
    double *x = work, *k1 = x + d, *ks = k1 + d, *y = ks + 7 * d, *nw = y + d, *a = nw + d;
    const double last = times[T - 1];
    for (Py_ssize_t j = 0; j < d; j++)
        x[j] = x0[i * d + j];
    eval(&f, d, R, x, 1, k1, a);
    double speed = 0.0, size = 0.0;
    for (Py_ssize_t j = 0; j < d; j++) {
        speed += k1[j] * k1[j];
        size += x[j] * x[j];
    }
    speed = sqrt(speed);
    double scale = atol + rtol * sqrt(size);
    double h = nan_min(last, 0.01 * scale / nan_max(speed, 1e-300) + 1e-3 * last);
    double t = 0.0;
    Py_ssize_t slot = 0;
    int alive = finite_all(x, d) && finite_all(k1, d);
    long long steps = 0;
    while (alive && slot < T) {
        double hi = nan_min(h, times[slot] - t);
        for (Py_ssize_t j = 0; j < d; j++)
            ks[j] = k1[j];
        for (int st = 1; st < 7; st++) {
            for (Py_ssize_t j = 0; j < d; j++)
                y[j] = x[j] + hi * combine_at(DP_A[st], st, ks, d, j);
            eval(&f, d, R, y, 1, ks + st * d, a);
        }
        double ratio = 0.0;
        for (Py_ssize_t j = 0; j < d; j++) {
            nw[j] = x[j] + hi * combine_at(DP_B, 7, ks, d, j);
            double err = hi * combine_at(DP_E, 7, ks, d, j);
            double tol = atol + rtol * nan_max(fabs(x[j]), fabs(nw[j]));
            double q = err / tol;
            ratio += q * q;
        }
        ratio = sqrt(ratio / (double)d);
        if (!isfinite(ratio))
            ratio = INFINITY;
        int ok = ratio <= 1.0;
        if (ok) {
            for (Py_ssize_t j = 0; j < d; j++) {
                x[j] = nw[j];
                k1[j] = ks[6 * d + j];
            }
            t = t + hi;
        }
        double factor = 0.9 * pow(nan_max(ratio, 1e-10), -0.2);
        factor = factor < 0.2 ? 0.2 : (factor > 5.0 ? 5.0 : factor);
        h = ok ? hi * factor : hi * nan_min(factor, 0.5);
        steps += 1;
        int bad = 0;
        if (ok) {
            bad = !finite_all(x, d) || !finite_all(k1, d);
            for (Py_ssize_t j = 0; escape && j < d; j++)
                bad |= x[j] < escape[j] || x[j] > escape[d + j];
            if (bad)
                alive = 0;
        }
        if (steps >= max_steps || h < 1e-12 * last)
            alive = 0;
        if (ok && !bad && t >= times[slot] * (1 - 1e-12)) {
            for (Py_ssize_t j = 0; j < d; j++)
                out[(slot * n + i) * d + j] = x[j];
            slot += 1;
        }
    }
}

static int get_doubles(PyObject *obj, Py_buffer *view, int ndim, int writable, const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0)
        return -1;
    if (view->ndim != ndim || view->itemsize != 8 || view->format == NULL
        || !(view->format[0] == 'd' && view->format[1] == '\0')) {
        PyErr_Format(PyExc_ValueError, "%s must be a C-contiguous float64 array of %d "
                     "dimensions", name, ndim);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

PyDoc_STRVAR(rk4_doc,
"rk4(inner, shift, outer, offset, dt, max_step, path)\n\n"
"Classical Runge-Kutta on v(x) = tanh(x inner + shift) outer + offset from path[0] (the\n"
"starts) over path.shape[0] - 1 steps, written into path (steps + 1, n, d). inner (d, R),\n"
"shift (R,), outer (R, d), offset (d,), dt (n,), max_step (n,) or None: C-contiguous\n"
"float64. With max_step a start's step is min(dt, max_step / max(|k1|, 1e-300)).");

static PyObject *rk4_py(PyObject *self, PyObject *args)
{
    PyObject *objs[7];
    if (!PyArg_ParseTuple(args, "OOOOOOO", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4],
                          &objs[5], &objs[6]))
        return NULL;
    static const char *names[7] = {"inner", "shift", "outer", "offset", "dt", "max_step",
                                   "path"};
    static const int dims[7] = {2, 1, 2, 1, 1, 1, 3};
    Py_buffer v[7];
    int got = 0, has_max = objs[5] != Py_None;
    for (; got < 7; got++) {
        if (got == 5 && !has_max)
            continue;
        if (get_doubles(objs[got], &v[got], dims[got], got == 6, names[got]) < 0)
            break;
    }
    if (got == 7) {
        Py_ssize_t d = v[0].shape[0], R = v[0].shape[1];
        Py_ssize_t steps = v[6].shape[0] - 1, n = v[6].shape[1];
        int ok = d >= 1 && R >= 0 && v[1].shape[0] == R && v[2].shape[0] == R
            && v[2].shape[1] == d && v[3].shape[0] == d && v[4].shape[0] == n
            && (!has_max || v[5].shape[0] == n) && steps >= 0 && v[6].shape[2] == d;
        double *work = NULL;
        if (!ok) {
            PyErr_SetString(PyExc_ValueError, "rk4: shapes must be inner (d, R), shift (R,), "
                            "outer (R, d), offset (d,), dt and max_step (n,), path (m, n, d)");
        } else if (!(work = malloc(sizeof(double) * (size_t)(5 * n * d + n + R + 1)))) {
            PyErr_NoMemory();
        } else {
            Folded folded = {v[0].buf, v[1].buf, v[2].buf, v[3].buf};
            Field f = {&folded, NULL};
            Py_BEGIN_ALLOW_THREADS
            rk4(&f, d, R, v[4].buf, has_max ? v[5].buf : NULL, n, steps, v[6].buf, work);
            Py_END_ALLOW_THREADS
            free(work);
        }
    }
    for (int i = 0; i < got; i++)
        if (i != 5 || has_max)
            PyBuffer_Release(&v[i]);
    if (PyErr_Occurred())
        return NULL;
    Py_RETURN_NONE;
}

static int get_owner(PyObject *obj, Py_buffer *view)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return -1;
    if (view->ndim != 1 || view->itemsize != 8 || view->format == NULL
        || !((view->format[0] == 'q' || view->format[0] == 'l') && view->format[1] == '\0')) {
        PyErr_SetString(PyExc_ValueError, "owner must be a C-contiguous int64 array of 1 "
                        "dimension");
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

PyDoc_STRVAR(rk4_stacked_doc,
"rk4_stacked(offset, scale, weights, biases, readout, speed, owner, dt, max_step, path)\n\n"
"rk4's integration of the rows of a tune task: row i follows the model owner[i],\n"
"v = (f(((x - offset) scale) W + b) readout) speed with the Fermi function f. offset and\n"
"scale (M, d), weights (M, d, R), biases (M, R), readout (M, R, d), speed (M,): float64;\n"
"owner (n,) int64 in [0, M); dt (n,), max_step (n,) or None, path (steps + 1, n, d).");

static PyObject *rk4_stacked_py(PyObject *self, PyObject *args)
{
    PyObject *objs[10];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOO", &objs[0], &objs[1], &objs[2], &objs[3],
                          &objs[4], &objs[5], &objs[6], &objs[7], &objs[8], &objs[9]))
        return NULL;
    static const char *names[10] = {"offset", "scale", "weights", "biases", "readout",
                                    "speed", "owner", "dt", "max_step", "path"};
    static const int dims[10] = {2, 2, 3, 2, 3, 1, 1, 1, 1, 3};
    Py_buffer v[10];
    int got = 0, has_max = objs[8] != Py_None;
    for (; got < 10; got++) {
        if (got == 8 && !has_max)
            continue;
        int status = got == 6 ? get_owner(objs[6], &v[6])
            : get_doubles(objs[got], &v[got], dims[got], got == 9, names[got]);
        if (status < 0)
            break;
    }
    if (got == 10) {
        Py_ssize_t M = v[0].shape[0], d = v[0].shape[1], R = v[2].shape[2];
        Py_ssize_t steps = v[9].shape[0] - 1, n = v[9].shape[1];
        int ok = M >= 1 && d >= 1 && R >= 0 && v[1].shape[0] == M && v[1].shape[1] == d
            && v[2].shape[0] == M && v[2].shape[1] == d && v[3].shape[0] == M
            && v[3].shape[1] == R && v[4].shape[0] == M && v[4].shape[1] == R
            && v[4].shape[2] == d && v[5].shape[0] == M && v[6].shape[0] == n
            && v[7].shape[0] == n && (!has_max || v[8].shape[0] == n) && steps >= 0
            && v[9].shape[2] == d;
        const long long *owner = v[6].buf;
        for (Py_ssize_t i = 0; ok && i < n; i++)
            ok = owner[i] >= 0 && owner[i] < M;
        double *work = NULL;
        if (!ok) {
            PyErr_SetString(PyExc_ValueError, "rk4_stacked: shapes must be offset and scale "
                            "(M, d), weights (M, d, R), biases (M, R), readout (M, R, d), "
                            "speed (M,), owner (n,) in [0, M), dt and max_step (n,), path "
                            "(m, n, d)");
        } else if (!(work = malloc(sizeof(double) * (size_t)(5 * n * d + n + R + 1)))) {
            PyErr_NoMemory();
        } else {
            Stacked stacked = {v[0].buf, v[1].buf, v[2].buf, v[3].buf, v[4].buf, v[5].buf,
                               owner};
            Field f = {NULL, &stacked};
            Py_BEGIN_ALLOW_THREADS
            rk4(&f, d, R, v[7].buf, has_max ? v[8].buf : NULL, n, steps, v[9].buf, work);
            Py_END_ALLOW_THREADS
            free(work);
        }
    }
    for (int i = 0; i < got; i++)
        if (i != 8 || has_max)
            PyBuffer_Release(&v[i]);
    if (PyErr_Occurred())
        return NULL;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(dopri_stacked_doc,
"dopri_stacked(offset, scale, weights, biases, readout, speed, owner, x0, times, rtol, atol,\n"
"              escape, max_steps, out)\n\n"
"metrics.integrate of the rows of a tune task (the fields as in rk4_stacked), each start on\n"
"its own: states at times into out (T, n, d), which the caller fills with inf. x0 (n, d),\n"
"times (T,) increasing and > 0, escape (2, d) or None: float64.");

static PyObject *dopri_stacked_py(PyObject *self, PyObject *args)
{
    PyObject *objs[14];
    double rtol, atol;
    long long max_steps;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOddOLO", &objs[0], &objs[1], &objs[2], &objs[3],
                          &objs[4], &objs[5], &objs[6], &objs[7], &objs[8], &rtol, &atol,
                          &objs[11], &max_steps, &objs[13]))
        return NULL;
    static const char *names[14] = {"offset", "scale", "weights", "biases", "readout", "speed",
                                    "owner", "x0", "times", "", "", "escape", "", "out"};
    static const int dims[14] = {2, 2, 3, 2, 3, 1, 1, 2, 1, 0, 0, 2, 0, 3};
    static const int used[] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 11, 13};
    Py_buffer v[14];
    int got = 0, has_escape = objs[11] != Py_None;
    for (; got < 11; got++) {
        int k = used[got];
        if (k == 11 && !has_escape)
            continue;
        int status = k == 6 ? get_owner(objs[6], &v[6])
            : get_doubles(objs[k], &v[k], dims[k], k == 13, names[k]);
        if (status < 0)
            break;
    }
    if (got == 11) {
        Py_ssize_t M = v[0].shape[0], d = v[0].shape[1], R = v[2].shape[2];
        Py_ssize_t n = v[7].shape[0], T = v[8].shape[0];
        int ok = M >= 1 && d >= 1 && R >= 0 && v[1].shape[0] == M && v[1].shape[1] == d
            && v[2].shape[0] == M && v[2].shape[1] == d && v[3].shape[0] == M
            && v[3].shape[1] == R && v[4].shape[0] == M && v[4].shape[1] == R
            && v[4].shape[2] == d && v[5].shape[0] == M && v[6].shape[0] == n
            && v[7].shape[1] == d && T >= 1 && v[13].shape[0] == T && v[13].shape[1] == n
            && v[13].shape[2] == d && (!has_escape || (v[11].shape[0] == 2
                                                       && v[11].shape[1] == d));
        const long long *owner = v[6].buf;
        const double *times = v[8].buf;
        for (Py_ssize_t i = 0; ok && i < n; i++)
            ok = owner[i] >= 0 && owner[i] < M;
        for (Py_ssize_t k = 0; ok && k < T; k++)
            ok = times[k] > (k ? times[k - 1] : 0.0);
        double *work = NULL;
        if (!ok) {
            PyErr_SetString(PyExc_ValueError, "dopri_stacked: shapes must be as rk4_stacked's, "
                            "x0 (n, d), times (T,) increasing and > 0, escape (2, d), out "
                            "(T, n, d)");
        } else if (!(work = malloc(sizeof(double) * (size_t)(11 * d + R + 1)))) {
            PyErr_NoMemory();
        } else {
            Stacked stacked = {v[0].buf, v[1].buf, v[2].buf, v[3].buf, v[4].buf, v[5].buf,
                               owner};
            const double *escape = has_escape ? v[11].buf : NULL;
            Py_BEGIN_ALLOW_THREADS
            for (Py_ssize_t i = 0; i < n; i++)
                dopri_start(&stacked, i, d, R, v[7].buf, times, T, rtol, atol, escape,
                            max_steps, v[13].buf, n, work);
            Py_END_ALLOW_THREADS
            free(work);
        }
    }
    for (int g = 0; g < got; g++)
        if (used[g] != 11 || has_escape)
            PyBuffer_Release(&v[used[g]]);
    if (PyErr_Occurred())
        return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"dopri_stacked", dopri_stacked_py, METH_VARARGS, dopri_stacked_doc},
    {"rk4", rk4_py, METH_VARARGS, rk4_doc},
    {"rk4_stacked", rk4_stacked_py, METH_VARARGS, rk4_stacked_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_rollout", "RK4 rollouts of ELM fields in float64.", -1, methods,
};

PyMODINIT_FUNC PyInit__rollout(void)
{
    dp_init();
    return PyModule_Create(&module);
}
