/* _lidarfast: the compiled kernels of the RPLIDAR capsule, YDLIDAR packet and LDROBOT
 * packet decodes and the FA packets' checks (rplidar/protocol.py, ydlidar/protocol.py,
 * ldlidar.py, lds01.py, xv11.py), optional.
 *
 * RPLIDAR: ``nodes`` decodes standard 5-byte nodes; ``capsule_check`` finds the capsules that pass their sync nibbles and XOR
 * checksum; ``capsules`` decodes a run of capsules of any type: the per-sample angle
 * offsets and distances (the ultra cabins' variable-bit scale and predictions, the
 * ultra-dense samples' scales and qualities), the interpolated angles, the wrap of the rows that may leave [0, 360) and the revolution
 * starts. YDLIDAR: ``ydlidar_walk`` frames the AA 55 packets back to back from a header;
 * ``ydlidar_decode`` checks them and lays out the samples of the good ones before the first
 * bad one (start = (FSA >> 1) / 64, step = ((LSA >> 1) / 64 - start) mod 360 /
 * (max(LSN, 2) - 1), angle j = step * j + start, plus the triangulation table's entry of
 * the sample word, then modulo 360). LDROBOT: ``ldlidar_check`` (CRC-8) and
 * ``ldlidar_decode`` (angles, distances, intensities, the LD08's correction tables).
 * LDS-01 and XV-11: ``fa_check`` (the sum-8 and fold rules per packet). The revolution
 * assembler: ``wraps`` (where a batch's angles pass 0) and ``bin_nearest`` (a turn's bins).
 *
 * The pure paths' two dozen numpy calls a read each cost more than their work on a live
 * read's few packets when the caches are cold. The arithmetic is theirs, operation for
 * operation in IEEE double (each product goes through a volatile, so no compiler fuses it
 * into a multiply-add) and in 32-bit integers, so every value is the same to the bit.
 *
 * Only the buffer protocol: caller-made C-contiguous float64 and int64 outputs (numpy
 * arrays), so no numpy headers are needed to build it. Every offset is checked against
 * the buffers' lengths before a byte is read or written.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define ANS_CAPSULE 0x82
#define ANS_ULTRA 0x84
#define ANS_DENSE 0x85
#define ANS_ULTRA_DENSE 0x86
#define MARGIN 1e-6 /* rplidar.protocol.wrap_rows' */
#define HEADER_SIZE 10 /* a YDLIDAR scan packet's */
#define MAX_LSN 80     /* ydlidar.protocol.MAX_LSN */

/* A C-contiguous buffer of 8-byte items of format ``f`` (``q`` also takes ``l``), writable
 * if asked; 0 with an exception set if not. */
static int
get8(PyObject *obj, Py_buffer *view, char f, int writable, const char *what)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0)
        return 0;
    const char *s = view->format ? view->format : "B";
    if (*s == '<' || *s == '=' || *s == '@')
        s++;
    int ok = view->itemsize == 8 && s[1] == '\0' && (s[0] == f || (f == 'q' && s[0] == 'l'));
    if (!ok) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous %s buffer", what,
                     f == 'd' ? "float64" : "int64");
        return 0;
    }
    return 1;
}

/* numpy's float64 remainder (npy_divmod's ``mod``): fmod, moved into the divisor's sign. */
static double
np_remainder(double a, double b)
{
    double mod = fmod(a, b);
    if (mod != 0.0) {
        if ((b < 0) != (mod < 0))
            mod += b;
    }
    else {
        mod = copysign(0.0, b);
    }
    return mod;
}

/* --- RPLIDAR ------------------------------------------------------------------------ */

/* nodes(data, n, angles, values, quality) -> None: the first ``n`` (checked) standard
 * 5-byte nodes of ``data``: angles (float64, (word >> 1) / 64 degrees), distances (int64,
 * the raw quarter-mm word) and, unless ``quality`` is None, the quality (int64, flags >> 2). */
static PyObject *
nodes(PyObject *self, PyObject *args)
{
    Py_buffer data, views[3];
    Py_ssize_t n;
    PyObject *objs[3];
    static const char formats[] = {'d', 'q', 'q'};
    static const char *names[] = {"angles", "values", "quality"};
    if (!PyArg_ParseTuple(args, "y*nOOO", &data, &n, &objs[0], &objs[1], &objs[2]))
        return NULL;
    PyObject *result = NULL;
    int got = 0, want = objs[2] == Py_None ? 2 : 3;
    for (; got < want; got++)
        if (!get8(objs[got], &views[got], formats[got], 1, names[got]))
            goto done;
    if (n < 0 || 5 * n > data.len || views[0].len / 8 < n || views[1].len / 8 < n ||
        (want == 3 && views[2].len / 8 < n)) {
        PyErr_SetString(PyExc_ValueError, "n, the data and the outputs disagree");
        goto done;
    }
    const uint8_t *d = (const uint8_t *)data.buf;
    double *angles = (double *)views[0].buf;
    int64_t *values = (int64_t *)views[1].buf;
    int64_t *quality = want == 3 ? (int64_t *)views[2].buf : NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        const uint8_t *p = d + 5 * i;
        angles[i] = (double)((unsigned)(p[1] | (p[2] << 8)) >> 1) / 64.0;
        values[i] = p[3] | (p[4] << 8);
        if (quality != NULL)
            quality[i] = p[0] >> 2;
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&data);
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&views[i]);
    return result;
}

