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
#include "_buffers.h"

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

/* one field of either kind */
typedef struct {
    const Folded *folded;
    const Stacked *stacked;
} Field;

static void eval(const Field *f, Py_ssize_t d, Py_ssize_t R, const double *x, Py_ssize_t n,
                 double *v, double *a)
{
    if (f->folded)
        field(f->folded->inner, f->folded->shift, f->folded->outer, f->folded->offset, d, R, x,
              n, v, a);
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

/* The seven arrays of a tune task's models, from v[0..7) (offset, scale, weights, biases,
 * readout, speed, owner) for n rows: 1 with m, d and R set if their shapes agree and every
 * owner is in range, else 0. */
static int stacked_from(const Py_buffer *v, Py_ssize_t n, Stacked *m, Py_ssize_t *d,
                        Py_ssize_t *R)
{
    Py_ssize_t M = v[0].shape[0];
    *d = v[0].shape[1];
    *R = v[2].shape[2];
    int ok = M >= 1 && *d >= 1 && v[1].shape[0] == M && v[1].shape[1] == *d
        && v[2].shape[0] == M && v[2].shape[1] == *d && v[3].shape[0] == M
        && v[3].shape[1] == *R && v[4].shape[0] == M && v[4].shape[1] == *R
        && v[4].shape[2] == *d && v[5].shape[0] == M && v[6].shape[0] == n;
    const long long *owner = v[6].buf;
    for (Py_ssize_t i = 0; ok && i < n; i++)
        ok = owner[i] >= 0 && owner[i] < M;
    *m = (Stacked){v[0].buf, v[1].buf, v[2].buf, v[3].buf, v[4].buf, v[5].buf, owner};
    return ok;
}

#define STACKED_SPECS                                                                     \
    {"offset", 2, 'd', 0, 0}, {"scale", 2, 'd', 0, 0}, {"weights", 3, 'd', 0, 0},         \
    {"biases", 2, 'd', 0, 0}, {"readout", 3, 'd', 0, 0}, {"speed", 1, 'd', 0, 0},         \
    {"owner", 1, 'q', 0, 0}

/* rk4 of field f over the paths of v[path] (steps + 1, n, d), steps dt and max_step (or NULL);
 * MemoryError where its work space cannot be had */
static void run_rk4(const Field *f, Py_ssize_t d, Py_ssize_t R, const Py_buffer *dt,
                    const Py_buffer *max_step, const Py_buffer *path)
{
    Py_ssize_t steps = path->shape[0] - 1, n = path->shape[1];
    double *work = malloc(sizeof(double) * (size_t)(5 * n * d + n + R + 1));
    if (!work) {
        PyErr_NoMemory();
        return;
    }
    Py_BEGIN_ALLOW_THREADS
    rk4(f, d, R, dt->buf, max_step->buf, n, steps, path->buf, work);
    Py_END_ALLOW_THREADS
    free(work);
}

PyDoc_STRVAR(rk4_doc,
"rk4(inner, shift, outer, offset, dt, max_step, path)\n\n"
"Classical Runge-Kutta on v(x) = tanh(x inner + shift) outer + offset from path[0] (the\n"
"starts) over path.shape[0] - 1 steps, written into path (steps + 1, n, d). inner (d, R),\n"
"shift (R,), outer (R, d), offset (d,), dt (n,), max_step (n,) or None: C-contiguous\n"
"float64. With max_step a start's step is min(dt, max_step / max(|k1|, 1e-300)).");

static PyObject *rk4_py(PyObject *self, PyObject *args)
{
    static const ArraySpec specs[7] = {
        {"inner", 2, 'd', 0, 0}, {"shift", 1, 'd', 0, 0}, {"outer", 2, 'd', 0, 0},
        {"offset", 1, 'd', 0, 0}, {"dt", 1, 'd', 0, 0}, {"max_step", 1, 'd', 0, 1},
        {"path", 3, 'd', 1, 0}};
    PyObject *o[7];
    Py_buffer v[7];
    if (!PyArg_ParseTuple(args, "OOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6])
        || acquire(specs, o, v, 7) < 0)
        return NULL;
    Py_ssize_t d = v[0].shape[0], R = v[0].shape[1], n = v[6].shape[1];
    int ok = d >= 1 && v[1].shape[0] == R && v[2].shape[0] == R && v[2].shape[1] == d
        && v[3].shape[0] == d && v[4].shape[0] == n && (!v[5].buf || v[5].shape[0] == n)
        && v[6].shape[0] >= 1 && v[6].shape[2] == d;
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "rk4: shapes must be inner (d, R), shift (R,), "
                        "outer (R, d), offset (d,), dt and max_step (n,), path (m, n, d)");
    } else {
        Folded folded = {v[0].buf, v[1].buf, v[2].buf, v[3].buf};
        Field f = {&folded, NULL};
        run_rk4(&f, d, R, &v[4], &v[5], &v[6]);
    }
    return finish(v, 7);
}

