/* dsm.h - umbrella header of the dsmod runtime (plain C11, malloc-free, caller-owned structs).
 *
 * Numerics: docs/numerics.md §3-§6; parameter blob: docs/blob-format.md. Every function that can fail
 * returns a dsm_status (dsm_types.h) and is declared DSM_NODISCARD; the others cannot fail and return a
 * value: dsm_blob_length (0 for negative counts), dsm_crc32 and dsm_crc32_update, dsm_gamma and
 * dsm_scale_gain, the dsm_info_* build facts and dsm_status_name (dsm_approx.h, not included here, adds
 * the runtime's exp and sincos). Nothing aborts, prints or allocates. */
#ifndef DSM_H
#define DSM_H

#include "dsm/dsm_types.h"
#include "dsm/dsm_crc32.h"
#include "dsm/dsm_model.h"
#include "dsm/dsm_linalg.h"
#include "dsm/dsm_kinematics.h"
#include "dsm/dsm_gmr.h"
#include "dsm/dsm_dynamics.h"
#include "dsm/dsm_controller.h"
#include "dsm/dsm_modulation.h"
#include "dsm/dsm_field.h"
#include "dsm/dsm_info.h"

#endif /* DSM_H */
