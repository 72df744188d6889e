/* Float32 read-outs of hidden states for scoring candidates: C t and C t^2 of t = tanh(a / 2),
 * a = W x + b, block by block.
 *
 * The compiled form of stable_ds_ros.learning.elm.KernelStates: for every point the
 * preactivations (products with K = d + 1 terms), their tanh (and its square) and the m sums
 * of a read-out, in registers, 16 points at a time (AVX2 + FMA), with the GIL released; a
 * first read-out stores no state (numpy's passes store 40 MB per draw of 1e5 points), a
 * repeated one takes t and t^2 from tanh_blocks.
 * The tanh is 2 / (1 + exp(z)) - 1 of z = -a, as elm.tanh_from_exp computes it, with our own
 * float32 exp (below). Its error bound is elm.TANH_FROM_EXP_ERROR, measured on every float32
 * argument by benchmarks/activations.py --exhaustive.
 *
 * exp(z), z clamped to [-87, 87] (the tanh is -1 or 1 in float32 well before: 1 - tanh(y) <
 * 2 exp(-2 y) is below half an ulp of 1 for y > 10), with u = 2^-24:
 *   k = round(z log2 e); r = z - k ln2 in two steps (Cody & Waite). ln2_hi = 0.693359375 has 9
 *   significant bits, so k ln2_hi is exact for |k| <= 126 and z - k ln2_hi is exact
 *   (Sterbenz); the second step rounds once, at most 0.35 u relative in exp(r) (|r| <= 0.347);
 *   ln2_lo's own rounding, times |k| <= 126, adds under 1e-9.
 *   exp(r) by its Taylor polynomial of degree 7: the remainder is below
 *   e^|r| r^8 / 8! <= 2 * 5.2e-9 relative to exp(r), 0.2 u; Horner with FMA rounds once per
 *   step, about 1.5 u in all (the partial sums are near 1 at the last steps).
 *   Times 2^k by adding k to the exponent field (exact; k in [-126, 126]; a result below
 *   2^-126 is not formed correctly, but it only ever meets 1 + e, which is 1 for it either
 *   way).
 * In all about 2.1 u relative, within the 8 u that elm.tanh_from_exp's analysis assumes of
 * numpy's exp; the rest of that analysis (the sum, the quotient, the - 1) is the same here.
 */
#include "_buffers.h"

#include <stddef.h>

#define MAX_M 8   /* sums of one combine call (outputs of a read-out) */
#define MAX_K 16  /* terms of a preactivation (input dimension + 1) */

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define HAVE_KERNEL 1
#include <immintrin.h>

#define TARGET __attribute__((target("avx2,fma")))

TARGET static inline __m256 exp_lanes(__m256 z)
{
    const __m256 log2e = _mm256_set1_ps(1.44269504088896341f);
    const __m256 ln2_hi = _mm256_set1_ps(0.693359375f);
    const __m256 ln2_lo = _mm256_set1_ps(-2.12194440e-4f);
    __m256 k = _mm256_round_ps(_mm256_mul_ps(z, log2e),
                               _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    __m256 r = _mm256_fnmadd_ps(k, ln2_hi, z);
    r = _mm256_fnmadd_ps(k, ln2_lo, r);
    __m256 p = _mm256_set1_ps(1.0f / 5040.0f);
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 720.0f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 120.0f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 24.0f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 6.0f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(0.5f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f));
    __m256i scale = _mm256_slli_epi32(_mm256_cvtps_epi32(k), 23);
    return _mm256_castsi256_ps(_mm256_add_epi32(_mm256_castps_si256(p), scale));
}

/* 2 / (1 + exp(z)) - 1 = tanh(-z / 2) */
TARGET static inline __m256 tanh_lanes(__m256 z)
{
    const __m256 one = _mm256_set1_ps(1.0f);
    /* max_ps and min_ps return their second operand where one is NaN: constants first, so
     * that NaN stays NaN (as in elm.tanh_from_exp) */
    z = _mm256_min_ps(_mm256_set1_ps(87.0f), _mm256_max_ps(_mm256_set1_ps(-87.0f), z));
    __m256 e = exp_lanes(z);
    return _mm256_sub_ps(_mm256_div_ps(_mm256_set1_ps(2.0f), _mm256_add_ps(one, e)), one);
}

