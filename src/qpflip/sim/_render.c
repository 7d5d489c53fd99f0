/* qpflip.sim._render: the synthetic camera's marker discs composited in one compiled call (issue 15).
 *
 * SyntheticCamera._draw_markers (sim/camera.py) blends n anti-aliased discs into a frame: on each
 * disc's square patch, coverage a = clip(r + 1/2 - hypot(x - u, y - v), 0, 1) and, per channel,
 * round(p (1 - a) + colour a). The numpy path does this in ~15 array operations on (n, size, 3
 * size) arrays: ~0.25 ms a frame of interpreter and ufunc dispatch for ~15k values. This module
 * does the same arithmetic, element by element, in the same order and in float64:
 *
 *   dx = (x0 + i) - u,  dy = (y0 + j) - v          (x0 + i, y0 + j: integers, exact)
 *   a  = (r + 0.5) - hypot(dx, dy), then clipped to [0, 1]
 *   p' = rint((p (1 - a)) + (colour a))             (round half to even, as np.round)
 *
 * hypot is the C library's, as numpy's np.hypot; the file is compiled with -ffp-contract=off, so
 * no product is fused into a sum. The frames are the numpy path's, pixel for pixel
 * (tests/test_camera_render.py compares them on random scenes).
 *
 * No numpy C API: the frame comes in through the buffer protocol (uint8, C-contiguous,
 * (height, width, 3)); the discs as Python sequences. The caller has checked that the patches lie
 * inside the frame and do not overlap (each pixel is then blended once, in any order); this
 * module checks the bounds again and raises ValueError rather than write outside the frame.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define MAX_DISCS 64

/* n floats (or ints) of a sequence into out[]; -1 with an exception set. */
static int read_doubles(PyObject *seq, Py_ssize_t n, double *out, const char *name) {
    PyObject *fast = PySequence_Fast(seq, name);
    if (fast == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s must hold %zd values, got %zd", name, n,
                     PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (Py_ssize_t k = 0; k < n; k++) {
        out[k] = PyFloat_AsDouble(items[k]);
        if (out[k] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static PyObject *composite_discs(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError,
                        "composite_discs(image, x0, y0, size, u, v, radii, colour) takes 8 arguments");
        return NULL;
    }
    PyObject *image = args[0];
    Py_ssize_t size = PyLong_AsSsize_t(args[3]);
    if (size == -1 && PyErr_Occurred()) return NULL;
    Py_ssize_t n = PyObject_Length(args[1]);
    if (n < 0) return NULL;
    if (n > MAX_DISCS || size < 0 || size > 4096) {
        PyErr_Format(PyExc_ValueError, "at most %d discs on patches of at most 4096 px (got %zd, %zd)",
                     MAX_DISCS, n, size);
        return NULL;
    }
    double x0[MAX_DISCS], y0[MAX_DISCS], u[MAX_DISCS], v[MAX_DISCS], r[MAX_DISCS], colour[3];
    if (read_doubles(args[1], n, x0, "x0") < 0 || read_doubles(args[2], n, y0, "y0") < 0 ||
        read_doubles(args[4], n, u, "u") < 0 || read_doubles(args[5], n, v, "v") < 0 ||
        read_doubles(args[6], n, r, "radii") < 0 || read_doubles(args[7], 3, colour, "colour") < 0)
        return NULL;

    Py_buffer view;
    if (PyObject_GetBuffer(image, &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_ND) < 0) {
        PyErr_SetString(PyExc_TypeError, "image must be a writable, C-contiguous uint8 array");
        return NULL;
    }
    if (view.ndim != 3 || view.itemsize != 1 || view.format == NULL || strcmp(view.format, "B") != 0 ||
        view.shape[2] != 3) {
        PyErr_SetString(PyExc_ValueError, "image must be a (height, width, 3) uint8 array");
        PyBuffer_Release(&view);
        return NULL;
    }
    Py_ssize_t height = view.shape[0], width = view.shape[1];
    for (Py_ssize_t k = 0; k < n; k++) {
        if (x0[k] != floor(x0[k]) || y0[k] != floor(y0[k]) || x0[k] < 0 || y0[k] < 0 ||
            x0[k] + (double)size > (double)width || y0[k] + (double)size > (double)height) {
            PyErr_Format(PyExc_ValueError, "disc %zd's patch is not inside the %zd x %zd frame", k, width,
                         height);
            PyBuffer_Release(&view);
            return NULL;
        }
    }
    for (Py_ssize_t k = 0; k < n; k++) {
        if (!isfinite(u[k]) || !isfinite(v[k]) || !isfinite(r[k]) || !(r[k] >= 0.0)) {
            PyErr_Format(PyExc_ValueError, "disc %zd: centre and radius must be finite (radius >= 0)", k);
            PyBuffer_Release(&view);
            return NULL;
        }
    }
    for (int c = 0; c < 3; c++) {
        if (!(colour[c] >= 0.0 && colour[c] <= 255.0)) {
            PyErr_SetString(PyExc_ValueError, "colour values must lie in [0, 255]");
            PyBuffer_Release(&view);
            return NULL;
        }
    }
    unsigned char *pixels = (unsigned char *)view.buf;
    unsigned char solid[3];
    for (int c = 0; c < 3; c++) solid[c] = (unsigned char)rint(colour[c]);
    for (Py_ssize_t k = 0; k < n; k++) {
        const double reach = r[k] + 0.5;
        /* Two shortcuts that give the very bytes of the exact formula, without hypot:
         * - |dx| >= reach or |dy| >= reach: hypot >= max(|dx|, |dy|) >= reach, so a = 0 and
         *   rint(p * 1 + colour * 0) = p: the pixel is left as it is;
         * - dx^2 + dy^2 below inner^2 (1 - 1e-9), inner = reach - 1 (exact): hypot <= inner (its
         *   error and the sum's are ~1e-16 relative), so reach - hypot >= 1, a = 1 and
         *   rint(p * 0 + colour * 1) = rint(colour). */
        const double inner = reach - 1.0;
        const double inner2 = inner > 0.0 ? inner * inner * (1.0 - 1e-9) : -1.0;
        const Py_ssize_t col0 = (Py_ssize_t)x0[k], row0 = (Py_ssize_t)y0[k];
        for (Py_ssize_t j = 0; j < size; j++) {
            const double dy = (y0[k] + (double)j) - v[k];
            if (fabs(dy) >= reach) continue;
            unsigned char *px = pixels + ((row0 + j) * width + col0) * 3;
            for (Py_ssize_t i = 0; i < size; i++, px += 3) {
                const double dx = (x0[k] + (double)i) - u[k];
                if (fabs(dx) >= reach) continue;
                if (dx * dx + dy * dy < inner2) {
                    px[0] = solid[0], px[1] = solid[1], px[2] = solid[2];
                    continue;
                }
                double a = reach - hypot(dx, dy);
                a = a < 0.0 ? 0.0 : (a > 1.0 ? 1.0 : a);
                const double keep = 1.0 - a;
                for (int c = 0; c < 3; c++) {
                    const double blended = ((double)px[c] * keep) + (colour[c] * a);
                    px[c] = (unsigned char)rint(blended);
                }
            }
        }
    }
    PyBuffer_Release(&view);
    Py_RETURN_NONE;
}

static PyMethodDef render_methods[] = {
    {"composite_discs", (PyCFunction)(void (*)(void))composite_discs, METH_FASTCALL,
     "composite_discs(image, x0, y0, size, u, v, radii, colour): blend anti-aliased discs into a\n"
     "(height, width, 3) uint8 frame in place (sim/camera.py's marker discs; the numpy path's\n"
     "arithmetic, element by element). x0, y0: each disc's patch corner [px, integers]; size: the\n"
     "patches' side [px]; u, v, radii: centres and radii [px]; colour: 3 channel values."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef render_module = {
    PyModuleDef_HEAD_INIT, "qpflip.sim._render",
    "The synthetic camera's marker discs composited in one compiled call (sim/_render.c).", -1,
    render_methods,
};

PyMODINIT_FUNC PyInit__render(void) { return PyModule_Create(&render_module); }
