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
 */
#define _GNU_SOURCE
#include <Python.h> /* types and struct layouts only: every function is called via dlsym */
#include <dlfcn.h>
#include <link.h>
#include <fcntl.h>
#include <limits.h>
#include <pthread.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/file.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "fmi2.h"

#define PYTHON_RECORD "cosim_python.txt"
#define PYTHON_HALF "fmu_python.py"
#define OVERRIDE "COSIM_FMU_PYTHON"

typedef struct {
    void *inner;     /* the bridge's state (a PyObject) */
    uintptr_t token; /* the host's handle */
} State;

typedef struct {
    void *inner; /* pythonfmu's component */
    char *name;
    fmi2CallbackFunctions host;      /* the host's callbacks */
    fmi2CallbackFunctions forwarded; /* given to pythonfmu: our logger, this instance */
    int logging_on;
    size_t n_categories;
    char **categories;
    State **states; /* the registry of states handed out */
    size_t n_states, capacity;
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

/* ---- small file helpers -------------------------------------------------------------- */

static char *joined(const char *a, const char *b) {
    size_t n = strlen(a) + strlen(b) + 2;
    char *path = malloc(n);
    if (path != NULL) snprintf(path, n, "%s/%s", a, b);
    return path;
}

static char *read_all(int fd) {
    size_t size = 0, capacity = 4096;
    ssize_t got;
    char *text = malloc(capacity), *grown;
    if (text == NULL) return NULL;
    while ((got = read(fd, text + size, capacity - size - 1)) > 0) {
        size += (size_t)got;
        if (capacity - size < 2) {
            if ((grown = realloc(text, capacity * 2)) == NULL) break;
            text = grown;
            capacity *= 2;
        }
    }
    text[size] = '\0';
    return text;
}

static char *read_file(const char *folder, const char *name) {
    char *path = joined(folder, name), *text = NULL;
    int fd = path ? open(path, O_RDONLY | O_CLOEXEC) : -1;
    if (fd >= 0) {
        text = read_all(fd);
        close(fd);
    }
    free(path);
    return text;
}

/* The value of the first `key=value` line of a record, or NULL. */
static char *record_value(const char *record, const char *key) {
    size_t n = strlen(key);
    const char *line = record;
    while (line != NULL && *line) {
        const char *end = strchr(line, '\n');
        size_t length = end ? (size_t)(end - line) : strlen(line);
        if (length > n && strncmp(line, key, n) == 0 && line[n] == '=') {
            char *value = malloc(length - n);
            if (value == NULL) return NULL;
            memcpy(value, line + n + 1, length - n - 1);
            value[length - n - 1] = '\0';
            return value;
        }
        line = end ? end + 1 : NULL;
    }
    return NULL;
}

static int is_folder(const char *path) {
    struct stat info;
    return stat(path, &info) == 0 && S_ISDIR(info.st_mode);
}

/* ---- the resource location ----------------------------------------------------------- */

static int hex(int c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* Percent-decoded copy of text[0..n), or NULL if an escape is malformed. */
static char *percent_decoded(const char *text, size_t n) {
    char *out = malloc(n + 1), *o = out;
    size_t k;
    if (out == NULL) return NULL;
    for (k = 0; k < n; k++) {
        if (text[k] != '%') {
            *o++ = text[k];
        } else if (k + 2 < n && hex(text[k + 1]) >= 0 && hex(text[k + 2]) >= 0) {
            *o++ = (char)(hex(text[k + 1]) * 16 + hex(text[k + 2]));
            k += 2;
        } else {
            free(out);
            return NULL;
        }
    }
    *o = '\0';
    return out;
}

static int valid_utf8(const unsigned char *s) {
    while (*s) {
        int extra = *s < 0x80 ? 0 : (*s >> 5) == 6 ? 1 : (*s >> 4) == 14 ? 2
                                   : (*s >> 3) == 30 ? 3 : -1;
        if (extra < 0) return 0;
        for (s++; extra > 0; extra--, s++)
            if ((*s >> 6) != 2) return 0;
    }
    return 1;
}

static void trim_slashes(char *path) {
    size_t n = strlen(path);
    while (n > 1 && path[n - 1] == '/') path[--n] = '\0';
}

/* The local folder a file: URI names, or NULL with the reason in `why`. */
static char *resource_folder(fmi2String uri, char *why, size_t size) {
    const char *rest, *path;
    size_t n;
    char *decoded, *raw;
    if (uri == NULL || *uri == '\0') {
        snprintf(why, size, "no fmuResourceLocation was given");
        return NULL;
    }
    if (strncasecmp(uri, "file:", 5) != 0) {
        snprintf(why, size, "fmuResourceLocation \"%s\" is not a file: URI", uri);
        return NULL;
    }
    rest = uri + 5;
    if (strncmp(rest, "//", 2) == 0) { /* an authority: empty or localhost */
        const char *slash = strchr(rest + 2, '/');
        size_t authority = slash ? (size_t)(slash - rest - 2) : strlen(rest + 2);
        if (slash == NULL ||
            (authority != 0 && !(authority == 9 && strncasecmp(rest + 2, "localhost", 9) == 0))) {
            snprintf(why, size, "fmuResourceLocation \"%s\" names another host or no path", uri);
            return NULL;
        }
        path = slash;
    } else {
        path = rest;
    }
    if (*path != '/') {
        snprintf(why, size, "fmuResourceLocation \"%s\" has no absolute path", uri);
        return NULL;
    }
    n = strcspn(path, "?#"); /* RFC 3986: the path ends at a query or a fragment */
    decoded = percent_decoded(path, n);
    if (decoded != NULL) {
        trim_slashes(decoded);
        if (is_folder(decoded)) goto found;
    }
    raw = strdup(path); /* a host that did not escape its path ('#', '%', ' ' as they are) */
    if (raw != NULL) {
        trim_slashes(raw);
        if (is_folder(raw)) {
            free(decoded);
            decoded = raw;
            goto found;
        }
        free(raw);
    }
    snprintf(why, size, "fmuResourceLocation \"%s\" names no folder (decoded: \"%s\")", uri,
             decoded ? decoded : "malformed percent-escape");
    free(decoded);
    return NULL;
found:
    if (!valid_utf8((const unsigned char *)decoded)) {
        snprintf(why, size, "the resource folder \"%s\" is not UTF-8 text, which Python needs",
                 decoded);
        free(decoded);
        return NULL;
    }
    return decoded;
}

/* The path to give pythonfmu, which turns every "%20" into a space: the folder itself, or
 * for a path holding "%20", the same folder through a handle on its parent. */
static char *path_for_pythonfmu(const char *folder, int *handle) {
    const char *slash = strrchr(folder, '/');
    char parent[PATH_MAX], *path;
    size_t n;
    *handle = -1;
    if (strstr(folder, "%20") == NULL) return strdup(folder);
    if (slash == NULL || strstr(slash, "%20") != NULL) return NULL;
    n = (size_t)(slash - folder);
    if (n == 0 || n >= sizeof parent) return NULL;
    memcpy(parent, folder, n);
    parent[n] = '\0';
    *handle = open(parent, O_PATH | O_DIRECTORY | O_CLOEXEC);
    if (*handle < 0) return NULL;
    if ((path = malloc(64 + strlen(slash))) != NULL)
        sprintf(path, "/proc/self/fd/%d%s", *handle, slash);
    return path;
}

/* ---- Python -------------------------------------------------------------------------- */

/* The functions used, from whichever libpython the process has (dlsym: the FMU's binary
 * must load in a process without one). */
static struct {
    int ready;
    char *refusal; /* why Python cannot be had in this process, once started and failed */
    __typeof__(&Py_IsInitialized) IsInitialized;
    __typeof__(&PyGILState_Ensure) GILState_Ensure;
    __typeof__(&PyGILState_Release) GILState_Release;
    __typeof__(&PyDict_New) Dict_New;
    __typeof__(&PyDict_SetItemString) Dict_SetItemString;
    __typeof__(&PyDict_GetItemString) Dict_GetItemString;
    __typeof__(&PyEval_GetBuiltins) Eval_GetBuiltins;
    __typeof__(&PyRun_StringFlags) Run_StringFlags;
    __typeof__(&PyUnicode_FromString) Unicode_FromString;
    __typeof__(&PyUnicode_AsUTF8) Unicode_AsUTF8;
    __typeof__(&PyErr_Clear) Err_Clear;
    __typeof__(&Py_DecRef) DecRef;
} py;

static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER;

static int bind_python(void *library) {
#define BIND(NAME) (py.NAME = (__typeof__(py.NAME))dlsym(library, "Py" #NAME)) != NULL
    return BIND(GILState_Ensure) && BIND(GILState_Release) && BIND(Dict_New) &&
           BIND(Dict_SetItemString) && BIND(Dict_GetItemString) && BIND(Eval_GetBuiltins) &&
           BIND(Run_StringFlags) && BIND(Unicode_FromString) && BIND(Unicode_AsUTF8) &&
           BIND(Err_Clear) && (py.DecRef = (__typeof__(py.DecRef))dlsym(library, "Py_DecRef"));
#undef BIND
}

/* Runs `python -I fmu_python.py` and returns what it printed (its record), or NULL. */
static char *record_of(const char *python, const char *resources) {
    char *script = joined(resources, PYTHON_HALF), *text = NULL;
    char *argv[] = {(char *)python, "-I", script, NULL};
    posix_spawn_file_actions_t actions;
    int pipe_fds[2], status;
    pid_t child;
    extern char **environ;
    if (script == NULL || pipe2(pipe_fds, O_CLOEXEC) != 0) {
        free(script);
        return NULL;
    }
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], 1);
    posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
    if (posix_spawn(&child, python, &actions, NULL, argv, environ) == 0) {
        close(pipe_fds[1]);
        text = read_all(pipe_fds[0]);
        if (waitpid(child, &status, 0) != child || !WIFEXITED(status) ||
            WEXITSTATUS(status) != 0) {
            free(text);
            text = NULL;
        }
    } else {
        close(pipe_fds[1]);
    }
    close(pipe_fds[0]);
    posix_spawn_file_actions_destroy(&actions);
    free(script);
    return text;
}

