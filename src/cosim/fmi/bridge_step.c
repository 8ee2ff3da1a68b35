/* The step path's buffers (bridge.h): Real inputs kept in C until the slave needs them,
 * outputs read with the step and served from C. */
#include "bridge.h"

/* ---- the step path's buffers ----------------------------------------------------------- */
void free_ports(Bridge *b) {
    size_t i;
    for (i = 0; i < b->n_inputs; i++) {
        Py_XDECREF(b->stores[i]);
        Py_XDECREF(b->store_keys[i]);
    }
    for (i = 0; i < b->n_outputs; i++) Py_XDECREF(b->getters[i]);
    free(b->input_slot);
    free(b->output_slot);
    free(b->stores);
    free(b->store_keys);
    free(b->store_items);
    free(b->getters);
    free(b->input_value);
    free(b->output_value);
    free(b->pending);
    free(b->output_state);
    free(b->wanted);
    free(b->feedthrough);
    free(b->output_kind);
    free(b->output_index);
    free(b->eager);
    free(b->eager_seen);
    Py_CLEAR(b->advance);
    Py_CLEAR(b->step_failed);
    b->output_index = NULL;
    b->eager = b->eager_seen = NULL;
    b->time_known = b->set_since_step = 0;
    b->input_slot = b->output_slot = NULL;
    b->stores = b->getters = b->store_keys = NULL;
    b->store_items = NULL;
    b->input_value = b->output_value = NULL;
    b->pending = b->output_state = b->wanted = b->feedthrough = b->output_kind = NULL;
    b->n_inputs = b->n_outputs = 0;
    b->max_vr = -1;
    b->any_pending = b->in_step = 0;
}

/* Read `_bridge_ports()`: (step mode, ((vr, store), ...), ((vr, getter, feedthrough, kind,
 * index), ...)[, (advance, step_failed, time tolerance)]).
 * A slave without it, or with a table this code cannot read, takes the thin path only. */
void read_ports(Bridge *b) {
    PyObject *ports, *inputs, *outputs, *stepper = NULL;
    Py_ssize_t i, n_in, n_out;
    int max_vr = -1, ok = 1;
    free_ports(b);
    if (!PyObject_HasAttrString(b->slave, "_bridge_ports")) return;
    ports = PyObject_CallMethod(b->slave, "_bridge_ports", NULL);
    if (ports == NULL || !PyArg_ParseTuple(ports, "lO!O!|O!", &b->step_mode, &PyTuple_Type,
                                           &inputs, &PyTuple_Type, &outputs, &PyTuple_Type,
                                           &stepper)) {
        PyErr_Clear();
        Py_XDECREF(ports);
        return;
    }
    if (stepper != NULL && PyArg_ParseTuple(stepper, "OOd", &b->advance, &b->step_failed,
                                            &b->time_tolerance)) {
        Py_INCREF(b->advance);
        Py_INCREF(b->step_failed);
    } else {
        b->advance = b->step_failed = NULL;
        PyErr_Clear();
    }
    n_in = PyTuple_GET_SIZE(inputs);
    n_out = PyTuple_GET_SIZE(outputs);
    for (i = 0; i < n_in + n_out; i++) {
        PyObject *row = PyTuple_GET_ITEM(i < n_in ? inputs : outputs, i < n_in ? i : i - n_in);
        long vr = PyTuple_Check(row) ? PyLong_AsLong(PyTuple_GET_ITEM(row, 0)) : -1;
        if (vr < 0 || vr > 1000000) ok = 0;
        else if (vr > max_vr) max_vr = (int)vr;
    }
    if (PyErr_Occurred()) { PyErr_Clear(); ok = 0; }
    if (!ok) { Py_DECREF(ports); return; }
    b->max_vr = max_vr;
    b->input_slot = malloc(sizeof(int) * (size_t)(max_vr + 1));
    b->output_slot = malloc(sizeof(int) * (size_t)(max_vr + 1));
    b->stores = calloc((size_t)n_in + 1, sizeof(PyObject *));
    b->store_keys = calloc((size_t)n_in + 1, sizeof(PyObject *));
    b->store_items = calloc((size_t)n_in + 1, 1);
    b->getters = calloc((size_t)n_out + 1, sizeof(PyObject *));
    b->input_value = calloc((size_t)n_in + 1, sizeof(double));
    b->output_value = calloc((size_t)n_out + 1, sizeof(double));
    b->pending = calloc((size_t)n_in + 1, 1);
    b->output_state = malloc((size_t)n_out + 1);
    b->wanted = calloc((size_t)n_out + 1, 1);
    b->output_kind = calloc((size_t)n_out + 1, 1);
    b->feedthrough = calloc((size_t)n_out + 1, 1);
    b->output_index = calloc((size_t)n_out + 1, sizeof(int));
    b->eager = calloc((size_t)n_out + 1, 1);
    b->eager_seen = calloc((size_t)n_out + 1, 1);
    for (i = 0; i <= max_vr; i++) b->input_slot[i] = b->output_slot[i] = -1;
    for (i = 0; i < n_in; i++) {
        PyObject *row = PyTuple_GET_ITEM(inputs, i);
        b->input_slot[PyLong_AsLong(PyTuple_GET_ITEM(row, 0))] = (int)i;
        b->stores[i] = Py_NewRef(PyTuple_GET_ITEM(row, 1));
        if (PyTuple_GET_SIZE(row) > 3) {  /* (vr, object, key, item): a plain store */
            b->store_keys[i] = Py_NewRef(PyTuple_GET_ITEM(row, 2));
            b->store_items[i] = (unsigned char)PyObject_IsTrue(PyTuple_GET_ITEM(row, 3));
        }
    }
    b->n_inputs = (size_t)n_in;
    for (i = 0; i < n_out; i++) {
        PyObject *row = PyTuple_GET_ITEM(outputs, i);
        b->output_slot[PyLong_AsLong(PyTuple_GET_ITEM(row, 0))] = (int)i;
        b->getters[i] = PyTuple_GET_ITEM(row, 1);
        Py_INCREF(b->getters[i]);
        b->feedthrough[i] = (unsigned char)PyObject_IsTrue(PyTuple_GET_ITEM(row, 2));
        b->output_kind[i] = (unsigned char)(PyTuple_GET_SIZE(row) > 3
                                            ? PyLong_AsLong(PyTuple_GET_ITEM(row, 3)) : REAL);
        b->output_index[i] = PyTuple_GET_SIZE(row) > 4
                                 ? (int)PyLong_AsLong(PyTuple_GET_ITEM(row, 4)) : -1;
        b->output_state[i] = STALE;
    }
    b->n_outputs = (size_t)n_out;
    Py_DECREF(ports);
}

