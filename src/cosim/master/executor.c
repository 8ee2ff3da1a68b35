/* The master's macro step in C: the same algorithm as Master._micro_steps (master.py),
 * run from a program the Python side compiles once (executor.py). It calls the FMUs'
 * fmi2 or fmi3 functions directly: no Python between calls, so the master's own cost per
 * FMU call is a few tens of nanoseconds instead of microseconds. An FMI 3 instance
 * (`fmi3`) is called with FMI 3.0's signatures: nValues after the values, fmi3Boolean a
 * C bool, fmi3DoStep with its four outputs (early return is not allowed to the instances
 * run here: the Python loop takes those). An instance using Event Mode (`enter_event` set)
 * whose step reports eventHandlingNeeded is settled right after it, as RawCalls.do_step
 * does: fmi3EnterEventMode, fmi3UpdateDiscreteStates until discreteStatesNeedUpdate is
 * false (at most MAX_EVENT_ITERATIONS calls), fmi3EnterStepMode. A terminateSimulation
 * there ends the macro step with -1 (the Python side raises TerminateSimulation).
 *
 * Values travel as one double per connection: `current` (the source's last value),
 * `when` (the time it was read) and `slope` (from the value before, for linear
 * extrapolation). Integer and Boolean values are whole numbers held as doubles.
 *
 * The program is a list of (opcode, argument) pairs for one macro step:
 *   MICRO j        micro step j begins: tj = t + j H / micro_count
 *   SAMPLE b       read batch b, its values are new at tj (slope from the last ones)
 *   FRESH_COPY     fresh = current (Gauss-Seidel: outputs after the step of those stepped)
 *   TURN i         instance i steps next: t_mid = tj + h_i / 2 for its inputs
 *   WRITE b        write batch b by its rules (hold, extrapolate, fresh, fresh midpoint,
 *                  interpolate: extrapolate plus the bend, as PREDICT_BENT)
 *   STEP i         doStep(tj, h_i, no_set_prior)
 *   READ_FRESH b   read batch b into fresh
 *   PROPAGATE      values = current (the macro point t + H)
 *   PROP_WRITE b   write batch b from values
 *   PROP_READ b    read batch b into values
 *   END            every connection's value is new at t + H
 * and, for the parts of a step-controlled run (step_control.Controlled: the adaptive
 * part's step from t to t_end, a fixed-period part's sample at t), programs that end in
 *   RETURN         the program is done
 * and use
 *   WHOLE i        instance i steps the whole span: h_i = t_end - t
 *   PREDICT        values = each connection's rule (hold, line) at tj
 *   COMMIT b       the connections of batch b have values new at tj
 *   END_SOME b     the connections of batch b have values new at t_end
 *   NORM b         before END_SOME (the history still the step's start): norm_sum = the
 *                  indicator's weighted squares over the connections of batch b, in
 *                  their order (estimate.weighted_squares, the same arithmetic)
 *   PREDICT_BENT   PREDICT plus each connection's bend (a trailing part's quadratic
 *                  interpolation: bend (tj - when) (tj - pivot), the parabola through the
 *                  source's last three points in Newton's form; bend 0 off the adaptive
 *                  part's lines)
 * A batch not changed since it was last written is not written again.
 *
 * cosim_read_row reads a run's recorded outputs: batches whose `connections` are the
 * row's columns, one call for the whole row.
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>

typedef int (*do_step_fn)(void *, double, double, int);
typedef int (*get_real_fn)(void *, const unsigned *, size_t, double *);
typedef int (*set_real_fn)(void *, const unsigned *, size_t, const double *);
typedef int (*get_int_fn)(void *, const unsigned *, size_t, int *);
typedef int (*set_int_fn)(void *, const unsigned *, size_t, const int *);
/* FMI 3.0 */
typedef int (*do_step3_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*get_real3_fn)(void *, const unsigned *, size_t, double *, size_t);
typedef int (*set_real3_fn)(void *, const unsigned *, size_t, const double *, size_t);
typedef int (*get_int3_fn)(void *, const unsigned *, size_t, int *, size_t);
typedef int (*set_int3_fn)(void *, const unsigned *, size_t, const int *, size_t);
typedef int (*get_bool3_fn)(void *, const unsigned *, size_t, bool *, size_t);
typedef int (*set_bool3_fn)(void *, const unsigned *, size_t, const bool *, size_t);
typedef int (*mode3_fn)(void *);  /* fmi3EnterEventMode, fmi3EnterStepMode */
typedef int (*update3_fn)(void *, bool *, bool *, bool *, bool *, bool *, double *);

