/* FMI 3.0 co-simulation entry library of the project's FMUs: the FMI 3 face of the same C
 * layer as the FMI 2 one (docs/fmi3.md).
 *
 * This library is status_shim.c compiled with COSIM_FMI3 and its fmi2 functions hidden
 * (EXPORT empty), plus this file, which maps each FMI 3 call onto them. So an FMI 3
 * instance is the FMI 2 face's instance: the same resource handling (FMI 3's resourcePath
 * is a native path, checked by uri.c), Python started or found the same way, the same GUID
 * check (instantiationToken is the GUID), the same bridge (cosim_bridge.so) and slave, the
 * same FMU-state registry and serialization format,
 * failures returned in-band. Only what FMI 3 says differently is here:
 *
 * - the state machine of FMI 3.0 co-simulation (Instantiated, Initialization Mode, Step
 *   Mode, Event Mode, Terminated; Configuration Mode unused): this face keeps the mode and
 *   refuses a call out of turn with fmi3Error and one message naming the call and the
 *   mode; Event Mode is the slave's step mode. A restored FMU state carries the slave's
 *   mode (docs/fmi-contract.md); Event Mode stays Event Mode if the state is in step mode;
 * - fmi3EnterInitializationMode carries the experiment: fmi2SetupExperiment then
 *   fmi2EnterInitializationMode;
 * - events (FMUs with the `next_event_time` output, docs/fmi-contract.md, whose value
 *   reference the build passes as COSIM_NEXT_EVENT_VR): with earlyReturnAllowed, a step
 *   that would pass the announced time steps only to it and returns early there; with
 *   eventModeUsed, a step that ends on it asks for Event Mode (eventHandlingNeeded), and
 *   fmi3UpdateDiscreteStates gives the next announced time. The event itself happens in
 *   the step (the slave's), so Event Mode has nothing left to update. Without either
 *   flag the announcement is not even read: the FMI 2 twin's steps, to the bit;
 * - fmi3DoStep's other outputs: terminateSimulation only with a discarded step that asks
 *   for it, lastSuccessfulTime the slave's new time t + h (h cut short at an early return)
 *   after a step, else t;
 * - the independent variable, time (value reference COSIM_TIME_VR, given by the build: the
 *   one after the slave's last), is read from the slave (its current communication point)
 *   and never set;
 * - Float64, Int32 and Boolean values are FMI 2's Real, Integer and Boolean (fmi3Boolean
 *   is a C bool, converted); Int32 and Boolean variables are scalars, so nValues must
 *   equal nvr; Float64 arrays (the vector quantities, COSIM_ARRAYS from the build) are
 *   read, and the input and parameter arrays set, as their scalar components, nValues the
 *   sum of the sizes;
 * - what these FMUs do not have (other types, clocks, Configuration Mode, derivatives,
 *   intermediate variables, and Event Mode where nothing is announced) is fmi3Error with
 *   a message naming the call;
 * - messages are plain text (FMI 3's logMessage takes no format), errors always sent.
 *
 * Nothing is written to the host's stdout or stderr.
 */
#define _GNU_SOURCE
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2.h"
#include "fmi3.h"

#ifndef COSIM_TIME_VR
#error "COSIM_TIME_VR: the value reference of time, the build passes it (build.py)"
#endif

