/* cosim's FMI 2.0 bridge into Python: a drop-in for pythonfmu's binary (pythonfmu_export.so)
 * behind the status shim, speaking to the same Python slave classes (pythonfmu's Fmi2Slave
 * protocol: the class named in resources/slavemodule.txt, created with instance_name,
 * resources, visible and logger; do_step, get_real, ..., _get_fmu_state, the log queue).
 *
 * The algorithm (docs/fmi-bridge.md has the measurements and the reasons):
 *
 * 1. Thin calls. Each instance resolves its bound methods and its log queue once, at
 *    fmi2Instantiate, and calls them by vectorcall; value references and values travel as
 *    tuples built directly from the C arrays. The log queue's length is read before any log
 *    work. The GIL is taken per call with PyGILState_Ensure/Release, as pythonfmu does, so
 *    hosts may call from threads Python never saw (libcosim's workers).
 *
 * 2. The step path. A slave that offers `_bridge_ports()` (cosim.fmi.slave.CosimSlave does)
 *    gives its Real inputs whose only check is finiteness (value reference and store: a
 *    function, or an object and the attribute or item to set), its outputs (value
 *    reference, getter, direct feedthrough or not, type: Real, Integer or Boolean, and the
 *    item when the getter is shared: one call gives several outputs), and its step
 *    (advance, its failure handler, the time tolerance of do_step's guard).
 *    In step mode:
 *    - fmi2SetReal on such inputs with finite values stores them in a C buffer, marked
 *      pending: no Python, no GIL;
 *    - fmi2DoStep enters Python once: it stores the pending inputs and, if do_step's guard
 *      would let the step through (checked here, with the slave's time kept here too),
 *      calls advance and sets the slave's time; otherwise do_step, which refuses it. Then
 *      it calls the getters of the outputs the host asked for since the last step (a
 *      master asks for the same ones at every step), keeping the values in a C buffer:
 *      those with direct feedthrough only if the host read them, in the step before, with
 *      no input set since the step (then it reads them before it sets inputs); a shared
 *      getter fills all its outputs;
 *    - fmi2GetReal/Integer/Boolean on outputs are served from that buffer, no Python, no
 *      GIL (a Real that is not finite is refused by the thin path). An output not
 *      read since the step (asked for the first time), or one with direct feedthrough asked
 *      for while inputs are pending, is read first, after the pending inputs are stored
 *      (one Python entry for the call).
 *    Anything else goes the thin way, with the exact Python behaviour (checks, refusals,
 *    messages): a value that is not finite, a value reference the buffers do not hold, an
 *    output whose getter failed or gave a non-finite value (the slow call then refuses it
 *    with the slave's own message), other types, other modes, FMU states. Before any thin
 *    call the pending inputs are stored, and after one that may change the slave the
 *    buffered outputs are marked stale and the slave's mode and time read again, so the
 *    order of calls the slave sees is the host's order, only its stores of inputs later
 *    (they are pure stores: FMI leaves an input's effect undefined until the next get or
 *    step) and its getters earlier or for outputs not asked for (they are pure reads).
 *    Messages the eager getter calls log are dropped: the host did not ask for them.
 *
 * 3. Failures, in-band. A slave's refusal is an exception of its class's `_cosim_refusal`
 *    type (already logged by the slave); any other Exception is logged here. Either way the
 *    call the host made returns fmi2Error, and the instance stays. A BaseException that is
 *    not an Exception (KeyboardInterrupt) is logged, fails the call with fmi2Error, and a
 *    KeyboardInterrupt is handed back to the host's Python (PyErr_SetInterrupt, which does
 *    nothing where Python handles no SIGINT) as the call returns; the cores leave their
 *    state as it was. No status travels any other way.
 *    The protocol: the slave class's `_cosim_protocol` must be COSIM_PROTOCOL, or the
 *    instance is refused with a message (never a silent slower path).
 *    Messages reach the host's logger after the GIL is released, from a copy taken out of
 *    the slave's queue: a logger may call back into the instance.
 *
 * 4. The interpreter. In a Python host it is there. Elsewhere (libpython loaded globally,
 *    e.g. preloaded or by the shim) the first fmi2Instantiate initialises it and releases
 *    the GIL. It is never finalised here: the process's exit does that, and there is no
 *    C++ static to run after it (pythonfmu 0.7's exit heap corruption has no counterpart).
 *
 * One FMI instance is called by one thread at a time (FMI 2.0, 2.1.3); the buffers are the
 * instance's own, so the GIL-free paths need no lock.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2.h"

#define COSIM_PROTOCOL 1  /* as cosim.fmi.slave.PROTOCOL */

enum { FRESH, STALE, BAD };  /* a buffered output's state */
enum { REAL, INTEGER, BOOLEAN };  /* its type, as _bridge_ports numbers them */