#define MAX_EVENT_ITERATIONS 100  /* as instance.py's */
/* Instance.event_call: the call that failed or asked to terminate */
enum { DO_STEP_CALL, ENTER_EVENT_CALL, UPDATE_CALL, ENTER_STEP_CALL, UNSETTLED };

enum { REAL = 0, INTEGER = 1, BOOLEAN = 2 };  /* both C int in FMI 2.0 */
enum { HOLD, EXTRAPOLATE, FRESH, FRESH_MIDPOINT, INTERPOLATE };  /* INTERPOLATE: bent */
enum { MICRO, SAMPLE, FRESH_COPY, TURN, WRITE, STEP, READ_FRESH, PROPAGATE, PROP_WRITE,
       PROP_READ, END, WHOLE, PREDICT, COMMIT, END_SOME, RETURN, PREDICT_BENT, NORM };

typedef struct {
    void *component;
    void *do_step;
    void *get[3];  /* Real, Integer, Boolean */
    void *set[3];
    double h;
    int fmi3;  /* its functions are FMI 3.0's */
    /* Event Mode (NULL: not used): fmi3EnterEventMode, fmi3UpdateDiscreteStates,
       fmi3EnterStepMode */
    void *enter_event, *update, *enter_step;
    int entered;  /* fmi3EnterEventMode calls */
    int event_call;  /* after a failure or a terminate: which call (the enum above) */
    double event_time;  /* the last step's lastSuccessfulTime with eventHandlingNeeded */
    double next_event;  /* the last fmi3UpdateDiscreteStates' nextEventTime */
    int next_event_defined;
} Instance;

typedef struct {
    int instance, kind, count;
    const unsigned *refs;
    const int *connections;
    const int *rules;  /* per value, for WRITE */
    const double *fractions;  /* per value, for FRESH_MIDPOINT: the midpoint in the
                                 source's step */
    double *last;      /* the values last written (shared by a writer's batches) */
    int *written;      /* last is valid */
} Batch;

typedef struct {
    int connection_count, micro_count;
    double macro_step;
    double *current, *when, *slope, *fresh, *values;
    Instance *instances;
    Batch *batches;
    const int *program;
    int program_length;  /* in pairs */
    double *real_buffer;  /* as long as the longest batch */
    int *int_buffer;
    int no_set_prior;  /* fmi2DoStep's noSetFMUStatePriorToCurrentPoint (the master's) */
    /* the indicator (estimate.py): per connection, 1 where its rule extrapolates along a
       line; the largest, summed-square and sample count of |new value - prediction|, the
       source's range, the largest since the recorder last looked */
    const double *rule_order;
    double *largest, *squares, *count, *low, *high, *recent;
    /* a trailing part's quadratic interpolation (step_control.Controlled._bend): per
       connection the second divided difference through its last three points, and the
       time of the middle one */
    const double *bend, *pivot;
    /* the step-control indicator's norm (NORM): the weights, range_scale (error_scale
       "range"), and the sum of squares it leaves */
    double atol, rtol, norm_sum;
    int range_scale;
} Executor;

/* connection i has the new source value v at t > when[i]: the indicator, then the history
 * (as Master._sample and Indicator.add) */
static void observe(const Executor *x, int i, double v, double t) {
    double e = v - (x->current[i] + x->rule_order[i] * x->slope[i] * (t - x->when[i]));
    if (e < 0) e = -e;
    if (e > x->largest[i]) x->largest[i] = e;
    if (e > x->recent[i]) x->recent[i] = e;
    x->squares[i] += e * e;
    x->count[i] += 1.0;
    if (v < x->low[i]) x->low[i] = v;
    if (v > x->high[i]) x->high[i] = v;
    x->slope[i] = (v - x->current[i]) / (t - x->when[i]);
    x->when[i] = t;
}

/* NORM: sum over the connections of batch b (values new at t, history not yet
 * committed) of ((v - p) / (atol + rtol size))^2 in order, p the rule's prediction for t,
 * size max(|v|, |p|) and (range_scale) the range the source will have produced with v
 * (estimate.weighted_squares) */