/* The FMI 2 face (status_shim.c), hidden in this library */
fmi2Component fmi2Instantiate(fmi2String, fmi2Type, fmi2String, fmi2String,
                              const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
void fmi2FreeInstance(fmi2Component);
fmi2Status fmi2SetDebugLogging(fmi2Component, fmi2Boolean, size_t, const fmi2String[]);
fmi2Status fmi2SetupExperiment(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean,
                               fmi2Real);
fmi2Status fmi2EnterInitializationMode(fmi2Component);
fmi2Status fmi2ExitInitializationMode(fmi2Component);
fmi2Status fmi2Terminate(fmi2Component);
fmi2Status fmi2Reset(fmi2Component);
fmi2Status fmi2GetReal(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
fmi2Status fmi2GetInteger(fmi2Component, const fmi2ValueReference[], size_t, fmi2Integer[]);
fmi2Status fmi2GetBoolean(fmi2Component, const fmi2ValueReference[], size_t, fmi2Boolean[]);
fmi2Status fmi2SetReal(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
fmi2Status fmi2SetInteger(fmi2Component, const fmi2ValueReference[], size_t,
                          const fmi2Integer[]);
fmi2Status fmi2SetBoolean(fmi2Component, const fmi2ValueReference[], size_t,
                          const fmi2Boolean[]);
fmi2Status fmi2DoStep(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
fmi2Status fmi2GetBooleanStatus(fmi2Component, const fmi2StatusKind, fmi2Boolean *);
fmi2Status fmi2GetFMUstate(fmi2Component, fmi2FMUstate *);
fmi2Status fmi2SetFMUstate(fmi2Component, fmi2FMUstate);
fmi2Status fmi2FreeFMUstate(fmi2Component, fmi2FMUstate *);
fmi2Status fmi2SerializedFMUstateSize(fmi2Component, fmi2FMUstate, size_t *);
fmi2Status fmi2SerializeFMUstate(fmi2Component, fmi2FMUstate, fmi2Byte[], size_t);
fmi2Status fmi2DeSerializeFMUstate(fmi2Component, const fmi2Byte[], size_t, fmi2FMUstate *);
fmi2Status cosim_entry_time(fmi2Component, fmi2Real *);
fmi2Status cosim_entry_mode(fmi2Component, fmi2Integer *);

#ifdef COSIM_NEXT_EVENT_VR
#define HAS_EVENTS 1 /* the FMU announces its events: it has Event Mode, returns early */
#else
#define HAS_EVENTS 0
#define COSIM_NEXT_EVENT_VR 0u
#endif
#define NO_EVENT 1e300 /* the announcement's "none ahead" (docs/fmi-contract.md) */
/* The tether's rule for "a step ends on the event" (fmus/tether_spacecraft.py EVENT_SNAP):
 * 1e-12 relative, floor 1 s; with a start time other than 0 two roundings differ an ulp. */
#define SAME_INSTANT 1e-12

/* FMI 3.0's co-simulation modes; the slave's (slave.py) are the first four, Event Mode is
 * the slave's step mode. */
typedef enum { INSTANTIATED, INITIALIZATION, STEP, TERMINATED, EVENT } Mode;
static const char *const MODE_NAMES[] = {"Instantiated", "Initialization Mode", "Step Mode",
                                         "Terminated", "Event Mode"};
#define IN(mode) (1u << (mode))

typedef struct {
    fmi2Component inner; /* the FMI 2 face's instance */
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log; /* may be NULL: the host wants no messages */
    fmi2CallbackFunctions callbacks; /* given to the FMI 2 face: its logger is relay() */
    Mode mode;
    int event_mode_used, early_return_allowed; /* as instantiated */
    char name[128]; /* the instance's name: FMI 3's logMessage takes none, so it leads
                     * each message, as the slave's do */
} Face;

/* fmi2Status and fmi3Status number OK, Warning, Discard, Error and Fatal alike */
#define AS3(status) ((fmi3Status)(status))

/* The FMI 2 face's messages (plain text in this library, COSIM_FMI3), to the host. */
static void relay(fmi2ComponentEnvironment environment, fmi2String name, fmi2Status status,
                  fmi2String category, fmi2String message, ...) {
    Face *face = environment;
    (void)name;
    if (face != NULL && face->log != NULL)
        face->log(face->environment, AS3(status), category ? category : "logAll",
                  message ? message : "");
}

/* A refusal of this face: one message, sent whatever the logging flag. */
static fmi3Status refuse(const Face *face, const char *format, ...) {
    char text[1024];
    va_list args;
    if (face == NULL || face->log == NULL) return fmi3Error;
    int lead = snprintf(text, sizeof text, "%s: ", face->name);
    if (lead < 0 || (size_t)lead >= sizeof text) lead = 0;
    va_start(args, format);
    vsnprintf(text + lead, sizeof text - (size_t)lead, format, args);
    va_end(args);
    face->log(face->environment, fmi3Error, "logStatusError", text);
    return fmi3Error;
}

#define FACE(instance) ((Face *)(instance))

/* Is the call allowed in the instance's mode? If not: why, to the host, and 0. */
static int allowed(const Face *face, const char *call, unsigned modes, const char *where) {
    if (modes & IN(face->mode)) return 1;
    refuse(face, "%s is not allowed in %s (only in %s)", call, MODE_NAMES[face->mode], where);
    return 0;
}

static int same_instant(double a, double b) {
    double scale = b < 0 ? -b : b, difference = a > b ? a - b : b - a;
    return difference <= SAME_INSTANT * (scale > 1.0 ? scale : 1.0);
}

/* The FMU's next announced event, from its `next_event_time` output. */
static fmi2Status announced(const Face *face, double *time) {
    const fmi2ValueReference reference = COSIM_NEXT_EVENT_VR;
    return fmi2GetReal(face->inner, &reference, 1, time);
}

/* ---- version, logging, instances ------------------------------------------------------- */

EXPORT3 const char *fmi3GetVersion(void) { return "3.0"; }

EXPORT3 fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn,
                                       size_t nCategories, const fmi3String categories[]) {
    if (instance == NULL) return fmi3Error;
    return AS3(fmi2SetDebugLogging(FACE(instance)->inner, loggingOn, nCategories, categories));
}

EXPORT3 fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Face *face = calloc(1, sizeof *face);
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate; /* providesIntermediateUpdate is false */
    if (face == NULL) return NULL;
    face->environment = instanceEnvironment;
    face->log = logMessage;
    snprintf(face->name, sizeof face->name, "%s", instanceName ? instanceName : "");
    face->callbacks.logger = relay;
    face->callbacks.allocateMemory = calloc;
    face->callbacks.freeMemory = free;
    face->callbacks.componentEnvironment = face;
    face->mode = INSTANTIATED;
    face->event_mode_used = eventModeUsed != fmi3False;
    face->early_return_allowed = earlyReturnAllowed != fmi3False; /* only announcers do */
    if (eventModeUsed && !HAS_EVENTS) {
        refuse(face, "cosim FMU: fmi3InstantiateCoSimulation with eventModeUsed: this FMU "
               "has no Event Mode (hasEventMode is false in its modelDescription.xml)");
    } else if (nRequiredIntermediateVariables > 0) {
        refuse(face, "cosim FMU: fmi3InstantiateCoSimulation: %zu required intermediate "
               "variables, but this FMU has none", nRequiredIntermediateVariables);
    } else {
        face->inner = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken,
                                      resourcePath, &face->callbacks, visible, loggingOn);
    }
    if (face->inner == NULL) { /* the FMI 2 face said why */
        free(face);
        return NULL;
    }
    return face;
}

EXPORT3 void fmi3FreeInstance(fmi3Instance instance) {
    if (instance == NULL) return;
    fmi2FreeInstance(FACE(instance)->inner);
    free(instance);
}

/* ---- the state machine ----------------------------------------------------------------- */

/* A transition of the FMI 2 face's: the new mode if it succeeded. */
static fmi3Status moved(Face *face, fmi2Status status, Mode to) {
    if (status <= fmi2Warning) face->mode = to;
    return AS3(status);
}

EXPORT3 fmi3Status fmi3EnterInitializationMode(fmi3Instance instance,
                                               fmi3Boolean toleranceDefined,
                                               fmi3Float64 tolerance, fmi3Float64 startTime,
                                               fmi3Boolean stopTimeDefined,
                                               fmi3Float64 stopTime) {
    Face *face = FACE(instance);
    fmi2Status status;
    if (instance == NULL) return fmi3Error;
    if (!allowed(face, "fmi3EnterInitializationMode", IN(INSTANTIATED), "Instantiated"))
        return fmi3Error;
    status = fmi2SetupExperiment(face->inner, toleranceDefined, tolerance, startTime,
                                 stopTimeDefined, stopTime);
    if (status >= fmi2Error) return AS3(status);
    return moved(face, fmi2EnterInitializationMode(face->inner), INITIALIZATION);
}

/* FMI 3.0: with eventModeUsed the instance leaves Initialization Mode into Event Mode. */
EXPORT3 fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Face *face = FACE(instance);
    if (instance == NULL) return fmi3Error;
    if (!allowed(face, "fmi3ExitInitializationMode", IN(INITIALIZATION), "Initialization Mode"))
        return fmi3Error;
    return moved(face, fmi2ExitInitializationMode(face->inner),
                 face->event_mode_used ? EVENT : STEP);
}

