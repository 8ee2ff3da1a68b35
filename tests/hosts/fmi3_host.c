/* A plain C FMI 3.0 co-simulation host, for the tests: fmi_host.c's twin for FMI 3 FMUs,
 * with no Python in it.
 *
 *   fmi3_host [--log-all] [--event-mode] [--early-return] FMU... where each FMU is 8
 *   arguments:
 *     DIR MODEL TOKEN INSTANCES STEP STEPS OUTPUTS SETS
 *   as fmi_host's: OUTPUTS Float64 value references printed after each step, SETS Float64
 *   values set before initialisation. The library is DIR/binaries/x86_64-linux/MODEL.so,
 *   the resource path DIR/resources/ (FMI 3.0: a native path, with its separator).
 *
 * The output is fmi_host's, line for line ("OUT fmu instance step time values..." in %a),
 * so a test compares the two hosts' runs of the twins as text. --event-mode instantiates
 * with eventModeUsed (Event Mode after initialisation, and wherever a step asks for it:
 * "EVENT fmu instance time nextEventTime|-" once it is settled); --early-return with
 * earlyReturnAllowed: a step that returns early prints its OUT line at lastSuccessfulTime
 * ("EARLY fmu instance time" before it) and the host steps on to the same grid point, as
 * fmusim and FMPy's simulate_fmu do. Logger messages print as
 * "LOG ..." lines. Exit status: 0 all calls fmi3OK, 3 an instantiate returned NULL, 4
 * another call failed, 5 a library did not load, 2 bad arguments.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../../src/cosim/fmi/fmi3.h"
#include "host_fmu.h"

typedef fmi3Instance (*Instantiate)(fmi3String, fmi3String, fmi3String, fmi3Boolean,
                                    fmi3Boolean, fmi3Boolean, fmi3Boolean,
                                    const fmi3ValueReference[], size_t,
                                    fmi3InstanceEnvironment, fmi3LogMessageCallback,
                                    fmi3IntermediateUpdateCallback);
typedef fmi3Status (*EnterInit)(fmi3Instance, fmi3Boolean, fmi3Float64, fmi3Float64,
                                fmi3Boolean, fmi3Float64);
typedef fmi3Status (*Plain)(fmi3Instance);
typedef fmi3Status (*Floats)(fmi3Instance, const fmi3ValueReference[], size_t, fmi3Float64[],
                             size_t);
typedef fmi3Status (*DoStep)(fmi3Instance, fmi3Float64, fmi3Float64, fmi3Boolean,
                             fmi3Boolean *, fmi3Boolean *, fmi3Boolean *, fmi3Float64 *);
typedef fmi3Status (*Update)(fmi3Instance, fmi3Boolean *, fmi3Boolean *, fmi3Boolean *,
                             fmi3Boolean *, fmi3Boolean *, fmi3Float64 *);
typedef void (*Free)(fmi3Instance);

typedef struct {
    HostFmu a; /* its arguments and library */
    fmi3Instance instances_[MAX_INSTANCES];
    Instantiate instantiate;
    EnterInit enter;
    Plain exit_init, terminate, enter_event, enter_step;
    Update update;
    double time[MAX_INSTANCES]; /* each instance's communication point */
    Floats get, set;
    DoStep do_step;
    Free free_instance;
} Fmu;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    printf("LOG %s %d %s: %s\n", env ? (const char *)env : "?", (int)status,
           category ? category : "-", message ? message : "");
    fflush(stdout);
}

/* Event Mode until the discrete states are settled, then Step Mode (FMI 3.0, 4.2.x). */
static fmi3Status settle(Fmu *fmu, int f, int k, double time) {
    fmi3Boolean again = fmi3True, terminate, nominals, values, defined = fmi3False;
    fmi3Float64 next = 0.0;
    fmi3Status status = fmi3OK;
    int rounds = 0;
    while (again && status == fmi3OK && rounds++ < 100)
        status = fmu->update(fmu->instances_[k], &again, &terminate, &nominals, &values,
                             &defined, &next);
    if (status != fmi3OK || again) return status != fmi3OK ? status : fmi3Error;
    if (defined) printf("EVENT %d %d %a %a\n", f, k, time, next);
    else printf("EVENT %d %d %a -\n", f, k, time);
    return fmu->enter_step(fmu->instances_[k]);
}