/* capsule_check(data, size) -> good: how many of the whole capsules at the start of ``data`` pass
 * (sync nibbles 0xA and 0x5, the XOR of bytes 2.. against the split checksum) before the
 * first that does not. */
static PyObject *
capsule_check(PyObject *self, PyObject *args)
{
    Py_buffer data;
    Py_ssize_t size;
    if (!PyArg_ParseTuple(args, "y*n", &data, &size))
        return NULL;
    if (size < 3) {
        PyBuffer_Release(&data);
        PyErr_SetString(PyExc_ValueError, "size must be at least 3");
        return NULL;
    }
    const uint8_t *d = (const uint8_t *)data.buf;
    Py_ssize_t n = data.len / size, good = 0;
    for (; good < n; good++) {
        const uint8_t *r = d + good * size;
        if ((r[0] >> 4) != 0xA || (r[1] >> 4) != 0x5)
            break;
        unsigned x = 0;
        for (Py_ssize_t i = 2; i < size; i++)
            x ^= r[i];
        if (x != ((r[0] & 0xFu) | ((r[1] & 0xFu) << 4)))
            break;
    }
    PyBuffer_Release(&data);
    return PyLong_FromSsize_t(good);
}

/* The ultra capsule's variable-bit scale: 12-bit code -> mm and the shift of its steps. */
static void
varbit(unsigned code, int32_t *mm, int32_t *shift)
{
    static const int32_t cbase[] = {3328, 1792, 1280, 512, 0};
    static const int32_t mbase[] = {16384, 4096, 2048, 512, 0};
    static const int32_t sh[] = {4, 3, 2, 1, 0};
    for (int i = 0; i < 5; i++) {
        if ((int32_t)code >= cbase[i]) {
            *mm = mbase[i] + (((int32_t)code - cbase[i]) << sh[i]);
            *shift = sh[i];
            return;
        }
    }
}