/* A command name (no slash) as the shell finds it on PATH; NULL if it is not there. */
static char *on_path(const char *name) {
    const char *path = getenv("PATH"), *start;
    if (path == NULL || *path == '\0') path = "/usr/bin:/bin";
    for (start = path;; start++) {
        const char *end = strchr(start, ':');
        size_t n = end ? (size_t)(end - start) : strlen(start);
        char *candidate = NULL;
        if (asprintf(&candidate, "%.*s/%s", (int)n, n ? start : ".", name) >= 0) {
            if (access(candidate, X_OK) == 0 && !is_folder(candidate)) return candidate;
            free(candidate);
        }
        if (end == NULL) return NULL;
        start = end;
    }
}

/* The python executable COSIM_FMU_PYTHON names (itself, a venv's bin/python3, or a command
 * on PATH such as "python3.11"). */
static char *override_python(const char *value) {
    static const char *const inside[] = {"bin/python3", "bin/python"};
    size_t k;
    if (strchr(value, '/') == NULL) {
        char *found = on_path(value);
        return found ? found : strdup(value);
    }
    if (!is_folder(value)) return strdup(value);
    for (k = 0; k < 2; k++) {
        char *candidate = joined(value, inside[k]);
        if (candidate != NULL && access(candidate, X_OK) == 0) return candidate;
        free(candidate);
    }
    return strdup(value);
}