int main(int argc, char **argv) {
    static char names[MAX_FMUS][MAX_INSTANCES][256];
    Fmu fmus[MAX_FMUS];
    int n_fmus = 0, log_all = 0, event_mode = 0, early_return = 0, a = 1, f, k, s;
    int max_steps = 0, failed = 0;
    for (; a < argc && strncmp(argv[a], "--", 2) == 0; a++) {
        if (strcmp(argv[a], "--log-all") == 0) log_all = 1;
        else if (strcmp(argv[a], "--event-mode") == 0) event_mode = 1;
        else if (strcmp(argv[a], "--early-return") == 0) early_return = 1;
        else return 2;
    }
    if ((argc - a) % 8 != 0 || argc == a) {
        fprintf(stderr, "usage: fmi3_host [--log-all] (DIR MODEL TOKEN INSTANCES STEP STEPS "
                        "OUTPUTS SETS)...\n");
        return 2;
    }
    for (; a < argc && n_fmus < MAX_FMUS; a += FMU_ARGUMENTS, n_fmus++) {
        Fmu *fmu = &fmus[n_fmus];
        int problem = read_fmu(&fmu->a, &argv[a], "x86_64-linux");
        if (problem) return problem;
        if (fmu->a.steps > max_steps) max_steps = fmu->a.steps;
        fmu->instantiate = (Instantiate)symbol(&fmu->a, "fmi3InstantiateCoSimulation");
        fmu->enter = (EnterInit)symbol(&fmu->a, "fmi3EnterInitializationMode");
        fmu->exit_init = (Plain)symbol(&fmu->a, "fmi3ExitInitializationMode");
        fmu->terminate = (Plain)symbol(&fmu->a, "fmi3Terminate");
        fmu->enter_event = (Plain)symbol(&fmu->a, "fmi3EnterEventMode");
        fmu->enter_step = (Plain)symbol(&fmu->a, "fmi3EnterStepMode");
        fmu->update = (Update)symbol(&fmu->a, "fmi3UpdateDiscreteStates");
        fmu->get = (Floats)symbol(&fmu->a, "fmi3GetFloat64");
        fmu->set = (Floats)symbol(&fmu->a, "fmi3SetFloat64");
        fmu->do_step = (DoStep)symbol(&fmu->a, "fmi3DoStep");
        fmu->free_instance = (Free)symbol(&fmu->a, "fmi3FreeInstance");
    }
    for (f = 0; f < n_fmus; f++) {
        Fmu *fmu = &fmus[f];
        char resources[4096];
        snprintf(resources, sizeof resources, "%s/resources/", fmu->a.dir);
        for (k = 0; k < fmu->a.instances; k++) {
            snprintf(names[f][k], sizeof names[f][k], "%s_%d", fmu->a.model, k);
            fmu->instances_[k] = fmu->instantiate(names[f][k], fmu->a.token, resources,
                                                  fmi3False, log_all, event_mode, early_return,
                                                  NULL, 0, names[f][k], logger, NULL);
            if (fmu->instances_[k] == NULL) {
                printf("NULL %s\n", names[f][k]);
                fflush(stdout);
                return 3;
            }
        }
    }
#define CHECK(CALL)                                                                          \
    do {                                                                                     \
        fmi3Status status_ = (CALL);                                                         \
        if (status_ != fmi3OK) {                                                             \
            printf("FAILED %s %d: %s -> %d\n", fmus[f].a.model, k, #CALL, (int)status_);       \
            failed = 1;                                                                      \
        }                                                                                    \
    } while (0)
    for (f = 0; f < n_fmus; f++)
        for (k = 0; k < fmus[f].a.instances; k++) {
            fmi3Instance c = fmus[f].instances_[k];
            if (fmus[f].a.n_sets)
                CHECK(fmus[f].set(c, fmus[f].a.set_refs, fmus[f].a.n_sets, fmus[f].a.set_values,
                                  fmus[f].a.n_sets));
            CHECK(fmus[f].enter(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
            CHECK(fmus[f].exit_init(c));
            if (event_mode) CHECK(settle(&fmus[f], f, k, 0.0));
            fmus[f].time[k] = 0.0;
        }
    for (s = 0; s < max_steps && !failed; s++)
        for (f = 0; f < n_fmus; f++)
            for (k = 0; k < fmus[f].a.instances && s < fmus[f].a.steps && !failed; k++) {
                fmi3Instance c = fmus[f].instances_[k];
                double values[MAX_VALUES], grid = (s + 1) * fmus[f].a.step, last = -1.0;
                fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;
                size_t v;
                do { /* to the grid point, in one step or in several early returns */
                    /* fmi_host's steps (s h, h) unless early returns move the time off
                     * the grid: then, as fmusim and FMPy, from there to the grid point */
                    double t = early_return ? fmus[f].time[k] : s * fmus[f].a.step;
                    double h = early_return ? grid - t : fmus[f].a.step;
                    CHECK(fmus[f].do_step(c, t, h, fmi3True, &event, &terminate, &early,
                                          &last));
                    if (terminate || (early && !early_return) || (event && !event_mode)
                        || (early ? !(last > t && last < t + h) : last != t + h)) {
                        printf("FAILED %s %d: doStep flags %d %d %d, last %a\n",
                               fmus[f].a.model, k, event, terminate, early, last);
                        failed = 1;
                        break;
                    }
                    if (early) printf("EARLY %d %d %a\n", f, k, last);
                    /* fmusim's time: lastSuccessfulTime after an early return, else the
                     * grid point (the FMU's t + h may be an ulp off it: within its rule) */
                    fmus[f].time[k] = early ? last : early_return ? grid : t + h;
                    CHECK(fmus[f].get(c, fmus[f].a.outputs, fmus[f].a.n_outputs, values,
                                      fmus[f].a.n_outputs));
                    printf("OUT %d %d %d %a", f, k, s, fmus[f].time[k]);
                    for (v = 0; v < fmus[f].a.n_outputs; v++) printf(" %a", values[v]);
                    printf("\n");
                    if (event) {
                        CHECK(fmus[f].enter_event(c));
                        CHECK(settle(&fmus[f], f, k, fmus[f].time[k]));
                    }
                } while (early && !failed);
            }
    for (f = 0; f < n_fmus; f++) {
        for (k = 0; k < fmus[f].a.instances; k++) {
            CHECK(fmus[f].terminate(fmus[f].instances_[k]));
            fmus[f].free_instance(fmus[f].instances_[k]);
        }
        dlclose(fmus[f].a.library);
    }
    fflush(stdout);
    return failed ? 4 : 0;
}
