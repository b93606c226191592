/* _logfast: the compiled kernel of logformat's millimetre-table path, optional.
 *
 * A ranger line's values from the integers a scan was made of: whole millimetres as
 * "%.3f " of mm / 1000 ("h.rrr "), integer intensities as "%.3f " of the integer
 * ("n.000 "), each byte for byte the entry logformat's tables (MM_TABLE, INT_TABLE) hold,
 * written straight into the line's bytes object. The table path gathers 7 or 10 padded
 * bytes a value from a 460-650 KB table and then deletes the padding; this reads 8 bytes
 * a value and writes the token. None when a value is outside 0..65535 (the caller then
 * takes the float path, as for the tables). tests/test_logformat_native.py compares every
 * value against the tables.
 *
 * Only the buffer protocol (any 1-D int64 buffer, strided: an inverted scan's view), so
 * no numpy headers are needed to build it.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#define TABLE_MAX 65535

static char three_digits[1000][3]; /* "000".."999" */

PyDoc_STRVAR(format_table_doc,
"format_table(values, millimetres) -> bytes | None\n\n"
"The '%.3f ' tokens of 1-D int64 ``values``, joined: of value / 1000 (``millimetres``)\n"
"or of the value itself; None when one is negative or above 65535.");

static PyObject *
format_table(PyObject *Py_UNUSED(self), PyObject *args)
{
    PyObject *obj;
    int mm;
    Py_buffer v;
    if (!PyArg_ParseTuple(args, "Op", &obj, &mm))
        return NULL;
    if (PyObject_GetBuffer(obj, &v, PyBUF_STRIDES | PyBUF_FORMAT) < 0)
        return NULL;
    const char *f = v.format ? v.format : "B";
    if (*f == '<' || *f == '=' || *f == '@')
        f++;
    if (v.ndim != 1 || v.itemsize != 8 || (strcmp(f, "q") != 0 && strcmp(f, "l") != 0)) {
        PyBuffer_Release(&v);
        PyErr_SetString(PyExc_TypeError, "values must be a 1-D int64 buffer");
        return NULL;
    }
    Py_ssize_t n = v.shape[0], stride = v.strides[0];
    PyObject *out = PyBytes_FromStringAndSize(NULL, n * (mm ? 7 : 10));
    if (out == NULL) {
        PyBuffer_Release(&v);
        return NULL;
    }
    char *w = PyBytes_AS_STRING(out), *start = w;
    const char *p = (const char *)v.buf;
    for (Py_ssize_t i = 0; i < n; i++, p += stride) {
        int64_t x;
        memcpy(&x, p, 8);
        if ((uint64_t)x > TABLE_MAX) {
            Py_DECREF(out);
            PyBuffer_Release(&v);
            Py_RETURN_NONE;
        }
        unsigned u = (unsigned)x;
        if (mm) { /* "h.rrr ", h = 0..65 */
            unsigned h = u / 1000;
            if (h >= 10)
                *w++ = (char)('0' + h / 10);
            *w++ = (char)('0' + h % 10);
            *w++ = '.';
            memcpy(w, three_digits[u % 1000], 3);
            w += 3;
            *w++ = ' ';
        } else { /* "n.000 ", n without leading zeros */
            char digits[5];
            int k = 0;
            do {
                digits[k++] = (char)('0' + u % 10);
                u /= 10;
            } while (u);
            while (k)
                *w++ = digits[--k];
            memcpy(w, ".000 ", 5);
            w += 5;
        }
    }
    PyBuffer_Release(&v);
    if (_PyBytes_Resize(&out, w - start) < 0)
        return NULL;
    return out;
}

static PyMethodDef methods[] = {
    {"format_table", format_table, METH_VARARGS, format_table_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_logfast",
    "Compiled '%.3f' tokens of whole millimetres and integer intensities (logformat's).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC
PyInit__logfast(void)
{
    for (int i = 0; i < 1000; i++) {
        three_digits[i][0] = (char)('0' + i / 100);
        three_digits[i][1] = (char)('0' + i / 10 % 10);
        three_digits[i][2] = (char)('0' + i % 10);
    }
    return PyModule_Create(&module);
}
