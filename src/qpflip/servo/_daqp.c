/* qpflip.servo._daqp: daqp's solver called from C, on a workspace qpflip keeps (issue 15).
 *
 * The servo's box QP has 6 variables: daqp's own work on it (the LDP update and the dual
 * active-set iterations, warm-started) takes ~1 us, but a call through its Python binding
 * (daqp.Model.update, then .solve) takes ~5-6 us: four typed-memoryview acquisitions per update,
 * and per solve two array copies, a dict and a tuple. This module makes the same two C calls
 * that daqp.Model makes, with the same arguments, in one Python call whose arrays are re-read
 * only when they are other objects than the previous call's (docs/servo.md, "daqp without its
 * binding").
 *
 * What it relies on (and where it is checked):
 *   - the C functions of daqp's own extension module (setup_daqp_main, daqp_update_ldp,
 *     daqp_solve, free_daqp_workspace, free_daqp_ldp), which that module exports; they are
 *     looked up with dlsym in the module Python has already loaded (RTLD_NOLOAD), so the code
 *     that runs is daqp's, bit for bit;
 *   - the layout of daqp 0.11.0's DAQPProblem and DAQPResult records (declared below, field for
 *     field as in its include/types.h and include/api.h), and the offset of the workspace's
 *     `sense` field; the workspace itself is a block daqp fills, allocated larger than its
 *     328 bytes in that release. servo/solvers.py uses this module only with daqp 0.11.0
 *     (pyproject.toml pins it), and tests/test_daqp_direct.py compares every solution, exit
 *     flag and iteration count with daqp.Model's on long random sequences of QPs.
 *   - daqp.Model's sequence, made call for call as its daqp.pyx (0.11.0) makes it: setup with
 *     the given sense, the first solve without an update, then per cycle an update with the mask
 *     of the arrays given and, once a solve has run, the workspace's own constraint states as
 *     sense. One difference, on purpose: an update that fails (infeasible bounds) is the result
 *     here, where daqp.Model ignores it and its solve returns the previous solution as optimal
 *     (servo/solvers.py does the same on the binding path, so both paths still agree).
 *
 * No numpy C API: arrays come in through the buffer protocol (float64, C-contiguous, the sizes
 * of the setup). The GIL is kept during the ~1 us of solver work.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

/* daqp 0.11.0's records (include/types.h, include/api.h). */
typedef struct {
    int n;
    int m;
    int ms;
    double *H;
    double *f;
    double *A;
    double *bupper;
    double *blower;
    int *sense;
    int *break_points;
    int nh;
    int problem_type;
} DaqpProblem;

typedef struct {
    double *x;
    double *lam;
    double fval;
    double soft_slack;
    int exitflag;
    int iter;
    int nodes;
    double solve_time;
    double setup_time;
} DaqpResult;

/* The leading fields of DAQPWorkspace, up to `sense` (the only field read here). */
typedef struct {
    DaqpProblem *qp;
    int n;
    int m;
    int ms;
    double *M;
    double *dupper;
    double *dlower;
    double *Rinv;
    double *v;
    int *sense;
} DaqpWorkspaceHead;

#define WORKSPACE_BYTES 2048 /* sizeof(DAQPWorkspace) is 328 in daqp 0.11.0 */
#define UPDATE_RINV 1
#define UPDATE_M 2
#define UPDATE_V 4
#define UPDATE_D 8
#define UPDATE_SENSE 16

static PyObject *SetupError; /* _daqp.SetupError(ValueError), made once by the module's init */

typedef int (*setup_fn)(DaqpProblem *, void *, double *, int);
typedef int (*update_fn)(int, void *, DaqpProblem *);
typedef void (*solve_fn)(DaqpResult *, void *);
typedef void (*free_fn)(void *);

enum { V_H, V_F, V_A, V_BU, V_BL, V_X, V_LAM, NVIEWS };
static const char *VIEW_NAMES[NVIEWS] = {"H", "f", "A", "bupper", "blower", "x", "lam"};