/* The slave's methods, resolved once per instance (bound) */
enum {
    M_SETUP, M_ENTER_INIT, M_EXIT_INIT, M_DO_STEP, M_TERMINATE,
    M_GET_REAL, M_GET_INTEGER, M_GET_BOOLEAN, M_GET_STRING,
    M_SET_REAL, M_SET_INTEGER, M_SET_BOOLEAN, M_SET_STRING,
    M_GET_STATE, M_SET_STATE, N_METHODS
};
static const char *const METHOD_NAMES[N_METHODS] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
    "terminate", "get_real", "get_integer", "get_boolean", "get_string", "set_real",
    "set_integer", "set_boolean", "set_string", "_get_fmu_state", "_set_fmu_state"};

typedef struct {
    /* the host's side */
    char *instance_name;
    char *resources;  /* a folder path, decoded from the URI */
    int visible;
    fmi2CallbackFunctions functions;
    int logging_on;
    size_t n_categories;
    char **categories;
    double last_successful_time;
    int wants_to_terminate;
    /* the Python side */
    PyObject *cls, *slave, *log_queue, *method[N_METHODS];
    PyObject *refusal;  /* the slave's refusal type: an exception already logged */
    struct Message *outbox;  /* messages for the host, sent once the GIL is released */
    size_t n_outbox, outbox_capacity;
    PyObject *strings;  /* the last fmi2GetString's values, alive until the next call */
    /* the step path (empty when the slave offers no _bridge_ports) */
    long step_mode;     /* the slave's value of `mode` in step mode */
    int in_step;        /* the slave's mode, as read after the last call that may change it */
    int max_vr;         /* slot tables are indexed by value reference, 0..max_vr */
    int *input_slot, *output_slot;  /* -1: not buffered */
    size_t n_inputs, n_outputs;
    PyObject **stores, **getters;
    PyObject **store_keys;          /* NULL: stores[i] is called; else stores[i] is the
                                       object whose attribute or item this key is */
    unsigned char *store_items;     /* 1: an item, 0: an attribute */
    double *input_value, *output_value;
    unsigned char *pending, *feedthrough, *output_kind;
    unsigned char *output_state;  /* FRESH, STALE (to read) or BAD (the thin path serves it) */
    unsigned char *wanted;        /* asked for since the last step: read after the next */
    int *output_index;            /* -1, or the item of its getter's tuple (shared getters) */
    unsigned char *eager;         /* feedthrough, asked for with no input set since the
                                     step before: read with the step's outputs (the host
                                     reads it before it sets inputs) */
    unsigned char *eager_seen;    /* so asked for since the last step */
    int any_pending;
    int set_since_step;           /* an input was set since the last doStep */
    /* the step path of doStep: advance(t, h) when do_step's guard would let it through */
    PyObject *advance, *step_failed, *time_name;
    double time_tolerance;
    double time;        /* the slave's current communication point, `time` */
    int time_known;
} Bridge;

/* ---- logging ---------------------------------------------------------------------------- */
static int category_enabled(const Bridge *b, const char *category) {
    size_t i;
    if (!b->logging_on) return 0;
    if (b->n_categories == 0) return 1;
    for (i = 0; i < b->n_categories; i++)
        if (category != NULL && strcmp(b->categories[i], category) == 0) return 1;
    return 0;
}

/* As pythonfmu: only with logging on, only the categories asked for. */
static void log_message(const Bridge *b, fmi2Status status, const char *category,
                        const char *message) {
    if (b->functions.logger == NULL || !category_enabled(b, category)) return;
    b->functions.logger(b->functions.componentEnvironment, b->instance_name, status, category,
                        message);
}

typedef struct Message {
    fmi2Status status;
    char *category, *text;
} Message;

static char *copy_string(const char *s);

/* Keep a message for the host; sent by leave(), after the GIL is released. */
static void queue_message(Bridge *b, fmi2Status status, const char *category,
                          const char *text) {
    if (!category_enabled(b, category)) return;
    if (b->n_outbox == b->outbox_capacity) {
        size_t capacity = b->outbox_capacity ? 2 * b->outbox_capacity : 8;
        Message *grown = realloc(b->outbox, capacity * sizeof *grown);
        if (grown == NULL) return;
        b->outbox = grown;
        b->outbox_capacity = capacity;
    }
    b->outbox[b->n_outbox].status = status;
    b->outbox[b->n_outbox].category = copy_string(category);
    b->outbox[b->n_outbox].text = copy_string(text);
    b->n_outbox++;
}

static void log_format(Bridge *b, const char *format, ...) {
    char message[1024];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    queue_message(b, fmi2Error, "logStatusError", message);
}

/* Take the slave's queued messages into the outbox (GIL held). */
static void drain_log(Bridge *b) {
    Py_ssize_t i, n;
    if (b->log_queue == NULL || !PyList_Check(b->log_queue)) return;
    n = PyList_GET_SIZE(b->log_queue);
    if (n == 0) return;  /* the common case: nothing to do */
    for (i = 0; i < n; i++) {
        PyObject *entry = PyList_GET_ITEM(b->log_queue, i);
        PyObject *msg = PyObject_GetAttrString(entry, "msg");
        PyObject *category = PyObject_GetAttrString(entry, "category");
        PyObject *status = PyObject_GetAttrString(entry, "status");
        const char *msg_text = msg ? PyUnicode_AsUTF8(msg) : NULL;
        const char *category_text =
            (category && category != Py_None) ? PyUnicode_AsUTF8(category) : NULL;
        long status_value = status ? PyLong_AsLong(status) : (long)fmi2Error;
        if (PyErr_Occurred()) PyErr_Clear();
        if (msg_text != NULL)
            queue_message(b, (fmi2Status)status_value, category_text ? category_text : "",
                          msg_text);
        Py_XDECREF(msg);
        Py_XDECREF(category);
        Py_XDECREF(status);
    }
    PyList_SetSlice(b->log_queue, 0, n, NULL);
}