static double norm(const Executor *x, const Batch *b, double t) {
    double total = 0.0;
    int k;
    for (k = 0; k < b->count; k++) {
        const int i = b->connections[k];
        const double v = x->values[i];
        const double p = x->current[i] + x->rule_order[i] * x->slope[i] * (t - x->when[i]);
        double size = fabs(v), q;
        if (fabs(p) > size) size = fabs(p);
        if (x->range_scale) {
            const double high = v > x->high[i] ? v : x->high[i];
            const double low = v < x->low[i] ? v : x->low[i];
            if (high - low > size) size = high - low;
        }
        q = (v - p) / (x->atol + x->rtol * size);
        total += q * q;
    }
    return total;
}

/* the connections of batch b have the values new at t (as Master._sample) */
static void commit(const Executor *x, const Batch *b, double t) {
    int k;
    for (k = 0; k < b->count; k++) {
        int i = b->connections[k];
        if (t > x->when[i]) observe(x, i, x->values[i], t);
        x->current[i] = x->values[i];
    }
}

/* fmi3Boolean values go through int_buffer's bytes (a bool is one byte) */
#define BOOLS(x) ((bool *)(x)->int_buffer)

static int get_values(const Executor *x, const Batch *b, double *out) {
    const Instance *in = &x->instances[b->instance];
    const size_t n = (size_t)b->count;
    int status, k;
    if (in->fmi3) {
        if (b->kind == REAL)
            return ((get_real3_fn)in->get[REAL])(in->component, b->refs, n, out, n);
        if (b->kind == BOOLEAN) {
            status = ((get_bool3_fn)in->get[BOOLEAN])(in->component, b->refs, n, BOOLS(x), n);
            for (k = 0; k < b->count; k++) out[k] = BOOLS(x)[k] ? 1.0 : 0.0;
            return status;
        }
        status = ((get_int3_fn)in->get[INTEGER])(in->component, b->refs, n, x->int_buffer, n);
    } else {
        if (b->kind == REAL)
            return ((get_real_fn)in->get[REAL])(in->component, b->refs, n, out);
        status = ((get_int_fn)in->get[b->kind])(in->component, b->refs, n, x->int_buffer);
    }
    for (k = 0; k < b->count; k++) out[k] = (double)x->int_buffer[k];
    return status;
}

/* read batch b into target[connection] */
static int read_into(const Executor *x, const Batch *b, double *target) {
    int status = get_values(x, b, x->real_buffer), k;
    if (status > 1) return status;
    for (k = 0; k < b->count; k++) target[b->connections[k]] = x->real_buffer[k];
    return status;
}

static int sample(const Executor *x, const Batch *b, double t) {
    int status = get_values(x, b, x->real_buffer), k;
    if (status > 1) return status;
    for (k = 0; k < b->count; k++) {
        int i = b->connections[k];
        double v = x->real_buffer[k];
        if (t > x->when[i]) observe(x, i, v, t);
        x->current[i] = v;
    }
    return status;
}

static int write_values(const Executor *x, Batch *b) {
    const Instance *in = &x->instances[b->instance];
    double *v = x->real_buffer;
    int k, changed = !*b->written;
    for (k = 0; k < b->count && !changed; k++) changed = v[k] != b->last[k];
    if (!changed) return 0;
    for (k = 0; k < b->count; k++) b->last[k] = v[k];
    *b->written = 1;
    const size_t n = (size_t)b->count;
    if (in->fmi3) {
        if (b->kind == REAL)
            return ((set_real3_fn)in->set[REAL])(in->component, b->refs, n, v, n);
        if (b->kind == BOOLEAN) {
            for (k = 0; k < b->count; k++) BOOLS(x)[k] = v[k] != 0.0;
            return ((set_bool3_fn)in->set[BOOLEAN])(in->component, b->refs, n, BOOLS(x), n);
        }
        for (k = 0; k < b->count; k++) x->int_buffer[k] = (int)v[k];
        return ((set_int3_fn)in->set[INTEGER])(in->component, b->refs, n, x->int_buffer, n);
    }
    if (b->kind == REAL)
        return ((set_real_fn)in->set[REAL])(in->component, b->refs, n, v);
    for (k = 0; k < b->count; k++) x->int_buffer[k] = (int)v[k];
    return ((set_int_fn)in->set[b->kind])(in->component, b->refs, n, x->int_buffer);
}

