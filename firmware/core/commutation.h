/* Sinusoidal commutation of the GBM5108 from the encoder angle (portable).
 *
 * The GBM5108-120T is a 24N22P motor: 22 magnet poles, 11 pole pairs
 * (docs/hardware.md; assets/params/motor.toml derives its cogging_poles = 264 =
 * lcm(24, 22) from the same 24N22P). One mechanical revolution is 11
 * electrical ones, so the electrical angle in AS5048A counts is
 * (11 * (count - offset)) mod 2^14, kept in integers so it never loses bits.
 *
 * The controller's command mc is the equivalent DC motor's terminal drive
 * (docs/design.md, Motor): mc * driver_gain_v_per_unit volts, at most supply_v at
 * |mc| = command_limit. Here it becomes a voltage vector of that fraction u of
 * the supply, in quadrature (+90 electrical degrees) with the rotor's d-axis,
 * the torque-producing direction. Phase k = 0, 1, 2 (L6234 IN1..IN3) gets
 * duty_k = 0.5 + 0.5 * u * cos(theta_e + 90 deg - k * 120 deg).
 * The scale from u to torque on this firmware is to be identified on the rig
 * (python -m twin.run --profile chirp on the twin, python -m twin.identify on a
 * hardware run): the paper's own mc-to-volts mapping is not published.
 */
#ifndef COMMUTATION_H
#define COMMUTATION_H

#include <stdint.h>

#define COMM_POLE_PAIRS 11u /* GBM5108-120T, 24N22P: 22 poles (docs/hardware.md) */
#define COMM_COUNTS 16384u  /* AS5048A counts per revolution, mechanical or electrical here */

/* Electrical angle in counts of 2^14 per electrical turn. direction is +1 or -1:
 * the sign found at alignment (phase order against encoder direction). */
uint16_t comm_electrical_counts(uint16_t count, uint16_t offset, int32_t direction);

/* cos(2 pi t) for any t [turns], polynomial, |error| < 1e-6 (unit-tested). */
float comm_cos_turns(float t);

/* The three duties in [0, 1] for drive fraction u (clamped to [-1, 1]) at
 * electrical angle e (counts); lead_turns is 0.25 to drive torque (quadrature)
 * and 0 to hold the rotor aligned with the vector (used at alignment). */
void comm_duties(float u, uint16_t e, float lead_turns, float duty[3]);

/* Drive fraction of the supply for a command: mc * driver_gain_v_per_unit / supply_v. */
float comm_drive_fraction(float mc);

#endif /* COMMUTATION_H */
