/* qpflip.servo._kernel: the servo step's array work in one compiled call per piece (issue 15).
 *
 * QPServo.step (servo/qp.py) does, per cycle, ~15 small numpy calls on 6- to 36-element arrays:
 * the state vector, one affine product (the stack's last column and the joint box's rows), the
 * velocity clip, the slack test, the W^(1/2) J block, the H and f copies, the Cartesian rows'
 * activation test and the final projection onto the box. Each is ~0.5-1.5 us of interpreter and
 * ufunc dispatch for a few nanoseconds of arithmetic. This module does the same arithmetic, in the
 * same order, in three calls on buffers the servo owns (docs/benchmarks.md, "Compiled kernel").
 *
 * RowKernel (below) does the same for the Cartesian rows' exact evaluation of
 * servo/constraints.py (ConstraintStack._evaluate after the kinematics pass, and _update_near),
 * on the cycles where their activation test fails.
 *
 * The pure-Python path in servo/qp.py stays: it is used when this module was not built, and it is
 * the oracle of tests/test_servo_kernel.py, which requires bit-identical commands and boxes.
 *
 * Exactness: every value this module computes is either one IEEE operation per element (products,
 * clips, copies) or a sum whose only nonzero terms are one product and one constant, which any
 * order of summation rounds the same way (the box rows and the stack's last column; see
 * docs/benchmarks.md). The slack rows and the activation test's two dot products are sums of
 * more terms: they only decide which path is taken, and both paths give the same box. The file
 * is compiled with -ffp-contract=off so that no multiply-add is fused.
 *
 * No numpy C API: the arrays come in through the buffer protocol, checked once (float64,
 * contiguous, the expected size) when the kernel is built; per call, only q, qd_prev, J, x, lb, ub
 * are read through it.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define NQ 6
#define NBOUNDS (2 * NQ)
#define STATE 16 /* [q; qd_prev; V_t; V_v; omega_x; 1] */

typedef struct {
    PyObject_HEAD
    Py_buffer views[10]; /* one per buffer kept by __init__ */
    int nviews;
    double *state;    /* (16,) */
    double *affine;   /* (R, 16), C order */
    double *out;      /* (R,): the stack's last column (rows), then the box rows */
    double *clip_lo;  /* (12,) */
    double *clip_hi;  /* (12,) */
    double *stack;    /* (7 * rows,): the least-squares stack M, Fortran order */
    double *sqrt_w;   /* (6,) */
    double *gram;     /* (7, 7), C order: G = M'M */
    double *H;        /* (6, 6), C order */
    double *f;        /* (6,) */
    Py_ssize_t R;     /* rows of the affine map */
    Py_ssize_t rows;  /* rows of the stack */
} StepKernel;

/* A writable or read-only float64 buffer of exactly `n` elements, C-contiguous. */
static int get_vector(PyObject *obj, Py_buffer *view, Py_ssize_t n, int writable, const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous%s float64 array", name,
                     writable ? ", writable" : "");
        return -1;
    }
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0 ||
        view->len != n * 8) {
        PyErr_Format(PyExc_ValueError, "%s must hold %zd float64 values, got %zd bytes of format %s",
                     name, n, view->len, view->format ? view->format : "?");
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static void StepKernel_dealloc(StepKernel *self) {
    for (int i = 0; i < self->nviews; i++) PyBuffer_Release(&self->views[i]);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static double *keep(StepKernel *self, PyObject *obj, Py_ssize_t n, int writable, const char *name) {
    Py_buffer *view = &self->views[self->nviews];
    if (get_vector(obj, view, n, writable, name) < 0) return NULL;
    self->nviews++;
    return (double *)view->buf;
}

static int StepKernel_init(StepKernel *self, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"state", "affine", "out", "clip_lo", "clip_hi", "stack", "rows",
                             "sqrt_w", "gram", "H", "f", NULL};
    PyObject *state, *affine, *out, *lo, *hi, *stack, *sqrt_w, *gram, *H, *f;
    Py_ssize_t rows;
    if (self->nviews) {
        PyErr_SetString(PyExc_RuntimeError, "StepKernel is already initialised");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOOOnOOOO", kwlist, &state, &affine, &out, &lo,
                                     &hi, &stack, &rows, &sqrt_w, &gram, &H, &f))
        return -1;
    Py_buffer probe;
    if (PyObject_GetBuffer(out, &probe, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    Py_ssize_t R = probe.len / 8;
    PyBuffer_Release(&probe);
    if (rows < NQ || R < rows + NBOUNDS) {
        PyErr_Format(PyExc_ValueError, "bad sizes: rows=%zd, affine rows=%zd", rows, R);
        return -1;
    }
    self->R = R;
    self->rows = rows;
    if (!(self->state = keep(self, state, STATE, 1, "state")) ||
        !(self->affine = keep(self, affine, R * STATE, 0, "affine")) ||
        !(self->out = keep(self, out, R, 1, "out")) ||
        !(self->clip_lo = keep(self, lo, NBOUNDS, 0, "clip_lo")) ||
        !(self->clip_hi = keep(self, hi, NBOUNDS, 0, "clip_hi")) ||
        !(self->stack = keep(self, stack, (NQ + 1) * rows, 1, "stack")) ||
        !(self->sqrt_w = keep(self, sqrt_w, NQ, 0, "sqrt_w")) ||
        !(self->gram = keep(self, gram, (NQ + 1) * (NQ + 1), 0, "gram")) ||
        !(self->H = keep(self, H, NQ * NQ, 1, "H")) || !(self->f = keep(self, f, NQ, 1, "f")))
        return -1;
    return 0;
}

/* A StepKernel whose __init__ did not run (or failed) has no buffers: refuse, never read NULL. */
static int step_kernel_ready(StepKernel *self) {
    if (self->f) return 1;
    PyErr_SetString(PyExc_RuntimeError, "StepKernel is not initialised");
    return 0;
}

/* numpy's clip of one float64, bit for bit (signed zeros included): _NPY_MIN(_NPY_MAX(x, lo), hi),
 * where _NPY_MAX(a, b) = isnan(a) ? a : (a > b ? a : b) and _NPY_MIN(a, b) = isnan(a) ? a : (a < b ? a : b). */
static inline double np_clip(double x, double lo, double hi) {
    double m = isnan(x) ? x : (x > lo ? x : lo);
    return isnan(m) ? m : (m < hi ? m : hi);
}

/* Read a (6,) float64 vector of any stride into `dst`. */
static int read6(PyObject *obj, double *dst, const char *name) {
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_STRIDED_RO | PyBUF_FORMAT) < 0) return -1;
    if (view.ndim != 1 || view.shape[0] != NQ || view.itemsize != 8 || strcmp(view.format, "d") != 0) {
        PyBuffer_Release(&view);
        PyErr_Format(PyExc_ValueError, "%s must be a (6,) float64 array", name);
        return -1;
    }
    const char *p = (const char *)view.buf;
    for (int i = 0; i < NQ; i++) dst[i] = *(const double *)(p + i * view.strides[0]);
    PyBuffer_Release(&view);
    return 0;
}

