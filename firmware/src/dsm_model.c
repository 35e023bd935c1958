/* dsm_model.c - the parameter blob loader (docs/blob-format.md, versions 1-3). */
#include <string.h>

#include "dsm/dsm_crc32.h"
#include "dsm/dsm_model.h"
#include "dsm/dsm_field.h"
#include "dsm/dsm_modulation.h"
#include "dsm_math.h"

#if defined(__BYTE_ORDER__) && (__BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__)
#error "dsm_model.c reads reals as little-endian IEEE-754: port rd_real() for this target"
#endif

#ifdef DSM_REAL_FLOAT
#define DSM_WEIGHT_TOL DSM_R(1e-4)
#else
#define DSM_WEIGHT_TOL DSM_R(1e-9)
#endif
#define DSM_AXIS_TOL DSM_R(1e-3)

static uint32_t rd_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static int32_t rd_i32(const uint8_t *p)
{
    uint32_t u = rd_u32(p);
    int32_t v;
    memcpy(&v, &u, sizeof v);
    return v;
}

static dsm_real rd_real(const uint8_t *p)
{
    dsm_real v;
    memcpy(&v, p, sizeof v);
    return v;
}

/* Offset of the real tables: header + int tables, padded to a multiple of 8. */
static size_t real_offset(int32_t n, int32_t E)
{
    size_t off = DSM_BLOB_HEADER_SIZE + 4u * ((size_t)n + (size_t)E);
    return (off + 7u) & ~(size_t)7u;
}

static size_t real_count(int32_t K, int32_t n, int32_t E)
{
    size_t d = 3u * (size_t)E + (size_t)n;
    return 8u + 9u * (size_t)n + 3u * (size_t)E + 3u * d + 3u * (size_t)K + 3u * (size_t)K * d;
}

size_t dsm_blob_length(int32_t K, int32_t n, int32_t E)
{
    if (K < 0 || n < 0 || E < 0) {
        return 0;
    }
    return real_offset(n, E) + sizeof(dsm_real) * real_count(K, n, E) + 4u;
}

/* Declared in dsm_field.h; here, beside the length of the tables, because the loader checks a version-3 blob's
 * total length with it: an image that never loads a field links nothing of dsm_field.c. */
size_t dsm_field_section_length(int32_t K, int32_t m, int32_t n)
{
    if (K < 1 || K > DSM_MAX_COMPONENTS || m < 0 || m > DSM_MAX_TASK || n < 1 || n > DSM_MAX_JOINTS) {
        return 0u;
    }
    const int32_t p = m > 0 ? m : n;
    const int32_t count = K * p + K * DSM_FIELD_TRI(p) + K + K * m * m + K * n * n + DSM_FIELD_TRI(n) + K * (m + n) + 2;
    return (size_t)count * sizeof(dsm_real);
}

/* Read `count` reals from *cur into dst, advancing *cur. */
static void rd_reals(const uint8_t **cur, dsm_real *dst, int32_t count)
{
    for (int32_t i = 0; i < count; ++i) {
        dst[i] = rd_real(*cur);
        *cur += sizeof(dsm_real);
    }
}

/* DSM_VEC_* kind of a 3-vector: which components are exactly zero. */
static uint8_t vec_kind(const dsm_real v[3])
{
    const int nz0 = v[0] != 0, nz1 = v[1] != 0, nz2 = v[2] != 0;
    if (!nz0 && !nz1 && !nz2) {
        return DSM_VEC_ZERO;
    }
    if (nz0 + nz1 + nz2 == 1) {
        return (uint8_t)(DSM_VEC_AXIS + (nz0 ? 0u : (nz1 ? 1u : 2u)));
    }
    return DSM_VEC_FULL;
}

/* DSM_AXIS_* kind of a normalised axis: exactly ±e_q, or general. */
static uint8_t axis_kind(const dsm_real a[3])
{
    for (uint8_t q = 0; q < 3u; ++q) {
        const dsm_real o1 = a[(q + 1u) % 3u], o2 = a[(q + 2u) % 3u];
        if (o1 == 0 && o2 == 0) {
            if (a[q] == DSM_R(1.0)) {
                return (uint8_t)(DSM_AXIS_POS + q);
            }
            if (a[q] == DSM_R(-1.0)) {
                return (uint8_t)(DSM_AXIS_NEG + q);
            }
        }
    }
    return DSM_AXIS_GENERAL;
}