EXPORT3 fmi3Status fmi3Terminate(fmi3Instance instance) {
    Face *face = FACE(instance);
    if (instance == NULL) return fmi3Error;
    if (!allowed(face, "fmi3Terminate", IN(STEP) | IN(EVENT), "Step Mode or Event Mode"))
        return fmi3Error;
    return moved(face, fmi2Terminate(face->inner), TERMINATED);
}

EXPORT3 fmi3Status fmi3Reset(fmi3Instance instance) {
    return instance ? moved(FACE(instance), fmi2Reset(FACE(instance)->inner), INSTANTIATED)
                    : fmi3Error;
}

/* Event Mode: only for an instance made with eventModeUsed, of an FMU that has it. */
static int event_mode_possible(const Face *face, const char *call) {
    if (!HAS_EVENTS) {
        refuse(face, "%s: this FMU has no Event Mode (hasEventMode is false: it announces no "
               "events)", call);
        return 0;
    }
    if (!face->event_mode_used) {
        refuse(face, "%s: this instance does not use Event Mode (fmi3InstantiateCoSimulation "
               "had eventModeUsed false)", call);
        return 0;
    }
    return 1;
}

EXPORT3 fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    Face *face = FACE(instance);
    if (instance == NULL) return fmi3Error;
    if (!event_mode_possible(face, "fmi3EnterEventMode")
        || !allowed(face, "fmi3EnterEventMode", IN(STEP), "Step Mode"))
        return fmi3Error;
    face->mode = EVENT;
    return fmi3OK;
}

