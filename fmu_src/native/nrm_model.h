/* nrm_model.h -- what a native nrm model provides, and what it may use.
 *
 * The native FMUs follow the Python ones (fmu_src/common/nrm_fmi_common.py):
 * a model is a table of variables plus a few functions; everything else --
 * validation of set values, the error state, the clock, the FMU state and
 * the FMI calls -- is written once:
 *
 *   nrm_model_base.c  the C mirror of ModelBase (values, validation, the
 *                     error state, initialize/step, state check/serialize);
 *   nrm_fmi_base.c    the instance bookkeeping of every FMI API file
 *                     (messages, error state, FMU states, values);
 *   fmi2_api.c        the FMI 2.0 functions over any one model (fmi3_api.c
 *                     and the Model Exchange files sit beside it over the
 *                     same models);
 *   <model>.c         in fmu_src/<model>/: defines `nrm_this_model`.
 *
 * One model per binary: the model's C file defines
 *
 *     const nrm_model nrm_this_model = { ... };
 *
 * Generated headers (written by the build from the Python tables, never
 * edited, never committed; see nrm/fmi/native_build.py):
 *
 *   nrm_limits.h  every entry of fmu_src/common/nrm_limits.py as
 *                 LIM_<name>_LO/_HI/_DEFAULT/_OPEN_LO/_OPEN_HI/_ZERO_OK and
 *                 the table's module constants (NRM_<NAME>), and the
 *                 constants of nrm_fmi_common.py (COMMON_<NAME>);
 *   nrm_vars.h    the model's variables: `enum { V_<name>, ..., NRM_N_VARS }`
 *                 in the order of the Python VARIABLES (index = value
 *                 reference), `extern const nrm_var nrm_vars[NRM_N_VARS]`,
 *                 NRM_MODEL_NAME, NRM_GUID and the numeric module constants
 *                 of the model's Python module as MODEL_<NAME>;
 *   nrm_vars.c    the table nrm_vars[] itself (name, kind, type, start
 *                 value, unit, bounds, choices).
 *
 * Values: every variable's value is a double in inst->v[V_<name>] (an
 * Integer holds a whole number, a Boolean 0 or 1).
 *
 * State: the model's integrator state is an array of doubles,
 * inst->s[0 .. n_slots-1] (the Python model's self.s without the clock),
 * described by the model's slot table. It is plain data: the base copies
 * it for previews and FMU states and serializes it itself. The clock
 * (Python's s["t"], s["t_start"], s["tl"], s["n"]) lives in the instance.
 *
 * Errors: a model function that rejects something returns
 * nrm_fail(inst, format, ...) (NRM_ERROR), with the message of the Python
 * twin's ModelError; the base adds the call's prefix, logs fmi2Error and
 * makes the instance invalid, as ModelSlave does.
 *
 * C99, libc and libm only. This header is stable: the models of
 * TrainerDevice and ActivationController are written against it.
 */
#ifndef NRM_MODEL_H
#define NRM_MODEL_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define NRM_OK 0
#define NRM_ERROR (-1)

/* The longest message (with its call prefix) an instance keeps. */
#define NRM_MSG_SIZE 2048

/* --- the variable table (generated into nrm_vars.c) ------------------- */

/* Var.kind of the Python table. */
typedef enum {
    NRM_PARAMETER = 0,
    NRM_CALCULATED = 1,   /* calculated parameter */
    NRM_INPUT = 2,
    NRM_OUTPUT = 3
} nrm_kind;

/* Var.type of the Python table. */
typedef enum { NRM_REAL = 0, NRM_INTEGER = 1, NRM_BOOLEAN = 2 } nrm_type;

/* One row of a model's table: Var of nrm_fmi_common.py. */
typedef struct {
    const char *name;
    nrm_kind kind;
    nrm_type type;
    double start;               /* Var.default (Boolean 0/1) */
    const char *unit;           /* "1" for dimensionless */
    double lo, hi;              /* allowed bounds (+-INFINITY: none) */
    int open_lo, open_hi;       /* the bound itself excluded */
    int zero_ok;                /* 0 allowed besides [lo, hi] */
    int n_choices;              /* Integer with named values: how many */
    const int *choice_values;   /* sorted ascending */
    const char *const *choice_names;
} nrm_var;

