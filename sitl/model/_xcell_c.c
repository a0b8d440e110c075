/*
 * Compiled fast path of the X-Cell 60 airframe right-hand side, the skid ground contact and
 * the 400 Hz RK4 step (plain CPython C API, no dependencies).
 *
 * The Python code (sitl.model.xcell._build_airframe and the component factories it composes,
 * sitl.world.ground.GroundContact.force, sitl.model.simulate._build_step) is the reference
 * implementation. This file is a line-by-line transcription of it: every expression keeps the
 * Python evaluation order (left to right, no re-association, no fused multiply-add: build
 * with -std=c99 and without -ffast-math), every comparison keeps its direction (so NaN takes
 * the same branch), and the same libm functions are called (sqrt, sin, cos, pow), so the
 * results are normally bit-identical to the Python ones. Python's exceptions on the scalar
 * edge cases are mirrored too: ZeroDivisionError on a zero divisor, ValueError for
 * sin/cos of an infinity and sqrt of a negative number, OverflowError when pow overflows.
 *
 * All constants are packed by sitl/model/fast.py into one flat array, in the order of
 * CONST_NAMES below (exported to Python so the packer can check it). The two inflow solvers
 * keep their warm start (the Python closures' lam_cell) in the Airframe object.
 *
 * Types:
 *   Airframe(consts, contact=None)
 *       consts : sequence of len(CONST_NAMES) floats
 *       contact: None or (feet_body_m, k_n, c_n, k_t, c_t, mu, ground_d_m, reach_m, anchors):
 *                feet_body_m a sequence of (x, y, z) body points (m from the c.g.), the
 *                spring/damper constants per foot (N/m, N s/m), friction coefficient, the
 *                ground plane NED down (m), the largest foot distance from the c.g. (m), and
 *                the live list of anchors (each None or (north_m, east_m)), read every call.
 *       __call__(x, d_lon, d_lat, d_col, d_ped, engine_cmd, wind, out=None) -> 17 floats
 *   Step(airframe, servo_consts, h_s, gyro_kp, gyro_ki, gyro_kd, s_tr)
 *       servo_consts: 4 channels x 22 floats: eff, bias, stuck, lo, hi, rate*h, Phi_h (3x3,
 *                     row major), Gamma_h (3), Phi_{h/2} row 1 (3), Gamma_{h/2}[1]
 *       __call__(x, cmd, wind, out=None, k1=None) -> 29 floats (Stepper.step)
 *       derivative(x, engine_cmd, wind, out=None) -> 17 floats (Stepper.derivative)
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

#define N_DERIV 17
#define N_OUT 29
#define N_FULL 29
#define SERVO0 17
#define N_SERVO_CONSTS 22

/* ------------------------------------------------------------------------------ constants */

#define XCELL_CONSTS(X)                                                                       \
    /* rigid body and moment arms (about the possibly shifted c.g.) */                        \
    X(g) X(inv_m) X(inv_ixx) X(inv_iyy) X(inv_izz) X(c_p) X(c_q) X(c_r) X(k_beta)             \
    X(h_mr) X(l_tr) X(h_tr) X(l_ht) X(cx) X(cy) X(eps_vf) X(ped_offset)                        \
    /* atmosphere: rho_fixed is 1.0 for a fixed density, 0.0 for ISA */                       \
    X(rho_fixed) X(rho_const) X(alt0) X(isa_rho0) X(isa_k) X(isa_exp)                         \
    /* inflow solver */                                                                        \
    X(lambda_floor) X(inflow_tol)                                                              \
    /* main rotor; mr_ct_mode 0 table, 1 weight, 2 none */                                     \
    X(mr_R) X(mr_A) X(mr_a_sigma_2) X(mr_two_eta) X(mr_cq0) X(mr_omega_min) X(mr_ct_table)    \
    X(mr_t_max) X(mr_ct_mode) X(mr_lam0)                                                       \
    /* flapping; fl_live 1.0: tau_e from the live Omega */                                    \
    X(fl_gamma_16) X(fl_inv_tau_nom) X(fl_live) X(fl_inv_omega_nom2) X(fl_a_lon_nom)           \
    X(fl_b_lat_nom) X(fl_k_mu) X(fl_s_v) X(fl_a_sigma)                                         \
    /* wake factor; wk_off 1.0: K_lambda = 0 */                                                \
    X(wk_g_i) X(wk_g_f) X(wk_k_full) X(wk_span) X(wk_off)                                      \
    /* tail rotor */                                                                           \
    X(tr_R) X(tr_A) X(tr_n) X(tr_a_sigma_2) X(tr_two_eta) X(tr_cq0) X(tr_ct_max) X(tr_y_gain) \
    X(tr_omega_min) X(tr_factor) X(tr_lam0)                                                    \
    /* fin and horizontal stabiliser */                                                        \
    X(fin_half_s) X(fin_cla) X(ht_half_s) X(ht_cla) X(ht_sign)                                 \
    /* fuselage; fus_z_mode 0 download, 1 printed, 2 none */                                   \
    X(fus_hx) X(fus_hy) X(fus_hz) X(fus_momentum) X(fus_switch) X(fus_z_mode) X(fus_vsign)     \
    X(fus_two_a)                                                                               \
    /* governor and engine */                                                                  \
    X(gov_on) X(gov_kp) X(gov_ki) X(gov_omega_nom) X(gov_p_idle) X(gov_p_span) X(gov_floor)   \
    X(gov_off_command)                                                                         \
    /* rotor speed; rs_fixed 1.0: Omega held */                                                \
    X(rs_fixed) X(rs_inv_i) X(rs_n_tr) X(rs_sign)

#define AS_ENUM(n) K_##n,
enum { XCELL_CONSTS(AS_ENUM) N_CONSTS };
#undef AS_ENUM
#define AS_NAME(n) #n,
static const char *const const_names[N_CONSTS] = {XCELL_CONSTS(AS_NAME)};
#undef AS_NAME

/* ------------------------------------------------------------------------------ types */

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    double k[N_CONSTS];
    /* the inflow solvers' warm starts (the Python closures' lam_cell) */
    double lam_mr;
    double lam_tr;
    /* flags decoded once from k[] */
    int rho_fixed, ct_mode, fl_live, wk_off, fus_momentum, fus_switch, fus_z_mode, gov_on,
        rs_fixed;
    /* ground contact (has_contact == 0: none). tp_alloc tracks the object for the GC. */
    int has_contact;
    Py_ssize_t n_feet;
    double *feet; /* 3 * n_feet */
    double c_kn, c_cn, c_kt, c_ct, c_mu, c_ground, c_reach;
    PyObject *anchors; /* list */
} AirframeObject;

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    AirframeObject *af;
    double sc[4][N_SERVO_CONSTS];
    double h, h2, h6;
    double gkp, gki, gkd, s_tr;
    int gyro;
} StepObject;