/* prepare(q, qd_prev, v_t, v_v, omega_x, check) -> int
 * Writes the state; with check, returns -1 (nothing else done) if its squared norm is not finite;
 * then out = affine @ state, the 12 box rows clipped to [clip_lo, clip_hi], and returns 0 if every
 * slack row is >= 0 (the box is final) or 1 (the caller finishes it near the limits). */
static PyObject *StepKernel_prepare(StepKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "prepare(q, qd_prev, v_t, v_v, omega_x, check)");
        return NULL;
    }
    if (!step_kernel_ready(self)) return NULL;
    double *s = self->state;
    if (read6(args[0], s, "q") < 0 || read6(args[1], s + NQ, "qd_prev") < 0) return NULL;
    double v[3];
    for (int i = 0; i < 3; i++) {
        v[i] = PyFloat_AsDouble(args[2 + i]);
        if (v[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    s[12] = v[0];
    s[13] = v[1];
    s[14] = v[2];
    if (PyObject_IsTrue(args[5])) {
        double ss = 0.0;
        for (int j = 0; j < STATE; j++) ss += s[j] * s[j];
        if (!isfinite(ss)) return PyLong_FromLong(-1);
    }
    const double *A = self->affine;
    double *out = self->out;
    for (Py_ssize_t r = 0; r < self->R; r++) {
        const double *a = A + r * STATE;
        double acc = 0.0;
        for (int j = 0; j < STATE; j++) acc += a[j] * s[j];
        out[r] = acc;
    }
    double *b = out + self->rows;
    for (int i = 0; i < NBOUNDS; i++)
        b[i] = np_clip(b[i], self->clip_lo[i], self->clip_hi[i]);
    for (Py_ssize_t r = self->rows + NBOUNDS; r < self->R; r++)
        if (!(out[r] >= 0.0)) return PyLong_FromLong(1);
    return PyLong_FromLong(0);
}

/* fill(J): the stack's block W^(1/2) J (rows 0..5, columns 0..5), J a (6, 6) float64 array of any
 * strides. */
static PyObject *StepKernel_fill(StepKernel *self, PyObject *J) {
    if (!step_kernel_ready(self)) return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(J, &view, PyBUF_STRIDED_RO | PyBUF_FORMAT) < 0) return NULL;
    if (view.ndim != 2 || view.shape[0] != NQ || view.shape[1] != NQ || view.itemsize != 8 ||
        strcmp(view.format, "d") != 0) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_ValueError, "J must be a (6, 6) float64 array");
        return NULL;
    }
    const char *p = (const char *)view.buf;
    Py_ssize_t s0 = view.strides[0], s1 = view.strides[1], rows = self->rows;
    for (int j = 0; j < NQ; j++)
        for (int k = 0; k < NQ; k++)
            self->stack[j * rows + k] = *(const double *)(p + k * s0 + j * s1) * self->sqrt_w[k];
    PyBuffer_Release(&view);
    Py_RETURN_NONE;
}

/* hf(): H = G[:6, :6] and f = G[:6, 6] into their contiguous buffers. */
static PyObject *StepKernel_hf(StepKernel *self, PyObject *unused) {
    if (!step_kernel_ready(self)) return NULL;
    const double *G = self->gram;
    for (int i = 0; i < NQ; i++) {
        for (int j = 0; j < NQ; j++) self->H[i * NQ + j] = G[i * (NQ + 1) + j];
        self->f[i] = G[i * (NQ + 1) + NQ];
    }
    Py_RETURN_NONE;
}

static PyMethodDef StepKernel_methods[] = {
    {"prepare", (PyCFunction)(void (*)(void))StepKernel_prepare, METH_FASTCALL,
     "prepare(q, qd_prev, v_t, v_v, omega_x, check) -> -1 | 0 | 1 (see the module source)"},
    {"fill", (PyCFunction)StepKernel_fill, METH_O, "fill(J): the stack's W^(1/2) J block"},
    {"hf", (PyCFunction)StepKernel_hf, METH_NOARGS, "hf(): H and f from the Gram matrix"},
    {NULL}};

static PyTypeObject StepKernelType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "qpflip.servo._kernel.StepKernel",
    .tp_basicsize = sizeof(StepKernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The servo step's array work on the buffers of one QPServo (servo/qp.py).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)StepKernel_init,
    .tp_dealloc = (destructor)StepKernel_dealloc,
    .tp_methods = StepKernel_methods,
};

/* Writable (6,) float64 vector, C-contiguous. */
static double *vec6_w(PyObject *obj, Py_buffer *view, const char *name) {
    if (get_vector(obj, view, NQ, 1, name) < 0) return NULL;
    return (double *)view->buf;
}

/* clip(x, lb, ub, out) -> out: out = min(max(x, lb), ub), NaN kept (np.clip's semantics, bit for
 * bit). ``out`` is a new array of the caller's: a solver's x may be a view of its own memory
 * (ProxQP's results.x is, and warm-starts the next solve from it), so x is only read. */
static PyObject *kernel_clip(PyObject *mod, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "clip(x, lb, ub, out)");
        return NULL;
    }
    double x[NQ], lb[NQ], ub[NQ];
    if (read6(args[0], x, "x") < 0 || read6(args[1], lb, "lb") < 0 || read6(args[2], ub, "ub") < 0)
        return NULL;
    Py_buffer vo;
    double *out = vec6_w(args[3], &vo, "out");
    if (!out) return NULL;
    for (int i = 0; i < NQ; i++)
        out[i] = np_clip(x[i], lb[i], ub[i]);
    PyBuffer_Release(&vo);
    Py_INCREF(args[3]);
    return args[3];
}

/* activation_holds(q, q_ref, delta2, weights, lb, ub) -> bool: |q - q_ref|^2 <= delta2 and
 * weights . max(-lb, ub) <= 1, the Cartesian rows' activation test (servo/constraints.py). */