/* --- the model's state slots ------------------------------------------ */

typedef enum {
    NRM_SLOT_REAL = 0,      /* a finite number (or exactly what a fresh
                               initialization holds there, e.g. -inf) */
    NRM_SLOT_WHOLE = 1,     /* a whole number, |x| <= 2^53 */
    NRM_SLOT_FLAG = 2,      /* 0 or 1 */
    NRM_SLOT_OPTIONAL = 3   /* a finite number or NaN (Python's None) */
} nrm_slot_kind;

typedef struct {
    const char *name;       /* the key of the Python model's self.s */
    nrm_slot_kind kind;
    int fixed;              /* in the Python model's STATE_FIXED: a restored
                               state must hold exactly the value a fresh
                               initialization computes */
} nrm_slot;

/* --- an instance, as a model sees it ---------------------------------- */

typedef struct nrm_model nrm_model;
typedef struct nrm_instance nrm_instance;
struct nrm_private;

struct nrm_instance {
    const nrm_model *model;
    double *v;              /* values, by variable index V_<name> */
    double *s;              /* the model's state slots, S_<name> of the model */
    void *work;             /* model's scratch (work_size bytes; caches only,
                               never part of a state; zeroed at creation) */
    int initialized;        /* ModelBase.initialized */
    int failed;             /* ModelBase.failed is not None */
    double t_setup;         /* ModelBase.t_start: fmi2SetupExperiment's startTime [s] */
    /* The clock of a run (Python s["t"], s["t_start"], s["tl"], s["n"]). */
    double t;               /* host time of the last communication point [s] */
    double t_start;         /* start time of the run [s] */
    double tl;              /* local time since the start [s] */
    double n;               /* communication steps done */
    char why[NRM_MSG_SIZE]; /* ModelBase.failed: the first reason ("" while valid) */
    char msg[NRM_MSG_SIZE]; /* the message of the last nrm_fail */
    struct nrm_private *priv;   /* the base's own (preview cache) */
};

/* --- what a model provides --------------------------------------------- */

struct nrm_model {
    const char *name;           /* modelIdentifier (NRM_MODEL_NAME) */
    const char *guid;           /* NRM_GUID: the Python twin's GUID */
    const nrm_var *vars;        /* nrm_vars */
    int n_vars;                 /* NRM_N_VARS */
    const nrm_slot *slots;      /* the state slots */
    int n_slots;
    size_t work_size;           /* bytes of inst->work (0: none) */

    /* All hooks get the instance; those returning int return NRM_OK or
     * nrm_fail(...). NULL: the hook does nothing. */

    /* ModelBase._after_reset: after every value went back to its start. */
    void (*after_reset)(nrm_instance *inst);
    /* ModelBase._check_value: a value that passed its Var's validation,
     * before it is stored. */
    int (*check_value)(nrm_instance *inst, int var, double value);
    /* ModelBase._after_set: after a parameter or input was stored (also
     * called for every parameter of a state's values, as check_state does). */
    void (*after_set)(nrm_instance *inst, int var);
    /* ModelBase._check_all's checks across values (the base has already
     * validated every parameter and input against its Var). */
    int (*check_all)(nrm_instance *inst);
    /* ModelBase._initialize: inst->s (zeroed) from the values; the clock
     * is set (t = t_start, tl = 0, n = 0). Required. */
    int (*initialize)(nrm_instance *inst);
    /* ModelBase._advance: one communication step of h s from local time
     * tl (the base has checked t, h and the run's limits). Required. */
    int (*advance)(nrm_instance *inst, double tl, double h);
    /* ModelBase._publish: the outputs inst->v from the state. Required. */
    int (*publish)(nrm_instance *inst);
    /* ModelBase._state_reference: prepare ref (holding the saved state's
     * values) so that its initialization computes the fixed slots as the
     * saved run did, from the saved slots s. */
    int (*state_reference)(nrm_instance *ref, const double *s);
    /* ModelBase._check_state: ranges and consistency of the saved slots;
     * ref holds the state's values, clock and slots (ref->s == the saved
     * slots, which passed the kind and fixed-slot checks). */
    int (*check_state)(nrm_instance *ref);
};

