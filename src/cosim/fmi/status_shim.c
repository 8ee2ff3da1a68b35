/* FMI 2.0 entry library of the project's FMUs, in front of pythonfmu's binary.
 *
 * pythonfmu 0.7 alone works only inside a Python process, crashes on resource paths with
 * characters it does not decode, logs nothing unless the host turned logging on, turns
 * every Python exception into fmi2Fatal and trusts every FMU state pointer. This library
 * is the FMU's binary; pythonfmu's is beside it as pythonfmu_export.so. At instantiate:
 *
 * 1. The resource location is decoded as RFC 3986 / RFC 8089 say (file: scheme, empty or
 *    "localhost" authority, percent-escapes, UTF-8); if the decoded folder does not exist
 *    but the raw text names one (a host that did not escape its path), that is used. A
 *    location naming no folder is refused with a message. pythonfmu gets a plain path
 *    (it only turns "%20" into spaces and then fails on the rest: an empty module name,
 *    a NULL class, a segfault). A path holding "%20" itself reaches it through
 *    /proc/self/fd/N, a handle on the FMU's folder kept open for the instance.
 * 2. Python: if the process runs one (Py_IsInitialized found by dlsym), it is used as is.
 *    Otherwise the interpreter recorded at build (resources/cosim_python.txt), or the one
 *    named by COSIM_FMU_PYTHON (a python executable or a venv; its record comes from
 *    running fmu_python.py with it), is started: its libpython dlopen'd RTLD_GLOBAL (so
 *    pythonfmu and extension modules such as numpy resolve against it), then an isolated
 *    configuration (the host's PYTHON* variables ignored, UTF-8 mode, no signal handlers,
 *    no locale change, home = the record's base prefix), then the GIL released.
 *    pythonfmu then finds Python initialised and leaves it alone.
 * 3. fmu_python.prepare (resources/fmu_python.py) adds the record's site-packages, checks
 *    the FMU's requirements import, and forgets bundled modules imported from another
 *    extraction. Any failure: NULL, and one message to the host's logger saying what was
 *    looked for, what is missing, what to set.
 * 4. The bridge into Python is loaded: cosim's (cosim_bridge.so, bridge.c) unless the
 *    environment says COSIM_FMU_BRIDGE=pythonfmu (pythonfmu's binary, pythonfmu_export.so,
 *    kept for comparison); read once, when the first instance loads it; any other value
 *    is refused with a message. It is instantiated with logging on and this library's
 *    logger: error and fatal messages always reach the host's logger, others as the
 *    host's loggingOn flag and fmi2SetDebugLogging categories say.
 *
 * Every later call is forwarded, and its status is the bridge's, returned in-band: no
 * status travels any other way (the bridge returns fmi2Error for a refusal, bridge.c).
 * The GUID the host gives must be the FMU's (resources/cosim_guid.txt, written by the
 * build from the model description), or the instance is refused.
 *
 * FMU states: the host gets this library's own handles: tokens from a process-wide
 * counter, never reused (an address malloc hands out again would make a freed handle
 * valid again), registered per instance. A handle not in the instance's registry (another
 * FMU's state, a freed or garbage one) is refused with fmi2Error and a message, never
 * passed to Python. fmi2FreeFMUstate sets the caller's pointer to NULL; a NULL state is a
 * no-op.
 *
 * Nothing is written to the host's stdout or stderr.
 *
 * The C layer, one file per job (the bridge's are bridge.h's):
 *   status_shim.c     this file: the FMI 2 functions of the entry library, the instance,
 *                     the GUID check, loading the bridge
 *   uri.c             the one decoder of resource locations
 *   python_start.c    Python in any host: the process's own, or the record's started
 *   state_registry.c  the FMU states handed out, as tokens
 *   files.c           reading the FMU's own files and records
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "files.h"
#include "fmi2.h"
#include "python_start.h"
#include "state_registry.h"
#include "uri.h"

/* This file is also the core of the FMI 3 entry library (status_shim3.c), compiled there
 * with COSIM_FMI3 and its fmi2 functions hidden: the names its messages give the host's
 * calls, where its bridge is, how a resource location reads, and the logger's text are
 * then FMI 3's (docs/fmi3.md). */