static uint32_t
u32_at(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

/* A signed 10-bit field at bit ``at`` of ``w``. */
static int32_t
field10(uint32_t w, int at)
{
    int32_t v = (int32_t)((w >> at) & 0x3FF);
    return v >= 512 ? v - 1024 : v;
}

/* One prediction: base + p steps of 2^s mm; 0 (no return) for the two reserved codes. */
static int64_t
predicted(int32_t base, int32_t p, int32_t s)
{
    if (p == 0x1FF || p == -512)
        return 0;
    int32_t d = base + p * (1 << s);
    return d > 0 ? d : 0;
}

/* capsules(kind, rows, nexts, omega, delta, low, high, last, offsets, angles, dist[, quality])
 *   -> (starts, last)
 *
 * ``rows``, ``nexts``: n capsules and their successors (uint8, n x size, C-contiguous);
 * ``omega``, ``delta``: float64 start angles and spans to the successors' (in [0, 360));
 * ``low``, ``high``: the least and greatest per-sample offset (protocol._OFFSETS);
 * ``last``: the angle the previous run ended at; ``offsets``: the ultra optical offset
 * table (float64, protocol._ULTRA_OFFSET). Fills ``angles`` (float64) and ``dist`` (int64)
 * with n x k samples (and ``quality``, int64, the ultra-dense capsules' qualities, when
 * given); returns the revolution starts (sample indices where the interpolated
 * angle falls back by more than half a turn) and the last interpolated angle. */
static PyObject *
capsules(PyObject *self, PyObject *args)
{
    int kind;
    double low, high, last;
    PyObject *omega_obj, *delta_obj, *table_obj, *angles_obj, *dist_obj, *quality_obj = Py_None;
    Py_buffer rows, nexts, omega = {0}, delta = {0}, table = {0}, angles = {0}, dist = {0};
    Py_buffer qual = {0};
    if (!PyArg_ParseTuple(args, "iy*y*OOdddOOO|O", &kind, &rows, &nexts, &omega_obj, &delta_obj,
                          &low, &high, &last, &table_obj, &angles_obj, &dist_obj, &quality_obj))
        return NULL;
    PyObject *result = NULL, *starts = NULL;
    int got = 0; /* buffers acquired: omega, delta, table, angles, dist, quality */
    if (!get8(omega_obj, &omega, 'd', 0, "omega") || (got++, 0) ||
        !get8(delta_obj, &delta, 'd', 0, "delta") || (got++, 0) ||
        !get8(table_obj, &table, 'd', 0, "offsets") || (got++, 0) ||
        !get8(angles_obj, &angles, 'd', 1, "angles") || (got++, 0) ||
        !get8(dist_obj, &dist, 'q', 1, "dist") || (got++, 0) ||
        (quality_obj != Py_None && (!get8(quality_obj, &qual, 'q', 1, "quality") || (got++, 0))))
        goto done;
    Py_ssize_t size, k;
    if (kind == ANS_CAPSULE) {
        size = 84;
        k = 32;
    }
    else if (kind == ANS_ULTRA) {
        size = 132;
        k = 96;
    }
    else if (kind == ANS_DENSE) {
        size = 84;
        k = 40;
    }
    else if (kind == ANS_ULTRA_DENSE) {
        size = 170;
        k = 64;
    }
    else {
        PyErr_SetString(PyExc_ValueError, "kind must be a capsule type");
        goto done;
    }
    Py_ssize_t n = omega.len / 8;
    if (rows.len != n * size || nexts.len != n * size || delta.len / 8 != n ||
        angles.len / 8 < n * k || dist.len / 8 < n * k ||
        (got == 6 && (kind != ANS_ULTRA_DENSE || qual.len / 8 < n * k))) {
        PyErr_SetString(PyExc_ValueError, "rows, nexts, omega, delta and the outputs disagree");
        goto done;
    }
    const uint8_t *rb = (const uint8_t *)rows.buf, *nb = (const uint8_t *)nexts.buf;
    const double *om = (const double *)omega.buf, *de = (const double *)delta.buf;
    const double *off = (const double *)table.buf;
    Py_ssize_t offs = table.len / 8;
    double *out_a = (double *)angles.buf;
    int64_t *out_d = (int64_t *)dist.buf;
    int64_t *out_q = got == 6 ? (int64_t *)qual.buf : NULL;
    starts = PyList_New(0);
    if (starts == NULL)
        goto done;
    double prev = last;
    for (Py_ssize_t i = 0; i < n; i++) {
        const uint8_t *r = rb + i * size;
        double o = om[i], span = de[i];
        int unsafe = o - high < MARGIN || o + span - low >= 360.0 - MARGIN;
        int raw_unsafe = o < MARGIN || o + span >= 360.0 - MARGIN;
        double *a = out_a + i * k;
        int64_t *dd = out_d + i * k;
        if (kind == ANS_CAPSULE) {
            for (int c = 0; c < 16; c++) {
                const uint8_t *cab = r + 4 + 5 * c;
                for (int s = 0; s < 2; s++) {
                    unsigned w = cab[2 * s] | (cab[2 * s + 1] << 8);
                    unsigned lo = s == 0 ? cab[4] & 0xF : cab[4] >> 4;
                    dd[2 * c + s] = w >> 2;
                    a[2 * c + s] = (double)(((w & 3) << 4) | lo) * 0.125; /* the offset */
                }
            }
        }
        else if (kind == ANS_DENSE) {
            for (int j = 0; j < 40; j++) {
                dd[j] = r[4 + 2 * j] | (r[5 + 2 * j] << 8);
                a[j] = 0.0; /* no offsets */
            }
        }
        else if (kind == ANS_ULTRA_DENSE) {
            static const int64_t mask[] = {0x3FF, 0x7FF, 0xFFF, 0x1FFF}, step[] = {2, 3, 4, 5};
            static const int64_t base[] = {0, 2046, 8187, 24567};
            for (int c = 0; c < 32; c++) {
                const uint8_t *cab = r + 10 + 5 * c;
                int64_t w[2] = {cab[0] | (cab[1] << 8) | ((int64_t)(cab[4] & 0xF) << 16),
                                cab[2] | (cab[3] << 8) | ((int64_t)(cab[4] >> 4) << 16)};
                for (int t = 0; t < 2; t++) {
                    int sc = (int)(w[t] & 3);
                    dd[2 * c + t] = ((w[t] >> 2) & mask[sc]) * step[sc] + base[sc];
                    if (out_q != NULL)
                        out_q[i * k + 2 * c + t] = (w[t] >> (12 + sc)) << sc;
                    a[2 * c + t] = 0.0;
                }
            }
        }
        else {
            int32_t major[33], shift[33];
            uint32_t words[32];
            for (int c = 0; c < 32; c++) {
                words[c] = u32_at(r + 4 + 4 * c);
                varbit(words[c] & 0xFFF, &major[c], &shift[c]);
            }
            varbit(u32_at(nb + i * size + 4) & 0xFFF, &major[32], &shift[32]);
            for (int c = 0; c < 32; c++) {
                int32_t base1 = major[c], s1 = shift[c];
                if (major[c] == 0 && major[c + 1] != 0) { /* borrow the next cabin's major */
                    base1 = major[c + 1];
                    s1 = shift[c + 1];
                }
                dd[3 * c] = major[c];
                dd[3 * c + 1] = predicted(base1, field10(words[c], 12), s1);
                dd[3 * c + 2] = predicted(major[c + 1], field10(words[c], 22), shift[c + 1]);
            }
            for (Py_ssize_t j = 0; j < k; j++) {
                Py_ssize_t at = dd[j] < offs ? (Py_ssize_t)dd[j] : offs - 1; /* clip */
                a[j] = off[at];
            }
        }
        for (Py_ssize_t j = 0; j < k; j++) {
            volatile double product = span * ((double)j / (double)k); /* rounded on its own */
            double raw = o + product;
            double angle = raw - a[j];
            a[j] = unsafe ? np_remainder(angle, 360.0) : angle;
            if (raw_unsafe)
                raw = np_remainder(raw, 360.0);
            Py_ssize_t index = i * k + j;
            if (index == 0 ? last - raw > 180.0 : raw - prev < -180.0) {
                PyObject *at = PyLong_FromSsize_t(index);
                if (at == NULL || PyList_Append(starts, at) < 0) {
                    Py_XDECREF(at);
                    goto done;
                }
                Py_DECREF(at);
            }
            prev = raw;
        }
    }
    result = Py_BuildValue("(Od)", starts, prev);
done:
    Py_XDECREF(starts);
    PyBuffer_Release(&rows);
    PyBuffer_Release(&nexts);
    Py_buffer *views[] = {&omega, &delta, &table, &angles, &dist, &qual};
    for (int i = 0; i < got; i++)
        PyBuffer_Release(views[i]);
    return result;
}

/* --- YDLIDAR ------------------------------------------------------------------------ */

/* ydlidar_decode(data, starts, width, table, angles, values, intensity) -> (good, cts, lsns)
 *
 * ``starts``: the offsets of the framed packets in ``data`` (a list of int, each a whole
 * packet); ``width`` 2 or 3 bytes a sample; ``table``: None or 65536 float64 degrees added
 * per sample word (the triangulation correction); ``angles`` float64, ``values`` and
 * ``intensity`` (None for width 2) int64 outputs, each at least the framed packets'
 * samples long. ``good``: the packets before the first that fails its check; ``cts``
 * and ``lsns`` their CT and LSN bytes. The outputs hold the good packets' samples in order. */
static PyObject *
ydlidar_decode(PyObject *self, PyObject *args)
{
    PyObject *starts, *table_obj, *angles_obj, *values_obj, *inten_obj;
    Py_buffer data, table = {0}, angles, values, inten = {0};
    int width;
    if (!PyArg_ParseTuple(args, "y*O!iOOOO", &data, &PyList_Type, &starts, &width, &table_obj,
                          &angles_obj, &values_obj, &inten_obj))
        return NULL;
    PyObject *result = NULL;
    int have_table = 0, have_inten = 0, have_angles = 0, have_values = 0;
    if (width != 2 && width != 3) {
        PyErr_SetString(PyExc_ValueError, "width must be 2 or 3");
        goto done;
    }
    if (table_obj != Py_None) {
        if (!get8(table_obj, &table, 'd', 0, "table"))
            goto done;
        have_table = 1;
        if (table.len != 65536 * 8) {
            PyErr_SetString(PyExc_TypeError, "table must be 65536 float64");
            goto done;
        }
    }
    if (!get8(angles_obj, &angles, 'd', 1, "angles"))
        goto done;
    have_angles = 1;
    if (!get8(values_obj, &values, 'q', 1, "values"))
        goto done;
    have_values = 1;
    if (width == 3) {
        if (!get8(inten_obj, &inten, 'q', 1, "intensity"))
            goto done;
        have_inten = 1;
    }
    else if (inten_obj != Py_None) {
        PyErr_SetString(PyExc_TypeError, "intensity must be None for 2-byte samples");
        goto done;
    }

    const uint8_t *d = (const uint8_t *)data.buf;
    const double *corr = have_table ? (const double *)table.buf : NULL;
    double *out_a = (double *)angles.buf;
    int64_t *out_v = (int64_t *)values.buf;
    int64_t *out_i = have_inten ? (int64_t *)inten.buf : NULL;
    Py_ssize_t room = angles.len / 8;
    if (values.len / 8 < room)
        room = values.len / 8;
    if (have_inten && inten.len / 8 < room)
        room = inten.len / 8;
    Py_ssize_t count = PyList_GET_SIZE(starts);
    PyObject *cts = PyBytes_FromStringAndSize(NULL, 2 * count); /* CTs, then LSNs */
    if (cts == NULL)
        goto done;
    uint8_t *ct_out = (uint8_t *)PyBytes_AS_STRING(cts), *lsn_out = ct_out + count;
    Py_ssize_t good = 0, n = 0;
    for (; good < count; good++) {
        Py_ssize_t p = PyLong_AsSsize_t(PyList_GET_ITEM(starts, good));
        if (p == -1 && PyErr_Occurred()) {
            Py_DECREF(cts);
            goto done;
        }
        if (p < 0 || p + HEADER_SIZE > data.len)
            goto bounds;
        const uint8_t *h = d + p;
        unsigned ct = h[2], lsn = h[3];
        unsigned fsa = h[4] | (h[5] << 8), lsa = h[6] | (h[7] << 8), cs = h[8] | (h[9] << 8);
        if (p + HEADER_SIZE + (Py_ssize_t)lsn * width > data.len || n + (Py_ssize_t)lsn > room)
            goto bounds;
        const uint8_t *s = h + HEADER_SIZE;
        unsigned x = 0x55AA ^ fsa ^ lsa ^ ((lsn << 8) | ct);
        for (unsigned j = 0; j < lsn; j++) {
            const uint8_t *r = s + j * width;
            x ^= width == 2 ? (unsigned)(r[0] | (r[1] << 8)) : (unsigned)(r[0] ^ (r[1] | (r[2] << 8)));
        }
        if (x != cs)
            break;
        ct_out[good] = (uint8_t)ct;
        lsn_out[good] = (uint8_t)lsn;
        double start = (double)(fsa >> 1) / 64.0;
        double step = np_remainder((double)(lsa >> 1) / 64.0 - start, 360.0);
        step /= (double)((lsn > 2 ? lsn : 2) - 1);
        for (unsigned j = 0; j < lsn; j++) {
            const uint8_t *r = s + j * width;
            unsigned word;
            if (width == 2) {
                word = r[0] | (r[1] << 8);
            }
            else {
                word = (r[1] | (r[2] << 8)) & 0xFFFC; /* the low 2 bits are flags */
                out_i[n] = r[0];
            }
            volatile double product = step * (double)j; /* rounded on its own */
            double a = product + start;
            if (corr != NULL)
                a += corr[word];
            out_a[n] = np_remainder(a, 360.0);
            out_v[n] = word;
            n++;
        }
    }
    result = Py_BuildValue("(nNN)", good, PyBytes_FromStringAndSize((const char *)ct_out, good),
                           PyBytes_FromStringAndSize((const char *)lsn_out, good));
    Py_DECREF(cts);
    goto done;
bounds:
    Py_DECREF(cts);
    PyErr_SetString(PyExc_ValueError, "a packet runs past the data or the outputs");
done:
    PyBuffer_Release(&data);
    if (have_table)
        PyBuffer_Release(&table);
    if (have_angles)
        PyBuffer_Release(&angles);
    if (have_values)
        PyBuffer_Release(&values);
    if (have_inten)
        PyBuffer_Release(&inten);
    return result;
}

/* ydlidar_walk(buf, pos, width, zeros) -> (starts, end, samples)
 *
 * The scan packets back to back in ``buf`` from ``pos``: each an AA 55 header with a
 * sample count 1..MAX_LSN (1 for a zero packet, CT bit 0), both angle check bits set, and
 * whole; a zero packet only when ``zeros`` is true. It stops at the first that is not one
 * (or not whole): ``starts`` their offsets, ``end`` where the last ended (``pos`` if none),
 * ``samples`` their samples. Their checks are left to ``ydlidar_decode``. */
static PyObject *
ydlidar_walk(PyObject *self, PyObject *args)
{
    Py_buffer data;
    Py_ssize_t pos;
    int width, zeros;
    if (!PyArg_ParseTuple(args, "y*nip", &data, &pos, &width, &zeros))
        return NULL;
    PyObject *starts = NULL;
    if (pos < 0 || (width != 2 && width != 3)) {
        PyErr_SetString(PyExc_ValueError, "pos must be >= 0 and width 2 or 3");
        goto done;
    }
    starts = PyList_New(0);
    if (starts == NULL)
        goto done;
    const uint8_t *d = (const uint8_t *)data.buf;
    Py_ssize_t n = data.len, samples = 0;
    while (pos + HEADER_SIZE <= n && d[pos] == 0xAA && d[pos + 1] == 0x55) {
        const uint8_t *h = d + pos;
        unsigned ct = h[2], lsn = h[3];
        if (lsn == 0 || lsn > MAX_LSN || ((ct & 1) && (lsn != 1 || !zeros)) || !(h[4] & h[6] & 1))
            break;
        Py_ssize_t end = pos + HEADER_SIZE + (Py_ssize_t)lsn * width;
        if (end > n)
            break;
        PyObject *at = PyLong_FromSsize_t(pos);
        if (at == NULL || PyList_Append(starts, at) < 0) {
            Py_XDECREF(at);
            Py_CLEAR(starts);
            goto done;
        }
        Py_DECREF(at);
        samples += lsn;
        pos = end;
    }
done:
    PyBuffer_Release(&data);
    if (starts == NULL)
        return NULL;
    return Py_BuildValue("(Nnn)", starts, pos, samples);
}

/* --- LDROBOT ------------------------------------------------------------------------ */

#define LD_SIZE 47
#define LD_POINTS 12

static uint8_t crc_table[256]; /* CRC-8, polynomial 0x4D, MSB first (ldlidar.CRC_TABLE) */

static void
make_crc_table(void)
{
    for (int i = 0; i < 256; i++) {
        unsigned c = (unsigned)i;
        for (int b = 0; b < 8; b++)
            c = (c & 0x80) ? ((c << 1) ^ 0x4D) & 0xFF : (c << 1) & 0xFF;
        crc_table[i] = (uint8_t)c;
    }
}

/* ldlidar_check(data) -> bytes: per whole 47-byte packet of ``data``, 1 when the CRC-8 of
 * its first 46 bytes is its last byte, else 0. */
static PyObject *
ldlidar_check(PyObject *self, PyObject *args)
{
    Py_buffer data;
    if (!PyArg_ParseTuple(args, "y*", &data))
        return NULL;
    Py_ssize_t n = data.len / LD_SIZE;
    PyObject *out = PyBytes_FromStringAndSize(NULL, n);
    if (out != NULL) {
        uint8_t *o = (uint8_t *)PyBytes_AS_STRING(out);
        const uint8_t *d = (const uint8_t *)data.buf;
        for (Py_ssize_t r = 0; r < n; r++) {
            const uint8_t *p = d + r * LD_SIZE;
            unsigned c = 0;
            for (int i = 0; i < LD_SIZE - 1; i++)
                c = crc_table[c ^ p[i]];
            o[r] = c == p[LD_SIZE - 1];
        }
    }
    PyBuffer_Release(&data);
    return out;
}

/* ldlidar_decode(rows, angles, values, quality, steps, shift, range) -> (speeds, stamp)
 *
 * ``rows``: k checked data packets (k x 47 bytes). Fills 12 k ``angles`` (float64, point i
 * at (step * i + start) / 100 degrees, step = (end - start) mod 36000 / 11), ``values`` and
 * ``quality`` (int64 distance and intensity), the k ``steps``; with the LD08's tables
 * ``shift`` (float64) and ``range`` (int64, 65536 each; or both None) the angle less
 * shift[d] and the value range[d]. Returns the sum of the speed fields and the first
 * packet's timestamp. */
static PyObject *
ldlidar_decode(PyObject *self, PyObject *args)
{
    PyObject *objs[6];
    Py_buffer rows, views[6];
    static const char formats[] = {'d', 'q', 'q', 'd', 'd', 'q'};
    static const char *names[] = {"angles", "values", "quality", "steps", "shift", "range"};
    if (!PyArg_ParseTuple(args, "y*OOOOOO", &rows, &objs[0], &objs[1], &objs[2], &objs[3],
                          &objs[4], &objs[5]))
        return NULL;
    PyObject *result = NULL;
    int got = 0, tables = objs[4] != Py_None;
    for (; got < (tables ? 6 : 4); got++)
        if (!get8(objs[got], &views[got], formats[got], got < 4, names[got]))
            goto done;
    if (!tables && objs[5] != Py_None) {
        PyErr_SetString(PyExc_TypeError, "shift and range: both tables or both None");
        goto done;
    }
    Py_ssize_t k = rows.len / LD_SIZE;
    if (rows.len != k * LD_SIZE || k == 0 || views[0].len / 8 < k * LD_POINTS ||
        views[1].len / 8 < k * LD_POINTS || views[2].len / 8 < k * LD_POINTS ||
        views[3].len / 8 < k || (tables && (views[4].len != 65536 * 8 || views[5].len != 65536 * 8))) {
        PyErr_SetString(PyExc_ValueError, "rows, outputs and tables disagree");
        goto done;
    }
    const uint8_t *rb = (const uint8_t *)rows.buf;
    double *angles = (double *)views[0].buf, *steps = (double *)views[3].buf;
    int64_t *values = (int64_t *)views[1].buf, *quality = (int64_t *)views[2].buf;
    const double *shift = tables ? (const double *)views[4].buf : NULL;
    const int64_t *range = tables ? (const int64_t *)views[5].buf : NULL;
    long long speeds = 0;
    for (Py_ssize_t r = 0; r < k; r++) {
        const uint8_t *p = rb + r * LD_SIZE;
        unsigned start = p[4] | (p[5] << 8), end = p[42] | (p[43] << 8);
        speeds += p[2] | (p[3] << 8);
        double step = np_remainder((double)end - (double)start, 36000.0);
        step /= (double)(LD_POINTS - 1);
        steps[r] = step;
        for (int i = 0; i < LD_POINTS; i++) {
            const uint8_t *pt = p + 6 + 3 * i;
            unsigned d = pt[0] | (pt[1] << 8);
            volatile double product = step * (double)i; /* rounded on its own */
            double a = (product + (double)start) / 100.0;
            Py_ssize_t at = r * LD_POINTS + i;
            angles[at] = shift != NULL ? a - shift[d] : a;
            values[at] = range != NULL ? range[d] : (int64_t)d;
            quality[at] = pt[2];
        }
    }
    result = Py_BuildValue("(Li)", speeds, rb[44] | (rb[45] << 8));
done:
    PyBuffer_Release(&rows);
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&views[i]);
    return result;
}

