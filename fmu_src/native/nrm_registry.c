/* nrm_registry.c -- the registry of live instances and copies of the
 * host's strings, shared by every FMI binary of the project (see
 * nrm_registry.h). */
#include "nrm_registry.h"

#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#define WIN32_LEAN_AND_MEAN
#include <windows.h>
static SRWLOCK registry_lock = SRWLOCK_INIT;
#define LOCK() AcquireSRWLockExclusive(&registry_lock)
#define UNLOCK() ReleaseSRWLockExclusive(&registry_lock)
#else
#include <pthread.h>
static pthread_mutex_t registry_lock = PTHREAD_MUTEX_INITIALIZER;
#define LOCK() pthread_mutex_lock(&registry_lock)
#define UNLOCK() pthread_mutex_unlock(&registry_lock)
#endif

static void **registry = NULL;
static size_t n_registry = 0, max_registry = 0;

int nrm_registry_add(void *p) {
    int ok = 1;
    LOCK();
    if (n_registry == max_registry) {
        size_t max = max_registry ? 2 * max_registry : 16;
        void **grown = (void **)realloc(registry, max * sizeof(void *));
        if (grown) { registry = grown; max_registry = max; }
        else ok = 0;
    }
    if (ok) registry[n_registry++] = p;
    UNLOCK();
    return ok;
}

int nrm_registry_remove(const void *p) {
    size_t i;
    int found = 0;
    LOCK();
    for (i = 0; i < n_registry; i++)
        if ((const void *)registry[i] == p) {
            registry[i] = registry[--n_registry];
            found = 1;
            break;
        }
    if (n_registry == 0) {
        free(registry);
        registry = NULL;
        max_registry = 0;
    }
    UNLOCK();
    return found;
}

void *nrm_registry_find(const void *p) {
    size_t i;
    void *found = NULL;
    if (!p) return NULL;
    LOCK();
    for (i = 0; i < n_registry; i++)
        if ((const void *)registry[i] == p) { found = registry[i]; break; }
    UNLOCK();
    return found;
}

void *nrm_registry_live(const void *p, unsigned magic) {
    void *found = nrm_registry_find(p);
    if (found && *(const unsigned *)found != magic) found = NULL;
    return found;
}

char *nrm_dup_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *d = (char *)malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

int nrm_copy_strings(const char *const strings[], size_t n, char ***out) {
    size_t i;
    char **copy;
    if (n == 0) { *out = NULL; return 1; }
    copy = (char **)calloc(n, sizeof(char *));
    if (!copy) return 0;
    for (i = 0; i < n; i++) {
        copy[i] = nrm_dup_string(strings[i] ? strings[i] : "");
        if (!copy[i]) {
            nrm_free_strings(copy, i);
            return 0;
        }
    }
    *out = copy;
    return 1;
}

void nrm_free_strings(char **strings, size_t n) {
    size_t i;
    for (i = 0; i < n; i++) free(strings[i]);
    free(strings);
}
