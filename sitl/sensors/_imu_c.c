/* Compiled per-sample path of the IMU model (sitl.sensors.imu.Imu.sample).
 *
 * A transcription of the Python reference, operation for operation (built without FMA
 * contraction or fast-math, so every sum and product rounds as Python's): rotor vibration
 * (phase integration with Python's float modulo), suspension isolator, gain/offset from the
 * pre-drawn block, fault offsets, saturation, quantisation with round-half-even (Python's
 * round(); NaN raises ValueError and an infinity OverflowError there, as here). The random
 * blocks are still drawn by numpy in Python (Imu._refill) and handed over with set_block().
 * tests/test_sensors_fast.py checks the two paths give the same samples bit for bit.
 *
 *   ImuCore(gmax, amax, gq, giq, aq, aiq, vib, gv1, gv2, av1, av2, susp, iso)
 *   .set_block(buf)      float64 buffer of 12 values per sample (kept referenced)
 *   .set_faults(gfx, gfy, gfz, afx, afy, afz)
 *   .sample(t, p, q, r, fx, fy, fz, omega) -> (ax, ay, az, gx, gy, gz), or None when the
 *       block is used up (the caller refills and calls again)
 *   .index               floats of the block used so far (12 per sample)
 *   .rotor_phase_rad     integrated rotor azimuth of the vibration terms
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

typedef struct {
    PyObject_HEAD
    Py_buffer blk;
    int has_blk;
    Py_ssize_t i, end;
    double gmax, amax, gq, giq, aq, aiq;
    int vib, susp;
    double gv1[3], gv2[3], av1[3], av2[3];
    double iso[18];
    double iso_state[6];
    int iso_started;
    double phase, t_prev;
    int has_t_prev;
    double gf[3], af[3];
} ImuCore;

static int read_doubles(PyObject *seq, double *out, Py_ssize_t n, const char *what)
{
    PyObject *fast = PySequence_Fast(seq, what);
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd values expected", what, n);
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t k = 0; k < n; k++) {
        out[k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, k));
        if (out[k] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static int core_init(ImuCore *self, PyObject *args, PyObject *kw)
{
    (void)kw;
    PyObject *gv1, *gv2, *av1, *av2, *iso;
    int vib, susp;
    if (!PyArg_ParseTuple(args, "ddddddpOOOOpO", &self->gmax, &self->amax, &self->gq, &self->giq,
                          &self->aq, &self->aiq, &vib, &gv1, &gv2, &av1, &av2, &susp, &iso))
        return -1;
    self->vib = vib;
    self->susp = susp;
    if (read_doubles(gv1, self->gv1, 3, "gv1") || read_doubles(gv2, self->gv2, 3, "gv2")
        || read_doubles(av1, self->av1, 3, "av1") || read_doubles(av2, self->av2, 3, "av2"))
        return -1;
    PyObject *fast = PySequence_Fast(iso, "iso");
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != 3) {
        Py_DECREF(fast);
        PyErr_SetString(PyExc_ValueError, "iso: 3 isolators expected");
        return -1;
    }
    for (int k = 0; k < 3; k++) {
        if (read_doubles(PySequence_Fast_GET_ITEM(fast, k), self->iso + 6 * k, 6, "iso[k]")) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static void core_dealloc(ImuCore *self)
{
    if (self->has_blk)
        PyBuffer_Release(&self->blk);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *core_set_block(ImuCore *self, PyObject *arg)
{
    Py_buffer b;
    if (PyObject_GetBuffer(arg, &b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return NULL;
    if (b.itemsize != sizeof(double) || b.format == NULL || strcmp(b.format, "d") != 0
        || (b.len / (Py_ssize_t)sizeof(double)) % 12 != 0) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "block: float64, 12 values per sample");
        return NULL;
    }
    if (self->has_blk)
        PyBuffer_Release(&self->blk);
    self->blk = b;
    self->has_blk = 1;
    self->i = 0;
    self->end = b.len / (Py_ssize_t)sizeof(double);
    Py_RETURN_NONE;
}

static PyObject *core_set_faults(ImuCore *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "set_faults(gfx, gfy, gfz, afx, afy, afz)");
        return NULL;
    }
    double v[6];
    for (int k = 0; k < 6; k++) {
        v[k] = PyFloat_AsDouble(args[k]);
        if (v[k] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    for (int k = 0; k < 3; k++) {
        self->gf[k] = v[k];
        self->af[k] = v[3 + k];
    }
    Py_RETURN_NONE;
}

/* Python's float % float (CPython float_rem) */
static double py_fmod(double vx, double wx)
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

/* Python's round(x) * q for a float x: round half to even; NaN / inf raise as int() does */
static int py_round_q(double x, double q, double *out)
{
    if (isnan(x)) {
        PyErr_SetString(PyExc_ValueError, "cannot convert float NaN to integer");
        return -1;
    }
    if (isinf(x)) {
        PyErr_SetString(PyExc_OverflowError, "cannot convert float infinity to integer");
        return -1;
    }
    double r = round(x);
    if (fabs(x - r) == 0.5)
        r = 2.0 * round(x / 2.0);
    if (r == 0.0)
        r = 0.0; /* Python's round() gives the int 0: no negative zero */
    *out = r * q;
    return 0;
}

