/* Compiled kernels of the navigation filter (autopilot/navigation/ekf.py).
 *
 * The Python functions and methods in ekf.py stay the reference; these are transcriptions:
 *
 *   strapdown_step(18 floats) -> 13-tuple      same expressions, same order: the same doubles
 *   propagate_cov(P, q_rate, qw, qx, qy, qz, T, a1, a2, a3)
 *                                   P <- Phi P Phi^T + diag(q_rate) T, then (P + P^T) / 2, in
 *                                   place; Phi built as NavFilter._propagate_cov builds it. The
 *                                   products run over Phi's non-zeros in index order (numpy's
 *                                   BLAS sums in its own order: agreement to rounding, ~1e-16
 *                                   relative per step)
 *   scalar_update(P, pht, s, y) -> 16-tuple    NavFilter._scalar_update's covariance step
 *                                   (P -= pht k^T, k = pht / s) and the correction k y: the same
 *                                   doubles as the numpy element-wise operations
 *   baro_update(P, y, var, gate) -> (ratio, correction 16-tuple or None)
 *   mag_update(P, h0, h1, h2, y, var, gate) -> (ratio, correction or None)
 *                                   the gated scalar fusions of _fuse_baro / _fuse_mag
 *   block_update(P, i0, y, r) -> correction 16-tuple
 *                                   _block_update: S = P[i0:i0+m, i0:i0+m] + diag(r), K^T =
 *                                   S^-1 P[i0:i0+m, :] by Gaussian elimination with partial
 *                                   pivoting (LAPACK's getrf/getrs order for m <= 6, up to
 *                                   rounding), P -= K^T^T P[i0:i0+m, :]
 *
 * P is the filter's own C-contiguous float64 16x16 numpy array, written in place (buffer
 * protocol). Build: setup.py (optional extension), -ffp-contract=off: no fused multiply-add.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define N 16
#define ATT 0
#define VEL 3
#define POS 6
#define BG 9
#define BA 12
#define BARO 15

static int get_matrix(PyObject *obj, Py_buffer *view, Py_ssize_t n_doubles, int writable)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    if (view->itemsize != 8 || view->len != n_doubles * 8 || view->format == NULL ||
        strcmp(view->format, "d") != 0) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "expected a contiguous float64 buffer of %zd values", n_doubles);
        return -1;
    }
    return 0;
}

static PyObject *tuple_of(const double *v, int n)
{
    PyObject *t = PyTuple_New(n);
    if (t == NULL)
        return NULL;
    for (int i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (f == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, f);
    }
    return t;
}

/* ------------------------------------------------------------------ strapdown_step */
static PyObject *strapdown_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double a[18];
    if (nargs != 18) {
        PyErr_SetString(PyExc_TypeError, "strapdown_step takes 18 arguments");
        return NULL;
    }
    for (int i = 0; i < 18; i++) {
        a[i] = PyFloat_AsDouble(args[i]);
        if (a[i] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    double qw = a[0], qx = a[1], qy = a[2], qz = a[3];
    double vn = a[4], ve = a[5], vd = a[6];
    double pn = a[7], pe = a[8], pd = a[9];
    double wx = a[10], wy = a[11], wz = a[12];
    double fx = a[13], fy = a[14], fz = a[15];
    double dt = a[16], g = a[17];
    double rx = wx * dt;
    double ry = wy * dt;
    double rz = wz * dt;
    double a2 = rx * rx + ry * ry + rz * rz;
    double dw = 1.0 - 0.125 * a2;
    double sh = 0.5 - a2 / 48.0;
    double hx = sh * rx;
    double hy = sh * ry;
    double hz = sh * rz;
    double nw = qw * dw - qx * hx - qy * hy - qz * hz;
    double nx = qw * hx + qx * dw + qy * hz - qz * hy;
    double ny = qw * hy + qy * dw + qz * hx - qx * hz;
    double nz = qw * hz + qz * dw + qx * hy - qy * hx;
    double s = 1.0 / sqrt(nw * nw + nx * nx + ny * ny + nz * nz);
    nw *= s;
    nx *= s;
    ny *= s;
    nz *= s;
    double cx = fx - 0.5 * (ry * fz - rz * fy);
    double cy = fy - 0.5 * (rz * fx - rx * fz);
    double cz = fz - 0.5 * (rx * fy - ry * fx);
    double xx = nx * nx;
    double yy = ny * ny;
    double zz = nz * nz;
    double xy = nx * ny;
    double xz = nx * nz;
    double yz = ny * nz;
    double wx_ = nw * nx;
    double wy_ = nw * ny;
    double wz_ = nw * nz;
    double dvn = ((1.0 - 2.0 * (yy + zz)) * cx + 2.0 * (xy - wz_) * cy + 2.0 * (xz + wy_) * cz) * dt;
    double dve = (2.0 * (xy + wz_) * cx + (1.0 - 2.0 * (xx + zz)) * cy + 2.0 * (yz - wx_) * cz) * dt;
    double dvd = (2.0 * (xz - wy_) * cx + 2.0 * (yz + wx_) * cy + (1.0 - 2.0 * (xx + yy)) * cz) * dt;
    double vn2 = vn + dvn;
    double ve2 = ve + dve;
    double vd2 = vd + dvd + g * dt;
    double hdt = 0.5 * dt;
    double out[13] = {nw, nx, ny, nz, vn2, ve2, vd2,
                      pn + (vn + vn2) * hdt, pe + (ve + ve2) * hdt, pd + (vd + vd2) * hdt,
                      dvn, dve, dvd};
    return tuple_of(out, 13);
}

/* ------------------------------------------------------------------ propagate_cov */
static void set_block(double phi[N][N], int r0, int c0, const double b[9])
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            phi[r0 + i][c0 + j] = b[3 * i + j];
}

