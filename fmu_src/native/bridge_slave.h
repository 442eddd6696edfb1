/* bridge_slave.h -- the instance of the Python FMUs' bridge and its
 * Python call layer (bridge_slave.c): messages to the host's logger, the
 * Python helpers, the slave's log, entering and leaving a call. The FMI
 * 2.0 functions over it are in fmi2_python_bridge.c (the slave's creation
 * and run) and fmi2_python_values.c. Private to the binary (-fvisibility=hidden).
 * Include after defining _GNU_SOURCE. */
#ifndef BRIDGE_SLAVE_H
#define BRIDGE_SLAVE_H

#include <stddef.h>

#include "fmi2Functions.h"
#include "bridge_libpython.h"
#include "nrm_registry.h"

typedef struct State {
    struct State *next;
    PyObject *object; /* what _get_fmu_state returned */
    PyObject *bytes;  /* cached _fmu_state_to_bytes result, or NULL */
} State;

/* A message for the host's logger, held while the call holds the GIL. */
typedef struct {
    int status;
    char *category;
    char *message;
} Pending;

#define BRIDGE_MAGIC 0x6e726d46u /* "nrmF" */

typedef struct {
    unsigned magic;  /* BRIDGE_MAGIC while the instance lives */
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
    int logging_on;
    size_t n_categories;
    char **categories;
    PyObject *slave;
    State *states;
    char **strings; /* fmi2GetString results, valid until the next call */
    size_t n_strings;
    int status;     /* highest status of the call under way */
    PyGILState_STATE gil;
    int holding;    /* the call under way holds the GIL: messages wait */
    int invalidating; /* inside the slave's _invalidate */
    Pending *pending; /* messages for the logger once the GIL is released */
    size_t n_pending, max_pending;
    size_t lost;    /* messages that found no memory to wait in */
} Bridge;

/* `c` as a live instance, or NULL: every live instance is in the registry
   (nrm_registry.c); a call with any other pointer (NULL, freed, garbage)
   returns fmi2Error without touching it (its logger is unknown, so no
   message). */
#define live_bridge(c) ((Bridge *)nrm_registry_live((c), BRIDGE_MAGIC))

/* --- messages ----------------------------------------------------------- */

/* Every message goes through bridge_emit: it raises the call's status, and
   reaches the host if it is an error or logging is on for its category;
   while the call holds the GIL, only once it is released. */
void bridge_emit(Bridge *b, int status, const char *category, const char *message);
/* A message of the bridge's own (not the slave's): an error or worse also
   makes the slave invalid (its _invalidate), as its own rejections do. */
void bridge_emitf(Bridge *b, int status, const char *format, ...);
/* The host's mistake, not the run's: fmi2Error with a message, the instance
   stays valid and running. */
void bridge_host_error(Bridge *b, const char *format, ...);
void bridge_out_of_memory(Bridge *b, const char *function);
/* Pass the held messages to the host's logger (the GIL not held). */
void bridge_flush_messages(Bridge *b);

/* --- Python helpers (GIL held) ----------------------------------------- */

void bridge_decref(PyObject *o);
PyObject *bridge_none(void);
/* `o`, clearing the error if it is NULL (for optional lookups). */
PyObject *bridge_checked(PyObject *o);
/* The type name of o into buf. */
void bridge_type_name(PyObject *o, char *buf, size_t size);
/* The pending Python exception as text into buf (cleared). */
void bridge_exception_text(char *buf, size_t size);
/* obj.name(*items) (the items are stolen; NULL with an exception set). */
PyObject *bridge_call_method(PyObject *obj, const char *name, int n, PyObject *items[]);
/* Pass the slave's queued messages to the host and clear the queue. */
void bridge_drain_log(Bridge *b);
/* The pending exception becomes the call's fmi2Error message. */
void bridge_report_exception(Bridge *b, const char *function);

/* --- entering and leaving a call -------------------------------------- */

#define BRIDGE(c) Bridge *b = live_bridge(c); if (!b) return fmi2Error
#define ENTER(function) if (!bridge_enter(b, function)) return fmi2Error

/* The call's status reset and the GIL taken; 0 (with a message) if the
   interpreter is gone. */
int bridge_enter(Bridge *b, const char *function);
/* Drain the slave's log, release the GIL, then call the host's logger;
   the call's status. */
fmi2Status bridge_leave(Bridge *b);
/* A method whose result only matters as "no exception"; leaves the call. */
fmi2Status bridge_simple_call(Bridge *b, const char *function, const char *method, int n,
                              PyObject *items[]);
/* Free the strings of the last fmi2GetString. */
void bridge_free_strings(Bridge *b);

#endif