static PyObject *kernel_activation_holds(PyObject *mod, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "activation_holds(q, q_ref, delta2, weights, lb, ub)");
        return NULL;
    }
    double q[NQ], q_ref[NQ], w[NQ], lb[NQ], ub[NQ];
    if (read6(args[0], q, "q") < 0 || read6(args[1], q_ref, "q_ref") < 0) return NULL;
    double delta2 = PyFloat_AsDouble(args[2]);
    if (delta2 == -1.0 && PyErr_Occurred()) return NULL;
    double d2 = 0.0;
    for (int i = 0; i < NQ; i++) {
        double d = q[i] - q_ref[i];
        d2 += d * d;
    }
    if (!(d2 <= delta2)) Py_RETURN_FALSE;
    if (read6(args[3], w, "weights") < 0 || read6(args[4], lb, "lb") < 0 || read6(args[5], ub, "ub") < 0)
        return NULL;
    double rate = 0.0;
    for (int i = 0; i < NQ; i++) {
        double a = -lb[i], s = ub[i];
        s = (isnan(a) || a > s) ? a : s; /* np.maximum: NaN kept */
        rate += w[i] * s;
    }
    if (rate <= 1.0) Py_RETURN_TRUE;
    Py_RETURN_FALSE;
}

/* RowKernel(margin, decel, speed, G, h, room, dt, safety): the rows of the Cartesian constraints
 * that may bind (ConstraintStack._update_near in servo/constraints.py), on the stack's buffers:
 * margin, decel, speed, h, room are (m,), G is (m, 6), all float64 and C-contiguous.
 *
 * Exactness: the same scalar operations as the Python loop, in its order (IEEE doubles, no fused
 * multiply-add: -ffp-contract=off), so the same bits: Python's min(a, b) is `b < a ? b : a`, its
 * max(a, b) `b > a ? b : a` (NaN and signed zeros as Python's), math.sqrt is sqrt, and the box's
 * lowest and highest row values are summed from 0.0 in the joints' order as the loop does.
 * tests/test_servo_kernel.py compares both paths on random rows. */
typedef struct {
    PyObject_HEAD
    Py_buffer views[24];
    int nviews;
    double *margin, *decel, *speed, *G, *h, *room;
    /* brake_setup: the deliverable deceleration (ConstraintStack._deliverable_deceleration) */
    double *a_joint, *q_lo, *q_hi, *reach, *lambda_stack, *a_needed, *decel_floor, *decel_max, *a_buf,
        *decel_out;
    double share;
    int brake_ready;
    double *x_offset, *eight_a, *a_dt, *lambda_norm, *lambda_rows, *fractions, *weights;
    double *scratch; /* X, rate, g_sq, g_norm, ls (m each), delta (k), budget (k x m) */
    double dt, safety, headroom, rate_margin;
    int capped;
    Py_ssize_t m, k;
} RowKernel;