static PyObject *propagate_cov(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError, "propagate_cov(P, q_rate, qw, qx, qy, qz, T, a1, a2, a3)");
        return NULL;
    }
    double v[8];
    for (int i = 0; i < 8; i++) {
        v[i] = PyFloat_AsDouble(args[2 + i]);
        if (v[i] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    Py_buffer pb, qb;
    if (get_matrix(args[0], &pb, N * N, 1) < 0)
        return NULL;
    if (get_matrix(args[1], &qb, N, 0) < 0) {
        PyBuffer_Release(&pb);
        return NULL;
    }
    double *P = (double *)pb.buf;
    const double *qr = (const double *)qb.buf;
    double qw = v[0], qx = v[1], qy = v[2], qz = v[3], T = v[4], a1 = v[5], a2 = v[6], a3 = v[7];
    if (T > 0.0) {
        double xx = qx * qx, yy = qy * qy, zz = qz * qz;
        double xy = qx * qy, xz = qx * qz, yz = qy * qz;
        double wx = qw * qx, wy = qw * qy, wz = qw * qz;
        double r00 = 1.0 - 2.0 * (yy + zz), r01 = 2.0 * (xy - wz), r02 = 2.0 * (xz + wy);
        double r10 = 2.0 * (xy + wz), r11 = 1.0 - 2.0 * (xx + zz), r12 = 2.0 * (yz - wx);
        double r20 = 2.0 * (xz - wy), r21 = 2.0 * (yz + wx), r22 = 1.0 - 2.0 * (xx + yy);
        double s00 = -a3 * r10 + a2 * r20;
        double s01 = -a3 * r11 + a2 * r21;
        double s02 = -a3 * r12 + a2 * r22;
        double s10 = a3 * r00 - a1 * r20;
        double s11 = a3 * r01 - a1 * r21;
        double s12 = a3 * r02 - a1 * r22;
        double s20 = -a2 * r00 + a1 * r10;
        double s21 = -a2 * r01 + a1 * r11;
        double s22 = -a2 * r02 + a1 * r12;
        double mT = -T, h = 0.5 * T, c3 = T * T / 6.0, mh2 = -0.5 * T * T;
        double phi[N][N];
        memset(phi, 0, sizeof phi);
        for (int i = 0; i < N; i++)
            phi[i][i] = 1.0;
        double rm[9] = {r00 * mT, r01 * mT, r02 * mT, r10 * mT, r11 * mT, r12 * mT,
                        r20 * mT, r21 * mT, r22 * mT};
        double va[9] = {0.0, a3, -a2, -a3, 0.0, a1, a2, -a1, 0.0};
        double vb[9] = {s00 * h, s01 * h, s02 * h, s10 * h, s11 * h, s12 * h, s20 * h, s21 * h, s22 * h};
        double pa[9] = {0.0, a3 * h, -a2 * h, -a3 * h, 0.0, a1 * h, a2 * h, -a1 * h, 0.0};
        double pg[9] = {s00 * c3, s01 * c3, s02 * c3, s10 * c3, s11 * c3, s12 * c3, s20 * c3, s21 * c3,
                        s22 * c3};
        double pba[9] = {r00 * mh2, r01 * mh2, r02 * mh2, r10 * mh2, r11 * mh2, r12 * mh2,
                         r20 * mh2, r21 * mh2, r22 * mh2};
        set_block(phi, ATT, BG, rm);
        set_block(phi, VEL, ATT, va);
        set_block(phi, VEL, BG, vb);
        set_block(phi, VEL, BA, rm);
        set_block(phi, POS, ATT, pa);
        set_block(phi, POS, BG, pg);
        set_block(phi, POS, BA, pba);
        for (int i = 0; i < 3; i++)
            phi[POS + i][VEL + i] = T;
        /* Phi's non-zeros per row (index order) */
        int nz_col[N][N];
        double nz_val[N][N];
        int nz_n[N];
        for (int i = 0; i < N; i++) {
            int k = 0;
            for (int j = 0; j < N; j++)
                if (phi[i][j] != 0.0) {
                    nz_col[i][k] = j;
                    nz_val[i][k] = phi[i][j];
                    k++;
                }
            nz_n[i] = k;
        }
        double tmp[N][N];
        for (int i = 0; i < N; i++) /* tmp = Phi P */
            for (int j = 0; j < N; j++) {
                double acc = 0.0;
                for (int k = 0; k < nz_n[i]; k++)
                    acc += nz_val[i][k] * P[nz_col[i][k] * N + j];
                tmp[i][j] = acc;
            }
        for (int i = 0; i < N; i++) /* P = tmp Phi^T */
            for (int j = 0; j < N; j++) {
                double acc = 0.0;
                for (int k = 0; k < nz_n[j]; k++)
                    acc += tmp[i][nz_col[j][k]] * nz_val[j][k];
                P[i * N + j] = acc;
            }
        for (int i = 0; i < N; i++)
            P[i * N + i] += qr[i] * T;
        for (int i = 0; i < N; i++)
            for (int j = i + 1; j < N; j++) {
                double m = (P[i * N + j] + P[j * N + i]) * 0.5;
                P[i * N + j] = m;
                P[j * N + i] = m;
            }
    }
    PyBuffer_Release(&qb);
    PyBuffer_Release(&pb);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ scalar updates */
/* P -= pht k^T with k = pht * (1 / s); d = k * y (as NavFilter._scalar_update) */
static void scalar_core(double *P, const double *pht, double s, double y, double *d)
{
    double inv = 1.0 / s;
    double k[N];
    for (int i = 0; i < N; i++)
        k[i] = pht[i] * inv;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++)
            P[i * N + j] = P[i * N + j] - pht[i] * k[j];
    for (int i = 0; i < N; i++)
        d[i] = k[i] * y;
}

static PyObject *scalar_update(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "scalar_update(P, pht, s, y)");
        return NULL;
    }
    double s = PyFloat_AsDouble(args[2]);
    if (s == -1.0 && PyErr_Occurred())
        return NULL;
    double y = PyFloat_AsDouble(args[3]);
    if (y == -1.0 && PyErr_Occurred())
        return NULL;
    Py_buffer pb, hb;
    if (get_matrix(args[0], &pb, N * N, 1) < 0)
        return NULL;
    if (get_matrix(args[1], &hb, N, 0) < 0) {
        PyBuffer_Release(&pb);
        return NULL;
    }
    double pht[N], d[N];
    memcpy(pht, hb.buf, sizeof pht);
    scalar_core((double *)pb.buf, pht, s, y, d);
    PyBuffer_Release(&hb);
    PyBuffer_Release(&pb);
    return tuple_of(d, N);
}

