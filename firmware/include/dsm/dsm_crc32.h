/* dsm_crc32.h - CRC-32 as zlib computes it (reflected polynomial 0xEDB88320, init 0xFFFFFFFF, final xor). */
#ifndef DSM_CRC32_H
#define DSM_CRC32_H

#include "dsm/dsm_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Continue a CRC: crc = dsm_crc32_update(0, a, na); crc = dsm_crc32_update(crc, b, nb); equals zlib's
 * crc32() chaining. data may be NULL only when len is 0. */
uint32_t dsm_crc32_update(uint32_t crc, const uint8_t *data, size_t len);

/* CRC-32 of one buffer (zlib.crc32(data)). */
uint32_t dsm_crc32(const uint8_t *data, size_t len);

#ifdef __cplusplus
}
#endif

#endif /* DSM_CRC32_H */