static void RowKernel_dealloc(RowKernel *self) {
    for (int i = 0; i < self->nviews; i++) PyBuffer_Release(&self->views[i]);
    PyMem_Free(self->scratch);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static double *keep_row(RowKernel *self, PyObject *obj, Py_ssize_t n, int writable, const char *name) {
    Py_buffer *view = &self->views[self->nviews];
    if (get_vector(obj, view, n, writable, name) < 0) return NULL;
    self->nviews++;
    return (double *)view->buf;
}

static int RowKernel_init(RowKernel *self, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"margin",  "decel",       "speed",       "G",         "h",
                             "room",    "dt",          "safety",      "x_offset",  "eight_a",
                             "a_dt",    "lambda_norm", "lambda_rows", "fractions", "weights",
                             "capped",  "headroom",    "rate_margin", NULL};
    PyObject *margin, *decel, *speed, *G, *h, *room, *x_offset, *eight_a, *a_dt, *lambda_norm,
        *lambda_rows, *fractions, *weights;
    double dt, safety, headroom, rate_margin;
    int capped;
    if (self->nviews) {
        PyErr_SetString(PyExc_RuntimeError, "RowKernel is already initialised");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOOOddOOOOOOOpdd", kwlist, &margin, &decel, &speed,
                                     &G, &h, &room, &dt, &safety, &x_offset, &eight_a, &a_dt,
                                     &lambda_norm, &lambda_rows, &fractions, &weights, &capped,
                                     &headroom, &rate_margin))
        return -1;
    Py_buffer probe;
    if (PyObject_GetBuffer(h, &probe, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    Py_ssize_t m = probe.len / 8;
    PyBuffer_Release(&probe);
    if (PyObject_GetBuffer(fractions, &probe, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    Py_ssize_t k = probe.len / 8;
    PyBuffer_Release(&probe);
    if (m < 1 || k < 1 || !(dt > 0.0)) {
        PyErr_Format(PyExc_ValueError, "bad RowKernel: %zd rows, %zd fractions, dt=%g", m, k, dt);
        return -1;
    }
    self->m = m;
    self->k = k;
    self->dt = dt;
    self->safety = safety;
    self->headroom = headroom;
    self->rate_margin = rate_margin;
    self->capped = capped;
    if (!(self->margin = keep_row(self, margin, m, 0, "margin")) ||
        !(self->decel = keep_row(self, decel, m, 0, "decel")) ||
        !(self->speed = keep_row(self, speed, m, 0, "speed")) ||
        !(self->G = keep_row(self, G, m * NQ, 1, "G")) || !(self->h = keep_row(self, h, m, 1, "h")) ||
        !(self->room = keep_row(self, room, m, 1, "room")) ||
        !(self->x_offset = keep_row(self, x_offset, m, 0, "x_offset")) ||
        !(self->eight_a = keep_row(self, eight_a, m, 0, "eight_a")) ||
        !(self->a_dt = keep_row(self, a_dt, m, 0, "a_dt")) ||
        !(self->lambda_norm = keep_row(self, lambda_norm, m, 0, "lambda_norm")) ||
        !(self->lambda_rows = keep_row(self, lambda_rows, m * NQ, 0, "lambda_rows")) ||
        !(self->fractions = keep_row(self, fractions, k, 0, "fractions")) ||
        !(self->weights = keep_row(self, weights, NQ, 1, "weights")))
        return -1;
    self->scratch = PyMem_Malloc(sizeof(double) * (size_t)(5 * m + k + k * m));
    if (!self->scratch) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

static inline double py_min(double a, double b) { return b < a ? b : a; }
static inline double py_max(double a, double b) { return b > a ? b : a; }
/* numpy's maximum / minimum ufuncs on two float64 (NaN from either side propagates). */
static inline double np_maximum(double a, double b) { return (a >= b || isnan(a)) ? a : b; }
static inline double np_minimum(double a, double b) { return (a <= b || isnan(a)) ? a : b; }

/* screen(c, g, lb, ub) -> (near, delta2)
 * ConstraintStack._evaluate after the exact values (servo/constraints.py): room = max(X, 0) for
 * X = c - x_offset; the rows that may bind at this state (slack < 0, or NaN). If there are any,
 * returns them and delta2 = -1; else the activation test of the largest fraction that leaves
 * every row HEADROOM x its rate (else any budget above it): weights written, delta2 returned,
 * or delta2 = -1 if none. The row sums are the Python path's (_row_dot: the joints in order,
 * from the first product), every other value one IEEE operation per element as numpy's. */
static PyObject *RowKernel_screen(RowKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "screen(c, g, lb, ub)");
        return NULL;
    }
    if (!self->scratch) {
        PyErr_SetString(PyExc_RuntimeError, "RowKernel is not initialised");
        return NULL;
    }
    double lb[NQ], ub[NQ], sv[NQ];
    if (read6(args[2], lb, "lb") < 0 || read6(args[3], ub, "ub") < 0) return NULL;
    const Py_ssize_t m = self->m, k = self->k;
    Py_buffer vc, vg;
    if (get_vector(args[0], &vc, m, 0, "c") < 0) return NULL;
    if (get_vector(args[1], &vg, m * NQ, 0, "g") < 0) {
        PyBuffer_Release(&vc);
        return NULL;
    }
    const double *c = (const double *)vc.buf, *g = (const double *)vg.buf;
    double *X = self->scratch, *rate = X + m, *g_sq = rate + m, *g_norm = g_sq + m, *ls = g_norm + m;
    double *delta = ls + m, *budget = delta + k;
    const double rm = self->rate_margin, two_rm = 2.0 * rm;
    for (int i = 0; i < NQ; i++) sv[i] = np_maximum(-lb[i], ub[i]);
    PyObject *near = PyList_New(0), *result = NULL;
    if (!near) goto done;
    for (Py_ssize_t j = 0; j < m; j++) {
        const double *gj = g + j * NQ;
        X[j] = c[j] - self->x_offset[j];
        self->room[j] = np_maximum(X[j], 0.0);
        double r = fabs(gj[0]) * sv[0];
        for (int i = 1; i < NQ; i++) r += fabs(gj[i]) * sv[i];
        rate[j] = r;
        const double w = two_rm * r + self->a_dt[j];
        double slack = self->eight_a[j] * X[j] - w * w;
        if (self->capped) slack = np_minimum(slack, self->speed[j] - rm * r);
        if (!(slack >= 0.0)) {
            PyObject *index = PyLong_FromSsize_t(j);
            if (!index || PyList_Append(near, index) < 0) {
                Py_XDECREF(index);
                goto done;
            }
            Py_DECREF(index);
        }
    }
    double delta2 = -1.0;
    if (PyList_GET_SIZE(near) == 0) {
        for (Py_ssize_t j = 0; j < m; j++) {
            const double *gj = g + j * NQ, *lj = self->lambda_rows + j * NQ;
            double q2 = gj[0] * gj[0], l = lj[0] * sv[0];
            for (int i = 1; i < NQ; i++) {
                q2 += gj[i] * gj[i];
                l += lj[i] * sv[i];
            }
            g_sq[j] = q2;
            g_norm[j] = sqrt(q2);
            ls[j] = l;
        }
        const double half_over_rm = 0.5 / rm;
        for (Py_ssize_t f = 0; f < k; f++) { /* delta per fraction: the smallest over the rows */
            double d = 0.0;
            for (Py_ssize_t j = 0; j < m; j++) {
                const double lam = self->lambda_norm[j], drop = (2.0 * X[j]) * self->fractions[f];
                const double t = 0.999 * drop / (g_norm[j] + sqrt(g_sq[j] + lam * drop));
                d = j == 0 ? t : (isnan(d) ? d : (isnan(t) || t < d ? t : d)); /* np.min */
            }
            delta[f] = d;
            for (Py_ssize_t j = 0; j < m; j++) {
                const double x_low = X[j] - (g_norm[j] + (0.5 * self->lambda_norm[j]) * d) * d;
                double b = sqrt(self->eight_a[j] * x_low);
                b -= self->a_dt[j];
                b *= half_over_rm;
                if (self->capped) b = np_minimum(b, self->speed[j] / rm);
                budget[f * m + j] = b;
            }
        }
        Py_ssize_t chosen = -1;
        for (int pass = 0; pass < 2 && chosen < 0; pass++) {
            for (Py_ssize_t f = 0; f < k && chosen < 0; f++) {
                int ok = 1;
                for (Py_ssize_t j = 0; j < m && ok; j++) {
                    const double need = delta[f] * ls[j] + rate[j], b = budget[f * m + j];
                    ok = pass == 0 ? b >= self->headroom * need : b > need;
                }
                if (ok) chosen = f;
            }
        }
        if (chosen >= 0) {
            const double d = delta[chosen];
            for (int i = 0; i < NQ; i++) { /* np.max over the rows */
                double wmax = 0.0;
                for (Py_ssize_t j = 0; j < m; j++) {
                    const double v = (fabs(g[j * NQ + i]) + d * self->lambda_rows[j * NQ + i]) /
                                     budget[chosen * m + j];
                    wmax = j == 0 ? v : (isnan(wmax) ? wmax : (isnan(v) || v > wmax ? v : wmax));
                }
                self->weights[i] = wmax;
            }
            delta2 = d * d;
        }
    }
    result = Py_BuildValue("(Od)", near, delta2);
done:
    Py_XDECREF(near);
    PyBuffer_Release(&vc);
    PyBuffer_Release(&vg);
    return result;
}

/* near(c, g, e2, lb, ub, rows) -> (activated, conflicts)
 * c, e2: (m,) and g: (m, 6), C-contiguous float64, the exact values of this state; lb, ub: the
 * joint box; rows: the indices that may bind. Writes room[j] for each, and G[j], h[j] for the
 * rows that can bind somewhere in the box; returns those indices and, for the conflicting ones,
 * (j, shortfall, depth). */
static PyObject *RowKernel_near(RowKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "near(c, g, e2, lb, ub, rows)");
        return NULL;
    }
    if (!self->scratch) {
        PyErr_SetString(PyExc_RuntimeError, "RowKernel is not initialised");
        return NULL;
    }
    double lb[NQ], ub[NQ];
    if (read6(args[3], lb, "lb") < 0 || read6(args[4], ub, "ub") < 0) return NULL;
    if (!PyList_Check(args[5])) {
        PyErr_SetString(PyExc_TypeError, "rows must be a list of row indices");
        return NULL;
    }
    const Py_ssize_t m = self->m;
    Py_buffer vc, vg, ve;
    if (get_vector(args[0], &vc, m, 0, "c") < 0) return NULL;
    if (get_vector(args[1], &vg, m * NQ, 0, "g") < 0) {
        PyBuffer_Release(&vc);
        return NULL;
    }
    if (get_vector(args[2], &ve, m, 0, "e2") < 0) {
        PyBuffer_Release(&vc);
        PyBuffer_Release(&vg);
        return NULL;
    }
    const double *c = (const double *)vc.buf, *g = (const double *)vg.buf, *e2s = (const double *)ve.buf;
    const double dt = self->dt, safety = self->safety;
    PyObject *activated = PyList_New(0), *conflicts = PyList_New(0), *result = NULL;
    if (!activated || !conflicts) goto done;
    for (Py_ssize_t k = 0; k < PyList_GET_SIZE(args[5]); k++) {
        Py_ssize_t j = PyLong_AsSsize_t(PyList_GET_ITEM(args[5], k));
        if (j == -1 && PyErr_Occurred()) goto done;
        if (j < 0 || j >= m) {
            PyErr_Format(PyExc_IndexError, "row %zd out of range for %zd rows", j, m);
            goto done;
        }
        const double e2 = e2s[j];
        const double x = c[j] - self->margin[j] - e2;
        self->room[j] = py_max(x, 0.0);
        double h;
        if (x >= 0.0) { /* _braking(x, a, dt) for x >= 0, then the speed cap */
            const double a = self->decel[j], a_dt = a * dt;
            const double b = py_max(0.5 * (sqrt(8.0 * a * x) - a_dt), py_min(x / dt, a_dt));
            h = py_min(b, self->speed[j]);
        } else {
            h = -(e2 / dt + py_min(-x / dt, self->decel[j] * dt));
        }
        h = h > 0.0 ? h * safety : h * (2.0 - safety);
        double row[NQ], lo = 0.0, hi = 0.0;
        for (int i = 0; i < NQ; i++) {
            row[i] = -g[j * NQ + i];
            double p = row[i] * lb[i], q = row[i] * ub[i];
            if (p > q) {
                double t = p;
                p = q;
                q = t;
            }
            lo += p;
            hi += q;
        }
        if (hi <= h) continue;
        if (lo > h) {
            const double shortfall = lo - h;
            PyObject *item = Py_BuildValue("(ndd)", j, shortfall, (lo - h) * dt);
            if (!item || PyList_Append(conflicts, item) < 0) {
                Py_XDECREF(item);
                goto done;
            }
            Py_DECREF(item);
            h = lo + 1e-12 * (1.0 + fabs(lo));
        }
        memcpy(self->G + j * NQ, row, sizeof row);
        self->h[j] = h;
        PyObject *index = PyLong_FromSsize_t(j);
        if (!index || PyList_Append(activated, index) < 0) {
            Py_XDECREF(index);
            goto done;
        }
        Py_DECREF(index);
    }
    result = PyTuple_Pack(2, activated, conflicts);
done:
    Py_XDECREF(activated);
    Py_XDECREF(conflicts);
    PyBuffer_Release(&vc);
    PyBuffer_Release(&vg);
    PyBuffer_Release(&ve);
    return result;
}