typedef struct {
    char *text;      /* the record */
    char origin[PATH_MAX + 64]; /* where it came from, for messages */
} Record;

static char *advice(const char *version) {
    static char text[512];
    snprintf(text, sizeof text,
             "set " OVERRIDE " to a Python %s executable or venv that has the packages of the "
             "FMU's resources/requirements.txt (pip install -r resources/requirements.txt)",
             version);
    return text;
}

/* The first libpython mapped into this process whose file is not `wanted`'s (compared by
 * device and inode), or NULL: one process can hold one Python only. */
typedef struct {
    struct stat wanted;
    char other[PATH_MAX];
} Mapped;

static int other_libpython(struct dl_phdr_info *info, size_t size, void *data) {
    Mapped *mapped = data;
    const char *name = info->dlpi_name, *base;
    struct stat seen;
    (void)size;
    if (name == NULL || *name == '\0') return 0;
    base = strrchr(name, '/');
    base = base ? base + 1 : name;
    if (strncmp(base, "libpython", 9) != 0 || stat(name, &seen) != 0) return 0;
    if (seen.st_dev == mapped->wanted.st_dev && seen.st_ino == mapped->wanted.st_ino) return 0;
    snprintf(mapped->other, sizeof mapped->other, "%s", name);
    return 1;
}