static int write_by_rules(const Executor *x, Batch *b, double t_mid) {
    int k;
    for (k = 0; k < b->count; k++) {
        int i = b->connections[k];
        double v;
        switch (b->rules[k]) {
            case EXTRAPOLATE: v = x->current[i] + x->slope[i] * (t_mid - x->when[i]); break;
            case INTERPOLATE:
                v = x->current[i] + x->slope[i] * (t_mid - x->when[i])
                    + x->bend[i] * (t_mid - x->when[i]) * (t_mid - x->pivot[i]);
                break;
            case FRESH: v = x->fresh[i]; break;
            case FRESH_MIDPOINT:
                v = x->current[i] + (x->fresh[i] - x->current[i]) * b->fractions[k];
                break;
            default: v = x->current[i];
        }
        x->real_buffer[k] = v;
    }
    return write_values(x, b);
}

static int write_from(const Executor *x, Batch *b, const double *source) {
    int k;
    for (k = 0; k < b->count; k++) x->real_buffer[k] = source[b->connections[k]];
    return write_values(x, b);
}

/* Event Mode after a step of `in` that ended on its event (RawCalls.handle_event):
 * 0, an FMI status >= fmi3Discard, or -1 for a terminate asked; in->event_call says which
 * call. */
static int handle_event(Instance *in, double time) {
    bool again = true, terminate = false, nominals, values, defined;
    double next = 0.0;
    int k, status;
    in->event_time = time;
    in->entered++;
    in->event_call = ENTER_EVENT_CALL;
    if ((status = ((mode3_fn)in->enter_event)(in->component)) > 1) return status;
    in->event_call = UPDATE_CALL;
    for (k = 0; k < MAX_EVENT_ITERATIONS && again; k++) {
        status = ((update3_fn)in->update)(in->component, &again, &terminate, &nominals,
                                          &values, &defined, &next);
        if (status > 1) return status;
        in->next_event_defined = defined;
        in->next_event = next;
        if (terminate) return -1;
    }
    if (again) {
        in->event_call = UNSETTLED;
        return 3;  /* fmi3Error */
    }
    in->event_call = ENTER_STEP_CALL;
    return ((mode3_fn)in->enter_step)(in->component);
}

/* Run `program` (at most `length` pairs, or to RETURN) from t: micro steps of `micro`,
 * the span ending at t_end. Returns 0, or the FMI status (>= fmi2Discard) of the call
 * that failed, with *failed_at the index of its pair in the program. */
static int run(Executor *x, const int *program, int length, double t, double micro,
               double t_end, int *failed_at) {
    double tj = t, t_mid = t;
    int p, k, status = 0;
    for (p = 0; p < length; p++) {
        int op = program[2 * p], arg = program[2 * p + 1];
        switch (op) {
            case MICRO: tj = t + arg * micro; break;
            case WHOLE: x->instances[arg].h = t_end - t; break;
            case PREDICT:
                for (k = 0; k < x->connection_count; k++)
                    x->values[k] = x->current[k]
                        + x->rule_order[k] * x->slope[k] * (tj - x->when[k]);
                break;
            case PREDICT_BENT:
                for (k = 0; k < x->connection_count; k++)
                    x->values[k] = x->current[k]
                        + x->rule_order[k] * x->slope[k] * (tj - x->when[k])
                        + x->bend[k] * (tj - x->when[k]) * (tj - x->pivot[k]);
                break;
            case COMMIT: commit(x, &x->batches[arg], tj); break;
            case END_SOME: commit(x, &x->batches[arg], t_end); break;
            case NORM: x->norm_sum = norm(x, &x->batches[arg], t_end); break;
            case RETURN: return 0;
            case SAMPLE: status = sample(x, &x->batches[arg], tj); break;
            case FRESH_COPY:
                for (k = 0; k < x->connection_count; k++) x->fresh[k] = x->current[k];
                break;
            case TURN: t_mid = tj + 0.5 * x->instances[arg].h; break;
            case WRITE: status = write_by_rules(x, &x->batches[arg], t_mid); break;
            case STEP: {
                Instance *in = &x->instances[arg];
                if (in->fmi3) {
                    /* eventHandlingNeeded, terminateSimulation (with a discarded step,
                       which fails here), earlyReturn (not allowed), lastSuccessfulTime */
                    bool event, terminate, early;
                    double last;
                    in->event_call = DO_STEP_CALL;
                    status = ((do_step3_fn)in->do_step)(in->component, tj, in->h,
                                                        x->no_set_prior != 0, &event,
                                                        &terminate, &early, &last);
                    if (status <= 1 && terminate) {
                        in->event_time = last;
                        status = -1;
                    } else if (status <= 1 && event && in->enter_event) {
                        status = handle_event(in, last);
                    }
                } else {
                    status = ((do_step_fn)in->do_step)(in->component, tj, in->h,
                                                       x->no_set_prior);
                }
                break;
            }
            case READ_FRESH: status = read_into(x, &x->batches[arg], x->fresh); break;
            case PROPAGATE:
                for (k = 0; k < x->connection_count; k++) x->values[k] = x->current[k];
                break;
            case PROP_WRITE: status = write_from(x, &x->batches[arg], x->values); break;
            case PROP_READ: status = read_into(x, &x->batches[arg], x->values); break;
            case END:
                for (k = 0; k < x->connection_count; k++) {
                    if (t_end > x->when[k]) observe(x, k, x->values[k], t_end);
                    x->current[k] = x->values[k];
                }
                break;
            default: status = 4;
        }
        if (status > 1 || status < 0) {  /* < 0: a terminate asked */
            *failed_at = p;
            return status;
        }
    }
    return 0;
}