/* t[b, r, j] = tanh_lanes(sum_k Wz[r, k] X[b, k, j]) and q = t * t, 16 points at a time */
TARGET static void blocks_avx2(const float *Wz, const float *X, float *t, float *q,
                               Py_ssize_t nb, Py_ssize_t R, Py_ssize_t K, Py_ssize_t B)
{
    for (Py_ssize_t b = 0; b < nb; b++) {
        const float *x = X + b * K * B;
        for (Py_ssize_t r = 0; r < R; r++) {
            const float *w = Wz + r * K;
            float *tr = t + (b * R + r) * B, *qr = q + (b * R + r) * B;
            for (Py_ssize_t j = 0; j < B; j += 16) {
                __m256 w0 = _mm256_set1_ps(w[0]);
                __m256 z = _mm256_mul_ps(w0, _mm256_loadu_ps(x + j));
                __m256 z2 = _mm256_mul_ps(w0, _mm256_loadu_ps(x + j + 8));
                for (Py_ssize_t k = 1; k < K; k++) {
                    __m256 wk = _mm256_set1_ps(w[k]);
                    z = _mm256_fmadd_ps(wk, _mm256_loadu_ps(x + k * B + j), z);
                    z2 = _mm256_fmadd_ps(wk, _mm256_loadu_ps(x + k * B + j + 8), z2);
                }
                __m256 v = tanh_lanes(z), v2 = tanh_lanes(z2);
                _mm256_storeu_ps(tr + j, v);
                _mm256_storeu_ps(tr + j + 8, v2);
                _mm256_storeu_ps(qr + j, _mm256_mul_ps(v, v));
                _mm256_storeu_ps(qr + j + 8, _mm256_mul_ps(v2, v2));
            }
        }
    }
}

/* out[i, b B + j] = sum_r C[i, r] s_r, s = t or t^2 of the point j of block b: 16 points at a
 * time (two independent lanes of 8, which the CPU overlaps: 0.68 against 0.80 ns per state
 * with one), the m sums in registers, nothing stored but the sums. */
TARGET static inline void combine_m(const float *Wz, const float *X, const float *C, float *out,
                                    Py_ssize_t nb, Py_ssize_t R, Py_ssize_t K, Py_ssize_t B,
                                    Py_ssize_t stride, int squares, const int m)
{
    for (Py_ssize_t b = 0; b < nb; b++) {
        const float *x = X + b * K * B;
        for (Py_ssize_t j = 0; j < B; j += 16) {
            __m256 acc[MAX_M], acc2[MAX_M], xs[MAX_K], xs2[MAX_K];
            for (int i = 0; i < m; i++)
                acc[i] = acc2[i] = _mm256_setzero_ps();
            for (Py_ssize_t k = 0; k < K; k++) {
                xs[k] = _mm256_loadu_ps(x + k * B + j);
                xs2[k] = _mm256_loadu_ps(x + k * B + j + 8);
            }
            for (Py_ssize_t r = 0; r < R; r++) {
                const float *w = Wz + r * K;
                __m256 w0 = _mm256_set1_ps(w[0]);
                __m256 z = _mm256_mul_ps(w0, xs[0]), z2 = _mm256_mul_ps(w0, xs2[0]);
                for (Py_ssize_t k = 1; k < K; k++) {
                    __m256 wk = _mm256_set1_ps(w[k]);
                    z = _mm256_fmadd_ps(wk, xs[k], z);
                    z2 = _mm256_fmadd_ps(wk, xs2[k], z2);
                }
                __m256 v = tanh_lanes(z), v2 = tanh_lanes(z2);
                if (squares) {
                    v = _mm256_mul_ps(v, v);
                    v2 = _mm256_mul_ps(v2, v2);
                }
                for (int i = 0; i < m; i++) {
                    __m256 c = _mm256_set1_ps(C[i * R + r]);
                    acc[i] = _mm256_fmadd_ps(c, v, acc[i]);
                    acc2[i] = _mm256_fmadd_ps(c, v2, acc2[i]);
                }
            }
            for (int i = 0; i < m; i++) {
                _mm256_storeu_ps(out + i * stride + b * B + j, acc[i]);
                _mm256_storeu_ps(out + i * stride + b * B + j + 8, acc2[i]);
            }
        }
    }
}