/* Loads and starts the interpreter of the record. Returns NULL or why not (malloc'd). */
static char *start_python(const Record *record, const char *built_version) {
    char *version = record_value(record->text, "version");
    char *libpython = record_value(record->text, "libpython");
    char *home = record_value(record->text, "home");
    char *executable = record_value(record->text, "executable");
    char *refusal = NULL, stdlib[PATH_MAX];
    void *library = NULL;
    int lock = -1, attempted = 0;
#define REFUSE(...) do { if (asprintf(&refusal, __VA_ARGS__) < 0) refusal = NULL; goto done; } while (0)
    if (version == NULL || home == NULL || libpython == NULL)
        REFUSE("no usable Python: %s is not an interpreter record; %s", record->origin,
               advice(built_version));
    if (strcmp(version, built_version) != 0)
        REFUSE("no usable Python: the FMU was built for Python %s, %s gives Python %s; %s",
               built_version, record->origin, version, advice(built_version));
    snprintf(stdlib, sizeof stdlib, "%s/lib/python%s/os.py", home, version);
    if (*libpython == '\0' || access(stdlib, R_OK) != 0)
        REFUSE("no usable Python: looked for Python %s's shared library \"%s\" and standard "
               "library \"%s\" (from %s): %s; %s", version, libpython, stdlib, record->origin,
               *libpython ? "no standard library there" : "that Python has no shared library",
               advice(built_version));
    {
        Mapped mapped = {.other = ""};
        if (stat(libpython, &mapped.wanted) == 0 && dl_iterate_phdr(other_libpython, &mapped))
            REFUSE("no usable Python: this process has another Python's library loaded "
                   "(\"%s\", not initialised) and one process holds one Python only; the FMU "
                   "needs \"%s\" (from %s): initialise that Python in the host first, or run "
                   "the FMU in a process that has no other Python", mapped.other, libpython,
                   record->origin);
    }
    /* one start per process, even with several FMU types instantiated on several threads */
    lock = open(libpython, O_RDONLY | O_CLOEXEC);
    if (lock >= 0) flock(lock, LOCK_EX);
    library = dlopen(libpython, RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE);
    if (library == NULL)
        REFUSE("no usable Python: cannot load \"%s\" (from %s): %s; %s", libpython,
               record->origin, dlerror(), advice(built_version));
    {
        __typeof__(&Py_IsInitialized) initialized = dlsym(library, "Py_IsInitialized");
        __typeof__(&Py_PreInitialize) preinitialize = dlsym(library, "Py_PreInitialize");
        __typeof__(&PyPreConfig_InitIsolatedConfig) isolated_pre =
            dlsym(library, "PyPreConfig_InitIsolatedConfig");
        __typeof__(&PyConfig_InitIsolatedConfig) isolated = dlsym(library,
                                                                  "PyConfig_InitIsolatedConfig");
        __typeof__(&PyConfig_SetBytesString) set_string = dlsym(library,
                                                               "PyConfig_SetBytesString");
        __typeof__(&Py_InitializeFromConfig) initialize = dlsym(library,
                                                               "Py_InitializeFromConfig");
        __typeof__(&PyConfig_Clear) clear = dlsym(library, "PyConfig_Clear");
        __typeof__(&PyStatus_Exception) failed = dlsym(library, "PyStatus_Exception");
        __typeof__(&PyEval_SaveThread) release = dlsym(library, "PyEval_SaveThread");
        PyPreConfig pre;
        PyConfig config;
        PyStatus status;
        if (!initialized || !preinitialize || !isolated_pre || !isolated || !set_string ||
            !initialize || !clear || !failed || !release || !bind_python(library))
            REFUSE("no usable Python: \"%s\" lacks the functions of Python %s's C API; %s",
                   libpython, built_version, advice(built_version));
        if (initialized()) goto ready; /* another FMU's shim started it meanwhile */
        isolated_pre(&pre);
        pre.utf8_mode = 1;        /* paths are UTF-8 whatever the host's locale */
        pre.configure_locale = 0; /* and the host's locale is left as it is */
        pre.coerce_c_locale = 0;
        status = preinitialize(&pre);
        attempted = 1; /* from here on, a failure is final for this process */
        if (failed(status)) REFUSE("Python %s did not start: %s", libpython, status.err_msg);
        isolated(&config);
        config.site_import = 0; /* fmu_python.prepare adds the record's site-packages */
        config.install_signal_handlers = 0;
        config.parse_argv = 0;
        status = set_string(&config, &config.home, home);
        if (!failed(status) && executable != NULL)
            status = set_string(&config, &config.program_name, executable);
        if (!failed(status)) status = initialize(&config);
        clear(&config);
        if (failed(status))
            REFUSE("Python %s did not start (home \"%s\", from %s): %s%s%s", libpython, home,
                   record->origin, status.func ? status.func : "", status.func ? ": " : "",
                   status.err_msg ? status.err_msg : "unknown error");
        release(); /* the GIL: pythonfmu and prepare take it as any thread does */
    }
ready:
    py.IsInitialized = (__typeof__(py.IsInitialized))dlsym(library, "Py_IsInitialized");
    py.ready = 1;
done:
#undef REFUSE
    if (attempted && refusal != NULL) py.refusal = strdup(refusal);
    if (lock >= 0) close(lock);
    free(version);
    free(libpython);
    free(home);
    free(executable);
    return refusal;
}

