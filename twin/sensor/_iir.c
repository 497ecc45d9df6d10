/* The IMU model's two recursive filters in C (twin/sensor/iir.py loads them).
 *
 * Each repeats scipy.signal's own order of operations, in double precision
 * and without fused multiply-adds (-ffp-contract=off), so that the result is
 * the same to the last bit as the scipy call it replaces (tests/test_iir.py
 * holds the two to it): the IMU's counts and floats do not change with the
 * path that computed them.
 */
#include <stdint.h>

/* Cascaded second-order sections, transposed direct form II, in place.
 *
 * sos: n_sections rows of (b0, b1, b2, a0, a1, a2), a0 == 1.
 * x: n samples, `stride` doubles apart (one channel of a row-major array).
 * zi: n_sections x 2 delays, updated to the state after the last sample.
 * The per-sample update is scipy.signal.sosfilt's (_sosfilt.pyx):
 *   y = b0 x + z0;  z0 = b1 x - a1 y + z1;  z1 = b2 x - a2 y.
 */
void twin_sosfilt(const double *sos, int64_t n_sections, double *x, int64_t n, int64_t stride, double *zi)
{
    for (int64_t k = 0; k < n; k++) {
        double x_cur = x[k * stride];
        for (int64_t s = 0; s < n_sections; s++) {
            const double *c = sos + 6 * s;
            double *z = zi + 2 * s;
            double x_new = c[0] * x_cur + z[0];
            z[0] = c[1] * x_cur - c[4] * x_new + z[1];
            z[1] = c[2] * x_cur - c[5] * x_new;
            x_cur = x_new;
        }
        x[k * stride] = x_cur;
    }
}

/* States b_0 = first, b_{k+1} = phi b_k + e_k for k < m - 1, into out[0..m).
 *
 * Returns the state after the chunk, phi b_{m-1} + e_{m-1}. The expressions
 * are scipy.signal.lfilter([1], [1, -phi], [first, e_0, ...])'s: its output
 * y = z + 1 * x with the delay z = x * 0 - y * (-phi), which is phi * y
 * exactly (and y_0 = 0 + first, its zero initial delay).
 */
double twin_first_order(double phi, double first, const double *e, double *out, int64_t m)
{
    double y = 0.0 + first;
    out[0] = y;
    for (int64_t k = 1; k < m; k++) {
        y = phi * y + e[k - 1];
        out[k] = y;
    }
    return e[m - 1] + phi * y;
}