/* After a call that may have changed the slave: is it in step mode? (GIL held) */
void mark_stale(Bridge *b, int only_feedthrough) {
    size_t i;
    for (i = 0; i < b->n_outputs; i++)
        if (!only_feedthrough || b->feedthrough[i]) b->output_state[i] = STALE;
}

/* The slave's communication point, for doStep's step path (GIL held). */
void read_time(Bridge *b) {
    PyObject *time = b->advance ? PyObject_GetAttr(b->slave, b->time_name) : NULL;
    b->time_known = time != NULL && PyFloat_Check(time);
    if (b->time_known) b->time = PyFloat_AS_DOUBLE(time);
    Py_XDECREF(time);
    if (PyErr_Occurred()) PyErr_Clear();
}

void read_mode(Bridge *b) {
    PyObject *mode;
    mark_stale(b, 0);
    if (b->max_vr < 0) return;
    mode = PyObject_GetAttrString(b->slave, "mode");
    b->in_step = mode != NULL && PyLong_Check(mode) && PyLong_AsLong(mode) == b->step_mode;
    Py_XDECREF(mode);
    if (PyErr_Occurred()) PyErr_Clear();
    read_time(b);
}

/* Store the pending inputs in the slave, in slot order (GIL held). */
fmi2Status store_pending(Bridge *b) {
    size_t i;
    fmi2Status status = fmi2OK;
    if (!b->any_pending) return fmi2OK;
    for (i = 0; i < b->n_inputs; i++) {
        PyObject *value, *result;
        if (!b->pending[i]) continue;
        b->pending[i] = 0;
        value = PyFloat_FromDouble(b->input_value[i]);
        if (value == NULL || b->store_keys[i] == NULL) {
            result = value ? PyObject_CallOneArg(b->stores[i], value) : NULL;
        } else {
            int failed = b->store_items[i]
                             ? PyObject_SetItem(b->stores[i], b->store_keys[i], value)
                             : PyObject_SetAttr(b->stores[i], b->store_keys[i], value);
            result = failed ? NULL : Py_NewRef(Py_None);
        }
        Py_XDECREF(value);
        if (result == NULL) status = python_failed(b, "storing an input");
        Py_XDECREF(result);
    }
    b->any_pending = 0;
    mark_stale(b, 1);  /* outputs with direct feedthrough may have changed */
    return status;
}

/* A getter's result as get_real (float), _get (int, bool) convert it, held in a double
 * (exact for any fmi2Integer); NAN if it cannot be converted (GIL held). */
static double converted(PyObject *result, int kind) {
    if (kind == REAL) return PyFloat_AsDouble(result);
    if (kind == BOOLEAN) {
        int truth = PyObject_IsTrue(result);
        return truth < 0 ? NAN : truth;
    } else {
        PyObject *whole = PyNumber_Long(result);
        long value = whole ? PyLong_AsLong(whole) : 0;
        Py_XDECREF(whole);
        return (whole == NULL || PyErr_Occurred() || value < INT_MIN || value > INT_MAX)
                   ? NAN : (double)value;
    }
}

/* Read the stale outputs the host wants from the slave (GIL held). A getter that fails or
 * gives a non-finite value leaves its slot to the thin path (BAD); what getters log here is
 * dropped (the thin path logs it if the host asks for that output). */