static PyObject *gated_result(double ratio, int fused, const double *d)
{
    PyObject *r = PyFloat_FromDouble(ratio);
    if (r == NULL)
        return NULL;
    PyObject *corr;
    if (fused) {
        corr = tuple_of(d, N);
        if (corr == NULL) {
            Py_DECREF(r);
            return NULL;
        }
    } else {
        corr = Py_NewRef(Py_None);
    }
    PyObject *out = PyTuple_Pack(2, r, corr);
    Py_DECREF(r);
    Py_DECREF(corr);
    return out;
}

/* baro: y = -dpd + dh0 (H: -1 at pd, +1 at the datum) */
static PyObject *baro_update(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "baro_update(P, y, var, gate)");
        return NULL;
    }
    double v[3];
    for (int i = 0; i < 3; i++) {
        v[i] = PyFloat_AsDouble(args[1 + i]);
        if (v[i] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    double y = v[0], var = v[1], gate = v[2];
    Py_buffer pb;
    if (get_matrix(args[0], &pb, N * N, 1) < 0)
        return NULL;
    double *P = (double *)pb.buf;
    const int pd = POS + 2;
    double s = (P[pd * N + pd] - 2.0 * P[pd * N + BARO] + P[BARO * N + BARO]) + var;
    double ratio = y * y / s / gate;
    double d[N];
    int fused = ratio <= 1.0;
    if (fused) {
        double pht[N];
        for (int i = 0; i < N; i++)
            pht[i] = P[i * N + BARO] - P[i * N + pd];
        scalar_core(P, pht, s, y, d);
    }
    PyBuffer_Release(&pb);
    return gated_result(ratio, fused, d);
}

/* mag heading: H = (h0, h1, h2) on the attitude error */
static PyObject *mag_update(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "mag_update(P, h0, h1, h2, y, var, gate)");
        return NULL;
    }
    double v[6];
    for (int i = 0; i < 6; i++) {
        v[i] = PyFloat_AsDouble(args[1 + i]);
        if (v[i] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    double h0 = v[0], h1 = v[1], h2 = v[2], y = v[3], var = v[4], gate = v[5];
    Py_buffer pb;
    if (get_matrix(args[0], &pb, N * N, 1) < 0)
        return NULL;
    double *P = (double *)pb.buf;
    double pht[N];
    for (int i = 0; i < N; i++)
        pht[i] = P[i * N + 0] * h0 + P[i * N + 1] * h1 + P[i * N + 2] * h2;
    double s = (h0 * pht[0] + h1 * pht[1] + h2 * pht[2]) + var;
    double ratio = y * y / s / gate;
    double d[N];
    int fused = ratio <= 1.0;
    if (fused)
        scalar_core(P, pht, s, y, d);
    PyBuffer_Release(&pb);
    return gated_result(ratio, fused, d);
}

/* ------------------------------------------------------------------ block update */
static PyObject *block_update(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "block_update(P, i0, y, r)");
        return NULL;
    }
    long i0 = PyLong_AsLong(args[1]);
    if (i0 == -1 && PyErr_Occurred())
        return NULL;
    PyObject *ys = PySequence_Fast(args[2], "y must be a sequence");
    if (ys == NULL)
        return NULL;
    PyObject *rs = PySequence_Fast(args[3], "r must be a sequence");
    if (rs == NULL) {
        Py_DECREF(ys);
        return NULL;
    }
    Py_ssize_t m = PySequence_Fast_GET_SIZE(ys);
    double y[6], r[6];
    if (m < 1 || m > 6 || PySequence_Fast_GET_SIZE(rs) != m || i0 < 0 || i0 + m > N) {
        Py_DECREF(ys);
        Py_DECREF(rs);
        PyErr_SetString(PyExc_ValueError, "block_update: 1..6 measurements of states inside the error state");
        return NULL;
    }
    for (Py_ssize_t i = 0; i < m; i++) {
        y[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(ys, i));
        r[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(rs, i));
    }
    Py_DECREF(ys);
    Py_DECREF(rs);
    if (PyErr_Occurred())
        return NULL;
    Py_buffer pb;
    if (get_matrix(args[0], &pb, N * N, 1) < 0)
        return NULL;
    double *P = (double *)pb.buf;
    double a[6][6], kt[6][N], rows[6][N];
    for (Py_ssize_t i = 0; i < m; i++) {
        for (int j = 0; j < N; j++)
            rows[i][j] = kt[i][j] = P[(i0 + i) * N + j];
        for (Py_ssize_t j = 0; j < m; j++)
            a[i][j] = P[(i0 + i) * N + i0 + j];
        a[i][i] += r[i];
    }
    /* LU with partial pivoting, applied to the right-hand sides kt as it goes */
    int singular = 0;
    for (Py_ssize_t c = 0; c < m; c++) {
        Py_ssize_t p = c;
        for (Py_ssize_t i = c + 1; i < m; i++)
            if (fabs(a[i][c]) > fabs(a[p][c]))
                p = i;
        if (a[p][c] == 0.0) {
            singular = 1;
            break;
        }
        if (p != c) {
            for (Py_ssize_t j = 0; j < m; j++) {
                double t = a[c][j]; a[c][j] = a[p][j]; a[p][j] = t;
            }
            for (int j = 0; j < N; j++) {
                double t = kt[c][j]; kt[c][j] = kt[p][j]; kt[p][j] = t;
            }
        }
        double inv = 1.0 / a[c][c];
        for (Py_ssize_t i = c + 1; i < m; i++) {
            double l = a[i][c] * inv;
            a[i][c] = l;
            for (Py_ssize_t j = c + 1; j < m; j++)
                a[i][j] -= l * a[c][j];
            for (int j = 0; j < N; j++)
                kt[i][j] -= l * kt[c][j];
        }
    }
    if (singular) {
        PyBuffer_Release(&pb);
        PyErr_SetString(PyExc_ArithmeticError, "block_update: singular innovation covariance");
        return NULL;
    }
    for (Py_ssize_t c = m - 1; c >= 0; c--) /* back substitution */
        for (int j = 0; j < N; j++) {
            double acc = kt[c][j];
            for (Py_ssize_t k = c + 1; k < m; k++)
                acc -= a[c][k] * kt[k][j];
            kt[c][j] = acc / a[c][c];
        }
    double d[N];
    for (int j = 0; j < N; j++) { /* dx = y K^T */
        double acc = 0.0;
        for (Py_ssize_t i = 0; i < m; i++)
            acc += y[i] * kt[i][j];
        d[j] = acc;
    }
    for (int i = 0; i < N; i++) /* P -= K rows = kt^T rows */
        for (int j = 0; j < N; j++) {
            double acc = 0.0;
            for (Py_ssize_t k = 0; k < m; k++)
                acc += kt[k][i] * rows[k][j];
            P[i * N + j] = P[i * N + j] - acc;
        }
    PyBuffer_Release(&pb);
    return tuple_of(d, N);
}

