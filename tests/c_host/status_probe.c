/* status_probe.c -- fmi2_common.c's status functions (co-simulation) on
 * pointers of each kind, linked with the real nrm_registry.c and this file
 * as the API file (its magic and nrm_fmi2_not_supported). Prints one line
 * per pointer: its name and the statuses of fmi2GetStatus,
 * fmi2GetRealStatus, fmi2GetIntegerStatus, fmi2GetBooleanStatus
 * (fmi2Terminated) and fmi2GetStringStatus. */
#include <stdio.h>

#include "fmi2Functions.h"
#include "fmi2_common.h"
#include "nrm_registry.h"

#define PROBE_MAGIC 0x70726f62u

const unsigned nrm_fmi2_magic = PROBE_MAGIC;

fmi2Status nrm_fmi2_not_supported(fmi2Component c, const char *what) {
    (void)c; (void)what;
    return fmi2Error;
}

typedef struct {
    unsigned magic;
} instance;

static void probe(const char *name, fmi2Component c) {
    fmi2Status status;
    fmi2Real real;
    fmi2Integer integer;
    fmi2Boolean boolean = fmi2True;
    fmi2String string;
    int a = fmi2GetStatus(c, fmi2DoStepStatus, &status);
    int b = fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &real);
    int i = fmi2GetIntegerStatus(c, fmi2DoStepStatus, &integer);
    int t = fmi2GetBooleanStatus(c, fmi2Terminated, &boolean);
    int s = fmi2GetStringStatus(c, fmi2PendingStatus, &string);
    printf("%s %d %d %d %d %d\n", name, a, b, i, t, s);
}

int main(void) {
    instance live = {PROBE_MAGIC}, not_yet = {0}, foreign = {0x6e726d4du}, unknown = {PROBE_MAGIC};
    if (!nrm_registry_add(&live) || !nrm_registry_add(&not_yet) || !nrm_registry_add(&foreign))
        return 1;
    probe("live", &live);
    probe("not-yet-live", &not_yet);
    probe("foreign", &foreign);
    probe("unregistered", &unknown);
    probe("null", NULL);
    nrm_registry_remove(&live);
    probe("removed", &live);
    nrm_registry_remove(&not_yet);
    nrm_registry_remove(&foreign);
    return 0;
}
