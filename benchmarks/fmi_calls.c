/* Times FMI calls made from C on one co-simulation FMU instance (benchmarks/bridge_cost.py
 * loads it with ctypes, which releases the GIL during the call, as any C host would run).
 *
 * measure(): instantiate, initialise, then three timed phases of n calls each:
 *   set:   fmi2SetReal of one input, a new value each call;
 *   get:   fmi2GetReal of one output;
 *   cycle: fmi2SetReal, fmi2DoStep, fmi2GetReal, the output fed back as the next input
 *          (so every value changes at every step).
 * Writes seconds per call into out[0] (set), out[1] (get), out[2] (cycle, the three calls).
 * Returns 0, or the number of the step that failed. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stddef.h>
#include <stdlib.h>
#include <time.h>

typedef void *fmi2Component;
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, int);
    void *componentEnvironment;
} Callbacks;

static void quiet(void *env, const char *name, int status, const char *category,
                  const char *message, ...) {
    (void)env, (void)name, (void)status, (void)category, (void)message;
}

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

typedef fmi2Component (*Instantiate)(const char *, int, const char *, const char *,
                                     const Callbacks *, int, int);
typedef int (*Setup)(fmi2Component, int, double, double, int, double);
typedef int (*Plain)(fmi2Component);
typedef int (*SetReal)(fmi2Component, const unsigned *, size_t, const double *);
typedef int (*GetReal)(fmi2Component, const unsigned *, size_t, double *);
typedef int (*DoStep)(fmi2Component, double, double, int);
typedef void (*FreeInstance)(fmi2Component);

#define SYMBOL(TYPE, NAME) TYPE NAME = (TYPE)dlsym(library, #NAME); if (!NAME) return 1

int measure(const char *binary, const char *guid, const char *resources, unsigned u,
            unsigned y, long n, double h, double *out) {
    void *library = dlopen(binary, RTLD_NOW | RTLD_LOCAL);
    Callbacks callbacks = {quiet, calloc, free, NULL, NULL};
    fmi2Component c;
    double value = 0.0, start;
    long k;
    int failed = 0;
    if (library == NULL) return 1;
    {
        SYMBOL(Instantiate, fmi2Instantiate);
        SYMBOL(Setup, fmi2SetupExperiment);
        SYMBOL(Plain, fmi2EnterInitializationMode);
        SYMBOL(Plain, fmi2ExitInitializationMode);
        SYMBOL(SetReal, fmi2SetReal);
        SYMBOL(GetReal, fmi2GetReal);
        SYMBOL(DoStep, fmi2DoStep);
        SYMBOL(Plain, fmi2Terminate);
        SYMBOL(FreeInstance, fmi2FreeInstance);
        c = fmi2Instantiate("bench", 1, guid, resources, &callbacks, 0, 0);
        if (c == NULL) return 1;
        if (fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) || fmi2EnterInitializationMode(c) ||
            fmi2ExitInitializationMode(c))
            failed = 1;
        start = now();
        for (k = 0; k < n && !failed; k++) {
            value = 1e-3 * (double)k;
            failed = fmi2SetReal(c, &u, 1, &value) ? 2 : 0;
        }
        out[0] = (now() - start) / (double)n;
        start = now();
        for (k = 0; k < n && !failed; k++) failed = fmi2GetReal(c, &y, 1, &value) ? 3 : 0;
        out[1] = (now() - start) / (double)n;
        start = now();
        for (k = 0; k < n && !failed; k++) {
            if (fmi2SetReal(c, &u, 1, &value) || fmi2DoStep(c, (double)k * h, h, 1) ||
                fmi2GetReal(c, &y, 1, &value))
                failed = 4;
            value *= 0.5;  /* fed back, kept bounded */
        }
        out[2] = (now() - start) / (double)n;
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    dlclose(library);
    return failed;
}