/* FK scratch slots: joint i keeps its rotation in a slot from its own computation to that of its last child;
 * a slot is reused once its owner's last child is done. Fixed O(n·slots) at load. */
static int assign_rot_slots(dsm_model *model)
{
    const int32_t n = model->n;
    int32_t last_child[DSM_MAX_JOINTS];
    int32_t slot_end[DSM_MAX_ROT_SLOTS];
    for (int32_t i = 0; i < n; ++i) {
        last_child[i] = -1;
    }
    for (int32_t i = 0; i < n; ++i) {
        if (model->parent[i] >= 0) {
            last_child[model->parent[i]] = i;
        }
    }
    for (int32_t s = 0; s < DSM_MAX_ROT_SLOTS; ++s) {
        slot_end[s] = -1;
    }
    for (int32_t i = 0; i < n; ++i) {
        model->rot_slot[i] = -1;
        if (last_child[i] < 0) {
            continue;
        }
        int32_t s = 0;
        while (s < DSM_MAX_ROT_SLOTS && slot_end[s] >= i) {
            ++s;
        }
        if (s == DSM_MAX_ROT_SLOTS) {
            return 0; /* cannot happen: at most floor(n/2) + 1 rotations are live at once */
        }
        slot_end[s] = last_child[i];
        model->rot_slot[i] = (int8_t)s;
    }
    return 1;
}

/* The header fields of a blob (docs/blob-format.md), read by check_header(). */
typedef struct blob_header {
    uint32_t flags, T, ik_iters, rho_ppm;
    int32_t K, n, E;
    size_t field_len; /* bytes of the field section (version 3), else 0 */
} blob_header;

/* Header checks up to the CRC, in the order of docs/blob-format.md: size, magic, version, real size,
 * dimensions, total length, CRC-32; then the header fields whose rule is DSM_E_FORMAT and the zero
 * reserved bytes. */
static dsm_status check_header(const uint8_t *blob, size_t len, blob_header *h)
{
    if (len < DSM_BLOB_HEADER_SIZE) {
        return DSM_E_SIZE;
    }
    if (memcmp(blob, DSM_BLOB_MAGIC, 4) != 0) {
        return DSM_E_MAGIC;
    }
    const uint32_t version = rd_u32(blob + 4);
    if (version < DSM_BLOB_MIN_VERSION || version > DSM_BLOB_MAX_VERSION) {
        return DSM_E_VERSION;
    }
    if (rd_u32(blob + 8) != (uint32_t)sizeof(dsm_real)) {
        return DSM_E_REAL;
    }
    const uint32_t flags = rd_u32(blob + 12);
    const uint32_t uK = rd_u32(blob + 16);
    const uint32_t un = rd_u32(blob + 20);
    const uint32_t uE = rd_u32(blob + 24);
    const uint32_t uT = rd_u32(blob + 28);
    const uint32_t uik = rd_u32(blob + 32);
    const uint32_t total = rd_u32(blob + 36);
    if (uK < 1u || uK > (uint32_t)DSM_MAX_COMPONENTS || un < 1u || un > (uint32_t)DSM_MAX_JOINTS ||
        uE > (uint32_t)DSM_MAX_EFFECTORS) {
        return DSM_E_DIMENSION;
    }
    const int32_t K = (int32_t)uK, n = (int32_t)un, E = (int32_t)uE;
    /* version 3: the field section (dsm_field_load reads it) between the tables and the CRC */
    const size_t field_len = version >= DSM_FIELD_BLOB_VERSION ? dsm_field_section_length(K, 3 * E, n) : 0u;
    const size_t want = dsm_blob_length(K, n, E) + field_len;
    if ((size_t)total != want || want > len) {
        return DSM_E_SIZE;
    }
    if (dsm_crc32(blob, want - 4u) != rd_u32(blob + want - 4u)) {
        return DSM_E_CRC;
    }
    /* header fields whose rule is DSM_E_FORMAT */
    const int v2 = version >= 2u;
    const uint32_t known = DSM_FLAG_MODE_LOW | DSM_FLAG_MOMENT | (v2 ? DSM_FLAG_PHASE | DSM_FLAG_MODE_HIGH : 0u);
    const uint32_t rho_ppm = v2 ? rd_u32(blob + 40) : DSM_BLOB_DEFAULT_RHO_FULL;
    const dsm_modulation_mode *mode;
    /* the field section is there exactly for the autonomous mode */
    const int on_field = DSM_FLAGS_MODE(flags) == (int32_t)DSM_FIELD_MODE_CODE;
    if ((flags & ~known) != 0u || dsm_modulation_get(DSM_FLAGS_MODE(flags), &mode) != DSM_OK ||
        on_field != (version >= DSM_FIELD_BLOB_VERSION) || uT < 1u || uT > DSM_BLOB_MAX_T ||
        uik > DSM_BLOB_MAX_IK_ITERS || rho_ppm < 1u || rho_ppm > DSM_BLOB_RHO_FULL_SCALE) {
        return DSM_E_FORMAT;
    }
    for (size_t i = v2 ? 44u : 40u; i < DSM_BLOB_HEADER_SIZE; ++i) {
        if (blob[i] != 0u) {
            return DSM_E_FORMAT;
        }
    }
    h->flags = flags;
    h->T = uT;
    h->ik_iters = uik;
    h->rho_ppm = rho_ppm;
    h->K = K;
    h->n = n;
    h->E = E;
    h->field_len = field_len;
    return DSM_OK;
}