static PyMethodDef methods[] = {
    {"strapdown_step", (PyCFunction)(void (*)(void))strapdown_step, METH_FASTCALL,
     "strapdown_step(qw, qx, qy, qz, vn, ve, vd, pn, pe, pd, wx, wy, wz, fx, fy, fz, dt, g) -> 13-tuple"},
    {"propagate_cov", (PyCFunction)(void (*)(void))propagate_cov, METH_FASTCALL,
     "propagate_cov(P, q_rate, qw, qx, qy, qz, T, a1, a2, a3): P <- Phi P Phi^T + Q T, in place"},
    {"scalar_update", (PyCFunction)(void (*)(void))scalar_update, METH_FASTCALL,
     "scalar_update(P, pht, s, y) -> correction 16-tuple (P updated in place)"},
    {"baro_update", (PyCFunction)(void (*)(void))baro_update, METH_FASTCALL,
     "baro_update(P, y, var, gate) -> (ratio, correction or None)"},
    {"mag_update", (PyCFunction)(void (*)(void))mag_update, METH_FASTCALL,
     "mag_update(P, h0, h1, h2, y, var, gate) -> (ratio, correction or None)"},
    {"block_update", (PyCFunction)(void (*)(void))block_update, METH_FASTCALL,
     "block_update(P, i0, y, r) -> correction 16-tuple (P updated in place)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "autopilot.navigation._ekf_c",
    "Compiled kernels of the navigation filter (see autopilot/navigation/ekf.py).", -1, methods,
};

PyMODINIT_FUNC PyInit__ekf_c(void)
{
    return PyModule_Create(&module);
}
