/* Compiled step of the scheduled LQR (autopilot/control/controller.py, Controller.update).
 *
 * Controller.update stays the reference: this is a transcription of its arithmetic after the
 * gain-schedule selection -- the error state, the four blade pitches with their clipping, the
 * integrators with the anti-windup, the open-loop flapping propagation -- with the same
 * operations in the same order (and Python's min/max/% semantics), so it gives the same
 * doubles (tests/test_control_fast.py). Build: setup.py (optional extension),
 * -ffp-contract=off: no fused multiply-add.
 *
 * lqr_step(gains, limits, dt, u, v, w, phi, theta, psi, p, q, r, ur, vr, wr, psi_ref,
 *          integrate, ff_phi, ff_theta, z0, z1, z2, z3, a1_hat, b1_hat)
 *   gains  (105 floats): x0[11], d0[4], K[4][11], Ki[4][4], flap_a[2][11], flap_b[2][4]
 *   limits (14 floats):  vel_error_max, attitude_ff_max, (lo, hi) x 4 channels, integrator_max[4]
 *   -> (d0, d1, d2, d3, z0, z1, z2, z3, a1_hat, b1_hat, saturated bits, e0 .. e10)
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846 /* the double of Python's math.pi */
#endif

#define N_GAINS 105
#define N_LIMITS 14
#define N_ARGS 25

