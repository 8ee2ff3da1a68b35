/* cosim's FMI 2.0 bridge into Python: the instance (Bridge) and what its parts share.
 *   bridge.c       the FMI 2 functions, the slave class and instances, thin calls
 *   bridge_log.c   messages for the host, Python failures in-band, interrupts
 *   bridge_step.c  the step path's buffers (inputs kept in C, outputs read with the step)
 * (docs/fmi-bridge.md has the algorithm and the measurements) */
#ifndef COSIM_BRIDGE_H
#define COSIM_BRIDGE_H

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

#define COSIM_PROTOCOL 2  /* as cosim.fmi.slave.PROTOCOL */

enum { FRESH, STALE, BAD };  /* a buffered output's state */
enum { REAL, INTEGER, BOOLEAN };  /* its type, as _bridge_ports numbers them */

/* The slave's methods, resolved once per instance (bound) */
enum {
    M_SETUP, M_ENTER_INIT, M_EXIT_INIT, M_DO_STEP, M_TERMINATE,
    M_GET_REAL, M_GET_INTEGER, M_GET_BOOLEAN, M_GET_STRING,
    M_SET_REAL, M_SET_INTEGER, M_SET_BOOLEAN, M_SET_STRING,
    M_GET_STATE, M_SET_STATE, N_METHODS
};

typedef struct Bridge {
    /* the host's side */
    char *instance_name;
    char *resources;  /* a folder path, decoded from the URI */
    int standard;     /* 2, or 3 behind the FMI 3 face: the words of the messages */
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


typedef struct Message {
    fmi2Status status;
    char *category, *text;
} Message;

/* An interrupt taken from Python during this thread's call, to hand back as it returns */
extern __thread int cosim_interrupted;

int category_enabled(const Bridge *b, const char *category);
void log_message(const Bridge *b, fmi2Status status, const char *category, const char *message);
void queue_message(Bridge *b, fmi2Status status, const char *category, const char *text);
void log_format(Bridge *b, const char *format, ...);
void drain_log(Bridge *b);
void send_outbox(Bridge *b);
void leave(Bridge *b, PyGILState_STATE gil);
void clear_error(void);
fmi2Status python_failed(Bridge *b, const char *what);
const char *standard_word(const Bridge *b, const char *word);
char *copy_string(const char *s);
void free_ports(Bridge *b);
void read_ports(Bridge *b);
void mark_stale(Bridge *b, int only_feedthrough);
void read_time(Bridge *b);
void read_mode(Bridge *b);
fmi2Status store_pending(Bridge *b);
void read_outputs(Bridge *b, int after_step);
int outputs_buffered(Bridge *b, const fmi2ValueReference vr[], size_t n, int kind, int *stale);
int serve_outputs(const Bridge *b, const fmi2ValueReference vr[], size_t n, int kind, void *value);
int get_buffered(Bridge *b, const fmi2ValueReference vr[], size_t n, int kind, void *value);
int buffer_inputs(Bridge *b, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]);

#endif
