/* The FMU states an instance handed out: a host gets tokens, never addresses, and a token
 * is usable only with the instance that handed it out. */
#ifndef COSIM_STATE_REGISTRY_H
#define COSIM_STATE_REGISTRY_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    void *inner;     /* the bridge's state (a PyObject) */
    uintptr_t token; /* the host's handle */
} CosimState;

typedef struct {
    CosimState **states;
    size_t n, capacity;
} CosimStates;

CosimState *cosim_find_state(const CosimStates *registry, const void *handle);
CosimState *cosim_add_state(CosimStates *registry, void *inner_state);  /* a new token */
void cosim_forget_state(CosimStates *registry, CosimState *state);     /* frees it */

#endif