/* brake_setup(a_joint, q_lo, q_hi, reach, lambda_stack, a_needed, decel_floor, decel_max, a_buf,
 *             decel_out, share): the buffers of ConstraintStack._deliverable_deceleration (kept). */
static PyObject *RowKernel_brake_setup(RowKernel *self, PyObject *args) {
    PyObject *aj, *ql, *qh, *rc, *ls, *an, *df, *dm, *ab, *dout;
    double share;
    if (!self->scratch) {
        PyErr_SetString(PyExc_RuntimeError, "RowKernel is not initialised");
        return NULL;
    }
    if (self->brake_ready) {
        PyErr_SetString(PyExc_RuntimeError, "brake_setup was already called");
        return NULL;
    }
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOd", &aj, &ql, &qh, &rc, &ls, &an, &df, &dm, &ab, &dout, &share))
        return NULL;
    const Py_ssize_t m = self->m;
    if (!(self->a_joint = keep_row(self, aj, NQ, 0, "a_joint")) ||
        !(self->q_lo = keep_row(self, ql, NQ, 0, "q_lo")) || !(self->q_hi = keep_row(self, qh, NQ, 0, "q_hi")) ||
        !(self->reach = keep_row(self, rc, NQ, 0, "reach")) ||
        !(self->lambda_stack = keep_row(self, ls, m * NQ * NQ, 0, "lambda_stack")) ||
        !(self->a_needed = keep_row(self, an, m, 0, "a_needed")) ||
        !(self->decel_floor = keep_row(self, df, m, 0, "decel_floor")) ||
        !(self->decel_max = keep_row(self, dm, m, 0, "decel_max")) ||
        !(self->a_buf = keep_row(self, ab, m, 1, "a_buf")) ||
        !(self->decel_out = keep_row(self, dout, m, 1, "decel_out")))
        return NULL;
    self->share = share;
    self->brake_ready = 1;
    Py_RETURN_NONE;
}

/* a_eff = min(a_c, max(floor, share * A)) per row, numpy's minimum / maximum. */
static void brake_write(RowKernel *self) {
    for (Py_ssize_t j = 0; j < self->m; j++)
        self->decel_out[j] =
            np_minimum(self->decel_max[j], np_maximum(self->decel_floor[j], self->share * self->a_buf[j]));
}

/* brake(g, q, qd, rows) -> bool
 * ConstraintStack._deliverable_deceleration without the drift: A = sum_i |g_i| a_i (the joints
 * in order, from the first product, as _row_dot), less the held joints' share (summed from 0.0 in
 * the joints' order, as the Python loop); True if the drift is needed (its bound |qd|' Lambda |qd|
 * could take a row of `rows` below a_needed: A is in a_buf, call brake_drift), else a_eff is
 * written and False. */
