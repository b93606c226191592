/* _scipfast: the compiled kernel of the SCIP fast path (fast.py), optional.
 *
 * Data lines in the standard layout (64 characters + checksum + LF, a short last line)
 * are checked and combined straight into int64 values in one pass over the reply's bytes:
 * the pure path's float32 digit array (four bytes per character) is never made. Every
 * check is the pure path's (fast.data_fast): a line break where the layout puts one, every
 * other byte a 6-bit digit '0'..'o', every line's checksum; on any difference the caller
 * gets False and the generic path decides and names the fault, so the events are the same
 * with or without this module (tests/hokuyo/test_scip_native.py compares them).
 *
 * Only the buffer protocol: input any contiguous bytes-like object, output a caller-made
 * C-contiguous int64 buffer (a numpy array), so no numpy headers are needed to build it.
 * Every offset is checked against the buffers' lengths before a byte is read or written.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#define DATA_LINE 64
#define LINE (DATA_LINE + 2) /* data characters + checksum + LF */
#define ZERO 0x30

/* An int64 output buffer, C-contiguous and writable; 0 with an exception set if not. */
static int
get_int64_out(PyObject *obj, Py_buffer *view)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
        return 0;
    const char *f = view->format ? view->format : "B";
    if (*f == '<' || *f == '=' || *f == '@')
        f++;
    if (view->itemsize != 8 || (strcmp(f, "q") != 0 && strcmp(f, "l") != 0)) {
        PyBuffer_Release(view);
        PyErr_SetString(PyExc_TypeError, "out must be a C-contiguous int64 buffer");
        return 0;
    }
    return 1;
}

/* Check the data lines d[0:size] and store their values: ``nvalues`` values of ``width``
 * characters, value v to out[v] (no pairs) or, for range/intensity pairs, step s's range
 * to out[s] and its intensity to out[nvalues / 2 + s]. 1 when flawless and exactly that
 * many characters, else 0 (out's contents are then unspecified). */
static int
decode_lines(const uint8_t *d, Py_ssize_t size, int width, int pairs, int64_t *out,
             Py_ssize_t nvalues)
{
    Py_ssize_t full = size / LINE, rem = size % LINE;
    if (size == 0 || rem == 1 || rem == 2)
        return 0;
    Py_ssize_t chars = full * DATA_LINE + (rem ? rem - 2 : 0);
    if (chars != nvalues * width)
        return 0;
    Py_ssize_t half = nvalues / 2;
    Py_ssize_t v = 0; /* values stored so far */
    int have = 0;     /* digits of the value being built */
    int64_t acc = 0;
    Py_ssize_t lines = full + (rem > 0);
    for (Py_ssize_t li = 0; li < lines; li++) {
        const uint8_t *p = d + li * LINE;
        Py_ssize_t n = li < full ? DATA_LINE : rem - 2;
        unsigned sum = 0, bad = 0;
        for (Py_ssize_t i = 0; i < n; i++) {
            unsigned c = p[i];
            unsigned digit = c - ZERO; /* wraps above 63 for anything below '0' */
            bad |= digit > 63;
            sum += c;
            acc = (acc << 6) | (digit & 63);
            if (++have == width) {
                if (!pairs)
                    out[v] = acc;
                else
                    out[(v & 1) ? half + (v >> 1) : (v >> 1)] = acc;
                v++;
                have = 0;
                acc = 0;
            }
        }
        if (bad || p[n] != (uint8_t)((sum & 0x3F) + ZERO) || p[n + 1] != '\n')
            return 0;
    }
    return 1;
}

/* Bounds of buf[at:end] in a buffer of ``len`` bytes; 0 with ValueError if outside. */
static int
check_span(Py_ssize_t at, Py_ssize_t end, Py_ssize_t len)
{
    if (at < 0 || end < at || end > len) {
        PyErr_SetString(PyExc_ValueError, "span outside the buffer");
        return 0;
    }
    return 1;
}

/* What decode() and scan() do with their (buf, a, b, width, pairs, out) arguments: -1
 * for "not flawless", -2 with an exception set for arguments outside the contract. */