#ifdef COSIM_FMI3
#define BINARIES "x86_64-linux"
#define RESOURCE_FOLDER cosim_resource_path /* a native path, not a URI */
#define CALL_INSTANTIATE "fmi3InstantiateCoSimulation"
#define CALL_DEBUG_LOGGING "fmi3SetDebugLogging"
#define CALL_GET_STATE "fmi3GetFMUState"
#define CALL_SET_STATE "fmi3SetFMUState"
#define CALL_FREE_STATE "fmi3FreeFMUState"
#define CALL_STATE_SIZE "fmi3SerializedFMUStateSize"
#define CALL_SERIALIZE "fmi3SerializeFMUState"
#define CALL_DESERIALIZE "fmi3DeserializeFMUState"
#else
#define BINARIES "linux64"
#define RESOURCE_FOLDER cosim_resource_folder
#define CALL_INSTANTIATE "fmi2Instantiate"
#define CALL_DEBUG_LOGGING "fmi2SetDebugLogging"
#define CALL_GET_STATE "fmi2GetFMUstate"
#define CALL_SET_STATE "fmi2SetFMUstate"
#define CALL_FREE_STATE "fmi2FreeFMUstate"
#define CALL_STATE_SIZE "fmi2SerializedFMUstateSize"
#define CALL_SERIALIZE "fmi2SerializeFMUstate"
#define CALL_DESERIALIZE "fmi2DeSerializeFMUstate"
#endif


typedef struct {
    void *inner; /* pythonfmu's component */
    char *name;
    fmi2CallbackFunctions host;      /* the host's callbacks */
    fmi2CallbackFunctions forwarded; /* given to pythonfmu: our logger, this instance */
    int logging_on;
    size_t n_categories;
    char **categories;
    CosimStates states; /* the registry of states handed out */
    int folder; /* an open handle on the FMU's folder (the /proc/self/fd route), or -1 */
} Instance;

static void *inner;
static int inner_is_pythonfmu;
#define GUID_RECORD "cosim_guid.txt"

/* ---- messages ------------------------------------------------------------------------ */

static char *format(const char *fmt, va_list args) {
    va_list copy;
    int n;
    char *text;
    va_copy(copy, args);
    n = vsnprintf(NULL, 0, fmt, copy);
    va_end(copy);
    if (n < 0 || (text = malloc((size_t)n + 1)) == NULL) return NULL;
    vsnprintf(text, (size_t)n + 1, fmt, args);
    return text;
}

/* The text as a format string that prints as itself: FMI loggers take a printf format,
 * many hosts (FMPy among them) print it as it is, and paths may hold '%'. Each '%' is
 * doubled: a printf host prints the text, a literal one shows "%%". */
static char *as_format(const char *text) {
#ifdef COSIM_FMI3
    return strdup(text); /* FMI 3's logMessage takes plain text, not a format */
#else
    size_t n = strlen(text), percents = 0, k;
    char *out, *o;
    for (k = 0; k < n; k++) percents += text[k] == '%';
    if ((out = malloc(n + percents + 1)) == NULL) return NULL;
    for (k = 0, o = out; k < n; k++) {
        *o++ = text[k];
        if (text[k] == '%') *o++ = '%';
    }
    *o = '\0';
    return out;
#endif
}

static void to_host(const fmi2CallbackFunctions *host, fmi2String name, fmi2Status status,
                    fmi2String category, const char *text) {
    char *escaped = as_format(text);
    host->logger(host->componentEnvironment, name ? name : "", status, category,
                 escaped ? escaped : "(cosim FMU: out of memory for a message)");
    free(escaped);
}

/* A message of the shim itself, to the host's logger. */
static void say(const fmi2CallbackFunctions *host, fmi2String name, fmi2Status status,
                const char *fmt, ...) {
    va_list args;
    char *text;
    if (host == NULL || host->logger == NULL) return;
    va_start(args, fmt);
    text = format(fmt, args);
    va_end(args);
    to_host(host, name, status, status >= fmi2Error ? "logStatusError" : "logAll",
            text ? text : fmt);
    free(text);
}

static int wanted(const Instance *self, fmi2String category) {
    size_t k;
    if (!self->logging_on) return 0;
    if (self->n_categories == 0) return 1;
    for (k = 0; k < self->n_categories; k++)
        if (category != NULL && strcmp(category, self->categories[k]) == 0) return 1;
    return 0;
}

/* pythonfmu's messages: errors always reach the host, the rest as the host asked.
 * pythonfmu passes the message as the format with no arguments: it is text (a '%' in it
 * would make a printf host read arguments that are not there). */