static PyObject *RowKernel_brake(RowKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "brake(g, q, qd, rows)");
        return NULL;
    }
    if (!self->brake_ready) {
        PyErr_SetString(PyExc_RuntimeError, "RowKernel.brake before brake_setup");
        return NULL;
    }
    double q[NQ], qd[NQ];
    if (read6(args[1], q, "q") < 0 || read6(args[2], qd, "qd") < 0) return NULL;
    if (!PyList_Check(args[3])) {
        PyErr_SetString(PyExc_TypeError, "rows must be a list of row indices");
        return NULL;
    }
    const Py_ssize_t m = self->m;
    Py_buffer vg;
    if (get_vector(args[0], &vg, m * NQ, 0, "g") < 0) return NULL;
    const double *g = (const double *)vg.buf;
    int held[NQ], nheld = 0;
    for (int i = 0; i < NQ; i++) {
        const double v = qd[i], x = q[i];
        if ((v > 0.0 && self->q_hi[i] - x < self->reach[i]) || (v < 0.0 && x - self->q_lo[i] < self->reach[i]))
            held[nheld++] = i;
    }
    for (Py_ssize_t j = 0; j < m; j++) {
        const double *gj = g + j * NQ;
        double acc = fabs(gj[0]) * self->a_joint[0];
        for (int i = 1; i < NQ; i++) acc += fabs(gj[i]) * self->a_joint[i];
        if (nheld) {
            double s1 = 0.0, s2 = 0.0;
            for (int k = 0; k < nheld; k++) {
                const int i = held[k];
                const double r = fabs(gj[i]) * self->a_joint[i];
                s1 += r;
                s2 += gj[i] * qd[i] > 0.0 ? r : 0.0;
            }
            acc -= s1 + s2;
        }
        self->a_buf[j] = acc;
    }
    PyBuffer_Release(&vg);
    double speed[NQ];
    for (int i = 0; i < NQ; i++) speed[i] = fabs(qd[i]);
    int need = 0;
    for (Py_ssize_t k = 0; k < PyList_GET_SIZE(args[3]) && !need; k++) {
        Py_ssize_t j = PyLong_AsSsize_t(PyList_GET_ITEM(args[3], k));
        if (j == -1 && PyErr_Occurred()) return NULL;
        if (j < 0 || j >= m) {
            PyErr_Format(PyExc_IndexError, "row %zd out of range for %zd rows", j, m);
            return NULL;
        }
        const double *lam = self->lambda_stack + j * NQ * NQ;
        double bound = 0.0;
        for (int i = 0; i < NQ; i++) {
            double row = 0.0;
            for (int l = 0; l < NQ; l++) row += lam[i * NQ + l] * speed[l];
            bound += row * speed[i];
        }
        if (self->a_buf[j] - bound < self->a_needed[j]) need = 1;
    }
    if (!need) brake_write(self);
    return PyBool_FromLong(need);
}

/* brake_drift(drift): A -= max(-drift, 0) (numpy's maximum), then a_eff written. */
static PyObject *RowKernel_brake_drift(RowKernel *self, PyObject *drift_obj) {
    if (!self->brake_ready) {
        PyErr_SetString(PyExc_RuntimeError, "RowKernel.brake_drift before brake_setup");
        return NULL;
    }
    Py_buffer vd;
    if (get_vector(drift_obj, &vd, self->m, 0, "drift") < 0) return NULL;
    const double *drift = (const double *)vd.buf;
    for (Py_ssize_t j = 0; j < self->m; j++) self->a_buf[j] -= np_maximum(-drift[j], 0.0);
    PyBuffer_Release(&vd);
    brake_write(self);
    Py_RETURN_NONE;
}

static PyMethodDef RowKernel_methods[] = {
    {"brake_setup", (PyCFunction)RowKernel_brake_setup, METH_VARARGS,
     "brake_setup(a_joint, q_lo, q_hi, reach, lambda_stack, a_needed, decel_floor, decel_max, a_buf, decel_out, share)"},
    {"brake", (PyCFunction)(void (*)(void))RowKernel_brake, METH_FASTCALL, "brake(g, q, qd, rows) -> bool"},
    {"brake_drift", (PyCFunction)RowKernel_brake_drift, METH_O, "brake_drift(drift)"},
    {"screen", (PyCFunction)(void (*)(void))RowKernel_screen, METH_FASTCALL,
     "screen(c, g, lb, ub) -> (near, delta2)"},
    {"near", (PyCFunction)(void (*)(void))RowKernel_near, METH_FASTCALL,
     "near(c, g, e2, lb, ub, rows) -> (activated, conflicts)"},
    {NULL}};

static PyTypeObject RowKernelType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "qpflip.servo._kernel.RowKernel",
    .tp_basicsize = sizeof(RowKernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The Cartesian rows that may bind, on a ConstraintStack's buffers.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)RowKernel_init,
    .tp_dealloc = (destructor)RowKernel_dealloc,
    .tp_methods = RowKernel_methods,
};

/* StopKernel(a_dt, dt, lipschitz, Lambda, D): the stopping check's arithmetic
 * (servo/stopping.py, StoppingCheck: _vertices, far, _box, _scan), on the check's buffers:
 * a_dt (6,), lipschitz (m, 6), Lambda (m, 6, 6), D (nmax, 6) writable; float64, C-contiguous.
 * The same scalar operations as the Python path in its order (sums from the first product, in
 * the joints' order; no fused multiply-add), so the same decisions (tests/test_servo_kernel.py). */
typedef struct {
    PyObject_HEAD
    Py_buffer views[4];
    int nviews;
    double a_dt[NQ];
    double dt;
    double *lipschitz, *Lambda, *D;
    Py_ssize_t m, nmax;
} StopKernel;