/* The model of this binary, defined in the model's C file. */
extern const nrm_model nrm_this_model;

/* --- what a model may use (nrm_model_base.c) --------------------------- */

/* Write the message into inst->msg and return NRM_ERROR. printf-like, plus
 * two conversions for doubles: %r is Python's repr(x) (shortest round
 * trip: 0.1, 1e-06, 3.0, inf, nan) and %b is fmt_bound (%.6g, inf/-inf).
 * Supported besides: %d %i %u %ld %lld %s %c %g %e %f (with flags,
 * width, precision) and %%. */
int nrm_fail(nrm_instance *inst, const char *format, ...);

/* Python's repr of a float into buf (at least 32 bytes); returns buf. */
char *nrm_repr(double x, char *buf);

/* ModelError unless lo <= x <= hi: the message of check_range of
 * nrm_fmi_common.py ("FMU state: key = x unit is out of range; ..."). */
int nrm_check_range(nrm_instance *inst, const char *key, double x,
                    double lo, double hi, const char *unit);

/* math.ulp(x) for finite x. */
double nrm_ulp(double x);

/* Var.validate of variable `var`: the value to store in *out, or
 * nrm_fail with the Python message. */
int nrm_validate(nrm_instance *inst, int var, double value, double *out);

/* The variable index of `name`, or -1. */
int nrm_var_index(const nrm_model *model, const char *name);

/* --- what the FMI layer uses (nrm_model_base.c) ------------------------ */

/* A new instance of `model` with every value at its start (NULL if out of
 * memory); nrm_free(NULL) does nothing. */
nrm_instance *nrm_new(const nrm_model *model);
void nrm_free(nrm_instance *inst);

/* ModelBase.reset (fmi2Reset). */
void nrm_reset(nrm_instance *inst);

/* fmi2SetupExperiment's startTime [s] (ModelBase.t_start): the start
 * preview follows it. */
void nrm_set_start(nrm_instance *inst, double t_setup);

/* ModelBase.invalidate: the first reason is kept; valid = false. */
void nrm_invalidate(nrm_instance *inst, const char *why);

/* ModelBase.value: the reported value of variable `var` (NaN / -1 while
 * invalid, the start preview before initialization). */
double nrm_value(nrm_instance *inst, int var);

/* ModelBase.set: NRM_ERROR (message in inst->msg, the instance NOT yet
 * invalidated: the caller does that with its prefix). */
int nrm_set(nrm_instance *inst, int var, double value);

/* ModelBase.initialize and ModelBase.step (messages in inst->msg). */
int nrm_initialize(nrm_instance *inst, double t_start);
int nrm_step(nrm_instance *inst, double t, double h);

/* FMU states. A saved state is an opaque block made by nrm_state_save
 * (from a live instance: trusted) or nrm_state_decode (from bytes:
 * checked like input). */
typedef struct nrm_state nrm_state;

/* The state of the instance plus the FMI layer's own t_setup and
 * terminated flag (NULL: out of memory). */
nrm_state *nrm_state_save(const nrm_instance *inst, int terminated);
/* Overwrite an earlier saved state (the FMI layer's fmi2GetFMUstate with
 * a state it passed in); NRM_ERROR only for a state of another model. */
int nrm_state_save_into(const nrm_instance *inst, int terminated, nrm_state *state);
/* Restore a state (all or nothing: on NRM_ERROR the instance is as it
 * was); *terminated receives the saved flag. */
int nrm_state_restore(nrm_instance *inst, const nrm_state *state, int *terminated);
void nrm_state_free(nrm_state *state);
/* Bytes of the serialized state. */
size_t nrm_state_size(const nrm_state *state);
/* Serialize into buf of nrm_state_size bytes. */
void nrm_state_encode(const nrm_state *state, unsigned char *buf);
/* The state in `size` bytes, checked (structure, checksum, name and GUID,
 * values in their ranges, the slots against a fresh initialization):
 * NULL with the message in inst->msg if anything is wrong; inst is
 * otherwise untouched. */
nrm_state *nrm_state_decode(nrm_instance *inst, const unsigned char *data, size_t size);

#ifdef __cplusplus
}
#endif

#endif /* NRM_MODEL_H */
