/* The FMU-state registry (state_registry.h). */
#define _GNU_SOURCE
#include "state_registry.h"

#include <stdatomic.h>
#include <stdlib.h>
#include <sys/random.h>
#include <sys/types.h>
#include <time.h>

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

CosimState *cosim_find_state(const CosimStates *registry, const void *handle) {
    size_t k;
    for (k = 0; handle != NULL && k < registry->n; k++)
        if (registry->states[k]->token == (uintptr_t)handle) return registry->states[k];
    return NULL;
}

CosimState *cosim_add_state(CosimStates *registry, void *inner_state) {
    CosimState *state;
    if (registry->n == registry->capacity) {
        size_t capacity = registry->capacity ? 2 * registry->capacity : 8;
        CosimState **grown = realloc(registry->states, capacity * sizeof *grown);
        if (grown == NULL) return NULL;
        registry->states = grown;
        registry->capacity = capacity;
    }
    if ((state = malloc(sizeof *state)) == NULL) return NULL;
    state->inner = inner_state;
    state->token = (uintptr_t)next_token();
    registry->states[registry->n++] = state;
    return state;
}

void cosim_forget_state(CosimStates *registry, CosimState *state) {
    size_t k;
    for (k = 0; k < registry->n; k++)
        if (registry->states[k] == state) {
            registry->states[k] = registry->states[--registry->n];
            break;
        }
    free(state);
}

