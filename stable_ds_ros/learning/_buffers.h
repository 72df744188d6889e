/* The arrays an entry point of _activations.c or _rollout.c takes, checked and held in one
 * place: each a C-contiguous buffer of one element type and number of dimensions (writable
 * where the function writes it), None allowed where optional. */
#ifndef STABLE_DS_BUFFERS_H
#define STABLE_DS_BUFFERS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <string.h>

typedef struct {
    const char *name;
    int ndim;
    char type;     /* 'f' float32, 'd' float64, 'q' int64 */
    int writable;
    int optional;  /* None gives a view with buf NULL */
} ArraySpec;

static int type_matches(const Py_buffer *view, char type)
{
    const char *f = view->format;
    if (f == NULL || f[0] == '\0' || f[1] != '\0')
        return 0;
    if (type == 'q')
        return view->itemsize == 8 && (f[0] == 'q' || f[0] == 'l');
    return view->itemsize == (type == 'f' ? 4 : 8) && f[0] == type;
}

/* Buffers of objs[0..count) as specs says, into views (zeroed first). 0, or -1 with an
 * exception set and nothing held. */
static int acquire(const ArraySpec *specs, PyObject *const *objs, Py_buffer *views, int count)
{
    static const char *types[] = {"float32", "float64", "int64"};
    memset(views, 0, sizeof(Py_buffer) * (size_t)count);
    for (int i = 0; i < count; i++) {
        const ArraySpec *s = &specs[i];
        if (s->optional && objs[i] == Py_None)
            continue;
        int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (s->writable ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(objs[i], &views[i], flags) < 0) {
            memset(&views[i], 0, sizeof(Py_buffer));
        } else if (views[i].ndim == s->ndim && type_matches(&views[i], s->type)) {
            continue;
        } else {
            PyErr_Format(PyExc_ValueError, "%s must be a C-contiguous %s array of %d "
                         "dimensions", s->name,
                         types[s->type == 'f' ? 0 : (s->type == 'd' ? 1 : 2)], s->ndim);
        }
        for (int k = 0; k <= i; k++)
            PyBuffer_Release(&views[k]);  /* a view not held (obj NULL) is left as it is */
        return -1;
    }
    return 0;
}

static void release(Py_buffer *views, int count)
{
    for (int i = 0; i < count; i++)
        PyBuffer_Release(&views[i]);
}

/* The end of an entry point: the views released, None or the exception raised. */
static PyObject *finish(Py_buffer *views, int count)
{
    release(views, count);
    if (PyErr_Occurred())
        return NULL;
    Py_RETURN_NONE;
}

#endif