static PyTypeObject AirframeType;
static PyTypeObject StepType;

/* ------------------------------------------------------------------------------ helpers */

/* Python-like scalar functions: same libm call, same exceptions. */
#define PY_DIV(dst, a, b)                                                                     \
    do {                                                                                      \
        double b_ = (b);                                                                      \
        if (b_ == 0.0) {                                                                      \
            PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");               \
            return -1;                                                                        \
        }                                                                                     \
        (dst) = (a) / b_;                                                                     \
    } while (0)

static int math_domain_error(void)
{
    PyErr_SetString(PyExc_ValueError, "math domain error");
    return -1;
}

#define PY_SQRT(dst, a)                                                                       \
    do {                                                                                      \
        double a_ = (a);                                                                      \
        if (a_ < 0.0) return math_domain_error();                                             \
        (dst) = sqrt(a_);                                                                     \
    } while (0)

static inline int as_double(PyObject *o, double *v)
{
    if (PyFloat_CheckExact(o)) {
        *v = PyFloat_AS_DOUBLE(o);
        return 0;
    }
    *v = PyFloat_AsDouble(o);
    if (*v == -1.0 && PyErr_Occurred()) return -1;
    return 0;
}

/* Read the first n_read items of a sequence (which must have at least n_min) into dst;
 * returns the sequence length or -1. Lists and tuples are read in place. */
static Py_ssize_t read_doubles(PyObject *seq, double *dst, Py_ssize_t n_min, Py_ssize_t n_read,
                               const char *what)
{
    PyObject *fast = PySequence_Fast(seq, what);
    if (fast == NULL) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(fast);
    if (n < n_min) {
        PyErr_Format(PyExc_ValueError, "%s: not enough values (expected at least %zd, got %zd)",
                     what, n_min, n);
        Py_DECREF(fast);
        return -1;
    }
    if (n_read > n) n_read = n;
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (Py_ssize_t i = 0; i < n_read; i++) {
        if (as_double(items[i], &dst[i]) < 0) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return n;
}

static int read_wind(PyObject *wind, double *w)
{
    PyObject *fast = PySequence_Fast(wind, "wind must be a sequence of 3 floats (NED, m/s)");
    if (fast == NULL) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(fast);
    if (n != 3) {
        if (n < 3)
            PyErr_Format(PyExc_ValueError, "not enough values to unpack (expected 3, got %zd)", n);
        else
            PyErr_SetString(PyExc_ValueError, "too many values to unpack (expected 3)");
        Py_DECREF(fast);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (int i = 0; i < 3; i++) {
        if (as_double(items[i], &w[i]) < 0) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

/* Positional-or-keyword argument binding for vectorcall / METH_FASTCALL|METH_KEYWORDS.
 * slots[] receives borrowed references (NULL for missing optional arguments). */
static int bind_args(const char *fname, const char *const *names, int n_required, int n_max,
                     PyObject *const *args, Py_ssize_t nargs, PyObject *kwnames, PyObject **slots)
{
    if (nargs > n_max) {
        PyErr_Format(PyExc_TypeError, "%s() takes at most %d positional arguments (%zd given)",
                     fname, n_max, nargs);
        return -1;
    }
    for (int i = 0; i < n_max; i++) slots[i] = i < nargs ? args[i] : NULL;
    if (kwnames != NULL) {
        Py_ssize_t nkw = PyTuple_GET_SIZE(kwnames);
        for (Py_ssize_t j = 0; j < nkw; j++) {
            PyObject *key = PyTuple_GET_ITEM(kwnames, j);
            int found = -1;
            for (int i = 0; i < n_max; i++) {
                if (PyUnicode_CompareWithASCIIString(key, names[i]) == 0) {
                    found = i;
                    break;
                }
            }
            if (found < 0) {
                PyErr_Format(PyExc_TypeError, "%s() got an unexpected keyword argument '%U'",
                             fname, key);
                return -1;
            }
            if (slots[found] != NULL) {
                PyErr_Format(PyExc_TypeError, "%s() got multiple values for argument '%s'", fname,
                             names[found]);
                return -1;
            }
            slots[found] = args[nargs + j];
        }
    }
    for (int i = 0; i < n_required; i++) {
        if (slots[i] == NULL) {
            PyErr_Format(PyExc_TypeError, "%s() missing required argument '%s'", fname, names[i]);
            return -1;
        }
    }
    return 0;
}

static PyObject *list_of_doubles(const double *v, Py_ssize_t n)
{
    PyObject *list = PyList_New(n);
    if (list == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (f == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, i, f);
    }
    return list;
}

/* out[:] = values, in place for a list of the right length. */
static int fill_out(PyObject *out, const double *v, Py_ssize_t n)
{
    if (PyList_CheckExact(out) && PyList_GET_SIZE(out) == n) {
        for (Py_ssize_t i = 0; i < n; i++) {
            PyObject *f = PyFloat_FromDouble(v[i]);
            if (f == NULL) return -1;
            PyObject *old = PyList_GET_ITEM(out, i);
            PyList_SET_ITEM(out, i, f);
            Py_XDECREF(old);
        }
        return 0;
    }
    PyObject *tup = PyTuple_New(n);
    if (tup == NULL) return -1;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (f == NULL) {
            Py_DECREF(tup);
            return -1;
        }
        PyTuple_SET_ITEM(tup, i, f);
    }
    int rc = PySequence_SetSlice(out, 0, PY_SSIZE_T_MAX, tup);
    Py_DECREF(tup);
    return rc;
}

/* ------------------------------------------------------------------------------ inflow */

/* sitl.model.inflow._bisect */
static double inflow_bisect(double ct0, double k, double mu2, double muz, double two_eta,
                            double floor_)
{
    double b = 2.0 + 2.0 * fabs(muz) + 4.0 * fabs(ct0);
    double lo = -b, hi = b;
    for (int i = 0; i < 200; i++) {
        double mid = 0.5 * (lo + hi);
        double d = mid - muz;
        double big = mu2 + d * d;
        if (floor_ > big) big = floor_; /* max(big, floor): big unless floor > big */
        double g = two_eta * mid * sqrt(big) - ct0 + k * mid;
        if (g > 0.0)
            hi = mid;
        else
            lo = mid;
        if (hi - lo < 1e-15) break;
    }
    return 0.5 * (lo + hi);
}

/* sitl.model.inflow.solve_inflow -> lambda_0 and (unclipped) C_T */
static void solve_inflow(double theta0, double mu2, double muz, double a_sigma_2, double two_eta,
                         double lam, double floor_, double tol, double *lam_out, double *ct_out)
{
    double ct0 = a_sigma_2 * (theta0 * (1.0 / 3.0 + 0.5 * mu2) + 0.5 * muz);
    double k = 0.5 * a_sigma_2;
    for (int i = 0; i < 12; i++) {
        double d = lam - muz;
        double big = mu2 + d * d;
        if (big < floor_) big = floor_;
        double s = sqrt(big);
        double slope = two_eta * (s + lam * d / s) + k;
        if (slope <= 1e-9) break;
        double step = (two_eta * lam * s - ct0 + k * lam) / slope;
        lam -= step;
        if (-tol < step && step < tol) {
            *lam_out = lam;
            *ct_out = ct0 - k * lam;
            return;
        }
    }
    lam = inflow_bisect(ct0, k, mu2, muz, two_eta, floor_);
    *lam_out = lam;
    *ct_out = ct0 - k * lam;
}

/* sitl.model.main_rotor._inflow_for_ct */
static double inflow_for_ct(double ct, double mu2, double muz, double two_eta, double lam)
{
    for (int i = 0; i < 50; i++) {
        double dd = lam - muz;
        double big = mu2 + dd * dd;
        if (1e-12 > big) big = 1e-12;
        double s = sqrt(big);
        double slope = two_eta * (s + lam * dd / s);
        if (slope <= 1e-9) {
            lam += 1e-3;
            continue;
        }
        double step = (two_eta * lam * s - ct) / slope;
        lam -= step;
        if (fabs(step) < 1e-14) break;
    }
    return lam;
}

/* ------------------------------------------------------------------------------ airframe */

/* The airframe right-hand side: x[0..16] -> dx[0..16]; diagnostics into o[0..28].
 * 0 on success, -1 with a Python exception set. */
static int airframe_eval(AirframeObject *s, const double *x, double d_lon, double d_lat,
                         double d_col, double d_ped, double engine_cmd, const double *wind,
                         double *dx, double *o)
{
    const double *k = s->k;
    double u = x[0], v = x[1], w = x[2], phi = x[3], theta = x[4], psi = x[5];
    double pr = x[6], qr = x[7], rr = x[8], zd = x[11];
    double a1 = x[12], b1 = x[13], omega = x[14], omega_i = x[15];

    if (isinf(phi) || isinf(theta) || isinf(psi)) return math_domain_error();
    double sf = sin(phi), cf = cos(phi);
    double st = sin(theta), ct = cos(theta);
    double sp = sin(psi), cp = cos(psi);
    if (-1e-6 < ct && ct < 1e-6) ct = ct >= 0.0 ? 1e-6 : -1e-6;
    /* L_BI (NED -> body) */
    double l11 = ct * cp, l12 = ct * sp, l13 = -st;
    double l21 = sf * st * cp - cf * sp, l22 = sf * st * sp + cf * cp, l23 = sf * ct;
    double l31 = cf * st * cp + sf * sp, l32 = cf * st * sp - sf * cp, l33 = cf * ct;
    double wn = wind[0], we = wind[1], wd = wind[2];
    double ua = u - (l11 * wn + l12 * we + l13 * wd);
    double va = v - (l21 * wn + l22 * we + l23 * wd);
    double wa = w - (l31 * wn + l32 * we + l33 * wd);
    double rho;
    if (s->rho_fixed) {
        rho = k[K_rho_const];
    } else {
        double h = k[K_alt0] - zd;
        if (h < 11000.0) {
            double base = 1.0 - k[K_isa_k] * h;
            if (base < 0.0 && isfinite(base)) return math_domain_error(); /* complex in Python */
            double pw = pow(base, k[K_isa_exp]);
            if (isinf(pw) && isfinite(base)) {
                PyErr_SetString(PyExc_OverflowError, "(34, 'Numerical result out of range')");
                return -1;
            }
            rho = k[K_isa_rho0] * pw;
        } else {
            rho = 0.3639;
        }
    }

    /* main rotor (main_rotor.make_main_rotor) */
    double thrust, q_mr, lam, mux, muy, muz, v_imr;
    if (omega < k[K_mr_omega_min]) {
        thrust = q_mr = lam = mux = muy = muz = v_imr = 0.0;
    } else {
        double R = k[K_mr_R];
        double omr = omega * R;
        double inv;
        PY_DIV(inv, 1.0, omr);
        mux = ua * inv;
        muy = va * inv;
        muz = wa * inv;
        double mu2 = mux * mux + muy * muy;
        double ct_;
        solve_inflow(d_col, mu2, muz, k[K_mr_a_sigma_2], k[K_mr_two_eta], s->lam_mr,
                     k[K_lambda_floor], k[K_inflow_tol], &lam, &ct_);
        s->lam_mr = lam;
        double qdyn = rho * omr * omr * k[K_mr_A];
        double ct_max;
        if (s->ct_mode == 0)
            ct_max = k[K_mr_ct_table];
        else if (s->ct_mode == 1)
            PY_DIV(ct_max, k[K_mr_t_max], qdyn);
        else
            ct_max = HUGE_VAL;
        if (ct_ > ct_max || ct_ < -ct_max) {
            ct_ = ct_ > 0.0 ? ct_max : -ct_max;
            lam = inflow_for_ct(ct_, mu2, muz, k[K_mr_two_eta], lam);
        }
        thrust = ct_ * qdyn;
        double cq = ct_ * (lam - muz) + k[K_mr_cq0] * (1.0 + (7.0 / 3.0) * mu2);
        q_mr = cq * qdyn * R;
        v_imr = lam * omr;
    }

    /* flapping (main_rotor.make_flapping) */
    double a1_dot, b1_dot;
    {
        double inv_tau = s->fl_live ? k[K_fl_gamma_16] * omega : k[K_fl_inv_tau_nom];
        double scale = omega * omega * k[K_fl_inv_omega_nom2];
        double k_mu = k[K_fl_k_mu];
        double da1_dmu = 2.0 * k_mu * (4.0 * d_col / 3.0 - lam);
        double mu2 = mux * mux + muy * muy;
        double mu;
        PY_SQRT(mu, mu2);
        double da1_dmuz;
        PY_DIV(da1_dmuz, k_mu * 16.0 * mu2, (1.0 - 0.5 * mu2) * (8.0 * mu + k[K_fl_a_sigma]));
        if (mux < 0.0) da1_dmuz = -da1_dmuz;
        a1_dot = -qr + inv_tau * (-a1 + da1_dmu * mux + da1_dmuz * muz +
                                  k[K_fl_a_lon_nom] * scale * d_lon);
        b1_dot = -pr + inv_tau * (-b1 - k[K_fl_s_v] * da1_dmu * muy +
                                  k[K_fl_b_lat_nom] * scale * d_lat);
    }
    double kt = k[K_k_beta] + thrust * k[K_h_mr];

    /* wake factor (tail_rotor.make_wake_factor) */
    double k_lam;
    if (s->wk_off || v_imr <= wa) {
        k_lam = 0.0;
    } else {
        double ratio = ua / (v_imr - wa);
        if (ratio <= k[K_wk_g_i])
            k_lam = 0.0;
        else if (ratio >= k[K_wk_g_f])
            k_lam = k[K_wk_k_full];
        else
            k_lam = k[K_wk_k_full] * (ratio - k[K_wk_g_i]) * k[K_wk_span];
    }
    double l_tr = k[K_l_tr], h_tr = k[K_h_tr], l_ht = k[K_l_ht];
    double w_tr = wa + l_tr * qr - k_lam * v_imr;

    /* tail rotor (tail_rotor.make_tail_rotor) */
    double y_tr, q_tr, v_itr;
    {
        double v_tr = va - l_tr * rr + h_tr * pr;
        double theta_tr = d_ped + k[K_ped_offset];
        double omega_tr = k[K_tr_n] * omega;
        if (omega_tr < k[K_tr_omega_min]) {
            y_tr = q_tr = v_itr = 0.0;
        } else {
            double R = k[K_tr_R];
            double omr = omega_tr * R;
            double inv;
            PY_DIV(inv, 1.0, omr);
            double mu2 = (ua * ua + w_tr * w_tr) * inv * inv;
            double muz_t = v_tr * inv;
            double lam_t, ct_;
            solve_inflow(theta_tr, mu2, muz_t, k[K_tr_a_sigma_2], k[K_tr_two_eta], s->lam_tr,
                         k[K_lambda_floor], k[K_inflow_tol], &lam_t, &ct_);
            s->lam_tr = lam_t;
            double ct_max = k[K_tr_ct_max];
            if (ct_ > ct_max)
                ct_ = ct_max;
            else if (ct_ < -ct_max)
                ct_ = -ct_max;
            double qdyn = rho * omr * omr * k[K_tr_A];
            double cq = ct_ * (lam_t - muz_t) + k[K_tr_cq0] * (1.0 + (7.0 / 3.0) * mu2);
            y_tr = k[K_tr_y_gain] * ct_ * qdyn;
            q_tr = k[K_tr_factor] * cq * qdyn * R;
            v_itr = lam_t * omr;
        }
    }

    /* vertical fin (empennage.make_fin) */
    double y_vf;
    {
        double v_vf = va - k[K_eps_vf] * v_itr - l_tr * rr;
        double half_s = k[K_fin_half_s];
        double v_inf = sqrt(ua * ua + w_tr * w_tr);
        double y = -half_s * rho * (k[K_fin_cla] * v_inf + fabs(v_vf)) * v_vf;
        double lim = half_s * rho * (v_inf * v_inf + v_vf * v_vf);
        if (y > lim)
            y_vf = lim;
        else if (y < -lim)
            y_vf = -lim;
        else
            y_vf = y;
    }

    /* horizontal stabiliser (empennage.make_stabiliser) */
    double z_ht;
    {
        double w_ht = wa + l_ht * qr - k_lam * v_imr;
        double half_s = k[K_ht_half_s];
        double z = k[K_ht_sign] * half_s * rho * (k[K_ht_cla] * fabs(ua) * w_ht + fabs(w_ht) * w_ht);
        double lim = half_s * rho * (ua * ua + w_ht * w_ht);
        if (z > lim)
            z_ht = lim;
        else if (z < -lim)
            z_ht = -lim;
        else
            z_ht = z;
    }

    /* fuselage (fuselage.make_fuselage) */
    double x_fus, y_fus, z_fus;
    {
        double hx = k[K_fus_hx], hy = k[K_fus_hy], hz = k[K_fus_hz];
        double vi = v_imr;
        if (s->fus_momentum) {
            if (thrust > 0.0) {
                double q;
                PY_DIV(q, thrust, k[K_fus_two_a] * rho);
                PY_SQRT(vi, q);
            } else {
                vi = 0.0;
            }
        }
        double wz = wa + k[K_fus_vsign] * vi;
        double v_inf = sqrt(ua * ua + va * va + wz * wz);
        if (s->fus_switch && -vi < ua && ua < vi)
            x_fus = hx * rho * vi * ua;
        else
            x_fus = -hx * rho * ua * v_inf;
        if (s->fus_switch && -vi < va && va < vi)
            y_fus = hy * rho * vi * va;
        else
            y_fus = -hy * rho * va * v_inf;
        if (s->fus_z_mode == 0) {
            double wdn = wa - vi;
            z_fus = -hz * rho * wdn * sqrt(ua * ua + va * va + wdn * wdn);
        } else if (s->fus_z_mode == 1) {
            double wu = wa + vi;
            z_fus = -hz * rho * wu * sqrt(ua * ua + va * va + wu * wu);
        } else {
            z_fus = 0.0;
        }
    }

    /* governor and engine torque (engine.make_governor) */
    double delta_t, omega_i_dot, q_e;
    {
        double command = engine_cmd;
        int done = 0;
        if (s->gov_on) {
            if (command <= k[K_gov_off_command]) {
                delta_t = 0.0;
                omega_i_dot = -omega_i;
                q_e = 0.0;
                done = 1;
            } else {
                double err = command * k[K_gov_omega_nom] - omega;
                double raw = k[K_gov_kp] * err + k[K_gov_ki] * omega_i;
                if (raw > 1.0) {
                    delta_t = 1.0;
                    omega_i_dot = err > 0.0 ? 0.0 : err;
                } else if (raw < 0.0) {
                    delta_t = 0.0;
                    omega_i_dot = err < 0.0 ? 0.0 : err;
                } else {
                    delta_t = raw;
                    omega_i_dot = err;
                }
            }
        } else {
            delta_t = command < 0.0 ? 0.0 : (command > 1.0 ? 1.0 : command);
            omega_i_dot = 0.0;
        }
        if (!done) {
            double power = k[K_gov_p_idle] + k[K_gov_p_span] * delta_t;
            double floor_ = k[K_gov_floor];
            PY_DIV(q_e, power, omega > floor_ ? omega : floor_);
        }
    }

    double cx = k[K_cx], cy = k[K_cy];
    double fx = -thrust * a1 + x_fus;
    double fy = thrust * b1 + y_fus + y_tr + y_vf;
    double fz = -thrust + z_fus + z_ht;
    double mx = kt * b1 + cy * thrust + (y_vf + y_tr) * h_tr;
    double my = kt * a1 - cx * thrust + z_ht * l_ht;
    double mz = -(y_vf + y_tr) * l_tr - q_e - cx * thrust * b1 - cy * thrust * a1;

    /* ground contact (sitl.world.ground.GroundContact.force) */
    if (s->has_contact) {
        double cfx = 0.0, cfy = 0.0, cfz = 0.0, cmx = 0.0, cmy = 0.0, cmz = 0.0;
        double ground = s->c_ground;
        if (!(zd + s->c_reach < ground)) {
            double xn = x[9], ye = x[10];
            double kn = s->c_kn, cn = s->c_cn, kt_ = s->c_kt, ctd = s->c_ct, mu = s->c_mu;
            PyObject *anchors = s->anchors;
            for (Py_ssize_t i = 0; i < s->n_feet; i++) {
                double rx = s->feet[3 * i], ry = s->feet[3 * i + 1], rz = s->feet[3 * i + 2];
                double pd = zd + l13 * rx + l23 * ry + l33 * rz;
                double depth = pd - ground;
                if (depth <= 0.0) continue;
                double vbx = u + qr * rz - rr * ry;
                double vby = v + rr * rx - pr * rz;
                double vbz = w + pr * ry - qr * rx;
                double vn = l11 * vbx + l21 * vby + l31 * vbz;
                double ve = l12 * vbx + l22 * vby + l32 * vbz;
                double vd = l13 * vbx + l23 * vby + l33 * vbz;
                double fn = kn * depth + cn * vd;
                if (fn <= 0.0) continue;
                double pn = xn + l11 * rx + l21 * ry + l31 * rz;
                double pe = ye + l12 * rx + l22 * ry + l32 * rz;
                double an, ae;
                if (i >= PyList_GET_SIZE(anchors)) {
                    PyErr_SetString(PyExc_IndexError, "list index out of range");
                    return -1;
                }
                PyObject *a = PyList_GET_ITEM(anchors, i);
                if (a == Py_None) {
                    an = pn;
                    ae = pe;
                } else if (PyTuple_CheckExact(a) && PyTuple_GET_SIZE(a) >= 2) {
                    if (as_double(PyTuple_GET_ITEM(a, 0), &an) < 0) return -1;
                    if (as_double(PyTuple_GET_ITEM(a, 1), &ae) < 0) return -1;
                } else {
                    PyObject *a0 = PySequence_GetItem(a, 0);
                    if (a0 == NULL) return -1;
                    int rc = as_double(a0, &an);
                    Py_DECREF(a0);
                    if (rc < 0) return -1;
                    PyObject *a1o = PySequence_GetItem(a, 1);
                    if (a1o == NULL) return -1;
                    rc = as_double(a1o, &ae);
                    Py_DECREF(a1o);
                    if (rc < 0) return -1;
                }
                double ftn = -kt_ * (pn - an) - ctd * vn;
                double fte = -kt_ * (pe - ae) - ctd * ve;
                double mag = sqrt(ftn * ftn + fte * fte);
                double lim = mu * fn;
                if (mag > lim) {
                    double sc;
                    PY_DIV(sc, lim, mag);
                    ftn *= sc;
                    fte *= sc;
                }
                double fdn = -fn;
                double bx = l11 * ftn + l12 * fte + l13 * fdn;
                double by = l21 * ftn + l22 * fte + l23 * fdn;
                double bz = l31 * ftn + l32 * fte + l33 * fdn;
                cfx += bx;
                cfy += by;
                cfz += bz;
                cmx += ry * bz - rz * by;
                cmy += rz * bx - rx * bz;
                cmz += rx * by - ry * bx;
            }
        }
        fx += cfx;
        fy += cfy;
        fz += cfz;
        mx += cmx;
        my += cmy;
        mz += cmz;
    }

    double inv_m = k[K_inv_m];
    double qs_rc = qr * sf + rr * cf;
    double r_dot = k[K_c_r] * pr * qr + mz * k[K_inv_izz];
    if (o != NULL) {
        o[0] = thrust;
        o[1] = q_mr;
        o[2] = q_tr;
        o[3] = q_e;
        o[4] = lam;
        o[5] = v_imr;
        o[6] = v_itr;
        o[7] = y_tr;
        o[8] = k_lam;
        o[9] = delta_t;
        o[10] = fx;
        o[11] = fy;
        o[12] = fz;
        o[13] = mx;
        o[14] = my;
        o[15] = mz;
        o[16] = d_lon;
        o[17] = d_lat;
        o[18] = d_col;
        o[19] = d_ped;
        o[20] = rho;
        o[21] = fx * inv_m;
        o[22] = fy * inv_m;
        o[23] = fz * inv_m;
        o[24] = z_ht;
        o[25] = y_vf;
        o[26] = x_fus;
        o[27] = y_fus;
        o[28] = z_fus;
    }
    double g = k[K_g];
    dx[0] = v * rr - qr * w - g * st + fx * inv_m;
    dx[1] = w * pr - u * rr + g * sf * ct + fy * inv_m;
    dx[2] = u * qr - v * pr + g * cf * ct + fz * inv_m;
    dx[3] = pr + qs_rc * st / ct;
    dx[4] = qr * cf - rr * sf;
    dx[5] = qs_rc / ct;
    dx[6] = k[K_c_p] * qr * rr + mx * k[K_inv_ixx];
    dx[7] = k[K_c_q] * pr * rr + my * k[K_inv_iyy];
    dx[8] = r_dot;
    dx[9] = l11 * u + l21 * v + l31 * w;
    dx[10] = l12 * u + l22 * v + l32 * w;
    dx[11] = l13 * u + l23 * v + l33 * w;
    dx[12] = a1_dot;
    dx[13] = b1_dot;
    /* rotor speed (engine.make_rotor_speed) */
    if (s->rs_fixed) {
        dx[14] = 0.0;
    } else {
        double od = k[K_rs_sign] * r_dot + (q_e - q_mr - k[K_rs_n_tr] * q_tr) * k[K_rs_inv_i];
        dx[14] = (omega <= 0.0 && od < 0.0) ? 0.0 : od;
    }
    dx[15] = omega_i_dot;
    dx[16] = rr;
    return 0;
}

/* ------------------------------------------------------------------------------ Airframe */

static const char *const airframe_argnames[] = {"x", "d_lon", "d_lat", "d_col", "d_ped",
                                                "engine_cmd", "wind", "out"};

static PyObject *Airframe_vectorcall(PyObject *self_, PyObject *const *args, size_t nargsf,
                                     PyObject *kwnames)
{
    AirframeObject *self = (AirframeObject *)self_;
    PyObject *a[8];
    if (bind_args("airframe", airframe_argnames, 7, 8, args, PyVectorcall_NARGS(nargsf), kwnames,
                  a) < 0)
        return NULL;
    double x[N_DERIV], d[5], wind[3], dx[N_DERIV], o[N_OUT];
    if (read_doubles(a[0], x, N_DERIV, N_DERIV, "x (state: at least 17 floats)") < 0) return NULL;
    for (int i = 0; i < 5; i++)
        if (as_double(a[1 + i], &d[i]) < 0) return NULL;
    if (read_wind(a[6], wind) < 0) return NULL;
    PyObject *out = a[7] == Py_None ? NULL : a[7];
    if (airframe_eval(self, x, d[0], d[1], d[2], d[3], d[4], wind, dx, out ? o : NULL) < 0)
        return NULL;
    if (out != NULL && fill_out(out, o, N_OUT) < 0) return NULL;
    return list_of_doubles(dx, N_DERIV);
}

static int Airframe_traverse(AirframeObject *self, visitproc visit, void *arg)
{
    Py_VISIT(self->anchors);
    return 0;
}

static int Airframe_clear(AirframeObject *self)
{
    Py_CLEAR(self->anchors);
    return 0;
}

static void Airframe_dealloc(AirframeObject *self)
{
    PyObject_GC_UnTrack(self);
    Airframe_clear(self);
    PyMem_Free(self->feet);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int parse_contact(AirframeObject *self, PyObject *contact)
{
    if (!PyTuple_Check(contact) || PyTuple_GET_SIZE(contact) != 9) {
        PyErr_SetString(PyExc_TypeError,
                        "contact must be None or a 9-tuple (feet_body_m, k_n, c_n, k_t, c_t, mu, "
                        "ground_d_m, reach_m, anchors)");
        return -1;
    }
    PyObject *feet = PySequence_Fast(PyTuple_GET_ITEM(contact, 0),
                                     "contact feet_body_m must be a sequence of (x, y, z)");
    if (feet == NULL) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(feet);
    self->feet = PyMem_Calloc(n > 0 ? 3 * (size_t)n : 1, sizeof(double));
    if (self->feet == NULL) {
        Py_DECREF(feet);
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *pt = PySequence_Fast_GET_ITEM(feet, i);
        Py_ssize_t m = read_doubles(pt, &self->feet[3 * i], 3, 3, "contact foot point (x, y, z)");
        if (m < 0) {
            Py_DECREF(feet);
            return -1;
        }
        if (m != 3) {
            Py_DECREF(feet);
            PyErr_SetString(PyExc_ValueError, "contact foot point must have 3 coordinates");
            return -1;
        }
    }
    Py_DECREF(feet);
    self->n_feet = n;
    double *dst[7] = {&self->c_kn, &self->c_cn, &self->c_kt, &self->c_ct,
                      &self->c_mu, &self->c_ground, &self->c_reach};
    for (int i = 0; i < 7; i++)
        if (as_double(PyTuple_GET_ITEM(contact, 1 + i), dst[i]) < 0) return -1;
    PyObject *anchors = PyTuple_GET_ITEM(contact, 8);
    if (!PyList_Check(anchors)) {
        PyErr_SetString(PyExc_TypeError, "contact anchors must be the live list of anchors");
        return -1;
    }
    Py_INCREF(anchors);
    self->anchors = anchors;
    self->has_contact = 1;
    return 0;
}

static PyObject *Airframe_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"consts", "contact", NULL};
    PyObject *consts, *contact = Py_None;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O|O:Airframe", kwlist, &consts, &contact))
        return NULL;
    AirframeObject *self = (AirframeObject *)type->tp_alloc(type, 0);
    if (self == NULL) return NULL;
    self->vectorcall = Airframe_vectorcall;
    self->feet = NULL;
    self->anchors = NULL;
    Py_ssize_t n = read_doubles(consts, self->k, N_CONSTS, N_CONSTS, "consts");
    if (n < 0) goto fail;
    if (n != N_CONSTS) {
        PyErr_Format(PyExc_ValueError, "consts must have exactly %d values (got %zd)", N_CONSTS,
                     n);
        goto fail;
    }
    const double *k = self->k;
    self->lam_mr = k[K_mr_lam0];
    self->lam_tr = k[K_tr_lam0];
    self->rho_fixed = k[K_rho_fixed] != 0.0;
    self->ct_mode = (int)k[K_mr_ct_mode];
    self->fl_live = k[K_fl_live] != 0.0;
    self->wk_off = k[K_wk_off] != 0.0;
    self->fus_momentum = k[K_fus_momentum] != 0.0;
    self->fus_switch = k[K_fus_switch] != 0.0;
    self->fus_z_mode = (int)k[K_fus_z_mode];
    self->gov_on = k[K_gov_on] != 0.0;
    self->rs_fixed = k[K_rs_fixed] != 0.0;
    if (self->ct_mode < 0 || self->ct_mode > 2 || self->fus_z_mode < 0 || self->fus_z_mode > 2) {
        PyErr_SetString(PyExc_ValueError, "mr_ct_mode and fus_z_mode must be 0, 1 or 2");
        goto fail;
    }
    if (contact != Py_None && parse_contact(self, contact) < 0) goto fail;
    return (PyObject *)self;
fail:
    Py_DECREF(self);
    return NULL;
}

static PyObject *Airframe_get_inflow(AirframeObject *self, void *closure)
{
    return Py_BuildValue("(dd)", self->lam_mr, self->lam_tr);
}

static int Airframe_set_inflow(AirframeObject *self, PyObject *value, void *closure)
{
    double v[2];
    if (value == NULL) {
        PyErr_SetString(PyExc_TypeError, "cannot delete inflow_warm_start");
        return -1;
    }
    Py_ssize_t n = read_doubles(value, v, 2, 2, "inflow_warm_start (lambda_mr, lambda_tr)");
    if (n < 0) return -1;
    self->lam_mr = v[0];
    self->lam_tr = v[1];
    return 0;
}

static PyObject *Airframe_get_has_contact(AirframeObject *self, void *closure)
{
    return PyBool_FromLong(self->has_contact);
}

static PyGetSetDef Airframe_getset[] = {
    {"inflow_warm_start", (getter)Airframe_get_inflow, (setter)Airframe_set_inflow,
     "(lambda_0 main rotor, lambda_0 tail rotor): the inflow solvers' warm start", NULL},
    {"has_contact", (getter)Airframe_get_has_contact, NULL, "True if a ground contact is built in",
     NULL},
    {NULL, NULL, NULL, NULL, NULL}};

PyDoc_STRVAR(Airframe_doc,
             "Airframe(consts, contact=None)\n\n"
             "Compiled X-Cell airframe right-hand side. Call as\n"
             "airframe(x, d_lon, d_lat, d_col, d_ped, engine_cmd, wind, out=None) -> 17 floats,\n"
             "exactly like the Python airframe of sitl.model.xcell (see the module source).");

static PyTypeObject AirframeType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "sitl.model._xcell_c.Airframe",
    .tp_basicsize = sizeof(AirframeObject),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = Airframe_doc,
    .tp_new = Airframe_new,
    .tp_dealloc = (destructor)Airframe_dealloc,
    .tp_traverse = (traverseproc)Airframe_traverse,
    .tp_clear = (inquiry)Airframe_clear,
    .tp_vectorcall_offset = offsetof(AirframeObject, vectorcall),
    .tp_call = PyVectorcall_Call,
    .tp_getset = Airframe_getset,
};

/* ------------------------------------------------------------------------------ Step */

/* servo constant offsets within one channel */
enum { S_EFF, S_BIAS, S_STUCK, S_LO, S_HI, S_DMAX, S_PH, S_GH = S_PH + 9, S_PMR = S_GH + 3,
       S_GMR = S_PMR + 3 };

static inline double clip(double y, double lo, double hi)
{
    return y < lo ? lo : (y > hi ? hi : y);
}

/* _positions_now: blade pitches where the state has the servos. x has n entries. */
static int positions_now(StepObject *s, const double *x, Py_ssize_t n, double *d)
{
    for (int ch = 0; ch < 4; ch++) {
        const double *c = s->sc[ch];
        double stuck = c[S_STUCK];
        if (stuck == stuck) {
            d[ch] = stuck;
        } else {
            Py_ssize_t i = SERVO0 + 3 * ch + 1;
            if (i >= n) {
                PyErr_SetString(PyExc_IndexError, "list index out of range");
                return -1;
            }
            d[ch] = clip(x[i], c[S_LO], c[S_HI]);
        }
    }
    return 0;
}

static const char *const step_argnames[] = {"x", "cmd", "wind", "out", "k1"};

static PyObject *Step_vectorcall(PyObject *self_, PyObject *const *args, size_t nargsf,
                                 PyObject *kwnames)
{
    StepObject *s = (StepObject *)self_;
    AirframeObject *af = s->af;
    PyObject *a[5];
    if (bind_args("step", step_argnames, 3, 5, args, PyVectorcall_NARGS(nargsf), kwnames, a) < 0)
        return NULL;
    double x[N_FULL], cmd[5], wind[3], o[N_OUT];
    double k1[N_DERIV], k2[N_DERIV], k3[N_DERIV], k4[N_DERIV], xs[N_DERIV];
    Py_ssize_t n = read_doubles(a[0], x, N_DERIV, N_FULL, "x (state: 29 floats)");
    if (n < 0) return NULL;
    if (read_doubles(a[1], cmd, 5, 5, "cmd (4 servo commands and the engine command)") < 0)
        return NULL;
    if (read_wind(a[2], wind) < 0) return NULL;
    PyObject *out = (a[3] == NULL || a[3] == Py_None) ? NULL : a[3];
    int have_k1 = !(a[4] == NULL || a[4] == Py_None);
    if (have_k1) {
        Py_ssize_t m = read_doubles(a[4], k1, N_DERIV, N_DERIV, "k1 (17 floats)");
        if (m < 0) return NULL;
        if (m != N_DERIV) {
            PyErr_SetString(PyExc_ValueError, "k1 must be the 17-entry airframe derivative");
            return NULL;
        }
    }
    double eng = cmd[4];
    int out_filled = 0;
    double cmds[4] = {cmd[0], cmd[1], cmd[2], cmd[3]};
    if (s->gyro) {
        if (!have_k1) {
            double d0[4];
            if (positions_now(s, x, n, d0) < 0) return NULL;
            if (airframe_eval(af, x, d0[0], d0[1], d0[2], d0[3], eng, wind, k1, out ? o : NULL) < 0)
                return NULL;
            have_k1 = 1;
            out_filled = out != NULL;
        }
        cmds[3] = cmd[3] + s->s_tr * (s->gkp * x[8] + s->gki * x[16] + s->gkd * k1[8]);
    }
    /* servo_update */
    double p0[4], pm[4], p1[4], servo_new[12];
    double h = s->h;
    for (int ch = 0; ch < 4; ch++) {
        const double *c = s->sc[ch];
        double stuck = c[S_STUCK];
        if (stuck == stuck) {
            p0[ch] = pm[ch] = p1[ch] = stuck;
            servo_new[3 * ch] = stuck;
            servo_new[3 * ch + 1] = stuck;
            servo_new[3 * ch + 2] = 0.0;
            continue;
        }
        Py_ssize_t i = SERVO0 + 3 * ch;
        if (i + 2 >= n) {
            PyErr_SetString(PyExc_IndexError, "list index out of range");
            return NULL;
        }
        double cc = c[S_EFF] * cmds[ch] + c[S_BIAS];
        double z = x[i], y = x[i + 1], yd = x[i + 2];
        const double *ph = &c[S_PH], *gh = &c[S_GH], *pmr = &c[S_PMR];
        double dmax = c[S_DMAX];
        double z1 = ph[0] * z + ph[1] * y + ph[2] * yd + gh[0] * cc;
        double y1 = ph[3] * z + ph[4] * y + ph[5] * yd + gh[1] * cc;
        double yd1 = ph[6] * z + ph[7] * y + ph[8] * yd + gh[2] * cc;
        double ym = pmr[0] * z + pmr[1] * y + pmr[2] * yd + c[S_GMR] * cc;
        if (y1 - y > dmax) {
            y1 = y + dmax;
            ym = y + 0.5 * dmax;
            if (yd1 > dmax / h) yd1 = dmax / h;
        } else if (y - y1 > dmax) {
            y1 = y - dmax;
            ym = y - 0.5 * dmax;
            if (yd1 < -dmax / h) yd1 = -dmax / h;
        }
        double lo = c[S_LO], hi = c[S_HI];
        if (y1 > hi) {
            y1 = hi;
            yd1 = 0.0;
        } else if (y1 < lo) {
            y1 = lo;
            yd1 = 0.0;
        }
        p0[ch] = clip(y, lo, hi);
        pm[ch] = clip(ym, lo, hi);
        p1[ch] = y1;
        servo_new[3 * ch] = z1;
        servo_new[3 * ch + 1] = y1;
        servo_new[3 * ch + 2] = yd1;
    }
    /* RK4 over the 17 airframe states */
    if (!have_k1) {
        if (airframe_eval(af, x, p0[0], p0[1], p0[2], p0[3], eng, wind, k1, out ? o : NULL) < 0)
            return NULL;
        out_filled = out != NULL;
    }
    double h2 = s->h2, h6 = s->h6;
    for (int j = 0; j < N_DERIV; j++) xs[j] = x[j] + h2 * k1[j];
    if (airframe_eval(af, xs, pm[0], pm[1], pm[2], pm[3], eng, wind, k2, NULL) < 0) return NULL;
    for (int j = 0; j < N_DERIV; j++) xs[j] = x[j] + h2 * k2[j];
    if (airframe_eval(af, xs, pm[0], pm[1], pm[2], pm[3], eng, wind, k3, NULL) < 0) return NULL;
    for (int j = 0; j < N_DERIV; j++) xs[j] = x[j] + h * k3[j];
    if (airframe_eval(af, xs, p1[0], p1[1], p1[2], p1[3], eng, wind, k4, NULL) < 0) return NULL;
    double xn[N_FULL];
    for (int j = 0; j < N_DERIV; j++) xn[j] = x[j] + h6 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
    memcpy(&xn[N_DERIV], servo_new, sizeof servo_new);
    if (out_filled && fill_out(out, o, N_OUT) < 0) return NULL;
    return list_of_doubles(xn, N_FULL);
}

static const char *const derivative_argnames[] = {"x", "engine_cmd", "wind", "out"};

static PyObject *Step_derivative(StepObject *s, PyObject *const *args, Py_ssize_t nargs,
                                 PyObject *kwnames)
{
    PyObject *a[4];
    if (bind_args("derivative", derivative_argnames, 3, 4, args, nargs, kwnames, a) < 0)
        return NULL;
    double x[N_FULL], eng, wind[3], d[4], dx[N_DERIV], o[N_OUT];
    Py_ssize_t n = read_doubles(a[0], x, N_DERIV, N_FULL, "x (state: 29 floats)");
    if (n < 0) return NULL;
    if (as_double(a[1], &eng) < 0) return NULL;
    if (read_wind(a[2], wind) < 0) return NULL;
    PyObject *out = (a[3] == NULL || a[3] == Py_None) ? NULL : a[3];
    if (positions_now(s, x, n, d) < 0) return NULL;
    if (airframe_eval(s->af, x, d[0], d[1], d[2], d[3], eng, wind, dx, out ? o : NULL) < 0)
        return NULL;
    if (out != NULL && fill_out(out, o, N_OUT) < 0) return NULL;
    return list_of_doubles(dx, N_DERIV);
}

static PyObject *Step_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"airframe", "servo_consts", "h_s", "gyro_kp", "gyro_ki", "gyro_kd",
                             "s_tr", NULL};
    PyObject *af, *consts;
    double h, gkp, gki, gkd, s_tr;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O!Oddddd:Step", kwlist, &AirframeType, &af,
                                     &consts, &h, &gkp, &gki, &gkd, &s_tr))
        return NULL;
    if (!(h > 0.0) || !isfinite(h)) {
        PyErr_SetString(PyExc_ValueError, "h_s must be a positive finite step (s)");
        return NULL;
    }
    StepObject *self = (StepObject *)type->tp_alloc(type, 0);
    if (self == NULL) return NULL;
    self->vectorcall = Step_vectorcall;
    self->af = NULL;
    double flat[4 * N_SERVO_CONSTS];
    Py_ssize_t n = read_doubles(consts, flat, 4 * N_SERVO_CONSTS, 4 * N_SERVO_CONSTS,
                                "servo_consts");
    if (n < 0) goto fail;
    if (n != 4 * N_SERVO_CONSTS) {
        PyErr_Format(PyExc_ValueError, "servo_consts must have exactly %d values (got %zd)",
                     4 * N_SERVO_CONSTS, n);
        goto fail;
    }
    memcpy(self->sc, flat, sizeof flat);
    self->h = h;
    self->h2 = 0.5 * h;
    self->h6 = h / 6.0;
    self->gkp = gkp;
    self->gki = gki;
    self->gkd = gkd;
    self->s_tr = s_tr;
    self->gyro = (gkp != 0.0) || (gki != 0.0) || (gkd != 0.0);
    Py_INCREF(af);
    self->af = (AirframeObject *)af;
    return (PyObject *)self;