TARGET static void combine_avx2(const float *Wz, const float *X, const float *C, float *out,
                                Py_ssize_t nb, Py_ssize_t R, Py_ssize_t K, Py_ssize_t B,
                                int squares, int m)
{
    Py_ssize_t stride = nb * B;
    switch (m) {  /* constant m: the sums stay in registers */
    case 1: combine_m(Wz, X, C, out, nb, R, K, B, stride, squares, 1); break;
    case 2: combine_m(Wz, X, C, out, nb, R, K, B, stride, squares, 2); break;
    case 3: combine_m(Wz, X, C, out, nb, R, K, B, stride, squares, 3); break;
    default: combine_m(Wz, X, C, out, nb, R, K, B, stride, squares, m); break;
    }
}

TARGET static void values_avx2(const float *z, float *out, Py_ssize_t n)
{
    for (Py_ssize_t j = 0; j < n; j += 8)
        _mm256_storeu_ps(out + j, tanh_lanes(_mm256_loadu_ps(z + j)));
}

static int cpu_ok(void)
{
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
}
#else
#define HAVE_KERNEL 0
static int cpu_ok(void) { return 0; }
#endif

/* 0 where this CPU runs the kernel, else -1 with RuntimeError set */
static int kernel_ready(void)
{
    if (HAVE_KERNEL && cpu_ok())
        return 0;
    PyErr_SetString(PyExc_RuntimeError, "this CPU has no AVX2 and FMA");
    return -1;
}

PyDoc_STRVAR(tanh_blocks_doc,
"tanh_blocks(Wz, X, t, q)\n\n"
"t[b, r, j] = 2 / (1 + exp(z)) - 1 of z = sum_k Wz[r, k] X[b, k, j], and q = t * t.\n"
"Wz (R, K), X (nb, K, B), t and q (nb, R, B): C-contiguous float32, B a multiple of 16.");

static PyObject *tanh_blocks(PyObject *self, PyObject *args)
{
    static const ArraySpec specs[4] = {{"Wz", 2, 'f', 0, 0}, {"X", 3, 'f', 0, 0},
                                       {"t", 3, 'f', 1, 0}, {"q", 3, 'f', 1, 0}};
    PyObject *o[4];
    Py_buffer v[4];
    if (!PyArg_ParseTuple(args, "OOOO", &o[0], &o[1], &o[2], &o[3]) || kernel_ready() < 0
        || acquire(specs, o, v, 4) < 0)
        return NULL;
    Py_ssize_t R = v[0].shape[0], K = v[0].shape[1], nb = v[1].shape[0], B = v[1].shape[2];
    int ok = K >= 1 && v[1].shape[1] == K && B % 16 == 0;
    for (int i = 2; i < 4; i++)
        ok = ok && v[i].shape[0] == nb && v[i].shape[1] == R && v[i].shape[2] == B;
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "tanh_blocks: shapes must be Wz (R, K), X (nb, K, B),"
                        " t and q (nb, R, B) with B a multiple of 16");
    } else {
#if HAVE_KERNEL
        Py_BEGIN_ALLOW_THREADS
        blocks_avx2(v[0].buf, v[1].buf, v[2].buf, v[3].buf, nb, R, K, B);
        Py_END_ALLOW_THREADS
#endif
    }
    return finish(v, 4);
}