/* --- LDS-01 and XV-11 (FA packets) --------------------------------------------------- */

/* The XV-11 fold of the first ``n`` little-endian words at ``p``: c = (c << 1) + w word by
 * word, then ((c & 0x7FFF) + (c >> 15)) & 0x7FFF (spinning.fold_checksum). */
static unsigned
fold(const uint8_t *p, int n)
{
    uint64_t c = 0;
    for (int i = 0; i < n; i++)
        c = (c << 1) + (uint64_t)(p[2 * i] | (p[2 * i + 1] << 8));
    return (unsigned)(((c & 0x7FFF) + (c >> 15)) & 0x7FFF);
}

/* fa_check(data, size) -> bytes: per whole packet of ``data`` (22 bytes: XV-11, 42:
 * LDS-01), the rules it passes as bits: 1 the LDS-01's sum-8 (0xFF - the sum of bytes 0..39
 * in byte 40 or 41), 2 the fold of the words before the last (in the last). */
static PyObject *
fa_check(PyObject *self, PyObject *args)
{
    Py_buffer data;
    Py_ssize_t size;
    if (!PyArg_ParseTuple(args, "y*n", &data, &size))
        return NULL;
    if (size != 22 && size != 42) {
        PyBuffer_Release(&data);
        PyErr_SetString(PyExc_ValueError, "size must be 22 (XV-11) or 42 (LDS-01)");
        return NULL;
    }
    Py_ssize_t n = data.len / size;
    int words = (int)(size / 2) - 1;
    PyObject *out = PyBytes_FromStringAndSize(NULL, n);
    if (out != NULL) {
        uint8_t *o = (uint8_t *)PyBytes_AS_STRING(out);
        const uint8_t *d = (const uint8_t *)data.buf;
        for (Py_ssize_t r = 0; r < n; r++) {
            const uint8_t *p = d + r * size;
            unsigned flags = 0;
            if (size == 42) {
                unsigned sum = 0;
                for (int i = 0; i < 40; i++)
                    sum += p[i];
                if (((sum + p[40]) & 0xFF) == 0xFF || ((sum + p[41]) & 0xFF) == 0xFF)
                    flags |= 1;
            }
            if (fold(p, words) == (unsigned)(p[size - 2] | (p[size - 1] << 8)))
                flags |= 2;
            o[r] = (uint8_t)flags;
        }
    }
    PyBuffer_Release(&data);
    return out;
}