/* The integer tables: parents (each -1 or an earlier joint), effector joints (each a joint), zero padding
 * up to the real tables. */
static dsm_status read_int_tables(const uint8_t *blob, const blob_header *h, dsm_model *model)
{
    const uint8_t *cur = blob + DSM_BLOB_HEADER_SIZE;
    for (int32_t i = 0; i < h->n; ++i, cur += 4) {
        const int32_t p = rd_i32(cur);
        if (p < -1 || p >= i) {
            return DSM_E_FORMAT;
        }
        model->parent[i] = p;
    }
    for (int32_t e = 0; e < h->E; ++e, cur += 4) {
        const int32_t j = rd_i32(cur);
        if (j < 0 || j >= h->n) {
            return DSM_E_FORMAT;
        }
        model->eff_joint[e] = j;
    }
    const uint8_t *real_start = blob + real_offset(h->n, h->E);
    for (; cur < real_start; ++cur) {
        if (*cur != 0u) {
            return DSM_E_FORMAT;
        }
    }
    return DSM_OK;
}

/* `nreal` reals from real_start all finite (DSM_E_NONFINITE otherwise): the tables' before any value rule, the
 * field section's after them (docs/blob-format.md, "Version 3"). */
static dsm_status check_reals_finite(const uint8_t *real_start, size_t nreal)
{
    for (size_t i = 0; i < nreal; ++i) {
        const dsm_real v = rd_real(real_start + i * sizeof(dsm_real));
        if (!DSM_ISFINITE(v)) {
            return DSM_E_NONFINITE;
        }
    }
    return DSM_OK;
}

/* Scalars: tick within DSM_BLOB_MIN_TICK..DSM_BLOB_MAX_TICK, the gains and the IK damping positive, γ0,
 * ik_mu and the limit margin non-negative. */
static dsm_status read_scalars(const uint8_t **cur, dsm_model *model)
{
    dsm_real sc[8];
    rd_reals(cur, sc, 8);
    model->tick = sc[0];
    model->alpha = sc[1];
    model->beta = sc[2];
    model->t_ref = sc[3];
    model->gamma0 = sc[4];
    model->ik_mu = sc[5];
    model->ik_damping = sc[6];
    model->limit_margin = sc[7];
    if (!(model->tick >= (dsm_real)DSM_BLOB_MIN_TICK) || !(model->tick <= (dsm_real)DSM_BLOB_MAX_TICK) ||
        !(model->alpha > 0) || !(model->beta > 0) || !(model->t_ref > 0) || !(model->gamma0 >= 0) ||
        !(model->ik_mu >= 0) || !(model->ik_damping > 0) || !(model->limit_margin >= 0)) {
        return DSM_E_FORMAT;
    }
    return DSM_OK;
}

/* Kinematics: offsets, unit axes (normalised here), limits wider than twice the margin, positive vmax,
 * effector tips. */