EXPORT3 fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    Face *face = FACE(instance);
    if (instance == NULL) return fmi3Error;
    if (!event_mode_possible(face, "fmi3EnterStepMode")
        || !allowed(face, "fmi3EnterStepMode", IN(EVENT), "Event Mode"))
        return fmi3Error;
    face->mode = STEP;
    return fmi3OK;
}

/* The event happened in the step that reached it (the slave's), so there is nothing left
 * to update: one call settles Event Mode, and says when the next event is. */
EXPORT3 fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance,
                                            fmi3Boolean *discreteStatesNeedUpdate,
                                            fmi3Boolean *terminateSimulation,
                                            fmi3Boolean *nominalsOfContinuousStatesChanged,
                                            fmi3Boolean *valuesOfContinuousStatesChanged,
                                            fmi3Boolean *nextEventTimeDefined,
                                            fmi3Float64 *nextEventTime) {
    Face *face = FACE(instance);
    double event = NO_EVENT;
    fmi2Status status;
    if (instance == NULL) return fmi3Error;
    if (!event_mode_possible(face, "fmi3UpdateDiscreteStates")
        || !allowed(face, "fmi3UpdateDiscreteStates", IN(EVENT), "Event Mode"))
        return fmi3Error;
    if ((status = announced(face, &event)) >= fmi2Error) return AS3(status);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = event < NO_EVENT;
    if (nextEventTime) *nextEventTime = event < NO_EVENT ? event : 0.0;
    return AS3(status);
}

/* With early return allowed, a step that would pass the announced event ends on it. */
EXPORT3 fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                              fmi3Float64 communicationStepSize,
                              fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                              fmi3Boolean *eventHandlingNeeded,
                              fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                              fmi3Float64 *lastSuccessfulTime) {
    Face *face = FACE(instance);
    const double t = currentCommunicationPoint, end = t + communicationStepSize;
    double h = communicationStepSize, event = NO_EVENT;
    int early = 0, on_event = 0, taken;
    fmi2Status status;
    fmi2Boolean terminate = fmi2False;
    if (instance == NULL) return fmi3Error;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return refuse(face, "fmi3DoStep: an output argument is NULL");
    if (!allowed(face, "fmi3DoStep", IN(STEP),
                 face->mode == EVENT ? "Step Mode: fmi3EnterStepMode first" : "Step Mode"))
        return fmi3Error;
    if (HAS_EVENTS && (face->early_return_allowed || face->event_mode_used)) {
        if ((status = announced(face, &event)) >= fmi2Error) return AS3(status);
        if (face->early_return_allowed && event > t && event < end
            && !same_instant(event, end) && !same_instant(event, t)) {
            h = event - t;
            early = 1;
        }
        on_event = early || same_instant(end, event);
    }
    status = fmi2DoStep(face->inner, t, h, noSetFMUStatePriorToCurrentPoint);
    if (status == fmi2Discard)
        fmi2GetBooleanStatus(face->inner, fmi2Terminated, &terminate);
    taken = status <= fmi2Warning;
    *earlyReturn = early && taken;
    *eventHandlingNeeded = face->event_mode_used && on_event && taken;
    *terminateSimulation = terminate != fmi2False;
    /* as the slave's time: t + h in double, or unchanged for a step not taken */
    *lastSuccessfulTime = taken ? t + h : t;
    return AS3(status);
}