/* One macro step from t (the fixed-step master's program). */
int cosim_macro_step(Executor *x, double t, int *failed_at) {
    return run(x, x->program, x->program_length, t, x->macro_step / x->micro_count,
               t + x->macro_step, failed_at);
}

/* n parts of a step-controlled run, in order: item q runs the program at pair
 * entries[q] of `code` (length pairs long in all) over times[2 q] .. times[2 q + 1].
 * Returns 0, or the failing call's FMI status, with *failed_at its pair in `code`. */
int cosim_run_parts(Executor *x, const int *code, int length, const int *entries,
                    const double *times, int n, int *failed_at) {
    int q, status;
    for (q = 0; q < n; q++) {
        status = run(x, code + 2 * entries[q], length - entries[q], times[2 * q], 0.0,
                     times[2 * q + 1], failed_at);
        if (status) {
            *failed_at += entries[q];
            return status;
        }
    }
    return 0;
}

/* Two instants that are one (step_control.same_time): within 1e-12, relative beyond 1 s */
static int same_time(double a, double b) {
    return fabs(a - b) <= 1e-12 * (fabs(a) > 1.0 ? fabs(a) : 1.0);
}

/* A trailing fixed-period part of one period (step_control.Controlled._fixed_behind, the
 * same condition in the same arithmetic): from sample *k on, every sample whose step
 * ends by t_end (at the stop time, `last`: every one that starts before it) runs the
 * program at pair `entry` of `code` at s = start + k period. *k is left at the first
 * sample not taken. Then, with `now` >= 0, the program at pair `now` at that sample's
 * instant (Controlled._trailing_now's, before a row). Returns 0, or the failing call's
 * FMI status, with *failed_at its pair in `code`. */
int cosim_trailing(Executor *x, const int *code, int length, int entry, double start,
                   double period, double t_end, int last, int now, int *k, int *failed_at) {
    for (;;) {
        const double s = start + *k * period, end = s + period;
        int status;
        if (!(end < t_end || same_time(end, t_end)
              || (last && s < t_end && !same_time(s, t_end)))) {
            if (now < 0) return 0;
            status = run(x, code + 2 * now, length - now, s, 0.0, s, failed_at);
            if (status) *failed_at += now;
            return status;
        }
        status = run(x, code + 2 * entry, length - entry, s, 0.0, s, failed_at);
        if (status) {
            *failed_at += entry;
            return status;
        }
        (*k)++;
    }
}

/* The recorder's row: read each of the n batches into row[its connections]. Returns 0, or
 * the FMI status (>= fmi2Discard) of the read that failed, with *failed_at its batch. */
int cosim_read_row(const Executor *x, const Batch *batches, int n, double *row, int *failed_at) {
    int i, status;
    for (i = 0; i < n; i++) {
        status = read_into(x, &batches[i], row);
        if (status > 1) {
            *failed_at = i;
            return status;
        }
    }
    return 0;
}