/* Send the outbox to the host (GIL not held: the logger may call this instance again, and
 * what such a call logs goes out after these). */
static void send_outbox(Bridge *b) {
    while (b->n_outbox > 0) {
        Message *messages = b->outbox;
        size_t i, n = b->n_outbox;
        b->outbox = NULL;
        b->n_outbox = b->outbox_capacity = 0;
        for (i = 0; i < n; i++) {
            if (messages[i].category != NULL && messages[i].text != NULL)
                log_message(b, messages[i].status, messages[i].category, messages[i].text);
            free(messages[i].category);
            free(messages[i].text);
        }
        free(messages);
    }
}

/* An interrupt taken from Python during this thread's call, to hand back as it returns */
static __thread int interrupted;

/* The end of a call into Python: the slave's messages taken, the GIL released, the
 * messages sent, then an interrupt handed back to the host's Python (after the logger,
 * which may be Python too: raised in there it would be lost). */
static void leave(Bridge *b, PyGILState_STATE gil) {
    drain_log(b);
    PyGILState_Release(gil);
    send_outbox(b);
    if (interrupted) {
        interrupted = 0;
        PyErr_SetInterrupt();  /* the host's KeyboardInterrupt, once this call returns */
    }
}

/* Clear an exception the bridge does not report (an eager read's): an interrupt is kept for
 * the host all the same (GIL held). */
static void clear_error(void) {
    if (PyErr_ExceptionMatches(PyExc_KeyboardInterrupt)) interrupted = 1;
    PyErr_Clear();
}

/* A Python exception escaped a method: the call is fmi2Error (GIL held). A refusal was
 * logged by the slave; anything else is logged here; an interrupt goes back to the host. */
static fmi2Status python_failed(Bridge *b, const char *what) {
    PyObject *type, *value, *traceback, *text = NULL;
    int refused, interrupt;
    PyErr_Fetch(&type, &value, &traceback);
    PyErr_NormalizeException(&type, &value, &traceback);
    refused = b->refusal != NULL && value != NULL && PyObject_IsInstance(value, b->refusal) == 1;
    interrupt = type != NULL && PyErr_GivenExceptionMatches(type, PyExc_KeyboardInterrupt);
    if (interrupt) interrupted = 1;
    if (!refused) {
        text = value ? PyObject_Str(value) : NULL;
        if (text == NULL) PyErr_Clear();
        const char *said = text ? PyUnicode_AsUTF8(text) : NULL;
        if (said == NULL) PyErr_Clear();
        log_format(b, "%s: %s: %s%s%s%s", b->instance_name, what,
                   interrupt ? "interrupted (the instance is as before the call): " : "",
                   type ? ((PyTypeObject *)type)->tp_name : "error", said && *said ? ": " : "",
                   said ? said : "");
    }
    Py_XDECREF(text);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(traceback);
    PyErr_Clear();
    return fmi2Error;
}

/* ---- the interpreter and the slave class ----------------------------------------------- */
static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER;

static void ensure_python(void) {
    pthread_mutex_lock(&python_lock);
    if (!Py_IsInitialized()) {
        Py_InitializeEx(0);
        PyEval_SaveThread();  /* the GIL is taken per call, from whatever thread */
    }
    pthread_mutex_unlock(&python_lock);
}

/* The slave class: import the module slavemodule.txt names, with the resources on sys.path
 * only while it imports (a process that loads many FMUs keeps no entry per load), and with
 * the FMU's own pythonfmu (resources/pythonfmu): a host's modules of that name (another
 * version, or none) are set aside meanwhile and put back after, so the slave is built on
 * the bundled one and the host keeps its own. The class is the one in the module that
 * speaks the bridge's protocol (`_cosim_protocol`), the most derived. Run once per
 * instance, in Python for clarity (instantiation is not a hot path). */
