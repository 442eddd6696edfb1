/* Bind the libm functions whose default symbol version glibc renewed
 * (exp, log, pow: GLIBC_2.29) to their first x86_64 version, so the native
 * Linux binary loads on the same old glibc as the Python FMU's bridge
 * (nrm.fmi.build.GLIBC_FLOOR).
 *
 * Used on glibc only (the build passes it with -include for linux64). The
 * renewed versions changed only the error handling (the old entry points
 * wrap the same implementation for the SVID matherr callback, which glibc
 * removed), so both return the same bits: the native FMU stays bit-equal to
 * its Python twin, whose interpreter calls the new versions.
 */
#ifndef NRM_GLIBC_COMPAT_H
#define NRM_GLIBC_COMPAT_H

#include <features.h>

#if defined(__GLIBC__) && defined(__x86_64__)
#define NRM_GLIBC_OLD_VERSION "GLIBC_2.2.5"
__asm__(".symver exp,exp@" NRM_GLIBC_OLD_VERSION);
__asm__(".symver log,log@" NRM_GLIBC_OLD_VERSION);
__asm__(".symver pow,pow@" NRM_GLIBC_OLD_VERSION);
#endif

#endif /* NRM_GLIBC_COMPAT_H */
