/* dsm_fixed.h - private: stages of the tick compiled for the shipped shape (dsm_math.h DSM_FAST_*), entered
 * without the public functions' argument checks. For the controller's tick of that shape, whose arguments
 * are its own buffers; the numbers are those of dsm_eq21_solve / dsm_gmr_weights. */
#ifndef DSM_FIXED_H
#define DSM_FIXED_H

#include "dsm/dsm_types.h"
#include "dsm_math.h"

/* 1 when the tick has a copy for m = DSM_FAST_TASK, n = DSM_FAST_JOINTS */
#if DSM_FAST_JOINTS > 0 && DSM_FAST_JOINTS <= DSM_MAX_JOINTS && DSM_FAST_TASK > 0 && DSM_FAST_TASK <= DSM_MAX_TASK
#define DSM_FAST_SHAPE 1
#else
#define DSM_FAST_SHAPE 0
#endif

#if DSM_FAST_SHAPE
/* dsm_eq21_solve for m = DSM_FAST_TASK, n = DSM_FAST_JOINTS (every pointer valid for that shape). */
DSM_NODISCARD dsm_status dsm_eq21_fixed(const dsm_real *J, const dsm_real *w_x, const dsm_real *w_theta,
                                        const dsm_real *xd_x, const dsm_real *xd_theta, dsm_real *dtheta);
#endif

#if DSM_FAST_OUT > 0 && DSM_FAST_OUT <= DSM_MAX_OUT
/* dsm_gmr_weights for d = DSM_FAST_OUT: floor is the model's var_floor. */
void dsm_gmr_weights_fixed(const dsm_real *floor, const dsm_real *var, dsm_real *w);
#endif

#endif /* DSM_FIXED_H */
