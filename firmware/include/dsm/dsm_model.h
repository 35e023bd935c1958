/* dsm_model.h - the model: every table of a parameter blob (docs/blob-format.md), loaded into a
 * caller-owned fixed-size struct. */
#ifndef DSM_MODEL_H
#define DSM_MODEL_H

#include "dsm/dsm_types.h"

#ifdef __cplusplus
extern "C" {
#endif

#define DSM_BLOB_MAGIC "DSMB"
#define DSM_BLOB_VERSION 2u     /* the version written by the exporter */
#define DSM_BLOB_MIN_VERSION 1u /* the oldest version the loader reads (v1: time clock, no ρ_full) */
#define DSM_BLOB_MAX_VERSION 3u /* the newest it reads (v3: v2 + the field section of the autonomous mode) */
#define DSM_BLOB_HEADER_SIZE 64u
#define DSM_BLOB_MAX_IK_ITERS 1000u
/* Bounds of a movement: T ticks of the movement, the tick in seconds. A blob (and a model file, in the host
 * tools) outside them is rejected (DSM_E_FORMAT): T = 10^6 ticks is 100 s at the shortest tick, 2.8 h at
 * 10 ms; no controller ticks faster than 10 kHz or slower than once per 10 s. */
#define DSM_BLOB_MAX_T 1000000u
#define DSM_BLOB_MIN_TICK 1e-4
#define DSM_BLOB_MAX_TICK 10.0
#define DSM_FLAG_ACCELERATION 0x1u /* bit 0: modulation 0 velocity, 1 acceleration */
/* The modulation mode's code (dsm/dsm_modulation.h): its bit 0 is flag bit 0, its bits 1-4 are flag bits 4-7
 * (version 2; no shipped mode has a code above 1). A code no mode has is DSM_E_FORMAT. */
#define DSM_FLAG_MODE_LOW DSM_FLAG_ACCELERATION
#define DSM_FLAG_MODE_HIGH 0xF0u
#define DSM_FLAGS_MODE(flags) ((int32_t)(((flags) & DSM_FLAG_MODE_LOW) | (((flags) & DSM_FLAG_MODE_HIGH) >> 3)))
#define DSM_FLAG_MOMENT 0x2u       /* bit 1: variance 0 paper, 1 moment */
#define DSM_FLAG_PHASE 0x4u        /* bit 2 (version 2): clock 0 time-anchored, 1 phase */
/* Header offset 40 (version 2): ρ_full of the phase clock in millionths, 1..DSM_BLOB_RHO_FULL_SCALE. A
 * version-1 blob has none and gets the default. */
#define DSM_BLOB_RHO_FULL_SCALE 1000000u
#define DSM_BLOB_DEFAULT_RHO_FULL 800000u

/* Rotation scratch slots of the forward kinematics: a joint's rotation is kept only while a later child
 * still needs it (slots assigned at load, dsm_model.rot_slot); at most floor(n/2) + 1 are live at once. */
#define DSM_MAX_ROT_SLOTS (DSM_MAX_JOINTS / 2 + 1)

/* Structure of the kinematics, classified at load (dsm_model.axis_kind / trans_kind / tip_kind): the FK
 * skips the products with exact zeros, which leaves every result unchanged. */
#define DSM_AXIS_GENERAL 0u /* any unit axis: Rodrigues */
#define DSM_AXIS_POS 1u     /* 1 + q: the axis is exactly +e_q (q = 0, 1, 2 for x, y, z) */
#define DSM_AXIS_NEG 4u     /* 4 + q: exactly -e_q */
#define DSM_VEC_ZERO 0u     /* the offset is exactly 0 */
#define DSM_VEC_AXIS 1u     /* 1 + q: only component q is nonzero */
#define DSM_VEC_FULL 4u     /* general offset */
/* Code path of the forward kinematics, chosen at load from that structure (dsm_model.fk_path); every path
 * gives the numbers of the general one (up to the sign of a zero). */
#define DSM_FK_GENERAL 0u    /* any tree: rotation slots */
#define DSM_FK_CHAIN 1u      /* a serial chain of coordinate axes, one effector on its last joint */
#define DSM_FK_FAST_CHAIN 2u /* that chain with the structure of the shipped one, compiled in */

/* Variance form of GMR (docs/numerics.md §3). */
typedef enum dsm_variance { DSM_VARIANCE_PAPER = 0, DSM_VARIANCE_MOMENT = 1 } dsm_variance;

/* A loaded model. All fields are filled by dsm_model_load(); treat them as read-only. Arrays are sized
 * by the compile-time maxima; only the first K / n / E / m / d entries are meaningful. Per-component
 * output tables are component-major: mu_out[k][i], i < d, outputs ordered [x; θ]. */
typedef struct dsm_model {
    uint32_t loaded;   /* DSM_MODEL_LOADED after a successful load, else anything */
    uint32_t flags;    /* blob flags */
    int32_t K;         /* components */
    int32_t n;         /* joints */
    int32_t E;         /* end-effectors */
    int32_t m;         /* task dims, 3E */
    int32_t d;         /* outputs m + n */
    int32_t T;         /* ticks of the movement */
    int32_t ik_iters;  /* damped Gauss-Newton steps of the goal IK */
    int32_t modulation; /* the modulation mode code of the blob flags (dsm/dsm_modulation.h) */
    int32_t variance;   /* dsm_variance of the blob flags */
    int32_t clock;      /* dsm_clock of the blob flags (version 1: time) */
    /* scalars, in blob order */
    dsm_real tick, alpha, beta, t_ref, gamma0, ik_mu, ik_damping, limit_margin;
    dsm_real rho_full; /* header field / DSM_BLOB_RHO_FULL_SCALE */
    /* kinematics (docs/numerics.md §4) */
    int32_t parent[DSM_MAX_JOINTS];
    int32_t eff_joint[DSM_MAX_EFFECTORS];
    uint8_t eff_ancestor[DSM_MAX_EFFECTORS][DSM_MAX_JOINTS]; /* 1 if joint i is eff_joint[e] or above it */
    dsm_real trans[DSM_MAX_JOINTS][3];
    dsm_real axis[DSM_MAX_JOINTS][3]; /* normalised at load */
    dsm_real lower[DSM_MAX_JOINTS];
    dsm_real upper[DSM_MAX_JOINTS];
    dsm_real vmax[DSM_MAX_JOINTS];    /* rad/s */
    dsm_real tip[DSM_MAX_EFFECTORS][3];
    /* demonstrations */
    dsm_real start[DSM_MAX_OUT];      /* ξ̄_0 */
    dsm_real end[DSM_MAX_OUT];        /* ξ̄_T */
    dsm_real var_floor[DSM_MAX_OUT];  /* eps_rel · var_data */
    /* GMR tables (docs/numerics.md §3) */
    dsm_real prior[DSM_MAX_COMPONENTS];
    dsm_real mu_t[DSM_MAX_COMPONENTS];
    dsm_real var_t[DSM_MAX_COMPONENTS];
    dsm_real mu_out[DSM_MAX_COMPONENTS][DSM_MAX_OUT];
    dsm_real slope[DSM_MAX_COMPONENTS][DSM_MAX_OUT];
    dsm_real sighat[DSM_MAX_COMPONENTS][DSM_MAX_OUT];
    /* precomputed at load: log(prior_k) − ½·log(2π·var_t_k) */
    dsm_real lw0[DSM_MAX_COMPONENTS];
    /* kinematic structure, derived at load (see DSM_AXIS_* / DSM_VEC_* / DSM_MAX_ROT_SLOTS above) */
    uint8_t axis_kind[DSM_MAX_JOINTS];
    uint8_t trans_kind[DSM_MAX_JOINTS];
    uint8_t tip_kind[DSM_MAX_EFFECTORS];
    int8_t rot_slot[DSM_MAX_JOINTS]; /* FK scratch slot of R_i, -1 when no later joint has i as parent */
    uint8_t eff_mask[DSM_MAX_JOINTS]; /* bit e set if eff_joint[e] == i */
    uint8_t fk_path;                  /* DSM_FK_* */
} dsm_model;

#define DSM_MODEL_LOADED 0x4D4F444Cu /* "MODL" */

/* The derived tables hold what the maxima allow: one bit per effector in eff_mask, a slot index in rot_slot. */
_Static_assert(DSM_MAX_EFFECTORS <= 8 * (int)sizeof(((dsm_model *)0)->eff_mask[0]), "eff_mask: one bit per effector");
_Static_assert(DSM_MAX_ROT_SLOTS <= INT8_MAX, "rot_slot: a slot index in an int8_t");

/* Length in bytes of a blob (version 1 or 2: the same layout) of these dimensions for this build's real size (CRC
 * included); a version-3 blob (the autonomous mode) has dsm_field_section_length(K, 3E, n) more before its CRC. */
size_t dsm_blob_length(int32_t K, int32_t n, int32_t E);

/* Parse and check a parameter blob (docs/blob-format.md, every rule, in the order stated there):
 *   len < 64                         DSM_E_SIZE
 *   magic                            DSM_E_MAGIC
 *   version not 1..DSM_BLOB_MAX_VERSION DSM_E_VERSION
 *   real size != sizeof(dsm_real)    DSM_E_REAL
 *   K, n, E out of range             DSM_E_DIMENSION
 *   total length != computed or > len DSM_E_SIZE
 *   CRC-32                           DSM_E_CRC
 *   flags, T (1..DSM_BLOB_MAX_T), ik_iters, ρ_full (v2), reserved
 *                                    DSM_E_FORMAT   (header fields, checked after the CRC)
 *   parents, effector joints, pad    DSM_E_FORMAT
 *   any real non-finite              DSM_E_NONFINITE
 *   scalars (tick within DSM_BLOB_MIN_TICK..DSM_BLOB_MAX_TICK), axes, limits, vmax
 *                                    DSM_E_FORMAT
 *   variance floor <= 0              DSM_E_VARIANCE
 *   prior <= 0 or sum off            DSM_E_WEIGHTS
 *   var_t <= 0, sighat < 0           DSM_E_VARIANCE
 *   a real of the field section (v3) non-finite   DSM_E_NONFINITE (its other rules: dsm_field_load)
 * Never reads outside blob[0, len). On failure *model is left marked not loaded. The blob may be
 * unaligned. Reals are read as little-endian IEEE-754 (the host byte order of x86 and Cortex-M). */
DSM_NODISCARD dsm_status dsm_model_load(dsm_model *model, const uint8_t *blob, size_t len);

#ifdef __cplusplus
}
#endif

#endif /* DSM_MODEL_H */