/* numpy's float64 ``np.mod(a, b)`` for b > 0: fmod, moved into [0, b), a zero made +0. */
static double
py_mod(double a, double b)
{
    double m = fmod(a, b);
    if (m != 0.0) {
        if (m < 0.0)
            m += b;
    }
    else
        m = 0.0;
    return m;
}

/* numpy's ``np.maximum``: NaN in either wins. */
static double
np_max(double a, double b)
{
    return (a >= b || isnan(a)) ? a : b;
}

/* wraps(angles, first, lead, backward) -> (starts, lead): the revolution assembler's
 * ``_wraps`` (ranger_driver/revolution.py) over one batch's angles (float64, in [0, 360)):
 * steps modulo 360 from ``first`` (a step back up to ``backward`` taken as one), their
 * running sum, the furthest position reached (not below ``first + lead``), and the samples
 * where it enters a new turn. Operation for operation numpy's, in order, so ``lead`` and the
 * starts are those of the numpy path to the bit. */
static PyObject *
wraps(PyObject *self, PyObject *args)
{
    PyObject *angles_obj;
    double first, lead, backward;
    Py_buffer a;
    if (!PyArg_ParseTuple(args, "Oddd", &angles_obj, &first, &lead, &backward))
        return NULL;
    if (!get8(angles_obj, &a, 'd', 0, "angles"))
        return NULL;
    const double *ang = (const double *)a.buf;
    Py_ssize_t n = a.len / 8;
    PyObject *starts = PyList_New(0);
    if (starts == NULL || n == 0) {
        PyBuffer_Release(&a);
        return starts == NULL ? NULL : Py_BuildValue("(Nd)", starts, lead);
    }
    double ahead = first + lead;
    volatile double q = ahead / 360.0;
    double before = floor(q);
    double prev = first, sum = 0.0, furthest = 0.0, position = 0.0, turns_prev = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double step = py_mod(ang[i] - prev, 360.0);
        if (step > 360.0 - backward)
            step -= 360.0;
        prev = ang[i];
        sum = i ? sum + step : step;
        position = sum + first;
        double m = np_max(position, ahead);
        furthest = i ? np_max(furthest, m) : m;
        volatile double t = furthest / 360.0;
        double turns = floor(t);
        int passed = i ? turns > turns_prev : turns > before;
        turns_prev = turns;
        if (passed) {
            PyObject *k = PyLong_FromSsize_t(i);
            if (k == NULL || PyList_Append(starts, k) < 0) {
                Py_XDECREF(k);
                Py_DECREF(starts);
                PyBuffer_Release(&a);
                return NULL;
            }
            Py_DECREF(k);
        }
    }
    PyBuffer_Release(&a);
    if (turns_prev <= before) /* the numpy path returns no start then */
        PyList_SetSlice(starts, 0, PyList_GET_SIZE(starts), NULL);
    return Py_BuildValue("(Nd)", starts, furthest - position);
}