static void keep_output(Bridge *b, size_t i, PyObject *result) {
    double value = result != NULL ? converted(result, b->output_kind[i]) : NAN;
    if (PyErr_Occurred()) {  /* not a number: the thin path refuses it with the reason */
        value = NAN;
        clear_error();
    }
    b->output_value[i] = value;
    b->output_state[i] = isfinite(value) ? FRESH : BAD;
}

/* A shared getter's outputs, all of them from one call: those not asked for too, as they
 * come for free and are as current as the others (GIL held). */
static void read_shared(Bridge *b, PyObject *getter) {
    size_t j;
    PyObject *result = PyObject_CallNoArgs(getter);
    if (result != NULL && !PyTuple_Check(result)) Py_CLEAR(result);
    if (PyErr_Occurred()) clear_error();
    for (j = 0; j < b->n_outputs; j++) {
        int index = b->output_index[j];
        if (b->getters[j] != getter || b->output_state[j] != STALE) continue;
        keep_output(b, j, result != NULL && index < PyTuple_GET_SIZE(result)
                              ? PyTuple_GET_ITEM(result, index) : NULL);
    }
    Py_XDECREF(result);
}

void read_outputs(Bridge *b, int after_step) {
    size_t i;
    Py_ssize_t queued = b->log_queue && PyList_Check(b->log_queue)
                            ? PyList_GET_SIZE(b->log_queue) : 0;
    for (i = 0; i < b->n_outputs; i++) {
        if (!b->wanted[i] || b->output_state[i] != STALE) continue;
        if (after_step && b->feedthrough[i] && !b->eager[i]) continue;
        if (b->output_index[i] < 0) {
            PyObject *result = PyObject_CallNoArgs(b->getters[i]);
            keep_output(b, i, result);
            Py_XDECREF(result);
        } else {
            read_shared(b, b->getters[i]);
        }
    }
    if (b->log_queue && PyList_Check(b->log_queue) && PyList_GET_SIZE(b->log_queue) > queued)
        PyList_SetSlice(b->log_queue, queued, PyList_GET_SIZE(b->log_queue), NULL);
}

/* ---- values ---------------------------------------------------------------------------- */
/* Are these outputs of this type all buffered (then they are wanted from now on)? *stale:
 * some must be read first (after storing the pending inputs, which feedthrough sees). */
int outputs_buffered(Bridge *b, const fmi2ValueReference vr[], size_t n, int kind,
                            int *stale) {
    size_t i;
    *stale = 0;
    for (i = 0; i < n; i++) {
        int slot = vr[i] <= (unsigned)b->max_vr ? b->output_slot[vr[i]] : -1;
        if (slot < 0 || b->output_kind[slot] != kind) return 0;
        b->wanted[slot] = 1;
        if (b->feedthrough[slot] && !b->set_since_step) b->eager_seen[slot] = 1;
        if (b->output_state[slot] == STALE || (b->any_pending && b->feedthrough[slot]))
            *stale = 1;
    }
    return 1;
}

int serve_outputs(const Bridge *b, const fmi2ValueReference vr[], size_t n, int kind,
                         void *value) {
    size_t i;
    for (i = 0; i < n; i++)
        if (b->output_state[b->output_slot[vr[i]]] != FRESH) return 0;
    for (i = 0; i < n; i++) {
        double v = b->output_value[b->output_slot[vr[i]]];
        if (kind == REAL) ((fmi2Real *)value)[i] = v;
        else ((int *)value)[i] = (int)v;  /* fmi2Integer and fmi2Boolean are both int */
    }
    return 1;
}

/* The step path of the getters: 1 if the values were served from the buffer. */
int get_buffered(Bridge *b, const fmi2ValueReference vr[], size_t n, int kind,
                        void *value) {
    int stale, served = 0;
    PyGILState_STATE gil;
    if (!b->in_step || !outputs_buffered(b, vr, n, kind, &stale)) return 0;
    if (!stale) return serve_outputs(b, vr, n, kind, value);
    gil = PyGILState_Ensure();
    if (store_pending(b) == fmi2OK) {
        read_outputs(b, 0);
        served = serve_outputs(b, vr, n, kind, value);
    }
    leave(b, gil);
    return served;
}

/* fmi2SetReal: finite values for buffered inputs, in step mode, wait in the buffer. */
int buffer_inputs(Bridge *b, const fmi2ValueReference vr[], size_t n,
                         const fmi2Real value[]) {
    size_t i;
    if (!b->in_step) return 0;
    for (i = 0; i < n; i++)  /* all checked before any is kept: a refused call keeps none */
        if (vr[i] > (unsigned)b->max_vr || b->input_slot[vr[i]] < 0 || !isfinite(value[i]))
            return 0;
    for (i = 0; i < n; i++) {
        int slot = b->input_slot[vr[i]];
        b->input_value[slot] = value[i];
        b->pending[slot] = 1;
    }
    if (n > 0) b->any_pending = b->set_since_step = 1;
    return 1;
}

