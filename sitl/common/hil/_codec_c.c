/* Compiled framing of the HIL codec (sitl.common.hil.codec): MAVLink 2 frame building and
 * datagram splitting with the CRC-16/MCRF4XX check, the two per-frame costs of the 400 Hz
 * HIL link in both processes.
 *
 * Optional: built by setup.py with optional=True. Without it the codec runs its pure-Python
 * framing, which stays the reference: tests/test_hil_codec_fast.py checks both give the same
 * bytes and the same decoded messages.
 *
 *   frame(payload, seq, sysid, compid, msgid, crc_extra) -> bytes
 *       the complete unsigned MAVLink 2 frame of a packed payload: trailing zero bytes
 *       truncated (at least one byte kept), 10-byte header without flags, CRC over header
 *       (without the magic), payload and CRC_EXTRA. ValueError when seq, sysid, compid or
 *       crc_extra is outside 0..255 or msgid outside 0..2**24-1 (as the Python path).
 *
 *   split(data, crc_extras) -> list[(msgid, sysid, compid, payload)] | None
 *       the frames of one datagram when it is *exactly* a run of CRC-valid MAVLink 2 frames
 *       (unsigned or signed, no unknown incompat flags, every message id in the dict
 *       crc_extras: msgid -> CRC_EXTRA); None for anything else (the caller's general scan
 *       then does the error accounting). payload: the frame's payload bytes as sent
 *       (possibly zero-truncated), without the checksum and signature.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

static uint16_t crc_acc(uint16_t crc, const uint8_t *p, Py_ssize_t n)
{
    while (n-- > 0) {
        uint8_t tmp = (uint8_t)(*p++ ^ (uint8_t)(crc & 0xFF));
        tmp = (uint8_t)(tmp ^ (uint8_t)(tmp << 4));
        crc = (uint16_t)((crc >> 8) ^ ((uint16_t)tmp << 8) ^ ((uint16_t)tmp << 3) ^ (tmp >> 4));
    }
    return crc;
}

static int as_range(PyObject *o, long lo, long hi, const char *what, long *out)
{
    long v = PyLong_AsLong(o);
    if (v == -1 && PyErr_Occurred())
        return -1;
    if (v < lo || v > hi) {
        PyErr_Format(PyExc_ValueError, "%s %ld out of range %ld..%ld", what, v, lo, hi);
        return -1;
    }
    *out = v;
    return 0;
}

static PyObject *codec_frame(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    (void)mod;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "frame(payload, seq, sysid, compid, msgid, crc_extra)");
        return NULL;
    }
    if (!PyBytes_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "payload must be bytes");
        return NULL;
    }
    long seq, sysid, compid, msgid, extra;
    if (as_range(args[1], 0, 255, "seq", &seq) || as_range(args[2], 0, 255, "sysid", &sysid)
        || as_range(args[3], 0, 255, "compid", &compid)
        || as_range(args[4], 0, 0xFFFFFF, "msgid", &msgid)
        || as_range(args[5], 0, 255, "crc_extra", &extra))
        return NULL;
    const uint8_t *p = (const uint8_t *)PyBytes_AS_STRING(args[0]);
    Py_ssize_t plen = PyBytes_GET_SIZE(args[0]);
    if (plen > 255) {
        PyErr_SetString(PyExc_ValueError, "payload longer than 255 bytes");
        return NULL;
    }
    while (plen > 1 && p[plen - 1] == 0)
        plen--;
    static const uint8_t zero = 0;
    if (plen == 0) { /* an empty payload is sent as one zero byte, as b"".rstrip() or b"\0" */
        p = &zero;
        plen = 1;
    }
    PyObject *out = PyBytes_FromStringAndSize(NULL, 12 + plen);
    if (out == NULL)
        return NULL;
    uint8_t *o = (uint8_t *)PyBytes_AS_STRING(out);
    o[0] = 0xFD;
    o[1] = (uint8_t)plen;
    o[2] = 0;
    o[3] = 0;
    o[4] = (uint8_t)seq;
    o[5] = (uint8_t)sysid;
    o[6] = (uint8_t)compid;
    o[7] = (uint8_t)(msgid & 0xFF);
    o[8] = (uint8_t)((msgid >> 8) & 0xFF);
    o[9] = (uint8_t)(msgid >> 16);
    memcpy(o + 10, p, (size_t)plen);
    uint8_t e = (uint8_t)extra;
    uint16_t crc = crc_acc(0xFFFF, o + 1, 9 + plen);
    crc = crc_acc(crc, &e, 1);
    o[10 + plen] = (uint8_t)(crc & 0xFF);
    o[11 + plen] = (uint8_t)(crc >> 8);
    return out;
}