typedef struct {
    PyObject_HEAD
    void *library;     /* dlopen handle of daqp's extension module */
    setup_fn setup;
    update_fn update;
    solve_fn solve;
    free_fn free_workspace;
    free_fn free_ldp;
    void *work;        /* daqp's workspace (WORKSPACE_BYTES, zeroed) once set up, else NULL */
    DaqpProblem qp;    /* daqp keeps a pointer to it: it lives as long as the workspace */
    Py_buffer views[NVIEWS];
    int held[NVIEWS];
    int *sense;        /* (m,) the sense given to the setup: zeros (all inequalities) */
    Py_ssize_t n, m, mA;
    int fresh;         /* set up, not solved yet: the first solve runs without an update */
    int has_solved;
} Workspace;

static Py_ssize_t view_size(int which, const Workspace *self) {
    switch (which) {
    case V_H: return self->n * self->n;
    case V_A: return self->mA * self->n;
    case V_F: case V_X: return self->n;
    default: return self->m;
    }
}

/* Keep `obj` as view `which`: float64, C-contiguous, `view_size` values (writable for x, lam). */
static int hold(Workspace *self, int which, PyObject *obj) {
    Py_buffer view;
    int writable = which == V_X || which == V_LAM;
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    Py_ssize_t n = view_size(which, self);
    if (PyObject_GetBuffer(obj, &view, flags) < 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous%s float64 array",
                     VIEW_NAMES[which], writable ? ", writable" : "");
        return -1;
    }
    if (view.itemsize != 8 || view.format == NULL || strcmp(view.format, "d") != 0 ||
        view.len != n * 8) {
        PyErr_Format(PyExc_ValueError, "%s must hold %zd float64 values, got %zd bytes of format %s",
                     VIEW_NAMES[which], n, view.len, view.format ? view.format : "?");
        PyBuffer_Release(&view);
        return -1;
    }
    if (self->held[which]) PyBuffer_Release(&self->views[which]);
    self->views[which] = view;
    self->held[which] = 1;
    return 0;
}

static double *data(Workspace *self, int which) {
    return self->views[which].len ? (double *)self->views[which].buf : NULL;
}

static void release(Workspace *self) {
    if (self->work != NULL) {
        self->free_workspace(self->work);
        self->free_ldp(self->work);
        free(self->work);
        self->work = NULL;
    }
    for (int i = 0; i < NVIEWS; i++) {
        if (self->held[i]) PyBuffer_Release(&self->views[i]);
        self->held[i] = 0;
    }
    free(self->sense);
    self->sense = NULL;
    if (self->library != NULL) dlclose(self->library);
    self->library = NULL;
}

