/* dsm_types.h - scalar type, compile-time maxima and status codes of the dsmod runtime. */
#ifndef DSM_TYPES_H
#define DSM_TYPES_H

#include <stddef.h>
#include <stdint.h>

#ifndef DSM_MAX_COMPONENTS
#define DSM_MAX_COMPONENTS 16
#endif
#ifndef DSM_MAX_JOINTS
#define DSM_MAX_JOINTS 16
#endif
#ifndef DSM_MAX_EFFECTORS
#define DSM_MAX_EFFECTORS 2
#endif
#define DSM_MAX_TASK (3 * DSM_MAX_EFFECTORS)            /* m */
#define DSM_MAX_OUT (DSM_MAX_TASK + DSM_MAX_JOINTS)     /* d = m + n */

/* dsm_real is float when DSM_REAL_FLOAT is defined (the board build), double otherwise. */
#ifdef DSM_REAL_FLOAT
typedef float dsm_real;
#define DSM_R(x) (x##f)
#else
typedef double dsm_real;
#define DSM_R(x) (x)
#endif

/* Every function returns one of these. 0 is success; each failure has its own code. */
typedef enum dsm_status {
    DSM_OK = 0,
    DSM_E_ARG = 1,          /* bad argument: NULL pointer, wrong count, out-of-range option */
    DSM_E_MAGIC = 2,        /* blob: wrong magic */
    DSM_E_VERSION = 3,      /* blob: unsupported format version */
    DSM_E_REAL = 4,         /* blob: real size differs from this build's dsm_real */
    DSM_E_SIZE = 5,         /* blob: truncated, or length field inconsistent */
    DSM_E_CRC = 6,          /* blob: CRC-32 mismatch */
    DSM_E_DIMENSION = 7,    /* blob: K, n or E over the compile-time maxima (or zero) */
    DSM_E_FORMAT = 8,       /* blob: a field breaks a rule of docs/blob-format.md */
    DSM_E_NONFINITE = 9,    /* a NaN or infinity: in the blob, or in a measurement or goal */
    DSM_E_VARIANCE = 10,    /* blob: non-positive variance */
    DSM_E_WEIGHTS = 11,     /* blob: priors do not sum to 1 (or one is <= 0) */
    DSM_E_NOT_SPD = 12,     /* Cholesky: matrix not symmetric positive definite */
    DSM_E_NOT_INIT = 13,    /* model or controller not initialised */
    DSM_E_WORKSPACE = 14    /* goal outside the reachable workspace (IK residual too large) */
} dsm_status;

#endif /* DSM_TYPES_H */
