/* Sinusoidal commutation (see commutation.h). */
#include "commutation.h"

#include "twin_params.h"

uint16_t comm_electrical_counts(uint16_t count, uint16_t offset, int32_t direction)
{
    /* Mechanical counts from the aligned zero, then times the pole pairs; the
     * mask is the mod 2^14 (two's complement makes it right for negatives). */
    int32_t m = ((int32_t)count - (int32_t)offset) * (direction < 0 ? -1 : 1);
    return (uint16_t)((uint32_t)(m * (int32_t)COMM_POLE_PAIRS) & (COMM_COUNTS - 1u));
}

float comm_cos_turns(float t)
{
    /* Reduce to x in [0, 0.5] turns (cos is even and 1-periodic)... */
    float x = t - (float)(int32_t)t; /* (-1, 1) */
    if (x < 0.0f)
        x = -x;
    if (x > 0.5f)
        x = 1.0f - x;
    /* ...then to [0, 0.25] with cos(2 pi x) = -cos(2 pi (0.5 - x)). */
    float sign = 1.0f;
    if (x > 0.25f) {
        x = 0.5f - x;
        sign = -1.0f;
    }
    /* Taylor series of cos to theta^10 on [0, pi/2]: the remainder is below
     * (pi/2)^12 / 12! = 4.7e-7, far under the PWM's 1/4200 duty step. */
    float th = 6.28318531f * x; /* 2 pi */
    float z = th * th;
    float c = 1.0f + z * (-1.0f / 2.0f + z * (1.0f / 24.0f + z * (-1.0f / 720.0f + z * (1.0f / 40320.0f + z * (-1.0f / 3628800.0f)))));
    return sign * c;
}

void comm_duties(float u, uint16_t e, float lead_turns, float duty[3])
{
    if (u > 1.0f)
        u = 1.0f;
    if (u < -1.0f)
        u = -1.0f;
    float t = (float)e * (1.0f / (float)COMM_COUNTS) + lead_turns;
    for (int k = 0; k < 3; k++) {
        float c = comm_cos_turns(t - (float)k * (1.0f / 3.0f)); /* 120 deg apart */
        duty[k] = 0.5f + 0.5f * u * c;
    }
}

float comm_drive_fraction(float mc)
{
    /* At |mc| = TWIN_COMMAND_LIMIT = supply / gain this is exactly +-1 (full modulation). */
    return mc * (TWIN_DRIVER_GAIN_V_PER_UNIT / TWIN_SUPPLY_V);
}