typedef long (*span_kernel)(const uint8_t *buf, Py_ssize_t len, Py_ssize_t a, Py_ssize_t b,
                            int width, int pairs, int64_t *out, Py_ssize_t nvalues);

/* Parse (buf, a, b, width, pairs, out), run ``kernel``, release the buffers: its result
 * as an int, or as a bool with ``as_bool``; NULL when the arguments are wrong. */
static PyObject *
run_span_kernel(PyObject *args, span_kernel kernel, int as_bool)
{
    Py_buffer buf, out;
    Py_ssize_t a, b;
    int width, pairs;
    PyObject *out_obj;
    if (!PyArg_ParseTuple(args, "y*nnipO", &buf, &a, &b, &width, &pairs, &out_obj))
        return NULL;
    if (!get_int64_out(out_obj, &out)) {
        PyBuffer_Release(&buf);
        return NULL;
    }
    Py_ssize_t nvalues = out.len / 8;
    long got = -2;
    if (width < 1 || width > 8 || (pairs && nvalues % 2))
        PyErr_SetString(PyExc_ValueError, "width must be 1..8 and pairs need an even out");
    else
        got = kernel((const uint8_t *)buf.buf, buf.len, a, b, width, pairs, (int64_t *)out.buf,
                     nvalues);
    PyBuffer_Release(&out);
    PyBuffer_Release(&buf);
    if (got == -2)
        return NULL;
    return as_bool ? PyBool_FromLong(got >= 0) : PyLong_FromLong(got);
}

static long
decode_span(const uint8_t *buf, Py_ssize_t len, Py_ssize_t at, Py_ssize_t end, int width,
            int pairs, int64_t *out, Py_ssize_t nvalues)
{
    if (!check_span(at, end, len))
        return -2;
    return decode_lines(buf + at, end - at, width, pairs, out, nvalues) ? 0 : -1;
}

PyDoc_STRVAR(decode_doc,
"decode(buf, at, end, width, pairs, out) -> bool\n\n"
"Check the standard-layout data lines buf[at:end] (last LF included) and store their\n"
"``width``-character values in ``out`` (int64, C-contiguous; its length is the number of\n"
"values): with ``pairs`` (range + intensity per step) the ranges fill its first half and\n"
"the intensities its second. False when anything differs from the layout, a character is\n"
"no 6-bit digit, a checksum is wrong or the characters are not len(out) values.");

/* A module function that runs a span kernel on its arguments (decode, scan). */
#define SPAN_FUNCTION(name, kernel, as_bool)                                                   \
    static PyObject *name(PyObject *Py_UNUSED(self), PyObject *args)                         \
    {                                                                                        \
        return run_span_kernel(args, kernel, as_bool);                                       \
    }

SPAN_FUNCTION(decode, decode_span, 1)

/* A reply's timestamp line t[0:6] (4 digits, checksum, LF): the 24-bit stamp, or -1. */
static long
timestamp_line(const uint8_t *t)
{
    unsigned sum = 0, bad = 0, stamp = 0;
    for (int i = 0; i < 4; i++) {
        unsigned digit = t[i] - ZERO;
        bad |= digit > 63;
        sum += t[i];
        stamp = (stamp << 6) | (digit & 63);
    }
    if (bad || t[4] != (uint8_t)((sum & 0x3F) + ZERO) || t[5] != '\n')
        return -1;
    return (long)stamp;
}

static long
scan_span(const uint8_t *buf, Py_ssize_t len, Py_ssize_t eol, Py_ssize_t stop, int width,
          int pairs, int64_t *out, Py_ssize_t nvalues)
{
    if (eol < 0 || !check_span(eol + 11, stop, len - 1))
        return -2;
    const uint8_t *r = buf + eol + 1; /* the status line */
    int status = memcmp(r, "00P\n", 4) == 0 ? 0 : memcmp(r, "99b\n", 4) == 0 ? 1 : -1;
    if (status < 0 || r[stop - eol - 1] != '\n')
        return -1;
    long stamp = timestamp_line(r + 4);
    if (stamp < 0 || !decode_lines(r + 10, stop - eol - 11, width, pairs, out, nvalues))
        return -1;
    return stamp | ((long)status << 24);
}

