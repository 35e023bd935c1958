/* dsm_info.h - build facts of the runtime (for bindings that must match its struct layout) and status names. */
#ifndef DSM_INFO_H
#define DSM_INFO_H

#include "dsm/dsm_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/* sizeof(dsm_real) of this build: 4 (float) or 8 (double). */
uint32_t dsm_info_real_size(void);
/* The compile-time maxima this library was built with. */
uint32_t dsm_info_max_components(void);
uint32_t dsm_info_max_joints(void);
uint32_t dsm_info_max_effectors(void);
/* sizeof the caller-owned structs as the library sees them (a binding checks its own against these). */
size_t dsm_info_sizeof_model(void);
size_t dsm_info_sizeof_controller(void);

/* A static, constant name for a status ("DSM_OK", "DSM_E_CRC", ...; "DSM_E_UNKNOWN" otherwise). */
const char *dsm_status_name(dsm_status status);

#ifdef __cplusplus
}
#endif

#endif /* DSM_INFO_H */
