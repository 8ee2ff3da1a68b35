/* A plain C FMI 2.0 co-simulation host, for the tests: no Python in it, as a C simulator
 * or an embedded tool would load an FMU.
 *
 *   fmi_host [--unescaped] [--log-all] FMU... where each FMU is 8 arguments:
 *     DIR MODEL GUID INSTANCES STEP STEPS OUTPUTS SETS
 *   DIR: the extracted FMU; OUTPUTS: Real value references to print after each step
 *   ("1,2,5" or "-"); SETS: Real values set before initialisation ("3=0.5,4=1" or "-").
 *
 * Every FMU is loaded (dlopen, RTLD_LOCAL) and all its instances created first, so the
 * FMUs and instances live side by side; then they are initialised and stepped in lock
 * step. Each step prints "OUT fmu instance step time values..." with values in C's exact
 * hexadecimal notation (%a), so a test can compare to the bit. The resource location is
 * the folder's file: URI, percent-encoded as RFC 3986 says (--unescaped: "file://" and
 * the path as it is, as careless hosts do). Logger messages print as "LOG ..." lines,
 * with logging off unless --log-all. Exit status: 0 all calls fmi2OK, 3 an instantiate
 * returned NULL, 4 another call failed, 5 a library did not load, 2 bad arguments.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../../src/cosim/fmi/fmi2.h"
#include "host_fmu.h"

typedef fmi2Component (*Instantiate)(fmi2String, int, fmi2String, fmi2String,
                                     const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*Setup)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean,
                            fmi2Real);
typedef fmi2Status (*Plain)(fmi2Component);
typedef fmi2Status (*Reals)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*DoStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef void (*Free)(fmi2Component);

typedef struct {
    HostFmu a; /* its arguments and library */
    fmi2Component components[MAX_INSTANCES];
    Instantiate instantiate;
    Setup setup;
    Plain enter, exit_init, terminate;
    Reals get_real, set_real;
    DoStep do_step;
    Free free_instance;
} Fmu;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    printf("LOG %s %d %s: ", name ? name : "?", (int)status, category ? category : "-");
    va_start(args, message);
    vprintf(message, args);
    va_end(args);
    printf("\n");
    fflush(stdout);
}

/* The folder's file: URI, every byte outside RFC 3986's unreserved set and '/' escaped. */
static char *file_uri(const char *dir, int escaped) {
    static const char *unreserved = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                    "0123456789-._~/";
    size_t n = strlen(dir) + strlen("/resources");
    char *uri = malloc(8 + 3 * n + 1), *o = uri;
    char *path = malloc(n + 1);
    const unsigned char *p;
    sprintf(path, "%s/resources", dir);
    o += sprintf(o, "file://");
    for (p = (const unsigned char *)path; *p; p++) {
        if (!escaped || strchr(unreserved, *p)) *o++ = (char)*p;
        else o += sprintf(o, "%%%02X", *p);
    }
    *o = '\0';
    free(path);
    return uri;
}

int main(int argc, char **argv) {
    Fmu fmus[MAX_FMUS];
    int n_fmus = 0, escaped = 1, log_all = 0, a = 1, f, k, s, max_steps = 0, failed = 0;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    for (; a < argc && strncmp(argv[a], "--", 2) == 0; a++) {
        if (strcmp(argv[a], "--unescaped") == 0) escaped = 0;
        else if (strcmp(argv[a], "--log-all") == 0) log_all = 1;
        else return 2;
    }
    if ((argc - a) % 8 != 0 || argc == a) {
        fprintf(stderr, "usage: fmi_host [--unescaped] [--log-all] (DIR MODEL GUID INSTANCES "
                        "STEP STEPS OUTPUTS SETS)...\n");
        return 2;
    }
    for (; a < argc && n_fmus < MAX_FMUS; a += FMU_ARGUMENTS, n_fmus++) {
        Fmu *fmu = &fmus[n_fmus];
        int problem = read_fmu(&fmu->a, &argv[a], "linux64");
        if (problem) return problem;
        if (fmu->a.steps > max_steps) max_steps = fmu->a.steps;
        fmu->instantiate = (Instantiate)symbol(&fmu->a, "fmi2Instantiate");
        fmu->setup = (Setup)symbol(&fmu->a, "fmi2SetupExperiment");
        fmu->enter = (Plain)symbol(&fmu->a, "fmi2EnterInitializationMode");
        fmu->exit_init = (Plain)symbol(&fmu->a, "fmi2ExitInitializationMode");
        fmu->terminate = (Plain)symbol(&fmu->a, "fmi2Terminate");
        fmu->get_real = (Reals)symbol(&fmu->a, "fmi2GetReal");
        fmu->set_real = (Reals)symbol(&fmu->a, "fmi2SetReal");
        fmu->do_step = (DoStep)symbol(&fmu->a, "fmi2DoStep");
        fmu->free_instance = (Free)symbol(&fmu->a, "fmi2FreeInstance");
    }
    for (f = 0; f < n_fmus; f++) {
        Fmu *fmu = &fmus[f];
        char *uri = file_uri(fmu->a.dir, escaped);
        for (k = 0; k < fmu->a.instances; k++) {
            char name[256];
            snprintf(name, sizeof name, "%s_%d", fmu->a.model, k);
            fmu->components[k] = fmu->instantiate(name, 1, fmu->a.token, uri, &callbacks, 0,
                                                   log_all);
            if (fmu->components[k] == NULL) {
                printf("NULL %s\n", name);
                fflush(stdout);
                return 3;
            }
        }
        free(uri);
    }
#define CHECK(CALL)                                                                          \
    do {                                                                                     \
        fmi2Status status_ = (CALL);                                                         \
        if (status_ != fmi2OK) {                                                             \
            printf("FAILED %s %d: %s -> %d\n", fmus[f].a.model, k, #CALL, (int)status_);       \
            failed = 1;                                                                      \
        }                                                                                    \
    } while (0)
    for (f = 0; f < n_fmus; f++)
        for (k = 0; k < fmus[f].a.instances; k++) {
            fmi2Component c = fmus[f].components[k];
            CHECK(fmus[f].setup(c, 0, 0.0, 0.0, 0, 0.0));
            if (fmus[f].a.n_sets)
                CHECK(fmus[f].set_real(c, fmus[f].a.set_refs, fmus[f].a.n_sets,
                                       fmus[f].a.set_values));
            CHECK(fmus[f].enter(c));
            CHECK(fmus[f].exit_init(c));
        }
    for (s = 0; s < max_steps && !failed; s++)
        for (f = 0; f < n_fmus; f++)
            for (k = 0; k < fmus[f].a.instances && s < fmus[f].a.steps; k++) {
                fmi2Component c = fmus[f].components[k];
                double values[MAX_VALUES], t = s * fmus[f].a.step;
                size_t v;
                CHECK(fmus[f].do_step(c, t, fmus[f].a.step, 1));
                CHECK(fmus[f].get_real(c, fmus[f].a.outputs, fmus[f].a.n_outputs, values));
                printf("OUT %d %d %d %a", f, k, s, t + fmus[f].a.step);
                for (v = 0; v < fmus[f].a.n_outputs; v++) printf(" %a", values[v]);
                printf("\n");
            }
    for (f = 0; f < n_fmus; f++) {
        for (k = 0; k < fmus[f].a.instances; k++) {
            CHECK(fmus[f].terminate(fmus[f].components[k]));
            fmus[f].free_instance(fmus[f].components[k]);
        }
        dlclose(fmus[f].a.library);
    }
    fflush(stdout);
    return failed ? 4 : 0;
}