static PyObject *codec_split(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    (void)mod;
    if (nargs != 2 || !PyDict_Check(args[1])) {
        PyErr_SetString(PyExc_TypeError, "split(data: bytes, crc_extras: dict)");
        return NULL;
    }
    Py_buffer view;
    if (PyObject_GetBuffer(args[0], &view, PyBUF_SIMPLE) < 0)
        return NULL;
    const uint8_t *d = (const uint8_t *)view.buf;
    Py_ssize_t n = view.len, pos = 0;
    PyObject *crc_extras = args[1];
    PyObject *list = PyList_New(0);
    if (list == NULL) {
        PyBuffer_Release(&view);
        return NULL;
    }
    if (n == 0)
        goto reject;
    while (pos < n) {
        if (n - pos < 12 || d[pos] != 0xFD || (d[pos + 2] & 0xFE))
            goto reject;
        Py_ssize_t plen = d[pos + 1];
        Py_ssize_t flen = 12 + plen + ((d[pos + 2] & 1) ? 13 : 0);
        if (pos + flen > n)
            goto reject;
        long msgid = (long)d[pos + 7] | ((long)d[pos + 8] << 8) | ((long)d[pos + 9] << 16);
        PyObject *key = PyLong_FromLong(msgid);
        if (key == NULL)
            goto error;
        PyObject *ex = PyDict_GetItemWithError(crc_extras, key); /* borrowed */
        Py_DECREF(key);
        if (ex == NULL) {
            if (PyErr_Occurred())
                goto error;
            goto reject;
        }
        long extra = PyLong_AsLong(ex);
        if (extra == -1 && PyErr_Occurred())
            goto error;
        uint8_t e = (uint8_t)extra;
        uint16_t crc = crc_acc(0xFFFF, d + pos + 1, 9 + plen);
        crc = crc_acc(crc, &e, 1);
        Py_ssize_t end = pos + 10 + plen;
        if (crc != (uint16_t)(d[end] | (d[end + 1] << 8)))
            goto reject;
        PyObject *item = Py_BuildValue("(lii y#)", msgid, (int)d[pos + 5], (int)d[pos + 6],
                                       (const char *)(d + pos + 10), plen);
        if (item == NULL)
            goto error;
        if (PyList_Append(list, item) < 0) {
            Py_DECREF(item);
            goto error;
        }
        Py_DECREF(item);
        pos += flen;
    }
    PyBuffer_Release(&view);
    return list;
reject:
    PyBuffer_Release(&view);
    Py_DECREF(list);
    Py_RETURN_NONE;
error:
    PyBuffer_Release(&view);
    Py_DECREF(list);
    return NULL;
}

static PyMethodDef codec_methods[] = {
    {"frame", (PyCFunction)(void (*)(void))codec_frame, METH_FASTCALL,
     "frame(payload, seq, sysid, compid, msgid, crc_extra) -> bytes: one MAVLink 2 frame"},
    {"split", (PyCFunction)(void (*)(void))codec_split, METH_FASTCALL,
     "split(data, crc_extras) -> list of (msgid, sysid, compid, payload), or None"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef codec_module = {
    PyModuleDef_HEAD_INIT, "_codec_c",
    "Compiled MAVLink 2 framing of the HIL codec (see sitl.common.hil.codec).", -1, codec_methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__codec_c(void)
{
    return PyModule_Create(&codec_module);
}