static void forward_log(fmi2ComponentEnvironment environment, fmi2String name,
                        fmi2Status status, fmi2String category, fmi2String message, ...) {
    Instance *self = environment;
    if (self == NULL || self->host.logger == NULL) return;
    if (status < fmi2Error && !wanted(self, category)) return;
    to_host(&self->host, name, status, category, message ? message : "");
}

/* ---- pythonfmu's library ------------------------------------------------------------- */

/* pythonfmu 0.7 corrupts the heap when its library is finalised at process exit: exit()
 * first runs the C++ static destructor of its shared_ptr<PyState> (freeing the state),
 * then its __attribute__((destructor)) assigns nullptr to that destroyed pointer, which
 * decrements the count inside the freed block (valgrind: invalid access 8 bytes inside a
 * freed 128-byte block, in finalizePythonInterpreter). Glibc finds the damage later, in
 * an unrelated free ("corrupted double-linked list", seen in libgfortran's fini). It hits
 * every pythonfmu library still loaded at exit, and dlclose does not always unload one
 * (the first one loaded in a process stays). Releasing the state first, through
 * pythonfmu's own finalizePythonInterpreter, leaves both destructors nothing to do. */
static void release_python_state(void) {
    void (*finalize)(void);
    if (inner == NULL) return;
    finalize = (void (*)(void))dlsym(inner, "finalizePythonInterpreter");
    if (finalize != NULL) finalize();
}

/* Unload pythonfmu's library with this one, as the host would without the shim: left
 * loaded, copies of it pile up and crash the host at exit. */
__attribute__((destructor)) static void unload_inner(void) {
    release_python_state();
    if (inner != NULL) dlclose(inner);
    inner = NULL;
}

/* The bridge's file name, from COSIM_FMU_BRIDGE (docs/fmi-bridge.md); NULL if unknown. */
static const char *inner_name(void) {
    const char *choice = getenv("COSIM_FMU_BRIDGE");
    if (choice == NULL || *choice == '\0' || strcmp(choice, "cosim") == 0)
        return "cosim_bridge.so";
#ifdef COSIM_FMI3
    return NULL; /* pythonfmu's binary speaks FMI 2 only: not in an FMI 3 FMU */
#endif
    if (strcmp(choice, "pythonfmu") == 0) return "pythonfmu_export.so";
    return NULL;
}

/* Loads the bridge into Python (once Python is there), from the FMU's own binaries folder
 * beside the resources the host gave (a host may run this library from a copy elsewhere);
 * NULL with the reason in `why`. */
static void *load_inner(const char *resources, char *why, size_t size) {
    char path[PATH_MAX];
    const char *file = inner_name();
    if (inner != NULL) return inner;
    if (file == NULL) {
        snprintf(why, size, "COSIM_FMU_BRIDGE=%s: set it to cosim (the default)%s",
                 getenv("COSIM_FMU_BRIDGE"),
#ifdef COSIM_FMI3
                 " (an FMI 3 FMU has cosim's bridge only)"
#else
                 " or pythonfmu"
#endif
                 );
        return NULL;
    }
    if (snprintf(path, sizeof path, "%s/../binaries/" BINARIES "/%s", resources, file) >=
        (int)sizeof path) {
        snprintf(why, size, "the FMU's folder \"%s\" is too long a path", resources);
        return NULL;
    }
    inner_is_pythonfmu = strcmp(file, "pythonfmu_export.so") == 0;
    inner = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (inner == NULL) {
        snprintf(why, size, "cannot load %s: %s", path, dlerror());
        return NULL;
    }
    atexit(release_python_state); /* runs before pythonfmu's static destructor */
    return inner;
}

static void *inner_symbol(const char *name) { return inner ? dlsym(inner, name) : NULL; }

/* Is `guid` this FMU's (the build's record of its model description's)? NULL, or why not. */
static char *guid_problem(const char *resources, const char *guid) {
    char *recorded = cosim_read_file(resources, GUID_RECORD), *problem = NULL, *end;
    if (recorded == NULL) {
        if (asprintf(&problem, "the FMU's %s/" GUID_RECORD " is missing", resources) < 0)
            problem = NULL;
        return problem;
    }
    for (end = recorded + strlen(recorded); end > recorded && (end[-1] == '\n' ||
                                                               end[-1] == '\r'); end--)
        end[-1] = '\0';
    if (guid == NULL || strcmp(guid, recorded) != 0) {
        if (asprintf(&problem, "the GUID \"%.80s\" given at " CALL_INSTANTIATE " is not this FMU's "
                     "(\"%s\", in its modelDescription.xml): the host mixed up two FMUs",
                     guid ? guid : "(none)", recorded) < 0)
            problem = NULL;
    }
    free(recorded);
    return problem;
}