static void StopKernel_dealloc(StopKernel *self) {
    for (int i = 0; i < self->nviews; i++) PyBuffer_Release(&self->views[i]);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static double *keep_stop(StopKernel *self, PyObject *obj, Py_ssize_t n, int writable, const char *name) {
    Py_buffer *view = &self->views[self->nviews];
    if (get_vector(obj, view, n, writable, name) < 0) return NULL;
    self->nviews++;
    return (double *)view->buf;
}

static int StopKernel_init(StopKernel *self, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"a_dt", "dt", "lipschitz", "Lambda", "D", NULL};
    PyObject *a_dt, *lipschitz, *Lambda, *D;
    double dt;
    if (self->nviews) {
        PyErr_SetString(PyExc_RuntimeError, "StopKernel is already initialised");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OdOOO", kwlist, &a_dt, &dt, &lipschitz, &Lambda, &D))
        return -1;
    if (read6(a_dt, self->a_dt, "a_dt") < 0) return -1;
    Py_buffer probe;
    if (PyObject_GetBuffer(lipschitz, &probe, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    Py_ssize_t m = probe.len / (8 * NQ);
    PyBuffer_Release(&probe);
    if (PyObject_GetBuffer(D, &probe, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    Py_ssize_t nmax = probe.len / (8 * NQ);
    PyBuffer_Release(&probe);
    if (m < 1 || nmax < 1 || !(dt > 0.0)) {
        PyErr_Format(PyExc_ValueError, "bad StopKernel: %zd rows, %zd vertices, dt=%g", m, nmax, dt);
        return -1;
    }
    self->m = m;
    self->nmax = nmax;
    self->dt = dt;
    if (!(self->lipschitz = keep_stop(self, lipschitz, m * NQ, 0, "lipschitz")) ||
        !(self->Lambda = keep_stop(self, Lambda, m * NQ * NQ, 0, "Lambda")) ||
        !(self->D = keep_stop(self, D, nmax * NQ, 1, "D")))
        return -1;
    return 0;
}

static int stop_kernel_ready(StopKernel *self) {
    if (self->nviews == 3) return 0;
    PyErr_SetString(PyExc_RuntimeError, "StopKernel is not initialised");
    return -1;
}

static inline double np_sign(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : x); }

/* sum_i (sum_k L[i][k] x[k]) y[i], summed from the first product (StoppingCheck._bilinear). */
static inline double stop_bilinear(const double *L, const double *x, const double *y) {
    double total = 0.0;
    for (int i = 0; i < NQ; i++) {
        double inner = L[i * NQ] * x[0];
        for (int k = 1; k < NQ; k++) inner += L[i * NQ + k] * x[k];
        inner *= y[i];
        total = i ? total + inner : inner;
    }
    return total;
}

/* vertices(v) -> n (StoppingCheck._vertices): n = ceil(max |v_i| / a_dt_i), D[:n] = dt *
 * cumsum_r max(|v| - r a_dt, 0); -1 (nothing written) if v is not finite or n > nmax. */
static PyObject *StopKernel_vertices(StopKernel *self, PyObject *v_obj) {
    if (stop_kernel_ready(self) < 0) return NULL;
    double v[NQ], speed[NQ];
    if (read6(v_obj, v, "v") < 0) return NULL;
    double most = 0.0;
    for (int i = 0; i < NQ; i++) {
        speed[i] = fabs(v[i]);
        if (!isfinite(speed[i])) return PyLong_FromLong(-1);
        double r = speed[i] / self->a_dt[i];
        most = i ? np_maximum(most, r) : r;
    }
    double n_real = ceil(most);
    if (!(n_real <= (double)self->nmax)) return PyLong_FromLong(-1);
    Py_ssize_t n = (Py_ssize_t)n_real;
    for (int i = 0; i < NQ; i++) {
        double acc = 0.0, a_dt = self->a_dt[i];
        for (Py_ssize_t r = 0; r < n; r++) {
            double step = np_maximum(speed[i] - (double)r * a_dt, 0.0);
            acc = r ? acc + step : step;
            self->D[r * NQ + i] = acc * self->dt;
        }
    }
    return PyLong_FromSsize_t(n);
}

/* far(q, q_ref, v, c_ref) -> bool (StoppingCheck.far). */
static PyObject *StopKernel_far(StopKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    if (stop_kernel_ready(self) < 0) return NULL;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "far(q, q_ref, v, c_ref)");
        return NULL;
    }
    double q[NQ], q_ref[NQ], v[NQ], reach[NQ];
    if (read6(args[0], q, "q") < 0 || read6(args[1], q_ref, "q_ref") < 0 || read6(args[2], v, "v") < 0)
        return NULL;
    Py_buffer view;
    if (get_vector(args[3], &view, self->m, 0, "c_ref") < 0) return NULL;
    const double *c_ref = (const double *)view.buf;
    for (int i = 0; i < NQ; i++) {
        double speed = fabs(v[i]), a_dt = self->a_dt[i];
        double k = ceil(speed / a_dt);
        reach[i] = fabs(q[i] - q_ref[i]) + self->dt * (k * speed - a_dt * k * (k - 1.0) * 0.5);
    }
    int ok = 1;
    for (Py_ssize_t j = 0; j < self->m && ok; j++) {
        const double *L = self->lipschitz + j * NQ;
        double acc = L[0] * reach[0];
        for (int i = 1; i < NQ; i++) acc += L[i] * reach[i];
        double low = c_ref[j] - acc;
        if (!(low >= 0.0)) ok = 0;
    }
    PyBuffer_Release(&view);
    if (ok) Py_RETURN_TRUE;
    Py_RETURN_FALSE;
}

/* Read c (m,), g (m, 6) and v (6,) for box and scan. */
static int stop_inputs(StopKernel *self, PyObject *c_obj, PyObject *g_obj, PyObject *v_obj, Py_buffer *views,
                       double *sign) {
    double v[NQ];
    if (read6(v_obj, v, "v") < 0) return -1;
    if (get_vector(c_obj, &views[0], self->m, 0, "c") < 0) return -1;
    if (get_vector(g_obj, &views[1], self->m * NQ, 0, "g") < 0) {
        PyBuffer_Release(&views[0]);
        return -1;
    }
    for (int i = 0; i < NQ; i++) sign[i] = np_sign(v[i]);
    return 0;
}

/* box(c, g, v, E) -> bool (StoppingCheck._box): the rows with c >= 0 keep c >= 0 over the box;
 * for the others every moving joint takes them out (g_i sign(v_i) - (Lambda E)_i >= 0). */
static PyObject *StopKernel_box(StopKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    if (stop_kernel_ready(self) < 0) return NULL;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "box(c, g, v, E)");
        return NULL;
    }
    Py_buffer views[2];
    double sign[NQ], E[NQ];
    if (read6(args[3], E, "E") < 0 || stop_inputs(self, args[0], args[1], args[2], views, sign) < 0) return NULL;
    const double *c = views[0].buf, *g = views[1].buf;
    int ok = 1;
    for (Py_ssize_t j = 0; j < self->m && ok; j++) {
        const double *gj = g + j * NQ, *L = self->Lambda + j * NQ * NQ;
        if (c[j] >= 0.0) {
            double lin = np_minimum(gj[0] * sign[0], 0.0) * E[0];
            for (int i = 1; i < NQ; i++) lin += np_minimum(gj[i] * sign[i], 0.0) * E[i];
            if (!(c[j] + lin - 0.5 * stop_bilinear(L, E, E) >= 0.0)) ok = 0;
            continue;
        }
        for (int i = 0; i < NQ && ok; i++) {
            double LE = L[i * NQ] * E[0];
            for (int k = 1; k < NQ; k++) LE += L[i * NQ + k] * E[k];
            if (!(gj[i] * sign[i] - LE >= 0.0) && E[i] != 0.0) ok = 0;
        }
    }
    for (int k = 0; k < 2; k++) PyBuffer_Release(&views[k]);
    if (ok) Py_RETURN_TRUE;
    Py_RETURN_FALSE;
}