static dsm_status read_kinematics(const uint8_t **cur, int32_t n, int32_t E, dsm_model *model)
{
    for (int32_t i = 0; i < n; ++i) {
        rd_reals(cur, model->trans[i], 3);
    }
    for (int32_t i = 0; i < n; ++i) {
        rd_reals(cur, model->axis[i], 3);
        const dsm_real *a = model->axis[i];
        const dsm_real norm = DSM_SQRT(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
        if (!(DSM_FABS(norm - DSM_R(1.0)) <= DSM_AXIS_TOL)) {
            return DSM_E_FORMAT;
        }
        for (int32_t j = 0; j < 3; ++j) {
            model->axis[i][j] = model->axis[i][j] / norm;
        }
    }
    rd_reals(cur, model->lower, n);
    rd_reals(cur, model->upper, n);
    rd_reals(cur, model->vmax, n);
    for (int32_t i = 0; i < n; ++i) {
        if (!(model->upper[i] - model->lower[i] > DSM_R(2.0) * model->limit_margin) || !(model->vmax[i] > 0)) {
            return DSM_E_FORMAT;
        }
    }
    for (int32_t e = 0; e < E; ++e) {
        rd_reals(cur, model->tip[e], 3);
    }
    return DSM_OK;
}

/* Demonstration tables: start, end, a positive variance floor. */
static dsm_status read_demonstrations(const uint8_t **cur, int32_t d, dsm_model *model)
{
    rd_reals(cur, model->start, d);
    rd_reals(cur, model->end, d);
    rd_reals(cur, model->var_floor, d);
    for (int32_t i = 0; i < d; ++i) {
        if (!(model->var_floor[i] > 0)) {
            return DSM_E_VARIANCE;
        }
    }
    return DSM_OK;
}

/* GMR tables: positive priors summing to 1, μ_t, positive var_t, μ_out, slopes, non-negative σ̂. */
static dsm_status read_gmr(const uint8_t **cur, int32_t K, int32_t d, dsm_model *model)
{
    rd_reals(cur, model->prior, K);
    dsm_real psum = 0;
    for (int32_t k = 0; k < K; ++k) {
        if (!(model->prior[k] > 0)) {
            return DSM_E_WEIGHTS;
        }
        psum += model->prior[k];
    }
    if (!(DSM_FABS(psum - DSM_R(1.0)) <= DSM_WEIGHT_TOL)) {
        return DSM_E_WEIGHTS;
    }
    rd_reals(cur, model->mu_t, K);
    rd_reals(cur, model->var_t, K);
    for (int32_t k = 0; k < K; ++k) {
        if (!(model->var_t[k] > 0)) {
            return DSM_E_VARIANCE;
        }
    }
    for (int32_t k = 0; k < K; ++k) {
        rd_reals(cur, model->mu_out[k], d);
    }
    for (int32_t k = 0; k < K; ++k) {
        rd_reals(cur, model->slope[k], d);
    }
    for (int32_t k = 0; k < K; ++k) {
        rd_reals(cur, model->sighat[k], d);
        for (int32_t i = 0; i < d; ++i) {
            if (!(model->sighat[k][i] >= 0)) {
                return DSM_E_VARIANCE;
            }
        }
    }
    return DSM_OK;
}

/* The forward kinematics' code path (DSM_FK_*) from the kinds: a serial chain of coordinate axes with one
 * effector on its last joint, and among those the shipped chain's structure (dsm_math.h DSM_FAST_CHAIN_*,
 * compiled into dsm_kinematics.c); anything else takes the general path. */
static uint8_t fk_path(const dsm_model *md)
{
    const int32_t n = md->n;
    if (md->E != 1 || md->eff_joint[0] != n - 1) {
        return DSM_FK_GENERAL;
    }
    for (int32_t i = 0; i < n; ++i) {
        if (md->parent[i] != i - 1 || md->axis_kind[i] == DSM_AXIS_GENERAL) {
            return DSM_FK_GENERAL;
        }
    }
#if DSM_FAST_JOINTS > 0 && DSM_FAST_JOINTS <= DSM_MAX_JOINTS
    static const uint8_t fast_axes[] = {DSM_FAST_CHAIN_AXES}, fast_trans[] = {DSM_FAST_CHAIN_TRANS};
    if (n == DSM_FAST_JOINTS && md->tip_kind[0] == DSM_FAST_CHAIN_TIP) {
        int same = 1;
        for (int32_t i = 0; i < (int32_t)sizeof fast_axes; ++i) { /* = DSM_FAST_JOINTS, asserted in dsm_kinematics.c */
            same &= md->axis_kind[i] == fast_axes[i] && md->trans_kind[i] == fast_trans[i];
        }
        if (same) {
            return DSM_FK_FAST_CHAIN;
        }
    }
#endif
    return DSM_FK_CHAIN;
}

/* Derived fields: dimensions and modes from the header, effector ancestry, kinematic kinds and FK path, FK
 * rotation slots and the GMR log-weight constants. */
static dsm_status derive(const blob_header *h, dsm_model *model)
{
    const int32_t K = h->K, n = h->n, E = h->E;
    const uint32_t flags = h->flags;
    model->flags = flags;
    model->K = K;
    model->n = n;
    model->E = E;
    model->m = 3 * E;
    model->d = 3 * E + n;
    model->T = (int32_t)h->T;
    model->ik_iters = (int32_t)h->ik_iters;
    model->modulation = DSM_FLAGS_MODE(flags);
    model->variance = (flags & DSM_FLAG_MOMENT) != 0u ? 1 : 0;
    model->clock = (flags & DSM_FLAG_PHASE) != 0u ? 1 : 0;
    model->rho_full = (dsm_real)h->rho_ppm / (dsm_real)DSM_BLOB_RHO_FULL_SCALE;
    for (int32_t e = 0; e < E; ++e) {
        for (int32_t i = 0; i < n; ++i) {
            model->eff_ancestor[e][i] = 0u;
        }
        /* parent < own index: the chain from the effector's joint to the base has at most n steps */
        int32_t j = model->eff_joint[e];
        for (int32_t step = 0; step < n && j >= 0; ++step) {
            model->eff_ancestor[e][j] = 1u;
            j = model->parent[j];
        }
    }
    for (int32_t i = 0; i < n; ++i) {
        model->axis_kind[i] = axis_kind(model->axis[i]);
        model->trans_kind[i] = vec_kind(model->trans[i]);
    }
    for (int32_t i = 0; i < n; ++i) {
        model->eff_mask[i] = 0u;
    }
    for (int32_t e = 0; e < E; ++e) {
        model->tip_kind[e] = vec_kind(model->tip[e]);
        model->eff_mask[model->eff_joint[e]] = (uint8_t)(model->eff_mask[model->eff_joint[e]] | (1u << e));
    }
    model->fk_path = fk_path(model);
    if (!assign_rot_slots(model)) {
        return DSM_E_FORMAT;
    }
    for (int32_t k = 0; k < K; ++k) {
        model->lw0[k] = DSM_LOG(model->prior[k]) - DSM_R(0.5) * DSM_LOG(DSM_R(2.0) * DSM_PI * model->var_t[k]);
        if (!DSM_ISFINITE(model->lw0[k])) {
            return DSM_E_VARIANCE;
        }
    }
    return DSM_OK;
}

dsm_status dsm_model_load(dsm_model *model, const uint8_t *blob, size_t len)
{
    if (model == NULL || blob == NULL) {
        return DSM_E_ARG;
    }
    model->loaded = 0u;
    blob_header h;
    dsm_status st = check_header(blob, len, &h);
    if (st != DSM_OK) {
        return st;
    }
    const int32_t d = 3 * h.E + h.n;
    const uint8_t *cur = blob + real_offset(h.n, h.E);
    /* the integer tables, every real finite, then the real tables in blob order with their value rules */
    if ((st = read_int_tables(blob, &h, model)) != DSM_OK ||
        (st = check_reals_finite(cur, real_count(h.K, h.n, h.E))) != DSM_OK ||
        (st = read_scalars(&cur, model)) != DSM_OK || (st = read_kinematics(&cur, h.n, h.E, model)) != DSM_OK ||
        (st = read_demonstrations(&cur, d, model)) != DSM_OK || (st = read_gmr(&cur, h.K, d, model)) != DSM_OK ||
        (st = derive(&h, model)) != DSM_OK) {
        return st;
    }
    /* version 3: every real of the field section finite (its other rules are dsm_field_load's) */
    st = check_reals_finite(blob + dsm_blob_length(h.K, h.n, h.E) - 4u, h.field_len / sizeof(dsm_real));
    if (st != DSM_OK) {
        return st;
    }
    model->loaded = DSM_MODEL_LOADED;
    return DSM_OK;
}