/* ---- instances ----------------------------------------------------------------------- */

static void free_instance(Instance *self) {
    size_t k;
    if (self->folder >= 0) close(self->folder);
    for (k = 0; k < self->n_categories; k++) free(self->categories[k]);
    free(self->categories);
    free(self->states.states);
    free(self->name);
    free(self);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                     fmi2String location,
                                     const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
#ifdef COSIM_FMI3
    /* cosim's bridge told that the instance is FMI 3's: its messages name FMI 3's calls */
    fmi2Component (*target)(fmi2String, fmi2Type, fmi2String, fmi2String,
                            const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean, int);
#else
    fmi2Component (*target)(fmi2String, fmi2Type, fmi2String, fmi2String,
                            const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
#endif
    char why[PATH_MAX * 3 + 256], *resources = NULL, *given = NULL, *refusal = NULL;
    char *record = NULL;
    int loaded;
    Instance *self;
    if (functions == NULL || functions->logger == NULL) return NULL; /* FMI requires both */
    self = calloc(1, sizeof *self);
    if (self == NULL) return NULL;
    self->folder = -1;
    self->name = strdup(name ? name : "");
    self->host = *functions;
    self->forwarded = *functions;
    self->forwarded.logger = forward_log;
    self->forwarded.componentEnvironment = self;
    self->logging_on = loggingOn;
    resources = RESOURCE_FOLDER(location, why, sizeof why);
    if (resources == NULL) goto refused;
    refusal = cosim_ensure_python(resources, &record);
    if (refusal == NULL) refusal = cosim_prepare(resources, record ? record : "");
    if (refusal != NULL) {
        say(&self->host, name, fmi2Error, "cosim FMU: %s", refusal);
        goto failed;
    }
    if ((refusal = guid_problem(resources, guid)) != NULL) {
        say(&self->host, name, fmi2Error, "cosim FMU: %s", refusal);
        goto failed;
    }
    pthread_mutex_lock(&cosim_python_lock); /* instances may be created on several threads */
    loaded = load_inner(resources, why, sizeof why) != NULL;
    pthread_mutex_unlock(&cosim_python_lock);
    if (!loaded) goto refused;
#ifdef COSIM_FMI3
    target = (fmi2Component(*)(fmi2String, fmi2Type, fmi2String, fmi2String,
                               const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean, int))
        inner_symbol("cosim_bridge_instantiate");
#else
    target = (fmi2Component(*)(fmi2String, fmi2Type, fmi2String, fmi2String,
                               const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean))
        inner_symbol("fmi2Instantiate");
#endif
    /* cosim's bridge takes the folder as it is; pythonfmu's decodes "%20" in it */
    given = inner_is_pythonfmu ? cosim_path_for_pythonfmu(resources, &self->folder)
                               : strdup(resources);
    if (target == NULL || given == NULL) {
        snprintf(why, sizeof why, "cannot hand the resource folder \"%s\" to the bridge",
                 resources);
        goto refused;
    }
#ifdef COSIM_FMI3
    self->inner = target(name, type, guid, given, &self->forwarded, visible, fmi2True, 3);
#else
    self->inner = target(name, type, guid, given, &self->forwarded, visible, fmi2True);
#endif
    if (self->inner == NULL) goto failed; /* the bridge logged why */
    free(resources);
    free(given);
    free(record);
    return self;
refused:
    say(&self->host, name, fmi2Error, "cosim FMU: %s", why);
failed:
    free(resources);
    free(given);
    free(record);
    free(refusal);
    free_instance(self);
    return NULL;
}

static fmi2Status free_inner_state(Instance *self, void *inner_state) {
    fmi2Status (*target)(fmi2Component, fmi2FMUstate *) =
        (fmi2Status(*)(fmi2Component, fmi2FMUstate *))inner_symbol("fmi2FreeFMUstate");
    return target ? target(self->inner, &inner_state) : fmi2Fatal;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *self = c;
    void (*target)(fmi2Component) = (void (*)(fmi2Component))inner_symbol("fmi2FreeInstance");
    if (self == NULL) return;
    while (self->states.n > 0) {
        CosimState *state = self->states.states[self->states.n - 1];
        free_inner_state(self, state->inner);
        cosim_forget_state(&self->states, state);
    }
    if (target != NULL) target(self->inner);
    free_instance(self);
}

static int refuse_state(Instance *self, const char *call, const void *state) {
    say(&self->host, self->name, fmi2Error,
        "%s: %p is not an FMU state this instance handed out (another FMU's, freed, or "
        "corrupted); refused", call, state);
    return fmi2Error;
}

#define INNER(c) (((Instance *)(c))->inner)

/* A forwarded call: the bridge's status, as it returned it. */
#define DEFINE_FORWARD(QUALIFIER, FUNCTION, SYMBOL, PARAMS, ARGS)                           \
    QUALIFIER fmi2Status FUNCTION PARAMS {                                                   \
        static fmi2Status(*target) PARAMS;                                                   \
        if (c == NULL) return fmi2Error;                                                     \
        if (target == NULL) target = (fmi2Status(*) PARAMS)inner_symbol(SYMBOL);             \
        if (target == NULL) return fmi2Fatal;                                                \
        return target ARGS;                                                                  \
    }
#define FORWARD(NAME, PARAMS, ARGS) DEFINE_FORWARD(EXPORT, NAME, #NAME, PARAMS, ARGS)
/* pythonfmu's state calls, for the exported ones below, which check the registry first */
#define INNER_CALL(NAME, PARAMS, ARGS) DEFINE_FORWARD(static, inner_##NAME, #NAME, PARAMS, ARGS)

/* The slave's time, for the FMI 3 face's independent variable: cosim's bridge only (never
 * exported: the FMI 3 face calls it). */
fmi2Status cosim_entry_time(fmi2Component c, fmi2Real *value) {
    static fmi2Status (*target)(fmi2Component, fmi2Real *);
    if (c == NULL || value == NULL) return fmi2Error;
    if (target == NULL)
        target = (fmi2Status(*)(fmi2Component, fmi2Real *))inner_symbol("cosim_bridge_time");
    return target ? target(INNER(c), value) : fmi2Error;
}

/* The slave's FMI mode (0 instantiated .. 3 terminated), for the FMI 3 face after a
 * restored state: cosim's bridge only, never exported. */
fmi2Status cosim_entry_mode(fmi2Component c, fmi2Integer *value) {
    static fmi2Status (*target)(fmi2Component, fmi2Integer *);
    if (c == NULL || value == NULL) return fmi2Error;
    if (target == NULL)
        target = (fmi2Status(*)(fmi2Component, fmi2Integer *))inner_symbol("cosim_bridge_mode");
    return target ? target(INNER(c), value) : fmi2Error;
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String categories[]) {
    Instance *self = c;
    char **copies = NULL;
    size_t k;
    if (self == NULL) return fmi2Error;
    if (n > 0 && categories == NULL) {
        say(&self->host, self->name, fmi2Error, CALL_DEBUG_LOGGING ": %zu categories, no list", n);
        return fmi2Error;
    }
    if (n > 0 && (copies = calloc(n, sizeof *copies)) == NULL) return fmi2Error;
    for (k = 0; k < n; k++) copies[k] = strdup(categories[k] ? categories[k] : "");
    for (k = 0; k < self->n_categories; k++) free(self->categories[k]);
    free(self->categories);
    self->categories = copies;
    self->n_categories = n;
    self->logging_on = on; /* pythonfmu keeps logging everything to us */
    return fmi2OK;
}

FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol,
                              fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop),
        (INNER(c), tolDefined, tol, start, stopDefined, stop))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (INNER(c)))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (INNER(c)))