PyDoc_STRVAR(rk4_stacked_doc,
"rk4_stacked(offset, scale, weights, biases, readout, speed, owner, dt, max_step, path)\n\n"
"rk4's integration of the rows of a tune task: row i follows the model owner[i],\n"
"v = (f(((x - offset) scale) W + b) readout) speed with the Fermi function f. offset and\n"
"scale (M, d), weights (M, d, R), biases (M, R), readout (M, R, d), speed (M,): float64;\n"
"owner (n,) int64 in [0, M); dt (n,), max_step (n,) or None, path (steps + 1, n, d).");

static PyObject *rk4_stacked_py(PyObject *self, PyObject *args)
{
    static const ArraySpec specs[10] = {STACKED_SPECS, {"dt", 1, 'd', 0, 0},
                                        {"max_step", 1, 'd', 0, 1}, {"path", 3, 'd', 1, 0}};
    PyObject *o[10];
    Py_buffer v[10];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8], &o[9]) || acquire(specs, o, v, 10) < 0)
        return NULL;
    Py_ssize_t d, R, n = v[9].shape[1];
    Stacked stacked;
    int ok = stacked_from(v, n, &stacked, &d, &R) && v[7].shape[0] == n
        && (!v[8].buf || v[8].shape[0] == n) && v[9].shape[0] >= 1 && v[9].shape[2] == d;
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "rk4_stacked: shapes must be offset and scale "
                        "(M, d), weights (M, d, R), biases (M, R), readout (M, R, d), "
                        "speed (M,), owner (n,) in [0, M), dt and max_step (n,), path "
                        "(m, n, d)");
    } else {
        Field f = {NULL, &stacked};
        run_rk4(&f, d, R, &v[7], &v[8], &v[9]);
    }
    return finish(v, 10);
}

PyDoc_STRVAR(dopri_stacked_doc,
"dopri_stacked(offset, scale, weights, biases, readout, speed, owner, x0, times, rtol, atol,\n"
"              escape, max_steps, out)\n\n"
"metrics.integrate of the rows of a tune task (the fields as in rk4_stacked), each start on\n"
"its own: states at times into out (T, n, d), which the caller fills with inf. x0 (n, d),\n"
"times (T,) increasing and > 0, escape (2, d) or None: float64.");

static PyObject *dopri_stacked_py(PyObject *self, PyObject *args)
{
    static const ArraySpec specs[11] = {STACKED_SPECS, {"x0", 2, 'd', 0, 0},
                                        {"times", 1, 'd', 0, 0}, {"escape", 2, 'd', 0, 1},
                                        {"out", 3, 'd', 1, 0}};
    PyObject *o[11];
    Py_buffer v[11];
    double rtol, atol;
    long long max_steps;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOddOLO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &rtol, &atol, &o[9], &max_steps, &o[10])
        || acquire(specs, o, v, 11) < 0)
        return NULL;
    Py_ssize_t d, R, n = v[7].shape[0], T = v[8].shape[0];
    Stacked stacked;
    int ok = stacked_from(v, n, &stacked, &d, &R) && v[7].shape[1] == d && T >= 1
        && v[10].shape[0] == T && v[10].shape[1] == n && v[10].shape[2] == d
        && (!v[9].buf || (v[9].shape[0] == 2 && v[9].shape[1] == d));
    const double *times = v[8].buf;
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
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; i++)
            dopri_start(&stacked, i, d, R, v[7].buf, times, T, rtol, atol, v[9].buf,
                        max_steps, v[10].buf, n, work);
        Py_END_ALLOW_THREADS
        free(work);
    }
    return finish(v, 11);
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
