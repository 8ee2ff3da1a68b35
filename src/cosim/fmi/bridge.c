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
#include "bridge.h"
#include "uri.h"

static const char *const METHOD_NAMES[N_METHODS] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
    "terminate", "get_real", "get_integer", "get_boolean", "get_string", "set_real",
    "set_integer", "set_boolean", "set_string", "_get_fmu_state", "_set_fmu_state"};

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
 * instance, in Python for clarity (instantiation is not a hot path). sys.modules is read
 * from snapshots (list(...) copies it without letting another thread run: a Dask worker's
 * threads import while a task instantiates, and iterating the live dict then raised
 * "dictionary changed size during iteration"), and the setting-aside holds a process-wide
 * lock, so two instances made at once in two threads do not take each other's modules
 * for the host's. */
static const char FIND_CLASS[] =
    "def find_class(resources):\n"
    "    import os, sys, threading\n"
    "    with open(os.path.join(resources, 'slavemodule.txt'), encoding='utf-8') as f:\n"
    "        name = f.readline().strip()\n"
    "    lock = sys.__dict__.setdefault('_cosim_find_class_lock', threading.RLock())\n"
    "    with lock:\n"
    "        module = sys.modules.get(name)\n"
    "        if module is None:\n"
    "            module = import_aside(name, resources)\n"
    "    found = [c for c in list(vars(module).values()) if isinstance(c, type)\n"
    "             and '_cosim_protocol' in dir(c)]\n"
    "    if not found:\n"
    "        raise ImportError(f'{name} has no slave class that speaks the cosim bridge '\n"
    "                          'protocol (a cosim.fmi.slave.CosimSlave)')\n"
    "    return max(found, key=lambda c: len(c.__mro__))\n"
    "\n"
    "def import_aside(name, resources):\n"
    "    import importlib, sys\n"
    "    def theirs(key):\n"
    "        return key == 'pythonfmu' or key.startswith('pythonfmu.')\n"
    "    hosts = {key: sys.modules.pop(key) for key in list(sys.modules) if theirs(key)}\n"
    "    sys.path.insert(0, resources)\n"
    "    try:\n"
    "        return importlib.import_module(name)\n"
    "    finally:\n"
    "        if resources in sys.path:\n"
    "            sys.path.remove(resources)\n"
    "        sys.path_importer_cache.pop(resources, None)\n"
    "        for key in [k for k in list(sys.modules) if theirs(k)]:\n"
    "            sys.modules.pop(key, None)\n"
    "        sys.modules.update(hosts)\n";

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

/* The folder: the shim gives a plain path, taken as it is (it decoded the host's URI once;
 * a folder named "%41" stays "%41"). A file: URI, given to this library directly, goes
 * through the one decoder (uri.c). */
static char *resource_folder(const char *uri, char *why, size_t size) {
    if (strncmp(uri, "file:", 5) == 0) return cosim_resource_folder(uri, why, size);
    return copy_string(uri);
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
    if (ok && b->standard != 2) {  /* its messages in that standard's words */
        PyObject *told = PyObject_CallMethod(slave, "_use_fmi_standard", "i", b->standard);
        ok = told != NULL;
        Py_XDECREF(told);
    }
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

/* fmi2Instantiate, for an instance of FMI `standard` (2, or 3 behind the FMI 3 face, which
 * calls this: the slave's and the bridge's messages then name FMI 3's calls and types). */
EXPORT fmi2Component cosim_bridge_instantiate(fmi2String name, fmi2Type type,
                                              fmi2String guid, fmi2String resources,
                                              const fmi2CallbackFunctions *functions,
                                              fmi2Boolean visible, fmi2Boolean loggingOn,
                                              int standard) {
    Bridge *b;
    PyGILState_STATE gil;
    char why[PATH_MAX + 256] = "cannot read the resource location";
    int made;
    (void)guid;
    if (functions == NULL || name == NULL || resources == NULL) return NULL;
    b = calloc(1, sizeof *b);
    if (b == NULL) return NULL;
    b->functions = *functions;
    b->standard = standard == 3 ? 3 : 2;
    b->instance_name = copy_string(name);
    b->resources = resource_folder(resources, why, sizeof why);
    b->visible = visible != 0;
    b->logging_on = loggingOn != 0;
    b->last_successful_time = NAN;
    b->max_vr = -1;
    if (b->instance_name == NULL || b->resources == NULL) {
        if (b->resources == NULL) log_message(b, fmi2Error, "logStatusError", why);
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

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                     fmi2String resources,
                                     const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    return cosim_bridge_instantiate(name, type, guid, resources, functions, visible,
                                    loggingOn, 2);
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

#define GET_NUMBERS(NAME, TYPE, METHOD, KIND, CONVERT, WHAT)                                     \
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
        if (result != NULL && PyErr_Occurred()) status = python_failed(b, WHAT);            \
        Py_XDECREF(result);                                                                  \
        leave(b, gil);                                                                       \
        return status;                                                                       \
    }

GET_NUMBERS(fmi2GetInteger, fmi2Integer, M_GET_INTEGER, INTEGER, PyLong_AsLong,
            "get_integer's result")
GET_NUMBERS(fmi2GetBoolean, fmi2Boolean, M_GET_BOOLEAN, BOOLEAN, PyObject_IsTrue,
            "get_boolean's result")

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
    if (bytes == NULL)
        status = python_failed(b, b->standard == 3 ? "fmi3SerializedFMUStateSize"
                                                   : "_fmu_state_to_bytes");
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
        status = python_failed(b, b->standard == 3 ? "fmi3SerializeFMUState"
                                                   : "_fmu_state_to_bytes");
    } else if ((size_t)PyBytes_GET_SIZE(bytes) > size) {
        log_format(b, "%s: %s: %zu bytes given, the state needs %zd", b->instance_name,
                   standard_word(b, "fmi2SerializeFMUstate"), size,
                   PyBytes_GET_SIZE(bytes));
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

/* The slave's current communication point (its `time`): the FMI 3 face's independent
 * variable. Kept here after every call that may change it (read_time), else read. */
EXPORT fmi2Status cosim_bridge_time(fmi2Component c, fmi2Real *value) {
    Bridge *b = c;
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil;
    PyObject *time;
    if (b->time_known) {
        *value = b->time;
        return fmi2OK;
    }
    gil = PyGILState_Ensure();
    time = PyObject_GetAttr(b->slave, b->time_name);
    *value = time ? PyFloat_AsDouble(time) : NAN;
    if (time == NULL || PyErr_Occurred()) status = python_failed(b, "time");
    Py_XDECREF(time);
    leave(b, gil);
    return status;
}

/* The slave's FMI mode (slave.py's INSTANTIATED .. TERMINATED, 0 .. 3): the FMI 3 face
 * keeps its own mode and reads this one after a restored FMU state, which carries it. */
EXPORT fmi2Status cosim_bridge_mode(fmi2Component c, fmi2Integer *value) {
    Bridge *b = c;
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *mode = PyObject_GetAttrString(b->slave, "mode");
    *value = mode && PyLong_Check(mode) ? (fmi2Integer)PyLong_AsLong(mode) : -1;
    if (mode == NULL || PyErr_Occurred()) status = python_failed(b, "mode");
    Py_XDECREF(mode);
    leave(b, gil);
    return status;
}