static PyObject *core_sample(ImuCore *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "sample(t, p, q, r, fx, fy, fz, omega)");
        return NULL;
    }
    double v[8];
    for (int k = 0; k < 8; k++) {
        v[k] = PyFloat_AsDouble(args[k]);
        if (v[k] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    if (!self->has_blk || self->i >= self->end)
        Py_RETURN_NONE;
    const double *b = (const double *)self->blk.buf + self->i;
    self->i += 12;
    double t = v[0], p = v[1], q = v[2], r = v[3], fx = v[4], fy = v[5], fz = v[6], omega = v[7];

    if (self->vib) {
        if (self->has_t_prev)
            self->phase = py_fmod(self->phase + omega * (t - self->t_prev), 2.0 * M_PI);
        self->t_prev = t;
        self->has_t_prev = 1;
        double ph = self->phase;
        double s1 = sin(ph), c1 = cos(ph), s2 = sin(2.0 * ph), c2 = cos(2.0 * ph);
        const double *g1 = self->gv1, *g2 = self->gv2, *a1 = self->av1, *a2 = self->av2;
        p += g1[0] * s1 + g2[0] * s2;
        q += g1[1] * c1 + g2[1] * c2;
        r += g1[2] * s1 + g2[2] * s2;
        fx += a1[0] * s1 + a2[0] * s2;
        fy += a1[1] * c1 + a2[1] * c2;
        fz += a1[2] * s1 + a2[2] * s2;
    }
    if (self->susp) {
        double *s = self->iso_state;
        if (!self->iso_started) {
            self->iso_started = 1;
            s[0] = p;
            s[2] = q;
            s[4] = r;
        } else {
            double u[3] = {p, q, r};
            for (int k = 0; k < 3; k++) {
                const double *c = self->iso + 6 * k; /* a11 a12 a21 a22 b1 b2 */
                double y = s[2 * k], yd = s[2 * k + 1];
                s[2 * k] = c[0] * y + c[1] * yd + c[4] * u[k];
                s[2 * k + 1] = c[2] * y + c[3] * yd + c[5] * u[k];
            }
            p = s[0];
            q = s[2];
            r = s[4];
        }
    }
    double gx = p * b[0] + b[3] + self->gf[0];
    double gy = q * b[1] + b[4] + self->gf[1];
    double gz = r * b[2] + b[5] + self->gf[2];
    double ax = fx * b[6] + b[9] + self->af[0];
    double ay = fy * b[7] + b[10] + self->af[1];
    double az = fz * b[8] + b[11] + self->af[2];
    double m = self->gmax;
    if (gx > m) gx = m; else if (gx < -m) gx = -m;
    if (gy > m) gy = m; else if (gy < -m) gy = -m;
    if (gz > m) gz = m; else if (gz < -m) gz = -m;
    m = self->amax;
    if (ax > m) ax = m; else if (ax < -m) ax = -m;
    if (ay > m) ay = m; else if (ay < -m) ay = -m;
    if (az > m) az = m; else if (az < -m) az = -m;
    if (self->gq != 0.0) {
        if (py_round_q(gx * self->giq, self->gq, &gx) || py_round_q(gy * self->giq, self->gq, &gy)
            || py_round_q(gz * self->giq, self->gq, &gz))
            return NULL;
    }
    if (self->aq != 0.0) {
        if (py_round_q(ax * self->aiq, self->aq, &ax) || py_round_q(ay * self->aiq, self->aq, &ay)
            || py_round_q(az * self->aiq, self->aq, &az))
            return NULL;
    }
    PyObject *out = PyTuple_New(6);
    if (out == NULL)
        return NULL;
    double res[6] = {ax, ay, az, gx, gy, gz};
    for (int k = 0; k < 6; k++) {
        PyObject *f = PyFloat_FromDouble(res[k]);
        if (f == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, k, f);
    }
    return out;
}

static PyObject *core_get_index(ImuCore *self, void *c)
{
    (void)c;
    return PyLong_FromSsize_t(self->i);
}

static PyObject *core_get_phase(ImuCore *self, void *c)
{
    (void)c;
    return PyFloat_FromDouble(self->phase);
}

static PyMethodDef core_methods[] = {
    {"set_block", (PyCFunction)core_set_block, METH_O, "use this float64 block (12 per sample)"},
    {"set_faults", (PyCFunction)(void (*)(void))core_set_faults, METH_FASTCALL,
     "set_faults(gfx, gfy, gfz, afx, afy, afz): injected bias offsets"},
    {"sample", (PyCFunction)(void (*)(void))core_sample, METH_FASTCALL,
     "sample(t, p, q, r, fx, fy, fz, omega) -> (ax, ay, az, gx, gy, gz) or None (block used up)"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef core_getset[] = {
    {"index", (getter)core_get_index, NULL, "floats of the block used so far", NULL},
    {"rotor_phase_rad", (getter)core_get_phase, NULL, "vibration rotor azimuth, rad", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject ImuCoreType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "sitl.sensors._imu_c.ImuCore",
    .tp_basicsize = sizeof(ImuCore),
    .tp_dealloc = (destructor)core_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Compiled per-sample IMU path (see sitl.sensors.imu)",
    .tp_methods = core_methods,
    .tp_getset = core_getset,
    .tp_init = (initproc)core_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef imu_module = {
    PyModuleDef_HEAD_INIT, "_imu_c", "Compiled per-sample IMU path (see sitl.sensors.imu).", -1,
    NULL, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__imu_c(void)
{
    if (PyType_Ready(&ImuCoreType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&imu_module);
    if (m == NULL)
        return NULL;
    Py_INCREF(&ImuCoreType);
    if (PyModule_AddObject(m, "ImuCore", (PyObject *)&ImuCoreType) < 0) {
        Py_DECREF(&ImuCoreType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