static int read_floats(PyObject *obj, double *out, Py_ssize_t n, const char *what)
{
    if (!PyTuple_Check(obj) || PyTuple_GET_SIZE(obj) != n) {
        PyErr_Format(PyExc_TypeError, "%s: a tuple of %zd floats", what, n);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(obj, i));
        if (out[i] == -1.0 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

/* Python's float %: the result takes the sign of the divisor */
static double py_mod(double vx, double wx)
{
    double mod = fmod(vx, wx);
    if (mod) {
        if ((wx < 0) != (mod < 0))
            mod += wx;
    } else {
        mod = copysign(0.0, wx);
    }
    return mod;
}

static double wrap_pi(double a)
{
    return py_mod(a + M_PI, 2.0 * M_PI) - M_PI;
}

/* min(hi, max(lo, x)) with Python's semantics (the first of equal or unordered values) */
static double py_clip(double lo, double hi, double x)
{
    double t = x > lo ? x : lo;
    return t < hi ? t : hi;
}

static PyObject *lqr_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != N_ARGS) {
        PyErr_SetString(PyExc_TypeError, "lqr_step takes 25 arguments");
        return NULL;
    }
    double g[N_GAINS], L[N_LIMITS], a[N_ARGS - 2];
    if (read_floats(args[0], g, N_GAINS, "gains") < 0 || read_floats(args[1], L, N_LIMITS, "limits") < 0)
        return NULL;
    for (int i = 2; i < N_ARGS; i++) {
        if (i == 16) { /* integrate: truth value */
            int b = PyObject_IsTrue(args[i]);
            if (b < 0)
                return NULL;
            a[i - 2] = b;
            continue;
        }
        a[i - 2] = PyFloat_AsDouble(args[i]);
        if (a[i - 2] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    const double *x0 = g, *d0 = g + 11, *K = g + 15, *Ki = g + 59, *fa = g + 75, *fb = g + 97;
    double dt = a[0];
    double uvw[3] = {a[1], a[2], a[3]}, eul[3] = {a[4], a[5], a[6]}, pqr[3] = {a[7], a[8], a[9]};
    double vr[3] = {a[10], a[11], a[12]};
    double psi_ref = a[13];
    int integrate = a[14] != 0.0;
    double ffp_in = a[15], fft_in = a[16];
    double z[4] = {a[17], a[18], a[19], a[20]};
    double a1_hat = a[21], b1_hat = a[22];
    double lim_v = L[0], lim_a = L[1];
    double e[11];
    for (int i = 0; i < 3; i++)
        e[i] = py_clip(-lim_v, lim_v, uvw[i] - vr[i]);
    double ff_phi = py_clip(-lim_a, lim_a, ffp_in);
    double ff_theta = py_clip(-lim_a, lim_a, fft_in);
    e[3] = eul[0] - x0[3] - ff_phi;
    e[4] = eul[1] - x0[4] - ff_theta;
    e[5] = wrap_pi(eul[2] - psi_ref);
    e[6] = pqr[0];
    e[7] = pqr[1];
    e[8] = pqr[2];
    e[9] = a1_hat - x0[9];
    e[10] = b1_hat - x0[10];
    double out[4];
    int sat = 0;
    for (int j = 0; j < 4; j++) {
        const double *kj = K + 11 * j, *kij = Ki + 4 * j;
        double s1 = kj[0] * e[0];
        for (int k = 1; k < 11; k++)
            s1 = s1 + kj[k] * e[k];
        double s2 = kij[0] * z[0] + kij[1] * z[1] + kij[2] * z[2] + kij[3] * z[3];
        double d = d0[j] - s1 - s2;
        double lo = L[2 + 2 * j], hi = L[3 + 2 * j];
        if (d < lo || d > hi)
            sat |= 1 << j;
        out[j] = d < lo ? lo : (d > hi ? hi : d);
    }
    if (integrate && !sat) {
        const double *zmax = L + 10;
        double ek[4] = {e[0], e[1], e[2], e[5]};
        for (int k = 0; k < 4; k++) {
            double zk = z[k] + ek[k] * dt;
            z[k] = zk < -zmax[k] ? -zmax[k] : (zk > zmax[k] ? zmax[k] : zk);
        }
    }
    /* flapping rows about the scheduled trim (index 5, the heading, does not enter) */
    double dx[11] = {uvw[0] - x0[0], uvw[1] - x0[1], uvw[2] - x0[2], eul[0] - x0[3], eul[1] - x0[4],
                     0.0, pqr[0], pqr[1], pqr[2], a1_hat - x0[9], b1_hat - x0[10]};
    double dd[4] = {out[0] - d0[0], out[1] - d0[1], out[2] - d0[2], out[3] - d0[3]};
    double flap[2];
    for (int row = 0; row < 2; row++) {
        const double *ar = fa + 11 * row, *br = fb + 4 * row;
        double s = ar[0] * dx[0] + ar[1] * dx[1] + ar[2] * dx[2] + ar[3] * dx[3] + ar[4] * dx[4]
                   + ar[6] * dx[6] + ar[7] * dx[7] + ar[8] * dx[8] + ar[9] * dx[9] + ar[10] * dx[10]
                   + br[0] * dd[0] + br[1] * dd[1] + br[2] * dd[2] + br[3] * dd[3];
        flap[row] = s;
    }
    a1_hat += flap[0] * dt;
    b1_hat += flap[1] * dt;
    PyObject *res = PyTuple_New(22);
    if (res == NULL)
        return NULL;
    double vals[22] = {out[0], out[1], out[2], out[3], z[0], z[1], z[2], z[3], a1_hat, b1_hat, 0.0,
                       e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8], e[9], e[10]};
    for (int i = 0; i < 22; i++) {
        PyObject *o = i == 10 ? PyLong_FromLong(sat) : PyFloat_FromDouble(vals[i]);
        if (o == NULL) {
            Py_DECREF(res);
            return NULL;
        }
        PyTuple_SET_ITEM(res, i, o);
    }
    return res;
}

static PyMethodDef methods[] = {
    {"lqr_step", (PyCFunction)(void (*)(void))lqr_step, METH_FASTCALL,
     "lqr_step(gains, limits, dt, u, v, w, phi, theta, psi, p, q, r, ur, vr, wr, psi_ref, integrate, "
     "ff_phi, ff_theta, z0, z1, z2, z3, a1_hat, b1_hat) -> 22-tuple (see the source)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "autopilot.control._control_c",
    "Compiled step of the scheduled LQR (see autopilot/control/controller.py).", -1, methods,
};

PyMODINIT_FUNC PyInit__control_c(void)
{
    return PyModule_Create(&module);
}