/* What FMI 3 has and these FMUs do not: fmi3Error and why. */
#define NOT_USED(NAME, PARAMS, WHY)                                                         \
    EXPORT3 fmi3Status NAME PARAMS {                                                        \
        return instance ? refuse(FACE(instance), #NAME ": " WHY) : fmi3Error;               \
    }

NOT_USED(fmi3EnterConfigurationMode, (fmi3Instance instance),
         "this FMU has no structural parameters: Configuration Mode is not used")
NOT_USED(fmi3ExitConfigurationMode, (fmi3Instance instance),
         "this FMU has no structural parameters: Configuration Mode is not used")
NOT_USED(fmi3EvaluateDiscreteStates, (fmi3Instance instance),
         "not provided: the discrete states change in fmi3DoStep (this FMU has no clocks)")

/* ---- values ---------------------------------------------------------------------------- */

/* Scalars only (Int32, Boolean; Float64 without an array asked): one value per reference. */
static int scalars(const Face *face, const char *call, const fmi3ValueReference vr[],
                   size_t nvr, const void *values, size_t nValues) {
    if (nValues != nvr) {
        refuse(face, "%s: %zu values for %zu value references (the variables asked "
               "for are scalars)", call, nValues, nvr);
        return 0;
    }
    if (nvr > 0 && (vr == NULL || values == NULL)) {
        refuse(face, "%s: no array of value references or values", call);
        return 0;
    }
    return 1;
}

static int asks_for_time(const fmi3ValueReference vr[], size_t nvr) {
    size_t k;
    for (k = 0; k < nvr; k++)
        if (vr[k] == COSIM_TIME_VR) return 1;
    return 0;
}

/* Values with time among them: the others from the slave, then the time. */
static fmi3Status get_with_time(const Face *face, const fmi3ValueReference vr[], size_t nvr,
                                fmi3Float64 values[]) {
    fmi3ValueReference *others = calloc(nvr, sizeof *others);
    fmi3Float64 *got = calloc(nvr, sizeof *got), now = 0.0;
    fmi2Status status = fmi2OK, timed;
    size_t k, n = 0, j = 0;
    if (others == NULL || got == NULL) {
        free(others);
        free(got);
        return refuse(face, "fmi3GetFloat64: out of memory");
    }
    for (k = 0; k < nvr; k++)
        if (vr[k] != COSIM_TIME_VR) others[n++] = vr[k];
    if (n > 0) status = fmi2GetReal(face->inner, others, n, got);
    if (status <= fmi2Warning && (timed = cosim_entry_time(face->inner, &now)) > status)
        status = timed;
    if (status <= fmi2Warning)
        for (k = 0; k < nvr; k++) values[k] = vr[k] == COSIM_TIME_VR ? now : got[j++];
    free(others);
    free(got);
    return AS3(status);
}

/* ---- Float64 arrays: the vector quantities, as their scalar components -----------------
 * COSIM_ARRAYS (from the build, fmi3_description.arrays): rows {array, component 1, 2, 3,
 * settable} of value references (settable: an input or parameter array). An array is a
 * second name for its components, one storage: getting it gets them through the FMI 2
 * instance, setting a settable one sets them (so the values are the scalars', bit for bit,
 * and a set of either is seen by a get of both); an output array is never set. */
#define ARRAY_SIZE 3
#define SETTABLE (1 + ARRAY_SIZE)
#ifdef COSIM_ARRAYS
static const fmi3ValueReference ARRAYS[][2 + ARRAY_SIZE] = {COSIM_ARRAYS};
#define N_ARRAYS (sizeof ARRAYS / sizeof ARRAYS[0])
#else
static const fmi3ValueReference ARRAYS[1][2 + ARRAY_SIZE] = {{0}};
#define N_ARRAYS 0u
#endif

/* The row of the array with value reference `reference`, or -1 for a scalar. */
static long array_of(fmi3ValueReference reference) {
#ifdef COSIM_ARRAYS
    size_t k;
    for (k = 0; k < N_ARRAYS; k++)
        if (ARRAYS[k][0] == reference) return (long)k;
#endif
    (void)reference;
    return -1;
}

static int asks_for_array(const fmi3ValueReference vr[], size_t nvr) {
    size_t k;
    if (N_ARRAYS == 0 || vr == NULL) return 0;
    for (k = 0; k < nvr; k++)
        if (array_of(vr[k]) >= 0) return 1;
    return 0;
}

/* Scalars and arrays mixed: the value references of the values, in the order asked, each
 * array's ARRAY_SIZE components in a row (*expanded, malloc'd, *n of them); nValues must
 * be that count, or fmi3Error with one message and nothing allocated. */
static fmi3Status expand(const Face *face, const char *call, const fmi3ValueReference vr[],
                         size_t nvr, const void *values, size_t nValues,
                         fmi3ValueReference **expanded, size_t *n) {
    size_t k, j, count = 0;
    long row;
    for (k = 0; k < nvr; k++) count += array_of(vr[k]) >= 0 ? ARRAY_SIZE : 1;
    if (nValues != count)
        return refuse(face, "%s: %zu values for %zu value references holding %zu (an array "
                      "has %d)", call, nValues, nvr, count, ARRAY_SIZE);
    if (values == NULL) return refuse(face, "%s: no array of values", call);
    if ((*expanded = calloc(count, sizeof **expanded)) == NULL)
        return refuse(face, "%s: out of memory", call);
    for (k = 0, count = 0; k < nvr; k++)
        if ((row = array_of(vr[k])) < 0) (*expanded)[count++] = vr[k];
        else
            for (j = 1; j <= ARRAY_SIZE; j++) (*expanded)[count++] = ARRAYS[row][j];
    *n = count;
    return fmi3OK;
}

static fmi3Status get_arrays(const Face *face, const fmi3ValueReference vr[], size_t nvr,
                             fmi3Float64 values[], size_t nValues) {
    fmi3ValueReference *expanded = NULL;
    size_t n = 0;
    fmi3Status status = expand(face, "fmi3GetFloat64", vr, nvr, values, nValues, &expanded,
                               &n);
    if (status != fmi3OK) return status;
    status = asks_for_time(expanded, n) ? get_with_time(face, expanded, n, values)
                                        : AS3(fmi2GetReal(face->inner, expanded, n, values));
    free(expanded);
    return status;
}

static fmi3Status refuse_time_set(const Face *face) {
    return refuse(face, "fmi3SetFloat64: time (value reference %u) is the independent "
                  "variable: fmi3EnterInitializationMode and fmi3DoStep set it",
                  (unsigned)COSIM_TIME_VR);
}

/* A set with arrays: each settable array's values go to its components (one fmi2SetReal
 * for the whole call: the slave checks every value before it stores any, so a refused set
 * changes nothing); an output array in it refuses the call. */
static fmi3Status set_arrays(const Face *face, const fmi3ValueReference vr[], size_t nvr,
                             const fmi3Float64 values[], size_t nValues) {
    fmi3ValueReference *expanded = NULL;
    size_t k, n = 0;
    long row;
    fmi3Status status;
    for (k = 0; k < nvr; k++)
        if ((row = array_of(vr[k])) >= 0 && !ARRAYS[row][SETTABLE])
            return refuse(face, "fmi3SetFloat64: value reference %u is an output array (of "
                          "%d outputs): it cannot be set", (unsigned)vr[k], ARRAY_SIZE);
    if ((status = expand(face, "fmi3SetFloat64", vr, nvr, values, nValues, &expanded, &n))
        != fmi3OK)
        return status;
    status = asks_for_time(expanded, n) ? refuse_time_set(face)
                                        : AS3(fmi2SetReal(face->inner, expanded, n, values));
    free(expanded);
    return status;
}

EXPORT3 fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, fmi3Float64 values[], size_t nValues) {
    if (instance == NULL) return fmi3Error;
    if (asks_for_array(vr, nvr)) return get_arrays(FACE(instance), vr, nvr, values, nValues);
    if (!scalars(FACE(instance), "fmi3GetFloat64", vr, nvr, values, nValues)) return fmi3Error;
    if (asks_for_time(vr, nvr)) return get_with_time(FACE(instance), vr, nvr, values);
    return AS3(fmi2GetReal(FACE(instance)->inner, vr, nvr, values));
}

