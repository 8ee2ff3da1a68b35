/* Python for an FMU in any host (python_start.h).
 *
 * - If the process runs Python (Py_IsInitialized found by dlsym and true), it is used as
 *   it is; its version must be the FMU's.
 * - Otherwise the record's interpreter (resources/cosim_python.txt, or COSIM_FMU_PYTHON: a
 *   python executable, a venv, or a command on PATH) is started: libpython dlopen'd
 *   RTLD_GLOBAL, an isolated configuration, the GIL released. One process holds one
 *   Python: a libpython already mapped that is not the recorded file is a refusal.
 * - Every function of Python's is called through dlsym: the FMU's binary loads in a
 *   process without libpython.
 */
#define _GNU_SOURCE
#include <Python.h> /* types and struct layouts only: every function is called via dlsym */
#include <dlfcn.h>
#include <fcntl.h>
#include <link.h>
#include <limits.h>
#include <pthread.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "files.h"
#include "python_start.h"

#define PYTHON_RECORD COSIM_PYTHON_RECORD
#define PYTHON_HALF COSIM_PYTHON_HALF
#define OVERRIDE COSIM_PYTHON_OVERRIDE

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

pthread_mutex_t cosim_python_lock = PTHREAD_MUTEX_INITIALIZER;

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
    char *script = cosim_joined(resources, PYTHON_HALF), *text = NULL;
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
        text = cosim_read_all(pipe_fds[0]);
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
            if (access(candidate, X_OK) == 0 && !cosim_is_folder(candidate)) return candidate;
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
    if (!cosim_is_folder(value)) return strdup(value);
    for (k = 0; k < 2; k++) {
        char *candidate = cosim_joined(value, inside[k]);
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
    char *version = cosim_record_value(record->text, "version");
    char *libpython = cosim_record_value(record->text, "libpython");
    char *home = cosim_record_value(record->text, "home");
    char *executable = cosim_record_value(record->text, "executable");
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
char *cosim_ensure_python(const char *resources, char **first_record) {
    __typeof__(&Py_IsInitialized) running = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    __typeof__(&Py_GetVersion) version = dlsym(RTLD_DEFAULT, "Py_GetVersion");
    char *built, *built_version, *refusal = NULL;
    const char *chosen = getenv(OVERRIDE);
    Record record = {NULL, ""};
    *first_record = NULL;
    if (py.ready) return NULL;
    built = cosim_read_file(resources, PYTHON_RECORD);
    built_version = built ? cosim_record_value(built, "version") : NULL;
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
        pthread_mutex_lock(&cosim_python_lock);
        if (!py.ready) refusal = start_python(&record, built_version);
        pthread_mutex_unlock(&cosim_python_lock);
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
char *cosim_prepare(const char *resources, const char *record) {
    char *source = cosim_read_file(resources, PYTHON_HALF), *refusal = NULL;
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

