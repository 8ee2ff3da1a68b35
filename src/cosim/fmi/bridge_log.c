/* The bridge's messages for the host, Python failures returned in-band, interrupts handed
 * back (bridge.h). */
#include "bridge.h"

/* ---- logging ---------------------------------------------------------------------------- */
int category_enabled(const Bridge *b, const char *category) {
    size_t i;
    if (!b->logging_on) return 0;
    if (b->n_categories == 0) return 1;
    for (i = 0; i < b->n_categories; i++)
        if (category != NULL && strcmp(b->categories[i], category) == 0) return 1;
    return 0;
}

/* As pythonfmu: only with logging on, only the categories asked for. */
void log_message(const Bridge *b, fmi2Status status, const char *category,
                        const char *message) {
    if (b->functions.logger == NULL || !category_enabled(b, category)) return;
    b->functions.logger(b->functions.componentEnvironment, b->instance_name, status, category,
                        message);
}


/* Keep a message for the host; sent by leave(), after the GIL is released. */
void queue_message(Bridge *b, fmi2Status status, const char *category,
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

void log_format(Bridge *b, const char *format, ...) {
    char message[1024];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    queue_message(b, fmi2Error, "logStatusError", message);
}

/* Take the slave's queued messages into the outbox (GIL held). */
void drain_log(Bridge *b) {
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
void send_outbox(Bridge *b) {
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
__thread int cosim_interrupted;

/* The end of a call into Python: the slave's messages taken, the GIL released, the
 * messages sent, then an interrupt handed back to the host's Python (after the logger,
 * which may be Python too: raised in there it would be lost). */
void leave(Bridge *b, PyGILState_STATE gil) {
    drain_log(b);
    PyGILState_Release(gil);
    send_outbox(b);
    if (cosim_interrupted) {
        cosim_interrupted = 0;
        PyErr_SetInterrupt();  /* the host's KeyboardInterrupt, once this call returns */
    }
}

/* Clear an exception the bridge does not report (an eager read's): an interrupt is kept for
 * the host all the same (GIL held). */
void clear_error(void) {
    if (PyErr_ExceptionMatches(PyExc_KeyboardInterrupt)) cosim_interrupted = 1;
    PyErr_Clear();
}

/* The words of the messages behind the FMI 3 face: what a failure names (a slave's method,
 * an FMI 2 call, what the bridge was doing) -> the FMI 3 call the host made (slave.py's
 * FMI3_WORDS are the slave's own). An FMI 2 instance's messages keep the words on the
 * left; a word not here is the same in both. */
static const char *const FMI3_WORDS[][2] = {
    {"setup_experiment", "fmi3EnterInitializationMode"},
    {"enter_initialization_mode", "fmi3EnterInitializationMode"},
    {"exit_initialization_mode", "fmi3ExitInitializationMode"},
    {"do_step", "fmi3DoStep"}, {"terminate", "fmi3Terminate"},
    {"get_real", "fmi3GetFloat64"}, {"get_integer", "fmi3GetInt32"},
    {"get_boolean", "fmi3GetBoolean"}, {"get_string", "fmi3GetString"},
    {"set_real", "fmi3SetFloat64"}, {"set_integer", "fmi3SetInt32"},
    {"set_boolean", "fmi3SetBoolean"}, {"set_string", "fmi3SetString"},
    {"_get_fmu_state", "fmi3GetFMUState"}, {"_set_fmu_state", "fmi3SetFMUState"},
    {"get_real's result", "fmi3GetFloat64's result"},
    {"get_integer's result", "fmi3GetInt32's result"},
    {"get_boolean's result", "fmi3GetBoolean's result"},
    {"get_string's result", "fmi3GetString's result"},
    {"fmi2Instantiate", "fmi3InstantiateCoSimulation"}, {"fmi2Reset", "fmi3Reset"},
    {"fmi2SerializeFMUstate", "fmi3SerializeFMUState"},
    {"_fmu_state_from_bytes", "fmi3DeserializeFMUState"},
    {"time", "fmi3GetFloat64 of time"}, {"mode", "fmi3SetFMUState's mode"},
};

const char *standard_word(const Bridge *b, const char *word) {
    size_t k;
    if (b->standard != 3) return word;
    for (k = 0; k < sizeof FMI3_WORDS / sizeof FMI3_WORDS[0]; k++)
        if (strcmp(word, FMI3_WORDS[k][0]) == 0) return FMI3_WORDS[k][1];
    return word;
}

/* A Python exception escaped a method: the call is fmi2Error (GIL held). A refusal was
 * logged by the slave; anything else is logged here, naming `what` in the instance's
 * standard's words; an interrupt goes back to the host. */
fmi2Status python_failed(Bridge *b, const char *what) {
    PyObject *type, *value, *traceback, *text = NULL;
    int refused, interrupt;
    PyErr_Fetch(&type, &value, &traceback);
    PyErr_NormalizeException(&type, &value, &traceback);
    refused = b->refusal != NULL && value != NULL && PyObject_IsInstance(value, b->refusal) == 1;
    interrupt = type != NULL && PyErr_GivenExceptionMatches(type, PyExc_KeyboardInterrupt);
    if (interrupt) cosim_interrupted = 1;
    if (!refused) {
        text = value ? PyObject_Str(value) : NULL;
        if (text == NULL) PyErr_Clear();
        const char *said = text ? PyUnicode_AsUTF8(text) : NULL;
        if (said == NULL) PyErr_Clear();
        log_format(b, "%s: %s: %s%s%s%s", b->instance_name, standard_word(b, what),
                   interrupt ? "cosim_interrupted (the instance is as before the call): " : "",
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

char *copy_string(const char *s) {
    char *copy = malloc(strlen(s) + 1);
    if (copy != NULL) strcpy(copy, s);
    return copy;
}