fail:
    Py_DECREF(self);
    return NULL;
}

static int Step_traverse(StepObject *self, visitproc visit, void *arg)
{
    Py_VISIT((PyObject *)self->af);
    return 0;
}

static int Step_clear(StepObject *self)
{
    Py_CLEAR(self->af);
    return 0;
}

static void Step_dealloc(StepObject *self)
{
    PyObject_GC_UnTrack(self);
    Step_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Step_get_airframe(StepObject *self, void *closure)
{
    if (self->af == NULL) Py_RETURN_NONE;
    Py_INCREF(self->af);
    return (PyObject *)self->af;
}

static PyGetSetDef Step_getset[] = {
    {"airframe", (getter)Step_get_airframe, NULL, "the compiled airframe it steps", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

static PyMethodDef Step_methods[] = {
    {"derivative", (PyCFunction)(void (*)(void))Step_derivative, METH_FASTCALL | METH_KEYWORDS,
     "derivative(x, engine_cmd, wind, out=None) -> 17 floats: the airframe derivative with the "
     "servos where the state has them (Stepper.derivative)."},
    {NULL, NULL, 0, NULL}};

PyDoc_STRVAR(Step_doc,
             "Step(airframe, servo_consts, h_s, gyro_kp, gyro_ki, gyro_kd, s_tr)\n\n"
             "Compiled Stepper.step: step(x, cmd, wind, out=None, k1=None) -> 29 floats.");

static PyTypeObject StepType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "sitl.model._xcell_c.Step",
    .tp_basicsize = sizeof(StepObject),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = Step_doc,
    .tp_new = Step_new,
    .tp_dealloc = (destructor)Step_dealloc,
    .tp_traverse = (traverseproc)Step_traverse,
    .tp_clear = (inquiry)Step_clear,
    .tp_vectorcall_offset = offsetof(StepObject, vectorcall),
    .tp_call = PyVectorcall_Call,
    .tp_methods = Step_methods,
    .tp_getset = Step_getset,
};

/* ------------------------------------------------------------------------------ module */

static struct PyModuleDef xcell_c_module = {
    PyModuleDef_HEAD_INIT, "sitl.model._xcell_c",
    "Compiled fast path of the X-Cell airframe, ground contact and RK4 step (see the source).",
    -1, NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__xcell_c(void)
{
    if (PyType_Ready(&AirframeType) < 0 || PyType_Ready(&StepType) < 0) return NULL;
    PyObject *m = PyModule_Create(&xcell_c_module);
    if (m == NULL) return NULL;
    PyObject *names = PyTuple_New(N_CONSTS);
    if (names == NULL) goto fail;
    for (int i = 0; i < N_CONSTS; i++) {
        PyObject *s = PyUnicode_FromString(const_names[i]);
        if (s == NULL) {
            Py_DECREF(names);
            goto fail;
        }
        PyTuple_SET_ITEM(names, i, s);
    }
    if (PyModule_AddObject(m, "CONST_NAMES", names) < 0) {
        Py_DECREF(names);
        goto fail;
    }
    if (PyModule_AddIntConstant(m, "N_DERIV", N_DERIV) < 0 ||
        PyModule_AddIntConstant(m, "N_OUTPUTS", N_OUT) < 0 ||
        PyModule_AddIntConstant(m, "N_SERVO_CONSTS", N_SERVO_CONSTS) < 0)
        goto fail;
    Py_INCREF(&AirframeType);
    if (PyModule_AddObject(m, "Airframe", (PyObject *)&AirframeType) < 0) {
        Py_DECREF(&AirframeType);
        goto fail;
    }
    Py_INCREF(&StepType);
    if (PyModule_AddObject(m, "Step", (PyObject *)&StepType) < 0) {
        Py_DECREF(&StepType);
        goto fail;
    }
    return m;
fail:
    Py_DECREF(m);
    return NULL;
}