EXPORT3 fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, const fmi3Float64 values[], size_t nValues) {
    if (instance == NULL) return fmi3Error;
    if (asks_for_array(vr, nvr)) return set_arrays(FACE(instance), vr, nvr, values, nValues);
    if (!scalars(FACE(instance), "fmi3SetFloat64", vr, nvr, values, nValues)) return fmi3Error;
    if (asks_for_time(vr, nvr)) return refuse_time_set(FACE(instance));
    return AS3(fmi2SetReal(FACE(instance)->inner, vr, nvr, values));
}

/* fmi3Int32 is fmi2Integer (int, 32 bits here) */
_Static_assert(sizeof(fmi3Int32) == sizeof(fmi2Integer), "Int32 is FMI 2's Integer");

EXPORT3 fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, fmi3Int32 values[], size_t nValues) {
    if (instance == NULL) return fmi3Error;
    if (!scalars(FACE(instance), "fmi3GetInt32", vr, nvr, values, nValues)) return fmi3Error;
    return AS3(fmi2GetInteger(FACE(instance)->inner, vr, nvr, (fmi2Integer *)values));
}

EXPORT3 fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, const fmi3Int32 values[], size_t nValues) {
    if (instance == NULL) return fmi3Error;
    if (!scalars(FACE(instance), "fmi3SetInt32", vr, nvr, values, nValues)) return fmi3Error;
    return AS3(fmi2SetInteger(FACE(instance)->inner, vr, nvr, (const fmi2Integer *)values));
}

/* fmi3Boolean is a C bool, fmi2Boolean an int: converted through a buffer */
EXPORT3 fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, fmi3Boolean values[], size_t nValues) {
    fmi2Boolean *ints;
    fmi2Status status;
    size_t k;
    if (instance == NULL) return fmi3Error;
    if (!scalars(FACE(instance), "fmi3GetBoolean", vr, nvr, values, nValues)) return fmi3Error;
    if ((ints = calloc(nvr + 1, sizeof *ints)) == NULL)
        return refuse(FACE(instance), "fmi3GetBoolean: out of memory");
    status = fmi2GetBoolean(FACE(instance)->inner, vr, nvr, ints);
    if (status <= fmi2Warning)
        for (k = 0; k < nvr; k++) values[k] = ints[k] != fmi2False;
    free(ints);
    return AS3(status);
}

EXPORT3 fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, const fmi3Boolean values[], size_t nValues) {
    fmi2Boolean *ints;
    fmi2Status status;
    size_t k;
    if (instance == NULL) return fmi3Error;
    if (!scalars(FACE(instance), "fmi3SetBoolean", vr, nvr, values, nValues)) return fmi3Error;
    if ((ints = calloc(nvr + 1, sizeof *ints)) == NULL)
        return refuse(FACE(instance), "fmi3SetBoolean: out of memory");
    for (k = 0; k < nvr; k++) ints[k] = values[k] ? fmi2True : fmi2False;
    status = fmi2SetBoolean(FACE(instance)->inner, vr, nvr, ints);
    free(ints);
    return AS3(status);
}

