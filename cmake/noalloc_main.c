/* Link probe: references the runtime's entry points; linked with the whole libdsm.a and
 * -Wl,--wrap=<allocator> (no __wrap_ defined), so it links only if nothing references an allocator. */
#include "dsm/dsm.h"

#ifdef DSM_NOALLOC_NEGATIVE
void *dsm_noalloc_bad(void);
#endif

int main(void)
{
    dsm_model *volatile model = 0;
    int rc = dsm_model_load(model, 0, 0) == DSM_E_ARG ? 0 : 1;
#ifdef DSM_NOALLOC_NEGATIVE
    rc += dsm_noalloc_bad() != 0;
#endif
    return rc;
}