static const char FIND_CLASS[] =
    "def find_class(resources):\n"
    "    import importlib, os, sys\n"
    "    with open(os.path.join(resources, 'slavemodule.txt'), encoding='utf-8') as f:\n"
    "        name = f.readline().strip()\n"
    "    module = sys.modules.get(name)\n"
    "    if module is None:\n"
    "        def theirs(key):\n"
    "            return key == 'pythonfmu' or key.startswith('pythonfmu.')\n"
    "        hosts = {key: sys.modules.pop(key) for key in [k for k in sys.modules if theirs(k)]}\n"
    "        sys.path.insert(0, resources)\n"
    "        try:\n"
    "            module = importlib.import_module(name)\n"
    "        finally:\n"
    "            if resources in sys.path:\n"
    "                sys.path.remove(resources)\n"
    "            sys.path_importer_cache.pop(resources, None)\n"
    "            for key in [k for k in sys.modules if theirs(k)]:\n"
    "                del sys.modules[key]\n"
    "            sys.modules.update(hosts)\n"
    "    found = [c for c in vars(module).values() if isinstance(c, type)\n"
    "             and '_cosim_protocol' in dir(c)]\n"
    "    if not found:\n"
    "        raise ImportError(f'{name} has no slave class that speaks the cosim bridge '\n"
    "                          'protocol (a cosim.fmi.slave.CosimSlave)')\n"
    "    return max(found, key=lambda c: len(c.__mro__))\n";

static PyObject *find_class(const char *resources) {
    PyObject *globals = PyDict_New(), *code, *function, *cls = NULL;
    if (globals == NULL) return NULL;
    PyDict_SetItemString(globals, "__builtins__", PyEval_GetBuiltins());
    code = PyRun_String(FIND_CLASS, Py_file_input, globals, globals);
    Py_XDECREF(code);
    function = code ? PyDict_GetItemString(globals, "find_class") : NULL;
    if (function != NULL) cls = PyObject_CallFunction(function, "s", resources);
    Py_DECREF(globals);
    return cls;
}