/* A type this FMU has no variable of: nothing asked is fmi3OK, any reference fmi3Error. */
static fmi3Status no_such_type(fmi3Instance instance, const char *call, const char *type,
                               const fmi3ValueReference vr[], size_t nvr) {
    if (instance == NULL) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    return refuse(FACE(instance), "%s: this FMU has no %s variables (value reference %u)",
                  call, type, vr ? vr[0] : 0u);
}

#define NO_TYPE(TYPE, CTYPE)                                                                \
    EXPORT3 fmi3Status fmi3Get##TYPE(fmi3Instance instance, const fmi3ValueReference vr[],  \
                                     size_t nvr, CTYPE values[], size_t nValues) {          \
        (void)values, (void)nValues;                                                        \
        return no_such_type(instance, "fmi3Get" #TYPE, #TYPE, vr, nvr);                     \
    }                                                                                       \
    EXPORT3 fmi3Status fmi3Set##TYPE(fmi3Instance instance, const fmi3ValueReference vr[],  \
                                     size_t nvr, const CTYPE values[], size_t nValues) {    \
        (void)values, (void)nValues;                                                        \
        return no_such_type(instance, "fmi3Set" #TYPE, #TYPE, vr, nvr);                     \
    }

NO_TYPE(Float32, fmi3Float32)
NO_TYPE(Int8, fmi3Int8)
NO_TYPE(UInt8, fmi3UInt8)
NO_TYPE(Int16, fmi3Int16)
NO_TYPE(UInt16, fmi3UInt16)
NO_TYPE(UInt32, fmi3UInt32)
NO_TYPE(Int64, fmi3Int64)
NO_TYPE(UInt64, fmi3UInt64)
NO_TYPE(String, fmi3String)

EXPORT3 fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[],
                                 size_t nvr, size_t valueSizes[], fmi3Binary values[],
                                 size_t nValues) {
    (void)valueSizes, (void)values, (void)nValues;
    return no_such_type(instance, "fmi3GetBinary", "Binary", vr, nvr);
}

EXPORT3 fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[],
                                 size_t nvr, const size_t valueSizes[],
                                 const fmi3Binary values[], size_t nValues) {
    (void)valueSizes, (void)values, (void)nValues;
    return no_such_type(instance, "fmi3SetBinary", "Binary", vr, nvr);
}

EXPORT3 fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, fmi3Clock values[]) {
    (void)values;
    return no_such_type(instance, "fmi3GetClock", "Clock", vr, nvr);
}

EXPORT3 fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, const fmi3Clock values[]) {
    (void)values;
    return no_such_type(instance, "fmi3SetClock", "Clock", vr, nvr);
}

#define NO_CLOCKS "this FMU has no clocks"
NOT_USED(fmi3GetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]), NO_CLOCKS)
NOT_USED(fmi3GetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]), NO_CLOCKS)
NOT_USED(fmi3GetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference vr[],
                               size_t nvr, fmi3Float64 shifts[]), NO_CLOCKS)
NOT_USED(fmi3GetShiftFraction, (fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[]),
         NO_CLOCKS)
NOT_USED(fmi3SetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, const fmi3Float64 intervals[]), NO_CLOCKS)
NOT_USED(fmi3SetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]), NO_CLOCKS)
NOT_USED(fmi3SetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference vr[],
                               size_t nvr, const fmi3Float64 shifts[]), NO_CLOCKS)
NOT_USED(fmi3SetShiftFraction, (fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]), NO_CLOCKS)

/* ---- dependencies and derivatives: in the model description only ------------------------ */

#define NO_DERIVATIVES "this FMU provides no derivatives"
NOT_USED(fmi3GetNumberOfVariableDependencies,
         (fmi3Instance instance, fmi3ValueReference valueReference, size_t *nDependencies),
         "not provided: the modelDescription.xml's ModelStructure lists the dependencies")
NOT_USED(fmi3GetVariableDependencies,
         (fmi3Instance instance, fmi3ValueReference dependent,
          size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
          size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
          size_t nDependencies),
         "not provided: the modelDescription.xml's ModelStructure lists the dependencies")
NOT_USED(fmi3GetDirectionalDerivative,
         (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
          const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
          size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity), NO_DERIVATIVES)
NOT_USED(fmi3GetAdjointDerivative,
         (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
          const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
          size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity), NO_DERIVATIVES)
NOT_USED(fmi3GetOutputDerivatives,
         (fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
          const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues), NO_DERIVATIVES)

