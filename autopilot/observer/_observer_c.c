/* Compiled step of the rotor-state observer (autopilot/observer/observer.py,
 * RotorStateObserver.update); the Python method stays the reference.
 *
 * obs_step(A, B, C1, L, x, xp, nu, y, y_trim, du) -> bool
 *   if every entry of y and du is finite:
 *     xp = A x + B du;  y -= y_trim;  nu = y - C1 xp;  x = L nu + xp;  return True
 *   else: nothing is written, return False (the caller resets the observer)
 * A (n x n), B (n x 4), C1 (m x n), L (n x m), x/xp (n), nu/y/y_trim (m), du (4): contiguous
 * float64 numpy arrays, written in place. The products sum in index order, numpy's BLAS in its
 * own: agreement to rounding (tests/test_observer_fast.py). -ffp-contract=off.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define MAX_N 64

typedef struct {
    Py_buffer view;
    double *p;
    Py_ssize_t n;
} Arr;

static int get_arr(PyObject *obj, Arr *a, int writable)
{
    if (PyObject_GetBuffer(obj, &a->view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    if (a->view.itemsize != 8 || a->view.format == NULL || strcmp(a->view.format, "d") != 0) {
        PyBuffer_Release(&a->view);
        PyErr_SetString(PyExc_ValueError, "obs_step: contiguous float64 arrays expected");
        return -1;
    }
    a->p = (double *)a->view.buf;
    a->n = a->view.len / 8;
    return 0;
}

static PyObject *obs_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError, "obs_step(A, B, C1, L, x, xp, nu, y, y_trim, du)");
        return NULL;
    }
    Arr a[10];
    static const int writable[10] = {0, 0, 0, 0, 1, 1, 1, 1, 0, 0};
    int got = 0;
    for (; got < 10; got++)
        if (get_arr(args[got], &a[got], writable[got]) < 0)
            break;
    PyObject *result = NULL;
    if (got < 10)
        goto done;
    Py_ssize_t n = a[4].n, m = a[7].n;
    if (n < 1 || n > MAX_N || m < 1 || m > MAX_N || a[0].n != n * n || a[1].n != n * 4 ||
        a[2].n != m * n || a[3].n != n * m || a[5].n != n || a[6].n != m || a[8].n != m || a[9].n != 4) {
        PyErr_SetString(PyExc_ValueError, "obs_step: array shapes do not match");
        goto done;
    }
    const double *A = a[0].p, *B = a[1].p, *C1 = a[2].p, *L = a[3].p, *yt = a[8].p, *du = a[9].p;
    double *x = a[4].p, *xp = a[5].p, *nu = a[6].p, *y = a[7].p;
    int finite = 1;
    for (Py_ssize_t i = 0; i < m; i++)
        if (!isfinite(y[i]))
            finite = 0;
    for (int i = 0; i < 4; i++)
        if (!isfinite(du[i]))
            finite = 0;
    if (finite) {
        for (Py_ssize_t i = 0; i < n; i++) {
            double s = 0.0;
            for (Py_ssize_t j = 0; j < n; j++)
                s += A[i * n + j] * x[j];
            double t = 0.0;
            for (int j = 0; j < 4; j++)
                t += B[i * 4 + j] * du[j];
            xp[i] = s + t;
        }
        for (Py_ssize_t i = 0; i < m; i++) {
            y[i] -= yt[i];
            double s = 0.0;
            for (Py_ssize_t j = 0; j < n; j++)
                s += C1[i * n + j] * xp[j];
            nu[i] = y[i] - s;
        }
        for (Py_ssize_t i = 0; i < n; i++) {
            double s = 0.0;
            for (Py_ssize_t j = 0; j < m; j++)
                s += L[i * m + j] * nu[j];
            x[i] = s + xp[i];
        }
    }
    result = PyBool_FromLong(finite);
done:
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&a[i].view);
    return result;
}

static PyMethodDef methods[] = {
    {"obs_step", (PyCFunction)(void (*)(void))obs_step, METH_FASTCALL,
     "obs_step(A, B, C1, L, x, xp, nu, y, y_trim, du) -> bool (see the source)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "autopilot.observer._observer_c",
    "Compiled step of the rotor-state observer (see autopilot/observer/observer.py).", -1, methods,
};

PyMODINIT_FUNC PyInit__observer_c(void)
{
    return PyModule_Create(&module);
}