static void Workspace_dealloc(Workspace *self) {
    release(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static void *symbol(Workspace *self, const char *path, const char *name) {
    void *p = dlsym(self->library, name);
    if (p == NULL)
        PyErr_Format(PyExc_ImportError, "daqp's extension %s has no C function %s: this build of "
                     "daqp is not the one qpflip.servo._daqp was written for (use the binding)",
                     path, name);
    return p;
}

static int Workspace_init(Workspace *self, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"library", "H", "f", "A", "bupper", "blower", "x", "lam", NULL};
    const char *path;
    PyObject *objs[NVIEWS];
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "sOOOOOOO", kwlist, &path, &objs[V_H], &objs[V_F],
                                     &objs[V_A], &objs[V_BU], &objs[V_BL], &objs[V_X], &objs[V_LAM]))
        return -1;
    release(self); /* (__init__ called twice) */
    self->library = dlopen(path, RTLD_NOW | RTLD_NOLOAD);
    if (self->library == NULL) {
        PyErr_Format(PyExc_ImportError, "daqp's extension %s is not loaded (import daqp first): %s",
                     path, dlerror());
        return -1;
    }
    if ((self->setup = (setup_fn)symbol(self, path, "setup_daqp_main")) == NULL ||
        (self->update = (update_fn)symbol(self, path, "daqp_update_ldp")) == NULL ||
        (self->solve = (solve_fn)symbol(self, path, "daqp_solve")) == NULL ||
        (self->free_workspace = (free_fn)symbol(self, path, "free_daqp_workspace")) == NULL ||
        (self->free_ldp = (free_fn)symbol(self, path, "free_daqp_ldp")) == NULL) {
        release(self);
        return -1;
    }
    /* Sizes: n from f, m from bupper, the rows of A from its length. */
    Py_buffer probe;
    if (PyObject_GetBuffer(objs[V_F], &probe, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_SetString(PyExc_TypeError, "f must be a C-contiguous float64 array");
        release(self);
        return -1;
    }
    self->n = probe.len / 8;
    PyBuffer_Release(&probe);
    if (PyObject_GetBuffer(objs[V_BU], &probe, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_SetString(PyExc_TypeError, "bupper must be a C-contiguous float64 array");
        release(self);
        return -1;
    }
    self->m = probe.len / 8;
    PyBuffer_Release(&probe);
    if (PyObject_GetBuffer(objs[V_A], &probe, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_SetString(PyExc_TypeError, "A must be a C-contiguous float64 array");
        release(self);
        return -1;
    }
    self->mA = self->n > 0 ? probe.len / 8 / self->n : 0;
    PyBuffer_Release(&probe);
    if (self->n < 1 || self->mA > self->m) {
        PyErr_Format(PyExc_ValueError, "need n >= 1 variables and no more rows of A (%zd) than "
                     "bounds (%zd); got n = %zd", self->mA, self->m, self->n);
        release(self);
        return -1;
    }
    for (int i = 0; i < NVIEWS; i++)
        if (hold(self, i, objs[i]) < 0) {
            release(self);
            return -1;
        }
    self->sense = calloc(self->m > 0 ? (size_t)self->m : 1, sizeof(int));
    self->work = calloc(1, WORKSPACE_BYTES);
    if (self->sense == NULL || self->work == NULL) {
        free(self->work);
        self->work = NULL;
        release(self);
        PyErr_NoMemory();
        return -1;
    }
    DaqpProblem *qp = &self->qp;
    memset(qp, 0, sizeof(*qp));
    qp->n = (int)self->n;
    qp->m = (int)self->m;
    qp->ms = (int)(self->m - self->mA);
    qp->H = data(self, V_H);
    qp->f = data(self, V_F);
    qp->A = self->mA ? data(self, V_A) : NULL;
    qp->bupper = data(self, V_BU);
    qp->blower = data(self, V_BL);
    qp->sense = self->m ? self->sense : NULL;
    double setup_time = 0.0;
    /* daqp.Model allocates the settings before; without them setup_daqp_main allocates the same
       defaults itself, and frees everything it allocated if it fails. */
    int flag = self->setup(qp, self->work, &setup_time, 0);
    if (flag < 0) {
        self->free_ldp(self->work); /* (the setup freed the rest) */
        free(self->work);
        self->work = NULL;
        release(self);
        PyErr_Format(SetupError, "daqp could not set the QP up (exit flag %d): H must be "
                     "symmetric positive definite and the bounds consistent", flag);
        return -1;
    }
    self->fresh = 1;
    self->has_solved = 0;
    return 0;
}

/* Re-read argument `which` only if it is another object than the one held. */
static inline int refresh(Workspace *self, int which, PyObject *obj) {
    if (self->held[which] && self->views[which].obj == obj) return 0;
    return hold(self, which, obj);
}

static PyObject *Workspace_solve(Workspace *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "solve(H, f, A, bupper, blower): 5 arguments (A may be None)");
        return NULL;
    }
    if (self->work == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "the daqp workspace was not set up");
        return NULL;
    }
    int has_A = args[2] != Py_None;
    if (has_A && self->mA == 0) {
        PyErr_SetString(PyExc_ValueError, "A given to a workspace set up without rows");
        return NULL;
    }
    if (refresh(self, V_H, args[0]) < 0 || refresh(self, V_F, args[1]) < 0 ||
        (has_A && refresh(self, V_A, args[2]) < 0) || refresh(self, V_BU, args[3]) < 0 ||
        refresh(self, V_BL, args[4]) < 0)
        return NULL;
    DaqpProblem *qp = &self->qp;
    if (!self->fresh) { /* daqp.Model.update(H, f, A or None, bupper, blower) */
        int mask = UPDATE_RINV | UPDATE_V | UPDATE_D;
        qp->H = data(self, V_H);
        qp->f = data(self, V_F);
        qp->bupper = data(self, V_BU);
        qp->blower = data(self, V_BL);
        if (has_A) {
            qp->A = data(self, V_A);
            mask |= UPDATE_M;
        }
        /* no sense given and H changed: the constraint states of the previous solve */
        qp->sense = self->has_solved ? ((DaqpWorkspaceHead *)self->work)->sense
                                     : (self->m ? self->sense : NULL);
        mask |= UPDATE_SENSE;
        int flag = self->update(mask, self->work, qp);
        if (flag < 0) {
            /* Infeasible bounds or a Hessian that is not positive definite. daqp.Model ignores
               this flag, and its next solve returns the *previous* solution with a success flag;
               here (and in DaqpSolver's binding path) the update's flag is the result. */
            double *x = data(self, V_X);
            for (Py_ssize_t i = 0; i < self->n; i++) x[i] = Py_NAN;
            return Py_BuildValue("ii", flag, 0);
        }
    }
    DaqpResult res;
    memset(&res, 0, sizeof(res));
    res.x = data(self, V_X);
    res.lam = self->m ? data(self, V_LAM) : NULL;
    self->solve(&res, self->work);
    self->fresh = 0;
    self->has_solved = 1;
    PyObject *flag = PyLong_FromLong(res.exitflag);
    PyObject *iterations = PyLong_FromLong(res.iter);
    PyObject *out = (flag && iterations) ? PyTuple_Pack(2, flag, iterations) : NULL;
    Py_XDECREF(flag);
    Py_XDECREF(iterations);
    return out;
}