/* ---- the step path's buffers ----------------------------------------------------------- */
static void free_ports(Bridge *b) {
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
static void read_ports(Bridge *b) {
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
static void mark_stale(Bridge *b, int only_feedthrough) {
    size_t i;
    for (i = 0; i < b->n_outputs; i++)
        if (!only_feedthrough || b->feedthrough[i]) b->output_state[i] = STALE;
}

/* The slave's communication point, for doStep's step path (GIL held). */
static void read_time(Bridge *b) {
    PyObject *time = b->advance ? PyObject_GetAttr(b->slave, b->time_name) : NULL;
    b->time_known = time != NULL && PyFloat_Check(time);
    if (b->time_known) b->time = PyFloat_AS_DOUBLE(time);
    Py_XDECREF(time);
    if (PyErr_Occurred()) PyErr_Clear();
}

static void read_mode(Bridge *b) {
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
static fmi2Status store_pending(Bridge *b) {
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

static void read_outputs(Bridge *b, int after_step) {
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

/* ---- thin calls ------------------------------------------------------------------------ */
/* Call method `m` with `args` (stolen, may be NULL for none); the result, or NULL with the
 * failure logged in *status. Pending inputs are stored first. (GIL held) */
static PyObject *call(Bridge *b, int m, PyObject *args, fmi2Status *status) {
    PyObject *result;
    if (m >= M_SET_REAL && m <= M_SET_STRING) b->set_since_step = 1;
    *status = store_pending(b);
    result = args ? PyObject_Call(b->method[m], args, NULL) : PyObject_CallNoArgs(b->method[m]);
    Py_XDECREF(args);
    if (result == NULL) *status = python_failed(b, METHOD_NAMES[m]);
    return result;
}

/* A call whose result is not needed, and which may change the slave; releases the GIL. */
static fmi2Status call_and_release(Bridge *b, int m, PyObject *args, PyGILState_STATE gil) {
    fmi2Status status;
    PyObject *result = call(b, m, args, &status);
    Py_XDECREF(result);
    read_mode(b);
    leave(b, gil);
    return status;
}

static fmi2Status call_and_forget(Bridge *b, int m) {
    return call_and_release(b, m, NULL, PyGILState_Ensure());
}

static PyObject *references(const fmi2ValueReference vr[], size_t n) {
    PyObject *tuple = PyTuple_New((Py_ssize_t)n);
    size_t i;
    if (tuple == NULL) return NULL;
    for (i = 0; i < n; i++) PyTuple_SET_ITEM(tuple, (Py_ssize_t)i, PyLong_FromUnsignedLong(vr[i]));
    return tuple;
}

/* ---- instances ------------------------------------------------------------------------- */
static char *copy_string(const char *s) {
    char *copy = malloc(strlen(s) + 1);
    if (copy != NULL) strcpy(copy, s);
    return copy;
}

/* The folder: the shim gives a plain path, taken as it is (it decoded the host's URI once;
 * a folder named "%41" stays "%41"). A file: URI, given to this library directly, is
 * percent-decoded. */
static char *resource_folder(const char *uri) {
    const char *p = uri;
    char *out = malloc(strlen(uri) + 1), *q = out;
    if (out == NULL) return NULL;
    if (strncmp(p, "file:", 5) != 0) {
        strcpy(out, uri);
        return out;
    }
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (strncmp(p, "file:/", 6) == 0) {
        p += 5;
    }
    while (*p) {
        unsigned hex;
        if (p[0] == '%' && p[1] && p[2] && sscanf(p + 1, "%2x", &hex) == 1) {
            *q++ = (char)hex;
            p += 3;
        } else {
            *q++ = *p++;
        }
    }
    *q = '\0';
    return out;
}

static void drop_slave(Bridge *b) {
    int m;
    free_ports(b);
    for (m = 0; m < N_METHODS; m++) Py_CLEAR(b->method[m]);
    Py_CLEAR(b->log_queue);
    Py_CLEAR(b->strings);
    Py_CLEAR(b->time_name);
    Py_CLEAR(b->slave);
}

/* Create the slave object and resolve what the calls need (GIL held); 0 on failure, and
 * then the slave there was is kept (fmi2Reset that fails leaves a working instance). */
static int make_slave(Bridge *b) {
    PyObject *args = PyTuple_New(0), *kwargs, *slave, *queue = NULL, *methods[N_METHODS] = {0};
    int m, ok;
    kwargs = Py_BuildValue("{ss,ss,sO,si}", "instance_name", b->instance_name, "resources",
                           b->resources, "logger", Py_None, "visible", b->visible);
    slave = (args && kwargs) ? PyObject_Call(b->cls, args, kwargs) : NULL;
    Py_XDECREF(args);
    Py_XDECREF(kwargs);
    ok = slave != NULL;
    for (m = 0; ok && m < N_METHODS; m++)
        ok = (methods[m] = PyObject_GetAttrString(slave, METHOD_NAMES[m])) != NULL;
    if (ok) ok = (queue = PyObject_CallMethod(slave, "_get_log_queue", NULL)) != NULL;
    if (!ok) {
        for (m = 0; m < N_METHODS; m++) Py_XDECREF(methods[m]);
        Py_XDECREF(queue);
        Py_XDECREF(slave);
        return 0;
    }
    drop_slave(b);
    b->slave = slave;
    memcpy(b->method, methods, sizeof methods);
    b->log_queue = queue;
    b->time_name = PyUnicode_InternFromString("time");
    read_ports(b);
    read_mode(b);
    return 1;
}

/* The slave class's protocol is this bridge's (GIL held)? 0 with the reason logged. */
static int speaks_protocol(Bridge *b) {
    PyObject *protocol = PyObject_GetAttrString(b->cls, "_cosim_protocol");
    long version = protocol != NULL && PyLong_Check(protocol) ? PyLong_AsLong(protocol) : -1;
    Py_XDECREF(protocol);
    if (PyErr_Occurred()) PyErr_Clear();
    if (version != COSIM_PROTOCOL) {
        log_format(b, "%s: the FMU's slave class speaks cosim bridge protocol %ld and its "
                   "binary protocol %d: the FMU's files are from two builds (rebuild it)",
                   b->instance_name, version, COSIM_PROTOCOL);
        return 0;
    }
    b->refusal = PyObject_GetAttrString(b->cls, "_cosim_refusal");
    if (b->refusal == NULL || !PyExceptionClass_Check(b->refusal)) {
        Py_CLEAR(b->refusal);
        PyErr_Clear();
        log_format(b, "%s: the FMU's slave class names no refusal type (_cosim_refusal)",
                   b->instance_name);
        return 0;
    }
    return 1;
}

static void free_bridge(Bridge *b) {
    size_t i;
    if (b == NULL) return;
    send_outbox(b);
    free(b->outbox);
    for (i = 0; i < b->n_categories; i++) free(b->categories[i]);
    free(b->categories);
    free(b->instance_name);
    free(b->resources);
    free(b);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                     fmi2String resources,
                                     const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    Bridge *b;
    PyGILState_STATE gil;
    int made;
    (void)guid;
    if (functions == NULL || name == NULL || resources == NULL) return NULL;
    b = calloc(1, sizeof *b);
    if (b == NULL) return NULL;
    b->functions = *functions;
    b->instance_name = copy_string(name);
    b->resources = resource_folder(resources);
    b->visible = visible != 0;
    b->logging_on = loggingOn != 0;
    b->last_successful_time = NAN;
    b->max_vr = -1;
    if (b->instance_name == NULL || b->resources == NULL) {
        free_bridge(b);
        return NULL;
    }
    if (type != fmi2CoSimulation) {
        log_message(b, fmi2Error, "logStatusError", "only co-simulation is supported");
        free_bridge(b);
        return NULL;
    }
    ensure_python();
    gil = PyGILState_Ensure();
    b->cls = find_class(b->resources);
    if (b->cls == NULL) {
        made = 0;
        python_failed(b, "fmi2Instantiate");
    } else {
        made = speaks_protocol(b) && make_slave(b);
        if (!made && PyErr_Occurred()) python_failed(b, "fmi2Instantiate");
    }
    drain_log(b);
    if (!made) {
        drop_slave(b);
        Py_CLEAR(b->refusal);
        Py_CLEAR(b->cls);
    }
    PyGILState_Release(gil);
    if (!made) {
        free_bridge(b);  /* sends the messages first */
        return NULL;
    }
    send_outbox(b);
    return b;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Bridge *b = c;
    PyGILState_STATE gil;
    if (b == NULL) return;
    gil = PyGILState_Ensure();
    drain_log(b);
    drop_slave(b);
    Py_CLEAR(b->refusal);
    Py_CLEAR(b->cls);
    PyGILState_Release(gil);
    free_bridge(b);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String categories[]) {
    Bridge *b = c;
    size_t i;
    for (i = 0; i < b->n_categories; i++) free(b->categories[i]);
    free(b->categories);
    b->categories = NULL;
    b->n_categories = 0;
    b->logging_on = on != 0;
    if (n > 0 && categories != NULL) {
        b->categories = calloc(n, sizeof(char *));
        if (b->categories == NULL) return fmi2Error;
        for (i = 0; i < n; i++) b->categories[i] = copy_string(categories[i]);
        b->n_categories = n;
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                      fmi2Real tolerance, fmi2Real startTime,
                                      fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Bridge *b = c;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *stop = stopTimeDefined ? PyFloat_FromDouble(stopTime) : Py_NewRef(Py_None);
    PyObject *tol = toleranceDefined ? PyFloat_FromDouble(tolerance) : Py_NewRef(Py_None);
    return call_and_release(b, M_SETUP, Py_BuildValue("(dNN)", startTime, stop, tol), gil);
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return call_and_forget(c, M_ENTER_INIT);
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return call_and_forget(c, M_EXIT_INIT);
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c) {
    return call_and_forget(c, M_TERMINATE);
}

EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    Bridge *b = c;
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil = PyGILState_Ensure();
    drain_log(b);
    if (!make_slave(b)) status = python_failed(b, "fmi2Reset");
    leave(b, gil);
    return status;
}

/* May doStep take the step path? Exactly when do_step's guard lets the step through: step
 * mode, 0 < h < inf, t at the current communication point (within the slave's tolerance). */
static int step_path_allowed(const Bridge *b, double t, double h) {
    return b->in_step && b->advance != NULL && b->time_known && h > 0 && h < INFINITY &&
           fabs(t - b->time) <= b->time_tolerance * fmax(1.0, fabs(t));
}

/* The step path: advance(t, h), then time = t + h; a failure goes to the slave's
 * _step_failed, as do_step's own would (GIL held). */
static fmi2Status advance_slave(Bridge *b, PyObject *const args[2], double t, double h) {
    fmi2Status status = fmi2OK;
    PyObject *result = PyObject_Vectorcall(b->advance, args, 2, NULL);
    if (result != NULL) {
        PyObject *end = PyFloat_FromDouble(t + h);
        if (end == NULL || PyObject_SetAttr(b->slave, b->time_name, end) < 0)
            status = python_failed(b, "do_step");
        else
            b->time = t + h;
        Py_XDECREF(end);
        Py_DECREF(result);
    } else if (PyErr_ExceptionMatches(PyExc_Exception)) {
        PyObject *type, *value, *traceback, *failed[2];
        PyErr_Fetch(&type, &value, &traceback);
        PyErr_NormalizeException(&type, &value, &traceback);
        failed[0] = args[0];
        failed[1] = value ? value : Py_None;
        result = PyObject_Vectorcall(b->step_failed, failed, 2, NULL);
        if (result == NULL) status = python_failed(b, "do_step");
        Py_XDECREF(result);
        Py_XDECREF(type);
        Py_XDECREF(value);
        Py_XDECREF(traceback);
    } else {
        status = python_failed(b, "do_step");
    }
    return status;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Bridge *b = c;
    fmi2Status status;
    PyObject *args[2], *result;
    int accepted = 0, in_step = b->in_step;
    PyGILState_STATE gil = PyGILState_Ensure();
    (void)noSetPrior;
    status = store_pending(b);
    args[0] = PyFloat_FromDouble(t);
    args[1] = PyFloat_FromDouble(h);
    if (args[0] == NULL || args[1] == NULL) {
        status = python_failed(b, "do_step");
    } else if (step_path_allowed(b, t, h)) {
        fmi2Status stepped = advance_slave(b, args, t, h);
        if (stepped != fmi2OK) status = stepped;
        accepted = 1;  /* as do_step's: a failure is the shim's flag, or an error status */
    } else {
        result = PyObject_Vectorcall(b->method[M_DO_STEP], args, 2, NULL);
        if (result == NULL) {
            status = python_failed(b, "do_step");
        } else {
            accepted = PyObject_IsTrue(result) == 1;
            Py_DECREF(result);
        }
        read_time(b);
    }
    Py_XDECREF(args[0]);
    Py_XDECREF(args[1]);
    b->set_since_step = 0;
    if (in_step) {  /* a refused step changed nothing; reading again is harmless */
        mark_stale(b, 0);
        memcpy(b->eager, b->eager_seen, b->n_outputs);
        memset(b->eager_seen, 0, b->n_outputs);
        /* not the feedthrough outputs the host reads only after it sets inputs */
        read_outputs(b, 1);
        memset(b->wanted, 0, b->n_outputs);  /* from now on, what the host asks for again */
    } else {
        read_mode(b);
    }
    leave(b, gil);
    if (status != fmi2OK) return status;
    if (accepted) {
        b->last_successful_time = t + h;
        return fmi2OK;
    }
    b->last_successful_time = t;
    b->wants_to_terminate = 1;
    return fmi2Discard;
}

/* ---- values ---------------------------------------------------------------------------- */
/* Are these outputs of this type all buffered (then they are wanted from now on)? *stale:
 * some must be read first (after storing the pending inputs, which feedthrough sees). */
static int outputs_buffered(Bridge *b, const fmi2ValueReference vr[], size_t n, int kind,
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

static int serve_outputs(const Bridge *b, const fmi2ValueReference vr[], size_t n, int kind,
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
static int get_buffered(Bridge *b, const fmi2ValueReference vr[], size_t n, int kind,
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

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              fmi2Real value[]) {
    Bridge *b = c;
    fmi2Status status;
    PyObject *result;
    PyGILState_STATE gil;
    size_t i;
    if (get_buffered(b, vr, n, REAL, value)) return fmi2OK;
    gil = PyGILState_Ensure();
    result = call(b, M_GET_REAL, Py_BuildValue("(N)", references(vr, n)), &status);
    for (i = 0; result != NULL && i < n; i++) {
        PyObject *item = PySequence_GetItem(result, (Py_ssize_t)i);
        value[i] = item ? PyFloat_AsDouble(item) : NAN;
        Py_XDECREF(item);
    }
    if (result != NULL && PyErr_Occurred()) status = python_failed(b, "get_real's result");
    Py_XDECREF(result);
    leave(b, gil);
    return status;
}

#define GET_NUMBERS(NAME, TYPE, METHOD, KIND, CONVERT)                                       \
    EXPORT fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t n,         \
                           TYPE value[]) {                                                   \
        Bridge *b = c;                                                                       \
        fmi2Status status;                                                                   \
        size_t i;                                                                            \
        PyGILState_STATE gil;                                                                \
        if (get_buffered(b, vr, n, KIND, value)) return fmi2OK;                              \
        gil = PyGILState_Ensure();                                                           \
        PyObject *result = call(b, METHOD, Py_BuildValue("(N)", references(vr, n)), &status); \
        for (i = 0; result != NULL && i < n; i++) {                                          \
            PyObject *item = PySequence_GetItem(result, (Py_ssize_t)i);                      \
            value[i] = item ? (TYPE)CONVERT(item) : 0;                                       \
            Py_XDECREF(item);                                                                \
        }                                                                                    \
        if (result != NULL && PyErr_Occurred()) status = python_failed(b, #METHOD);          \
        Py_XDECREF(result);                                                                  \
        leave(b, gil);                                                                       \
        return status;                                                                       \
    }

GET_NUMBERS(fmi2GetInteger, fmi2Integer, M_GET_INTEGER, INTEGER, PyLong_AsLong)
GET_NUMBERS(fmi2GetBoolean, fmi2Boolean, M_GET_BOOLEAN, BOOLEAN, PyObject_IsTrue)

EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                fmi2String value[]) {
    Bridge *b = c;
    fmi2Status status;
    size_t i;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *result = call(b, M_GET_STRING, Py_BuildValue("(N)", references(vr, n)), &status);
    Py_CLEAR(b->strings);
    if (result != NULL) {
        b->strings = PyTuple_New((Py_ssize_t)n);  /* the UTF-8 bytes the host points into */
        for (i = 0; b->strings != NULL && i < n; i++) {
            PyObject *item = PySequence_GetItem(result, (Py_ssize_t)i);
            PyObject *bytes = item ? PyUnicode_AsUTF8String(item) : NULL;
            Py_XDECREF(item);
            value[i] = bytes ? PyBytes_AS_STRING(bytes) : "";
            PyTuple_SET_ITEM(b->strings, (Py_ssize_t)i, bytes ? bytes : Py_NewRef(Py_None));
        }
        if (PyErr_Occurred()) status = python_failed(b, "get_string's result");
        Py_DECREF(result);
    }
    leave(b, gil);
    return status;
}

/* fmi2SetReal: finite values for buffered inputs, in step mode, wait in the buffer. */
static int buffer_inputs(Bridge *b, const fmi2ValueReference vr[], size_t n,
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

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real value[]) {
    Bridge *b = c;
    PyObject *values;
    PyGILState_STATE gil;
    size_t i;
    if (buffer_inputs(b, vr, n, value)) return fmi2OK;
    gil = PyGILState_Ensure();
    values = PyTuple_New((Py_ssize_t)n);
    for (i = 0; values != NULL && i < n; i++)
        PyTuple_SET_ITEM(values, (Py_ssize_t)i, PyFloat_FromDouble(value[i]));
    return call_and_release(b, M_SET_REAL, Py_BuildValue("(NN)", references(vr, n), values),
                            gil);
}

#define SET_VALUES(NAME, TYPE, METHOD, MAKE)                                                 \
    EXPORT fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t n,         \
                           const TYPE value[]) {                                             \
        PyObject *values;                                                                    \
        size_t i;                                                                            \
        PyGILState_STATE gil = PyGILState_Ensure();                                          \
        values = PyTuple_New((Py_ssize_t)n);                                                 \
        for (i = 0; values != NULL && i < n; i++)                                            \
            PyTuple_SET_ITEM(values, (Py_ssize_t)i, MAKE(value[i]));                         \
        return call_and_release(c, METHOD, Py_BuildValue("(NN)", references(vr, n), values), \
                                gil);                                                        \
    }

SET_VALUES(fmi2SetInteger, fmi2Integer, M_SET_INTEGER, PyLong_FromLong)
SET_VALUES(fmi2SetBoolean, fmi2Boolean, M_SET_BOOLEAN, PyBool_FromLong)
SET_VALUES(fmi2SetString, fmi2String, M_SET_STRING, PyUnicode_FromString)

/* ---- FMU states: the slave's Python objects, owned by the host until freed -------------- */
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Bridge *b = c;
    fmi2Status status;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *result = call(b, M_GET_STATE, NULL, &status);
    if (result != NULL) {
        if (*state != NULL) Py_DECREF((PyObject *)*state);  /* FMI: overwrite a given state */
        *state = result;
    }
    leave(b, gil);
    return status;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Bridge *b = c;
    PyGILState_STATE gil;
    PyObject *args;
    if (state == NULL) return fmi2Error;
    gil = PyGILState_Ensure();
    args = PyTuple_Pack(1, (PyObject *)state);
    return call_and_release(b, M_SET_STATE, args, gil);
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    PyGILState_STATE gil;
    (void)c;
    if (state == NULL || *state == NULL) return fmi2OK;
    gil = PyGILState_Ensure();
    Py_DECREF((PyObject *)*state);
    PyGILState_Release(gil);
    *state = NULL;
    return fmi2OK;
}

/* The state's bytes from the class's _fmu_state_to_bytes (GIL held); NULL on failure. */
static PyObject *state_bytes(Bridge *b, fmi2FMUstate state) {
    PyObject *bytes = PyObject_CallMethod(b->cls, "_fmu_state_to_bytes", "(O)",
                                          (PyObject *)state);
    if (bytes != NULL && !PyBytes_Check(bytes)) {
        Py_DECREF(bytes);
        PyErr_SetString(PyExc_TypeError, "_fmu_state_to_bytes did not return bytes");
        bytes = NULL;
    }
    return bytes;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    Bridge *b = c;
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil;
    PyObject *bytes;
    if (state == NULL) return fmi2Error;
    gil = PyGILState_Ensure();
    bytes = state_bytes(b, state);
    if (bytes == NULL) status = python_failed(b, "_fmu_state_to_bytes");
    else *size = (size_t)PyBytes_GET_SIZE(bytes);
    Py_XDECREF(bytes);
    leave(b, gil);
    return status;
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte data[],
                                        size_t size) {
    Bridge *b = c;
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil;
    PyObject *bytes;
    if (state == NULL) return fmi2Error;
    gil = PyGILState_Ensure();
    bytes = state_bytes(b, state);
    if (bytes == NULL) {
        status = python_failed(b, "_fmu_state_to_bytes");
    } else if ((size_t)PyBytes_GET_SIZE(bytes) > size) {
        log_format(b, "%s: fmi2SerializeFMUstate: %zu bytes given, the state needs %zd",
                   b->instance_name, size, PyBytes_GET_SIZE(bytes));
        status = fmi2Error;
    } else {
        memcpy(data, PyBytes_AS_STRING(bytes), (size_t)PyBytes_GET_SIZE(bytes));
    }
    Py_XDECREF(bytes);
    leave(b, gil);
    return status;
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size,
                                          fmi2FMUstate *state) {
    Bridge *b = c;
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *result = PyObject_CallMethod(b->cls, "_fmu_state_from_bytes", "(y#)", data,
                                           (Py_ssize_t)size);
    if (result == NULL) {
        status = python_failed(b, "_fmu_state_from_bytes");
    } else {
        if (*state != NULL) Py_DECREF((PyObject *)*state);
        *state = result;
    }
    leave(b, gil);
    return status;
}

/* ---- what pythonfmu does not support either --------------------------------------------- */
static fmi2Status unsupported(fmi2Component c, const char *what) {
    log_format(c, "%s: %s is not supported", ((Bridge *)c)->instance_name, what);
    return fmi2Error;
}

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                               size_t nu, const fmi2ValueReference z[],
                                               size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                              size_t n, const fmi2Integer order[],
                                              const fmi2Real v[]) {
    (void)vr, (void)n, (void)order, (void)v;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                               size_t n, const fmi2Integer order[],
                                               fmi2Real v[]) {
    (void)vr, (void)n, (void)order, (void)v;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)k, (void)v;
    return unsupported(c, "fmi2GetStatus");
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k != fmi2LastSuccessfulTime) return unsupported(c, "this fmi2GetRealStatus kind");
    *v = ((Bridge *)c)->last_successful_time;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)k, (void)v;
    return unsupported(c, "fmi2GetIntegerStatus");
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    if (k != fmi2Terminated) return unsupported(c, "this fmi2GetBooleanStatus kind");
    *v = ((Bridge *)c)->wants_to_terminate;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)k, (void)v;
    return unsupported(c, "fmi2GetStringStatus");
}
