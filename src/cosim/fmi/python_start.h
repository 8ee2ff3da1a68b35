/* Python for an FMU in any host: the process's own interpreter, or the one the FMU's record
 * names (or COSIM_FMU_PYTHON), started; then the FMU's Python half prepares it. */
#ifndef COSIM_PYTHON_START_H
#define COSIM_PYTHON_START_H

#include <pthread.h>

#define COSIM_PYTHON_RECORD "cosim_python.txt"
#define COSIM_PYTHON_HALF "fmu_python.py"
#define COSIM_PYTHON_OVERRIDE "COSIM_FMU_PYTHON"

/* Held while Python is started or the bridge loaded: FMUs are instantiated on threads. */
extern pthread_mutex_t cosim_python_lock;

/* Python for an instance of the FMU whose resources are in `resources`: NULL, or the one
 * message of the refusal (malloc'd). *first_record gets the record's text when this call
 * started Python (cosim_prepare then adds its site folders). */
char *cosim_ensure_python(const char *resources, char **first_record);

/* fmu_python.prepare(resources, record), under the GIL: NULL or what is missing. */
char *cosim_prepare(const char *resources, const char *record);

#endif