PyDoc_STRVAR(combine_doc,
"combine(Wz, X, C, squares, out)\n\n"
"out[i, b B + j] = sum_r C[i, r] s[b, r, j] with s = t or t * t (squares) and\n"
"t[b, r, j] = 2 / (1 + exp(z)) - 1 of z = sum_k Wz[r, k] X[b, k, j], t never stored.\n"
"Wz (R, K), X (nb, K, B), C (m, R), out (m, nb B): C-contiguous float32, B a multiple of 16,\n"
"K <= 16, m <= 8.");

static PyObject *combine(PyObject *self, PyObject *args)
{
    static const ArraySpec specs[4] = {{"Wz", 2, 'f', 0, 0}, {"X", 3, 'f', 0, 0},
                                       {"C", 2, 'f', 0, 0}, {"out", 2, 'f', 1, 0}};
    PyObject *o[4];
    Py_buffer v[4];
    int squares;
    if (!PyArg_ParseTuple(args, "OOOpO", &o[0], &o[1], &o[2], &squares, &o[3])
        || kernel_ready() < 0 || acquire(specs, o, v, 4) < 0)
        return NULL;
    Py_ssize_t R = v[0].shape[0], K = v[0].shape[1], nb = v[1].shape[0], B = v[1].shape[2];
    Py_ssize_t m = v[2].shape[0];
    int ok = K >= 1 && K <= MAX_K && v[1].shape[1] == K && B % 16 == 0 && v[2].shape[1] == R
        && m >= 1 && m <= MAX_M && v[3].shape[0] == m && v[3].shape[1] == nb * B;
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "combine: shapes must be Wz (R, K), X (nb, K, B), "
                        "C (m, R), out (m, nb B) with B a multiple of 16, K <= 16, m <= 8");
    } else {
#if HAVE_KERNEL
        Py_BEGIN_ALLOW_THREADS
        combine_avx2(v[0].buf, v[1].buf, v[2].buf, v[3].buf, nb, R, K, B, squares, (int)m);
        Py_END_ALLOW_THREADS
#endif
    }
    return finish(v, 4);
}

PyDoc_STRVAR(tanh_values_doc,
"tanh_values(z, out)\n\nout = 2 / (1 + exp(z)) - 1 elementwise, the kernel's tanh alone (for\n"
"its error checks). z, out: C-contiguous float32 of one dimension, size a multiple of 8.");

static PyObject *tanh_values(PyObject *self, PyObject *args)
{
    static const ArraySpec specs[2] = {{"z", 1, 'f', 0, 0}, {"out", 1, 'f', 1, 0}};
    PyObject *o[2];
    Py_buffer v[2];
    if (!PyArg_ParseTuple(args, "OO", &o[0], &o[1]) || kernel_ready() < 0
        || acquire(specs, o, v, 2) < 0)
        return NULL;
    if (v[0].shape[0] != v[1].shape[0] || v[0].shape[0] % 8) {
        PyErr_SetString(PyExc_ValueError, "tanh_values: z and out of one size, a multiple of 8");
    } else {
#if HAVE_KERNEL
        Py_BEGIN_ALLOW_THREADS
        values_avx2(v[0].buf, v[1].buf, v[0].shape[0]);
        Py_END_ALLOW_THREADS
#endif
    }
    return finish(v, 2);
}

static PyObject *available(PyObject *self, PyObject *unused)
{
    return PyBool_FromLong(HAVE_KERNEL && cpu_ok());
}

static PyMethodDef methods[] = {
    {"tanh_blocks", tanh_blocks, METH_VARARGS, tanh_blocks_doc},
    {"combine", combine, METH_VARARGS, combine_doc},
    {"tanh_values", tanh_values, METH_VARARGS, tanh_values_doc},
    {"available", available, METH_NOARGS, "True where this CPU runs the kernel (AVX2, FMA)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_activations",
    "Fused float32 hidden states (preactivation, tanh, square) for candidate scoring.",
    -1, methods,
};

PyMODINIT_FUNC PyInit__activations(void)
{
    return PyModule_Create(&module);
}
