/* FMI 2.0 status shim in front of pythonfmu's binary.
 *
 * pythonfmu 0.7 turns every Python exception into fmi2Fatal and frees the Python side of
 * the instance, so a bad parameter kills the host's simulation. FMI wants fmi2Error for a
 * call that failed and left the instance usable. This library is the FMU's binary: it
 * loads pythonfmu's (renamed pythonfmu_export.so, same folder), forwards every call, and
 * returns fmi2Error when the Python side flagged the call as failed through
 * cosim_fmi_flag_error() (cosim.fmi.slave does, after logging why).
 *
 * The flag is thread-local: the Python code runs on the thread that made the FMI call.
 *
 * The inner library, the bridge into Python, is cosim's (cosim_bridge.so, bridge.c) unless
 * the environment says COSIM_FMU_BRIDGE=pythonfmu (pythonfmu's binary, for comparison);
 * read once, when this library first forwards a call. Any other value is refused.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime,
               fmi2Terminated } fmi2StatusKind;
typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String,
                   ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

static __thread int call_failed;
static void *inner;

EXPORT void cosim_fmi_flag_error(void) { call_failed = 1; }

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

/* The inner library's file name, from COSIM_FMU_BRIDGE; NULL (and a message) if unknown. */
static const char *inner_name(void) {
    const char *choice = getenv("COSIM_FMU_BRIDGE");
    if (choice == NULL || *choice == '\0' || strcmp(choice, "cosim") == 0)
        return "cosim_bridge.so";
    if (strcmp(choice, "pythonfmu") == 0) return "pythonfmu_export.so";
    fprintf(stderr, "cosim FMU: COSIM_FMU_BRIDGE=%s: use cosim or pythonfmu\n", choice);
    return NULL;
}

static void *inner_symbol(const char *name) {
    if (inner == NULL) {
        Dl_info info;
        char path[PATH_MAX];
        char *slash;
        const char *file = inner_name();
        if (file == NULL) return NULL;
        if (!dladdr((void *)&cosim_fmi_flag_error, &info) || info.dli_fname == NULL) return NULL;
        snprintf(path, sizeof path, "%s", info.dli_fname);
        slash = strrchr(path, '/');
        if (slash == NULL) return NULL;
        snprintf(slash + 1, sizeof path - (size_t)(slash + 1 - path), "%s", file);
        inner = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (inner == NULL) {
            fprintf(stderr, "cosim FMU: cannot load %s: %s\n", path, dlerror());
            return NULL;
        }
        atexit(release_python_state);  /* runs before pythonfmu's static destructor */
    }
    return dlsym(inner, name);
}

/* A forwarded call: fmi2Error if the Python side flagged it, whatever pythonfmu said. */
#define FORWARD(NAME, PARAMS, ARGS)                                                          \
    EXPORT fmi2Status NAME PARAMS {                                                          \
        static fmi2Status(*target) PARAMS;                                                   \
        fmi2Status status;                                                                   \
        if (target == NULL) target = (fmi2Status(*) PARAMS)inner_symbol(#NAME);              \
        if (target == NULL) return fmi2Fatal;                                                \
        call_failed = 0;                                                                     \
        status = target ARGS;                                                                \
        if (call_failed && status < fmi2Error) status = fmi2Error;                           \
        call_failed = 0;                                                                     \
        return status;                                                                       \
    }

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                     fmi2String resources,
                                     const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    fmi2Component (*target)(fmi2String, fmi2Type, fmi2String, fmi2String,
                            const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean) =
        (fmi2Component(*)(fmi2String, fmi2Type, fmi2String, fmi2String,
                          const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean))
            inner_symbol("fmi2Instantiate");
    fmi2Component c;
    if (target == NULL) return NULL;
    call_failed = 0;
    c = target(name, type, guid, resources, functions, visible, loggingOn);
    call_failed = 0;
    return c;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    void (*target)(fmi2Component) = (void (*)(fmi2Component))inner_symbol("fmi2FreeInstance");
    if (target != NULL) target(c);
}

FORWARD(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]),
        (c, on, n, cat))
FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol,
                              fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop),
        (c, tolDefined, tol, start, stopDefined, stop))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2Terminate, (fmi2Component c), (c))
FORWARD(fmi2Reset, (fmi2Component c), (c))
FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]),
        (c, vr, n, v))
FORWARD(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2Integer v[]), (c, vr, n, v))
FORWARD(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2Boolean v[]), (c, vr, n, v))
FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                        fmi2String v[]), (c, vr, n, v))
FORWARD(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                      const fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2Integer v[]), (c, vr, n, v))
FORWARD(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2Boolean v[]), (c, vr, n, v))
FORWARD(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                        const fmi2String v[]), (c, vr, n, v))
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size),
        (c, s, size))
FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size),
        (c, s, b, size))
FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size,
                                  fmi2FMUstate *s), (c, b, size, s))
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                       const fmi2ValueReference z[], size_t nz,
                                       const fmi2Real dv[], fmi2Real dz[]),
        (c, u, nu, z, nz, dv, dz))
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer order[], const fmi2Real v[]),
        (c, vr, n, order, v))
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], fmi2Real v[]),
        (c, vr, n, order, v))
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior),
        (c, t, h, noSetPrior))
FORWARD(fmi2CancelStep, (fmi2Component c), (c))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v),
        (c, k, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v),
        (c, k, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v),
        (c, k, v))