/* ---- FMU states: the FMI 2 face's registry and serialization ---------------------------- */

EXPORT3 fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    return instance ? AS3(fmi2GetFMUstate(FACE(instance)->inner, state)) : fmi3Error;
}

/* The state carries the slave's mode (docs/fmi-contract.md): the face follows it. Event
 * Mode is not in the state: an instance in Event Mode given a state in step mode stays in
 * Event Mode (FMI 3.0 has no transition for fmi3SetFMUState). */
EXPORT3 fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    Face *face = FACE(instance);
    fmi2Integer mode = -1;
    fmi2Status status, read;
    if (instance == NULL) return fmi3Error;
    status = fmi2SetFMUstate(face->inner, state);
    if (status > fmi2Warning) return AS3(status);
    if ((read = cosim_entry_mode(face->inner, &mode)) > status) status = read;
    if (mode < INSTANTIATED || mode > TERMINATED)
        return refuse(face, "fmi3SetFMUState: the restored slave is in no FMI mode (%d)",
                      (int)mode);
    if (!(mode == STEP && face->mode == EVENT)) face->mode = (Mode)mode;
    return AS3(status);
}

EXPORT3 fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    return instance ? AS3(fmi2FreeFMUstate(FACE(instance)->inner, state)) : fmi3Error;
}

EXPORT3 fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state,
                                              size_t *size) {
    return instance ? AS3(fmi2SerializedFMUstateSize(FACE(instance)->inner, state, size))
                    : fmi3Error;
}

EXPORT3 fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state,
                                         fmi3Byte serializedState[], size_t size) {
    return instance ? AS3(fmi2SerializeFMUstate(FACE(instance)->inner, state,
                                                (fmi2Byte *)serializedState, size))
                    : fmi3Error;
}

EXPORT3 fmi3Status fmi3DeserializeFMUState(fmi3Instance instance,
                                           const fmi3Byte serializedState[], size_t size,
                                           fmi3FMUState *state) {
    return instance ? AS3(fmi2DeSerializeFMUstate(FACE(instance)->inner,
                                                  (const fmi2Byte *)serializedState, size,
                                                  state))
                    : fmi3Error;
}

/* ---- Model Exchange and Scheduled Execution: not these FMUs' interface types ------------
 * Exported all the same: importers (FMPy) resolve every FMI 3 function when they load. */

#define CO_SIMULATION_ONLY "this FMU is for co-simulation only"

static fmi3Instance not_co_simulation(fmi3InstanceEnvironment environment,
                                      fmi3LogMessageCallback logMessage, const char *call) {
    if (logMessage != NULL)
        logMessage(environment, fmi3Error, "logStatusError", call);
    return NULL;
}

EXPORT3 fmi3Instance fmi3InstantiateModelExchange(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible;
    (void)loggingOn;
    return not_co_simulation(instanceEnvironment, logMessage,
                             "fmi3InstantiateModelExchange: " CO_SIMULATION_ONLY);
}

EXPORT3 fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, void (*clockUpdate)(fmi3InstanceEnvironment),
    void (*lockPreemption)(void), void (*unlockPreemption)(void)) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible;
    (void)loggingOn, (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    return not_co_simulation(instanceEnvironment, logMessage,
                             "fmi3InstantiateScheduledExecution: " CO_SIMULATION_ONLY);
}

NOT_USED(fmi3ActivateModelPartition, (fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime), CO_SIMULATION_ONLY)
NOT_USED(fmi3EnterContinuousTimeMode, (fmi3Instance instance), CO_SIMULATION_ONLY)
NOT_USED(fmi3CompletedIntegratorStep, (fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation), CO_SIMULATION_ONLY)
NOT_USED(fmi3SetTime, (fmi3Instance instance, fmi3Float64 time), CO_SIMULATION_ONLY)
NOT_USED(fmi3SetContinuousStates, (fmi3Instance instance, const fmi3Float64 states[],
                                   size_t nStates), CO_SIMULATION_ONLY)
NOT_USED(fmi3GetContinuousStateDerivatives, (fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nStates), CO_SIMULATION_ONLY)
NOT_USED(fmi3GetEventIndicators, (fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators), CO_SIMULATION_ONLY)
NOT_USED(fmi3GetContinuousStates, (fmi3Instance instance, fmi3Float64 states[],
                                   size_t nStates), CO_SIMULATION_ONLY)
NOT_USED(fmi3GetNominalsOfContinuousStates, (fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nStates), CO_SIMULATION_ONLY)
NOT_USED(fmi3GetNumberOfEventIndicators, (fmi3Instance instance, size_t *nEventIndicators),
         CO_SIMULATION_ONLY)
NOT_USED(fmi3GetNumberOfContinuousStates, (fmi3Instance instance, size_t *nStates),
         CO_SIMULATION_ONLY)
