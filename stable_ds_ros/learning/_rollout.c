/* RK4 rollouts of one ELM field (Eq. 3) in float64, with the GIL released.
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

static void rk4(const double *inner, const double *shift, const double *outer,
                const double *offset, Py_ssize_t d, Py_ssize_t R, const double *dt,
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
        field(inner, shift, outer, offset, d, R, x, n, k1, a);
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
        field(inner, shift, outer, offset, d, R, y, n, k2, a);
        for (Py_ssize_t i = 0; i < n * d; i++)
            y[i] = x[i] + 0.5 * h[i / d] * k2[i];
        field(inner, shift, outer, offset, d, R, y, n, k3, a);
        for (Py_ssize_t i = 0; i < n * d; i++)
            y[i] = x[i] + h[i / d] * k3[i];
        field(inner, shift, outer, offset, d, R, y, n, k4, a);
        for (Py_ssize_t i = 0; i < n * d; i++)
            next[i] = x[i] + h[i / d] / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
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
            Py_BEGIN_ALLOW_THREADS
            rk4(v[0].buf, v[1].buf, v[2].buf, v[3].buf, d, R, v[4].buf,
                has_max ? v[5].buf : NULL, n, steps, v[6].buf, work);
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

static PyMethodDef methods[] = {
    {"rk4", rk4_py, METH_VARARGS, rk4_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_rollout", "RK4 rollouts of one ELM field in float64.", -1, methods,
};

PyMODINIT_FUNC PyInit__rollout(void)
{
    return PyModule_Create(&module);
}
