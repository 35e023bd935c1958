/* dsm.h - umbrella header of the dsmod runtime (plain C11, malloc-free, caller-owned structs).
 *
 * Numerics: docs/numerics.md §3-§6; parameter blob: docs/blob-format.md. Every function returns a
 * dsm_status (dsm_types.h); nothing aborts, prints or allocates. */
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
#include "dsm/dsm_info.h"

#endif /* DSM_H */
