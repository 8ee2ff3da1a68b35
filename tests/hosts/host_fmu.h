/* What the plain C test hosts share (fmi_host.c for FMI 2.0, fmi3_host.c for FMI 3.0): one
 * FMU's 8 command-line arguments, its library loaded, its functions looked up.
 *
 *   DIR MODEL TOKEN INSTANCES STEP STEPS OUTPUTS SETS
 *   DIR: the extracted FMU; TOKEN: FMI 2's GUID or FMI 3's instantiationToken; OUTPUTS:
 *   Real/Float64 value references to print after each step ("1,2,5" or "-"); SETS:
 *   values set before initialisation ("3=0.5,4=1" or "-").
 */
#ifndef COSIM_TEST_HOST_FMU_H
#define COSIM_TEST_HOST_FMU_H

#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_VALUES 64
#define MAX_INSTANCES 8
#define MAX_FMUS 8
#define FMU_ARGUMENTS 8

typedef struct {
    const char *dir, *model, *token;
    int instances, steps;
    double step;
    unsigned int outputs[MAX_VALUES], set_refs[MAX_VALUES]; /* both standards' references */
    double set_values[MAX_VALUES];
    size_t n_outputs, n_sets;
    void *library;
} HostFmu;

static size_t parse_refs(const char *text, unsigned int *refs, double *values) {
    size_t n = 0;
    char *copy, *item, *save = NULL;
    if (strcmp(text, "-") == 0) return 0;
    copy = strdup(text);
    for (item = strtok_r(copy, ",", &save); item && n < MAX_VALUES;
         item = strtok_r(NULL, ",", &save)) {
        char *equals = strchr(item, '=');
        refs[n] = (unsigned int)strtoul(item, NULL, 10);
        if (values != NULL) values[n] = equals ? strtod(equals + 1, NULL) : 0.0;
        n++;
    }
    free(copy);
    return n;
}

/* The FMU of argv[0 .. 7], its library DIR/binaries/PLATFORM/MODEL.so loaded (RTLD_LOCAL:
 * FMUs side by side). 0, or the exit status: 2 bad arguments, 5 no library. */
static int read_fmu(HostFmu *fmu, char **argv, const char *platform) {
    char library[4096];
    memset(fmu, 0, sizeof *fmu);
    fmu->dir = argv[0];
    fmu->model = argv[1];
    fmu->token = argv[2];
    fmu->instances = atoi(argv[3]);
    fmu->step = strtod(argv[4], NULL);
    fmu->steps = atoi(argv[5]);
    fmu->n_outputs = parse_refs(argv[6], fmu->outputs, NULL);
    fmu->n_sets = parse_refs(argv[7], fmu->set_refs, fmu->set_values);
    if (fmu->instances < 1 || fmu->instances > MAX_INSTANCES) return 2;
    snprintf(library, sizeof library, "%s/binaries/%s/%s.so", fmu->dir, platform, fmu->model);
    fmu->library = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (fmu->library == NULL) {
        printf("ERROR cannot load %s: %s\n", library, dlerror());
        return 5;
    }
    return 0;
}

/* A function of the FMU's library; exit status 5 if it lacks it. */
static void *symbol(const HostFmu *fmu, const char *name) {
    void *found = dlsym(fmu->library, name);
    if (found == NULL) {
        printf("ERROR %s lacks %s\n", fmu->model, name);
        exit(5);
    }
    return found;
}

#endif