FORWARD(fmi2Terminate, (fmi2Component c), (INNER(c)))
FORWARD(fmi2Reset, (fmi2Component c), (INNER(c)))
FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]),
        (INNER(c), vr, n, v))
FORWARD(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2Integer v[]), (INNER(c), vr, n, v))
FORWARD(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2Boolean v[]), (INNER(c), vr, n, v))
FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                        fmi2String v[]), (INNER(c), vr, n, v))
FORWARD(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                      const fmi2Real v[]), (INNER(c), vr, n, v))
FORWARD(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2Integer v[]), (INNER(c), vr, n, v))
FORWARD(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2Boolean v[]), (INNER(c), vr, n, v))
FORWARD(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                        const fmi2String v[]), (INNER(c), vr, n, v))
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                       const fmi2ValueReference z[], size_t nz,
                                       const fmi2Real dv[], fmi2Real dz[]),
        (INNER(c), u, nu, z, nz, dv, dz))
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer order[], const fmi2Real v[]),
        (INNER(c), vr, n, order, v))
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], fmi2Real v[]),
        (INNER(c), vr, n, order, v))
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior),
        (INNER(c), t, h, noSetPrior))
FORWARD(fmi2CancelStep, (fmi2Component c), (INNER(c)))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (INNER(c), k, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v),
        (INNER(c), k, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v),
        (INNER(c), k, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v),
        (INNER(c), k, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v),
        (INNER(c), k, v))