/* Python for this instance: the process's own, or the record's, started. `first_record`
 * gets the record text when this call started Python (prepare then adds its sites).
 * Returns NULL or the one message of the refusal (malloc'd). */
static char *ensure_python(const char *resources, char **first_record) {
    __typeof__(&Py_IsInitialized) running = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    __typeof__(&Py_GetVersion) version = dlsym(RTLD_DEFAULT, "Py_GetVersion");
    char *built, *built_version, *refusal = NULL;
    const char *chosen = getenv(OVERRIDE);
    Record record = {NULL, ""};
    *first_record = NULL;
    if (py.ready) return NULL;
    built = read_file(resources, PYTHON_RECORD);
    built_version = built ? record_value(built, "version") : NULL;
    if (running != NULL && running()) { /* the host runs Python: use it as it is */
        size_t n = built_version ? strlen(built_version) : 0;
        const char *running_version = version ? version() : "";
        if (built_version != NULL && (strncmp(running_version, built_version, n) != 0 ||
                                      running_version[n] != '.')) {
            if (asprintf(&refusal, "the host runs Python %.16s; the FMU was built for Python "
                         "%s (its compiled parts need that version)", running_version,
                         built_version) < 0)
                refusal = NULL;
        } else if (!bind_python(RTLD_DEFAULT)) {
            refusal = strdup("the host's Python lacks the functions of Python's C API");
        } else {
            py.IsInitialized = running;
            py.ready = 1;
        }
        goto out;
    }
    if (py.refusal != NULL) {
        refusal = strdup(py.refusal);
        goto out;
    }
    if (built_version == NULL) {
        if (asprintf(&refusal, "no usable Python: the FMU's record %s/" PYTHON_RECORD
                     " is missing or unreadable; set " OVERRIDE " to a python executable or "
                     "venv with the FMU's requirements", resources) < 0)
            refusal = NULL;
        goto out;
    }
    if (chosen != NULL && *chosen) {
        char *python = override_python(chosen);
        snprintf(record.origin, sizeof record.origin, OVERRIDE "=%s", chosen);
        record.text = python ? record_of(python, resources) : NULL;
        if (record.text == NULL &&
            asprintf(&refusal, "no usable Python: " OVERRIDE "=%s: \"%s\" did not run as a "
                     "python interpreter; %s", chosen, python ? python : chosen,
                     advice(built_version)) < 0)
            refusal = NULL;
        free(python);
    } else {
        snprintf(record.origin, sizeof record.origin, "%s/" PYTHON_RECORD, resources);
        record.text = strdup(built);
    }
    if (record.text != NULL) {
        pthread_mutex_lock(&python_lock);
        if (!py.ready) refusal = start_python(&record, built_version);
        pthread_mutex_unlock(&python_lock);
        if (refusal == NULL) {
            *first_record = record.text;
            record.text = NULL;
        }
    }
    free(record.text);
out:
    free(built_version);
    free(built);
    return refusal;
}

