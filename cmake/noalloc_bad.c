/* Negative control of the no-allocator check: this object calls malloc, so its link must fail. */
#include <stdlib.h>

void *dsm_noalloc_bad(void);
void *dsm_noalloc_bad(void) { return malloc(16); }