/* ---- FMU states ---------------------------------------------------------------------- */

INNER_CALL(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (INNER(c), s))
INNER_CALL(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (INNER(c), s))
INNER_CALL(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size),
           (INNER(c), s, size))
INNER_CALL(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size),
           (INNER(c), s, b, size))
INNER_CALL(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size,
                                     fmi2FMUstate *s), (INNER(c), b, size, s))

/* A state from the bridge into *state: a new handle, or the caller's own handle updated
 * (FMI: a non-NULL *state on entry is overwritten). */
static fmi2Status hand_out(Instance *self, fmi2FMUstate *state, void *inner_state,
                           const char *call) {
    CosimState *handle = cosim_find_state(&self->states, *state);
    if (handle != NULL) {
        free_inner_state(self, handle->inner);
        handle->inner = inner_state;
        return fmi2OK;
    }
    if ((handle = cosim_add_state(&self->states, inner_state)) == NULL) {
        free_inner_state(self, inner_state);
        say(&self->host, self->name, fmi2Error, "%s: out of memory", call);
        return fmi2Error;
    }
    *state = (fmi2FMUstate)handle->token;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *self = c;
    void *inner_state = NULL;
    fmi2Status status;
    if (self == NULL || state == NULL) return fmi2Error;
    if (*state != NULL && !cosim_find_state(&self->states, *state))
        return refuse_state(self, CALL_GET_STATE, *state);
    status = inner_fmi2GetFMUstate(c, &inner_state);
    if (status >= fmi2Error) {
        if (inner_state != NULL) free_inner_state(self, inner_state);
        return status;
    }
    return hand_out(self, state, inner_state, CALL_GET_STATE);
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *self = c;
    CosimState *found;
    if (self == NULL) return fmi2Error;
    if ((found = cosim_find_state(&self->states, state)) == NULL)
        return refuse_state(self, CALL_SET_STATE, state);
    return inner_fmi2SetFMUstate(c, found->inner);
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *self = c;
    fmi2Status status;
    CosimState *found;
    if (self == NULL) return fmi2Error;
    if (state == NULL || *state == NULL) return fmi2OK;
    if ((found = cosim_find_state(&self->states, *state)) == NULL)
        return refuse_state(self, CALL_FREE_STATE, *state);
    status = free_inner_state(self, found->inner);
    cosim_forget_state(&self->states, found);
    *state = NULL;
    return status;
}

/* Serialization's failures are logged by the bridge, with the reason. */
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state,
                                             size_t *size) {
    Instance *self = c;
    CosimState *found;
    if (self == NULL || size == NULL) return fmi2Error;
    if ((found = cosim_find_state(&self->states, state)) == NULL)
        return refuse_state(self, CALL_STATE_SIZE, state);
    return inner_fmi2SerializedFMUstateSize(c, found->inner, size);
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                        size_t size) {
    Instance *self = c;
    CosimState *found;
    if (self == NULL || (bytes == NULL && size > 0)) return fmi2Error;
    if ((found = cosim_find_state(&self->states, state)) == NULL)
        return refuse_state(self, CALL_SERIALIZE, state);
    return inner_fmi2SerializeFMUstate(c, found->inner, bytes, size);
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate *state) {
    Instance *self = c;
    void *inner_state = NULL;
    fmi2Status status;
    if (self == NULL || state == NULL || (bytes == NULL && size > 0)) return fmi2Error;
    if (*state != NULL && !cosim_find_state(&self->states, *state))
        return refuse_state(self, CALL_DESERIALIZE, *state);
    status = inner_fmi2DeSerializeFMUstate(c, bytes, size, &inner_state);
    if (status >= fmi2Error) { /* refused bytes: the bridge said why */
        if (inner_state != NULL) free_inner_state(self, inner_state);
        return status; /* *state as it was: NULL, or the caller's state, unchanged */
    }
    return hand_out(self, state, inner_state, CALL_DESERIALIZE);
}