/* scan(c, g, v, phase, start, n, base) -> int (StoppingCheck._scan): the first vertex start + r
 * (its r) where a row fails, -1 if none does. phase (m,) writable: 1 on the allowed side (c's
 * lower bound must stay >= 0), 0 past the plane (the lower bound of c's increase over the
 * segment must be >= 0; it becomes 1 where c's lower bound is >= 0); updated to the phases after
 * the last vertex that passed. */
static PyObject *StopKernel_scan(StopKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    if (stop_kernel_ready(self) < 0) return NULL;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "scan(c, g, v, phase, start, n, base)");
        return NULL;
    }
    Py_ssize_t start = PyLong_AsSsize_t(args[4]), n = PyLong_AsSsize_t(args[5]);
    if ((start == -1 || n == -1) && PyErr_Occurred()) return NULL;
    if (start < 0 || n > self->nmax || start > n) {
        PyErr_Format(PyExc_ValueError, "scan: start=%zd, n=%zd (the buffer holds %zd)", start, n, self->nmax);
        return NULL;
    }
    double base[NQ], sign[NQ];
    Py_buffer views[3];
    if (read6(args[6], base, "base") < 0 || stop_inputs(self, args[0], args[1], args[2], views, sign) < 0)
        return NULL;
    if (get_vector(args[3], &views[2], self->m, 1, "phase") < 0) {
        PyBuffer_Release(&views[0]);
        PyBuffer_Release(&views[1]);
        return NULL;
    }
    const double *c = views[0].buf, *g = views[1].buf;
    double *phase = views[2].buf;
    double *after = PyMem_Malloc(sizeof(double) * (size_t)self->m);
    if (!after) {
        for (int k = 0; k < 3; k++) PyBuffer_Release(&views[k]);
        return PyErr_NoMemory();
    }
    Py_ssize_t found = -1;
    double prev[NQ] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (Py_ssize_t r = 0; start + r < n && found < 0; r++) {
        double rel[NQ], step[NQ];
        const double *Dr = self->D + (start + r) * NQ;
        for (int i = 0; i < NQ; i++) {
            rel[i] = Dr[i] - base[i];
            step[i] = rel[i] - prev[i];
        }
        for (Py_ssize_t j = 0; j < self->m; j++) {
            const double *gj = g + j * NQ, *L = self->Lambda + j * NQ * NQ;
            double lin = (gj[0] * sign[0]) * rel[0];
            for (int i = 1; i < NQ; i++) lin += (gj[i] * sign[i]) * rel[i];
            double low = c[j] + lin;
            low -= 0.5 * stop_bilinear(L, rel, rel);
            if (phase[j] == 1.0) {
                after[j] = 1.0;
                if (!(low >= 0.0)) {
                    found = r;
                    break;
                }
                continue;
            }
            double inc = (gj[0] * sign[0]) * step[0];
            for (int i = 1; i < NQ; i++) inc += (gj[i] * sign[i]) * step[i];
            inc -= stop_bilinear(L, prev, step);
            inc -= stop_bilinear(L, step, step);
            if (!(inc >= 0.0)) {
                found = r;
                break;
            }
            after[j] = low >= 0.0 ? 1.0 : 0.0;
        }
        if (found < 0) {
            memcpy(phase, after, sizeof(double) * (size_t)self->m);
            memcpy(prev, rel, sizeof(prev));
        }
    }
    PyMem_Free(after);
    for (int k = 0; k < 3; k++) PyBuffer_Release(&views[k]);
    return PyLong_FromSsize_t(found);
}

static PyMethodDef StopKernel_methods[] = {
    {"vertices", (PyCFunction)StopKernel_vertices, METH_O, "vertices(v) -> n"},
    {"far", (PyCFunction)(void (*)(void))StopKernel_far, METH_FASTCALL, "far(q, q_ref, v, c_ref) -> bool"},
    {"box", (PyCFunction)(void (*)(void))StopKernel_box, METH_FASTCALL, "box(c, g, v, E) -> bool"},
    {"scan", (PyCFunction)(void (*)(void))StopKernel_scan, METH_FASTCALL,
     "scan(c, g, v, phase, start, n, base) -> int"},
    {NULL}};

static PyTypeObject StopKernelType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "qpflip.servo._kernel.StopKernel",
    .tp_basicsize = sizeof(StopKernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The stopping check's arithmetic, on a StoppingCheck's buffers.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)StopKernel_init,
    .tp_dealloc = (destructor)StopKernel_dealloc,
    .tp_methods = StopKernel_methods,
};

static PyMethodDef module_methods[] = {
    {"clip", (PyCFunction)(void (*)(void))kernel_clip, METH_FASTCALL,
     "clip(x, lb, ub, out) -> out (np.clip's semantics; x is only read)"},
    {"activation_holds", (PyCFunction)(void (*)(void))kernel_activation_holds, METH_FASTCALL,
     "activation_holds(q, q_ref, delta2, weights, lb, ub) -> bool"},
    {NULL}};

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "qpflip.servo._kernel",
    "The servo step's array work, compiled (servo/_kernel.c; docs/benchmarks.md).", -1,
    module_methods};

PyMODINIT_FUNC PyInit__kernel(void) {
    if (PyType_Ready(&StepKernelType) < 0 || PyType_Ready(&RowKernelType) < 0 ||
        PyType_Ready(&StopKernelType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&kernel_module);
    if (!m) return NULL;
    Py_INCREF(&StepKernelType);
    if (PyModule_AddObject(m, "StepKernel", (PyObject *)&StepKernelType) < 0) {
        Py_DECREF(&StepKernelType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&RowKernelType);
    if (PyModule_AddObject(m, "RowKernel", (PyObject *)&RowKernelType) < 0) {
        Py_DECREF(&RowKernelType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&StopKernelType);
    if (PyModule_AddObject(m, "StopKernel", (PyObject *)&StopKernelType) < 0) {
        Py_DECREF(&StopKernelType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