PyDoc_STRVAR(scan_doc,
"scan(buf, eol, stop, width, pairs, out) -> int\n\n"
"The rest of a standard scan reply whose echo line ends at buf[eol] (its LF) and whose\n"
"data lines end at buf[stop - 1], with the empty line's LF at buf[stop]: the status line\n"
"(00 or 99, with checksum), the timestamp line, the data lines (decode()'s checks and\n"
"``out`` layout). Returns the timestamp, plus 1 << 24 for status 99; -1 when anything\n"
"differs.");

SPAN_FUNCTION(scan, scan_span, 0)

PyDoc_STRVAR(decode_run_doc,
"decode_run(buf, tmpl, at, size, count, head, width, pairs, out) -> list[int]\n\n"
"Scan replies of ``size`` bytes each at buf[at + j * size] (j < count) that repeat the\n"
"reply at buf[tmpl]'s first ``head`` bytes (echo and status lines) byte for byte, then\n"
"hold a timestamp line (4 digits, checksum, LF), standard data lines and the empty line's\n"
"LF. Reply j's values go to row j of ``out`` (int64, C-contiguous, count rows; the row\n"
"layout is decode()'s). Returns the timestamps of the replies before the first that\n"
"differs in any way (all of them when none does).");

static PyObject *
decode_run(PyObject *Py_UNUSED(self), PyObject *args)
{
    Py_buffer buf, out;
    Py_ssize_t tmpl, at, size, count, head;
    int width, pairs;
    PyObject *out_obj, *stamps = NULL;
    if (!PyArg_ParseTuple(args, "y*nnnnnipO", &buf, &tmpl, &at, &size, &count, &head, &width,
                          &pairs, &out_obj))
        return NULL;
    if (!get_int64_out(out_obj, &out)) {
        PyBuffer_Release(&buf);
        return NULL;
    }
    Py_ssize_t row = count > 0 ? out.len / 8 / count : 0;
    if (width < 1 || width > 8 || count < 0 || head < 0 || size < head + 7
        || row * count * 8 != out.len || (pairs && row % 2)) {
        PyErr_SetString(PyExc_ValueError, "bad layout or out shape");
        goto done;
    }
    if (!check_span(tmpl, tmpl + head, buf.len) || !check_span(at, at, buf.len))
        goto done;
    if (count > (buf.len - at) / size) {
        PyErr_SetString(PyExc_ValueError, "span outside the buffer");
        goto done;
    }
    stamps = PyList_New(0);
    if (stamps == NULL)
        goto done;
    const uint8_t *b = (const uint8_t *)buf.buf;
    for (Py_ssize_t j = 0; j < count; j++) {
        const uint8_t *r = b + at + j * size;
        if (memcmp(r, b + tmpl, head) != 0)
            break;
        long stamp = timestamp_line(r + head);
        if (stamp < 0 || r[size - 1] != '\n')
            break;
        if (!decode_lines(r + head + 6, size - 1 - head - 6, width, pairs,
                          (int64_t *)out.buf + j * row, row))
            break;
        PyObject *s = PyLong_FromLong(stamp);
        if (s == NULL || PyList_Append(stamps, s) < 0) {
            Py_XDECREF(s);
            Py_CLEAR(stamps);
            goto done;
        }
        Py_DECREF(s);
    }
done:
    PyBuffer_Release(&out);
    PyBuffer_Release(&buf);
    return stamps;
}

static PyMethodDef methods[] = {
    {"decode", decode, METH_VARARGS, decode_doc},
    {"scan", scan, METH_VARARGS, scan_doc},
    {"decode_run", decode_run, METH_VARARGS, decode_run_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_scipfast",
    "Compiled SCIP data-line decoding (the optional accelerator of fast.py).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC
PyInit__scipfast(void)
{
    return PyModule_Create(&module);
}
