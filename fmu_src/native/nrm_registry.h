/* nrm_registry.h -- the bookkeeping every FMI binary of the project shares,
 * whichever API (FMI 2.0 or 3.0, co-simulation or Model Exchange) and
 * whatever sits behind it (a C model or the embedded Python slave):
 *
 *   - the registry of live instances: a call with any other pointer (NULL,
 *     freed, garbage) is told apart without touching it;
 *   - copies of the host's strings.
 *
 * Every instance struct starts with `unsigned magic`, set once the
 * instance is complete and cleared before it is freed. C99; the only
 * platform code is the registry's lock. */
#ifndef NRM_REGISTRY_H
#define NRM_REGISTRY_H

#include <stddef.h>

/* Add a live instance; 0 if out of memory. */
int nrm_registry_add(void *p);
/* Remove p; 1 if it was there. The array is freed with the last instance
   (nothing stays allocated once all are freed). */
int nrm_registry_remove(const void *p);
/* p as a registered instance whose magic is `magic`, else NULL. */
void *nrm_registry_live(const void *p, unsigned magic);
/* p as a registered instance (whatever its magic), else NULL. */
void *nrm_registry_find(const void *p);

/* A malloc'ed copy of s (NULL if out of memory). */
char *nrm_dup_string(const char *s);
/* Copies of n strings (a NULL one as ""): 0 and *out unchanged if out of
   memory; n == 0 gives NULL. */
int nrm_copy_strings(const char *const strings[], size_t n, char ***out);
/* Free n strings made by nrm_copy_strings (and the array). */
void nrm_free_strings(char **strings, size_t n);

#endif