/* bin_nearest(angles, values, keep, quality, zero_offset, sign, res, raw, filled, counts):
 * the revolution assembler's binning (``RevolutionAssembler.assemble``) in one pass: each
 * kept sample's bin, ``rint((zero_offset + sign * deg2rad(angle) + pi) / res) mod bins``
 * (numpy's operations in order), and per bin the nearest value (the first of equal ones,
 * as the stable sort takes it) into ``raw``, 1 into ``filled`` and its quality into
 * ``counts`` (None: no quality). Outputs are ``bins`` long, zeroed by the caller. */
static PyObject *
bin_nearest(PyObject *self, PyObject *args)
{
    PyObject *objs[4], *raw_obj, *filled_obj, *counts_obj;
    double zero_offset, sign, res;
    if (!PyArg_ParseTuple(args, "OOOOdddOOO", &objs[0], &objs[1], &objs[2], &objs[3],
                          &zero_offset, &sign, &res, &raw_obj, &filled_obj, &counts_obj))
        return NULL;
    Py_buffer ang, val, keep, qual, raw, cnt, fil;
    int q = objs[3] != Py_None;
    if (q != (counts_obj != Py_None)) {
        PyErr_SetString(PyExc_TypeError, "quality and counts go together");
        return NULL;
    }
    if (!get8(objs[0], &ang, 'd', 0, "angles"))
        return NULL;
    if (!get8(objs[1], &val, 'q', 0, "values"))
        goto e0;
    if (!get8(objs[2], &keep, 'q', 0, "keep"))
        goto e1;
    if (q && !get8(objs[3], &qual, 'q', 0, "quality"))
        goto e2;
    if (!get8(raw_obj, &raw, 'q', 1, "raw"))
        goto e3;
    if (q && !get8(counts_obj, &cnt, 'q', 1, "counts"))
        goto e4;
    if (PyObject_GetBuffer(filled_obj, &fil, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0)
        goto e5;
    Py_ssize_t n = ang.len / 8, bins = raw.len / 8, kept = keep.len / 8;
    if (val.len / 8 != n || (q && qual.len / 8 != n) || fil.len != bins ||
        (q && cnt.len / 8 != bins) || bins <= 0) {
        PyErr_SetString(PyExc_ValueError, "bin_nearest: buffers of disagreeing lengths");
        goto e6;
    }
    const double *a = (const double *)ang.buf;
    const int64_t *v = (const int64_t *)val.buf, *k = (const int64_t *)keep.buf;
    int64_t *r = (int64_t *)raw.buf;
    char *f = (char *)fil.buf;
    for (Py_ssize_t j = 0; j < kept; j++) {
        int64_t i = k[j];
        if (i < 0 || i >= n) {
            PyErr_SetString(PyExc_ValueError, "bin_nearest: an index outside the samples");
            goto e6;
        }
        volatile double rad = a[i] * (M_PI / 180.0);
        volatile double turned = sign * rad;
        volatile double phi = zero_offset + turned;
        volatile double x = (phi + M_PI) / res;
        int64_t b = (int64_t)rint(x) % (int64_t)bins;
        if (b < 0)
            b += bins;
        if (!f[b] || v[i] < r[b]) {
            f[b] = 1;
            r[b] = v[i];
            if (q)
                ((int64_t *)cnt.buf)[b] = ((const int64_t *)qual.buf)[i];
        }
    }
    PyBuffer_Release(&fil);
    if (q) {
        PyBuffer_Release(&cnt);
        PyBuffer_Release(&qual);
    }
    PyBuffer_Release(&raw);
    PyBuffer_Release(&keep);
    PyBuffer_Release(&val);
    PyBuffer_Release(&ang);
    Py_RETURN_NONE;
e6:
    PyBuffer_Release(&fil);
e5:
    if (q)
        PyBuffer_Release(&cnt);
e4:
    PyBuffer_Release(&raw);
e3:
    if (q)
        PyBuffer_Release(&qual);
e2:
    PyBuffer_Release(&keep);
e1:
    PyBuffer_Release(&val);
e0:
    PyBuffer_Release(&ang);
    return NULL;
}

static PyMethodDef methods[] = {
    {"nodes", nodes, METH_VARARGS, "nodes(data, n, angles, values, quality) -> None"},
    {"capsule_check", capsule_check, METH_VARARGS, "capsule_check(data, size) -> good"},
    {"capsules", capsules, METH_VARARGS,
     "capsules(kind, rows, nexts, omega, delta, low, high, last, offsets, angles, dist) -> "
     "(starts, last)"},
    {"ydlidar_walk", ydlidar_walk, METH_VARARGS,
     "ydlidar_walk(buf, pos, width, zeros) -> (starts, end, samples)"},
    {"ydlidar_decode", ydlidar_decode, METH_VARARGS,
     "ydlidar_decode(data, starts, width, table, angles, values, intensity) -> "
     "(good, cts, lsns)"},
    {"ldlidar_check", ldlidar_check, METH_VARARGS, "ldlidar_check(data) -> bytes"},
    {"ldlidar_decode", ldlidar_decode, METH_VARARGS,
     "ldlidar_decode(rows, angles, values, quality, steps, shift, range) -> (speeds, stamp)"},
    {"fa_check", fa_check, METH_VARARGS, "fa_check(data, size) -> bytes"},
    {"wraps", wraps, METH_VARARGS, "wraps(angles, first, lead, backward) -> (starts, lead)"},
    {"bin_nearest", bin_nearest, METH_VARARGS,
     "bin_nearest(angles, values, keep, quality, zero_offset, sign, res, raw, filled, counts)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_lidarfast", "The rotating lidars' decode kernels (optional).", -1,
    methods,
};

PyMODINIT_FUNC
PyInit__lidarfast(void)
{
    make_crc_table();
    return PyModule_Create(&module);
}