static PyMethodDef Workspace_methods[] = {
    {"solve", (PyCFunction)(void (*)(void))Workspace_solve, METH_FASTCALL,
     "solve(H, f, A, bupper, blower) -> (exitflag, iterations): daqp.Model.update(H, f, A, "
     "bupper, blower) (not before the first solve), then .solve(); the solution is written into "
     "the x given to the constructor, the duals into lam. A is None for the box QP. If the "
     "update fails (exit flag < 0), x is NaN and nothing is solved."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject WorkspaceType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "qpflip.servo._daqp.Workspace",
    .tp_basicsize = sizeof(Workspace),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Workspace(library, H, f, A, bupper, blower, x, lam): daqp.Model.setup(H, f, A, "
              "bupper, blower, zeros) on daqp's C functions, found in its extension `library` "
              "(daqp.__file__; daqp 0.11.0). The arrays are kept, float64 and C-contiguous.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Workspace_init,
    .tp_dealloc = (destructor)Workspace_dealloc,
    .tp_methods = Workspace_methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "qpflip.servo._daqp",
    "daqp's solver called from C on a workspace qpflip keeps (servo/_daqp.c).", -1, NULL, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__daqp(void) {
    if (PyType_Ready(&WorkspaceType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    SetupError = PyErr_NewExceptionWithDoc(
        "qpflip.servo._daqp.SetupError",
        "daqp's setup failed: H not symmetric positive definite, or the bounds inconsistent.",
        PyExc_ValueError, NULL);
    if (SetupError == NULL || PyModule_AddObjectRef(m, "SetupError", SetupError) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&WorkspaceType);
    if (PyModule_AddObject(m, "Workspace", (PyObject *)&WorkspaceType) < 0) {
        Py_DECREF(&WorkspaceType);
        Py_DECREF(m);
        return NULL;
    }
    if (PyModule_AddIntConstant(m, "WORKSPACE_BYTES", WORKSPACE_BYTES) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