/* fmu_python.prepare(resources, record): "" or what is missing (malloc'd), under the GIL. */
static char *prepare(const char *resources, const char *record) {
    char *source = read_file(resources, PYTHON_HALF), *refusal = NULL;
    PyGILState_STATE gil;
    PyObject *globals, *result, *text;
    if (source == NULL) {
        if (asprintf(&refusal, "the FMU's %s/" PYTHON_HALF " is missing", resources) < 0)
            refusal = NULL;
        return refusal;
    }
    gil = py.GILState_Ensure();
    globals = py.Dict_New();
    if (globals != NULL) {
        py.Dict_SetItemString(globals, "__builtins__", py.Eval_GetBuiltins());
        py.Dict_SetItemString(globals, "__name__", text = py.Unicode_FromString("cosim_fmu_start"));
        py.DecRef(text);
        result = py.Run_StringFlags(source, Py_file_input, globals, globals, NULL);
        if (result != NULL) {
            py.DecRef(result);
            py.Dict_SetItemString(globals, "RESOURCES", text = py.Unicode_FromString(resources));
            py.DecRef(text);
            py.Dict_SetItemString(globals, "RECORD", text = py.Unicode_FromString(record));
            py.DecRef(text);
            result = py.Run_StringFlags("MESSAGE = prepare(RESOURCES, RECORD)", Py_file_input,
                                        globals, globals, NULL);
        }
        if (result == NULL) {
            py.Err_Clear();
            refusal = strdup("the FMU's " PYTHON_HALF " failed to run");
        } else {
            const char *message;
            py.DecRef(result);
            text = py.Dict_GetItemString(globals, "MESSAGE"); /* borrowed */
            message = text ? py.Unicode_AsUTF8(text) : NULL;
            if (message == NULL) py.Err_Clear();
            if (message != NULL && *message) refusal = strdup(message);
        }
        py.DecRef(globals);
    }
    py.GILState_Release(gil);
    free(source);
    return refusal;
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
        snprintf(why, size, "COSIM_FMU_BRIDGE=%s: set it to cosim (the default) or "
                 "pythonfmu", getenv("COSIM_FMU_BRIDGE"));
        return NULL;
    }
    if (snprintf(path, sizeof path, "%s/../binaries/linux64/%s", resources, file) >=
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
    char *recorded = read_file(resources, GUID_RECORD), *problem = NULL, *end;
    if (recorded == NULL) {
        if (asprintf(&problem, "the FMU's %s/" GUID_RECORD " is missing", resources) < 0)
            problem = NULL;
        return problem;
    }
    for (end = recorded + strlen(recorded); end > recorded && (end[-1] == '\n' ||
                                                               end[-1] == '\r'); end--)
        end[-1] = '\0';
    if (guid == NULL || strcmp(guid, recorded) != 0) {
        if (asprintf(&problem, "the GUID \"%.80s\" given at fmi2Instantiate is not this FMU's "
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
    free(self->states);
    free(self->name);
    free(self);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                     fmi2String location,
                                     const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    fmi2Component (*target)(fmi2String, fmi2Type, fmi2String, fmi2String,
                            const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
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
    resources = resource_folder(location, why, sizeof why);
    if (resources == NULL) goto refused;
    refusal = ensure_python(resources, &record);
    if (refusal == NULL) refusal = prepare(resources, record ? record : "");
    if (refusal != NULL) {
        say(&self->host, name, fmi2Error, "cosim FMU: %s", refusal);
        goto failed;
    }
    if ((refusal = guid_problem(resources, guid)) != NULL) {
        say(&self->host, name, fmi2Error, "cosim FMU: %s", refusal);
        goto failed;
    }
    pthread_mutex_lock(&python_lock); /* instances may be created on several threads */
    loaded = load_inner(resources, why, sizeof why) != NULL;
    pthread_mutex_unlock(&python_lock);
    if (!loaded) goto refused;
    target = (fmi2Component(*)(fmi2String, fmi2Type, fmi2String, fmi2String,
                               const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean))
        inner_symbol("fmi2Instantiate");
    /* cosim's bridge takes the folder as it is; pythonfmu's decodes "%20" in it */
    given = inner_is_pythonfmu ? path_for_pythonfmu(resources, &self->folder)
                               : strdup(resources);
    if (target == NULL || given == NULL) {
        snprintf(why, sizeof why, "cannot hand the resource folder \"%s\" to the bridge",
                 resources);
        goto refused;
    }
    self->inner = target(name, type, guid, given, &self->forwarded, visible, fmi2True);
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

/* The state registry: a state is usable only by the instance that handed it out, through
 * the token it was handed out as: this library's random 32 high bits (every FMU type in a
 * process is another copy of this library, with its own) and a counter, never reused. */
static _Atomic uint64_t last_token;

static uint64_t next_token(void) {
    uint64_t expected = 0, salt = 0;
    if (atomic_load(&last_token) == 0) {
        if (getrandom(&salt, sizeof salt, 0) != (ssize_t)sizeof salt)
            salt = (uint64_t)(uintptr_t)&last_token * 0x9e3779b97f4a7c15ULL ^ (uint64_t)time(NULL);
        salt = (salt | 1ULL << 63) & ~0xffffffffULL;
        atomic_compare_exchange_strong(&last_token, &expected, salt);
    }
    return atomic_fetch_add(&last_token, 16) + 16;
}

static State *registered(const Instance *self, const void *handle) {
    size_t k;
    for (k = 0; handle != NULL && k < self->n_states; k++)
        if (self->states[k]->token == (uintptr_t)handle) return self->states[k];
    return NULL;
}

static State *new_state(Instance *self, void *inner_state) {
    State *state;
    if (self->n_states == self->capacity) {
        size_t capacity = self->capacity ? 2 * self->capacity : 8;
        State **grown = realloc(self->states, capacity * sizeof *grown);
        if (grown == NULL) return NULL;
        self->states = grown;
        self->capacity = capacity;
    }
    if ((state = malloc(sizeof *state)) == NULL) return NULL;
    state->inner = inner_state;
    state->token = (uintptr_t)next_token();
    self->states[self->n_states++] = state;
    return state;
}

static void forget_state(Instance *self, State *state) {
    size_t k;
    for (k = 0; k < self->n_states; k++)
        if (self->states[k] == state) {
            self->states[k] = self->states[--self->n_states];
            break;
        }
    free(state);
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
    while (self->n_states > 0) {
        State *state = self->states[self->n_states - 1];
        free_inner_state(self, state->inner);
        forget_state(self, state);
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

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String categories[]) {
    Instance *self = c;
    char **copies = NULL;
    size_t k;
    if (self == NULL) return fmi2Error;
    if (n > 0 && categories == NULL) {
        say(&self->host, self->name, fmi2Error, "fmi2SetDebugLogging: %zu categories, no list", n);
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
    State *handle = registered(self, *state);
    if (handle != NULL) {
        free_inner_state(self, handle->inner);
        handle->inner = inner_state;
        return fmi2OK;
    }
    if ((handle = new_state(self, inner_state)) == NULL) {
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
    if (*state != NULL && !registered(self, *state))
        return refuse_state(self, "fmi2GetFMUstate", *state);
    status = inner_fmi2GetFMUstate(c, &inner_state);
    if (status >= fmi2Error) {
        if (inner_state != NULL) free_inner_state(self, inner_state);
        return status;
    }
    return hand_out(self, state, inner_state, "fmi2GetFMUstate");
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *self = c;
    State *found;
    if (self == NULL) return fmi2Error;
    if ((found = registered(self, state)) == NULL)
        return refuse_state(self, "fmi2SetFMUstate", state);
    return inner_fmi2SetFMUstate(c, found->inner);
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *self = c;
    fmi2Status status;
    State *found;
    if (self == NULL) return fmi2Error;
    if (state == NULL || *state == NULL) return fmi2OK;
    if ((found = registered(self, *state)) == NULL)
        return refuse_state(self, "fmi2FreeFMUstate", *state);
    status = free_inner_state(self, found->inner);
    forget_state(self, found);
    *state = NULL;
    return status;
}

/* Serialization's failures are logged by the bridge, with the reason. */
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state,
                                             size_t *size) {
    Instance *self = c;
    State *found;
    if (self == NULL || size == NULL) return fmi2Error;
    if ((found = registered(self, state)) == NULL)
        return refuse_state(self, "fmi2SerializedFMUstateSize", state);
    return inner_fmi2SerializedFMUstateSize(c, found->inner, size);
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                        size_t size) {
    Instance *self = c;
    State *found;
    if (self == NULL || (bytes == NULL && size > 0)) return fmi2Error;
    if ((found = registered(self, state)) == NULL)
        return refuse_state(self, "fmi2SerializeFMUstate", state);
    return inner_fmi2SerializeFMUstate(c, found->inner, bytes, size);
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate *state) {
    Instance *self = c;
    void *inner_state = NULL;
    fmi2Status status;
    if (self == NULL || state == NULL || (bytes == NULL && size > 0)) return fmi2Error;
    if (*state != NULL && !registered(self, *state))
        return refuse_state(self, "fmi2DeSerializeFMUstate", *state);
    status = inner_fmi2DeSerializeFMUstate(c, bytes, size, &inner_state);
    if (status >= fmi2Error) { /* refused bytes: the bridge said why */
        if (inner_state != NULL) free_inner_state(self, inner_state);
        return status; /* *state as it was: NULL, or the caller's state, unchanged */
    }
    return hand_out(self, state, inner_state, "fmi2DeSerializeFMUstate");
}
