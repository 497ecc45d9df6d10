/* AS5048A frames (see as5048a.h for the datasheet facts used). */
#include "as5048a.h"

#include "twin_params.h"

_Static_assert(TWIN_ENCODER_COUNTS == AS5048A_COUNTS, "encoder.toml bits must be the AS5048A's 14");

static bool parity_even(uint16_t v)
{
    v ^= v >> 8;
    v ^= v >> 4;
    v ^= v >> 2;
    v ^= v >> 1;
    return (v & 1u) == 0u;
}

uint16_t as5048a_read_command(uint16_t address)
{
    uint16_t frame = (uint16_t)(0x4000u | (address & 0x3FFFu)); /* bit 14: read */
    if (!parity_even(frame))
        frame |= 0x8000u; /* PAR makes the ones even */
    return frame;
}

bool as5048a_parity_ok(uint16_t frame)
{
    return parity_even(frame);
}

as5048a_status as5048a_parse(uint16_t frame, uint16_t *data)
{
    if (!parity_even(frame))
        return AS5048A_PARITY_ERROR;
    if (frame & 0x4000u)
        return AS5048A_ERROR_FLAG;
    *data = (uint16_t)(frame & 0x3FFFu);
    return AS5048A_OK;
}

float as5048a_angle_rad(uint16_t count)
{
    int32_t c = (int32_t)(count & (AS5048A_COUNTS - 1u));
    int32_t s = c >= (int32_t)(AS5048A_COUNTS / 2u) ? c - (int32_t)AS5048A_COUNTS : c;
    /* (float)s is exact (|s| <= 8192); one rounding in the product, the same as
     * numpy.float32(s) * numpy.float32(step) on the Python side. */
    return (float)s * TWIN_ENCODER_STEP_RAD;
}
