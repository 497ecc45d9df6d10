/* COBS encode and decode (see cobs.h). */
#include "cobs.h"

size_t cobs_encode(const uint8_t *src, size_t n, uint8_t *dst)
{
    size_t code_at = 0, o = 1; /* dst[code_at] gets the open block's code */
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (src[i] == 0) {
            dst[code_at] = code; /* a block ended by an (implied) zero */
            code_at = o++;
            code = 1;
            continue;
        }
        dst[o++] = src[i];
        if (++code == 0xFFu) {
            dst[code_at] = 0xFFu; /* 254 data bytes, no implied zero */
            if (i + 1 == n)
                return o; /* canonical: no trailing 0x01 block */
            code_at = o++;
            code = 1;
        }
    }
    dst[code_at] = code;
    return o;
}

bool cobs_decode(const uint8_t *src, size_t n, uint8_t *dst, size_t *out_n)
{
    if (n == 0)
        return false;
    size_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = src[i];
        if (code == 0)
            return false;
        size_t end = i + code;
        if (end > n)
            return false; /* the block runs past the end */
        for (size_t k = i + 1; k < end; k++) {
            if (src[k] == 0)
                return false; /* 0x00 inside a frame */
            dst[o++] = src[k];
        }
        if (code != 0xFFu && end < n)
            dst[o++] = 0;
        i = end;
    }
    *out_n = o;
    return true;
}
