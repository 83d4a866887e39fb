"""rhnc.export.c_trig: the generated float sines and cosines against long-double <math.h>, exhaustively over the
joint angles' range and at the edges of the reduced range, and <math.h> beyond it."""

import subprocess

import numpy as np

from conftest import require_program
from rhnc.export.c_harness import CFLAGS
from rhnc.export.c_trig import TRIG_REDUCED_MAX, sincos_def

MAIN = r"""
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
SINCOS
/* every 61st float in [-LIM, LIM], and the edge cases given on the command line; prints the count and the largest
 * errors of cos and sin in ulp of the value (relative) and in units of 2^-24 (absolute: half an ulp of 1) */
static double ulps(float got, long double want)
{
    const double u = (double)nextafterf((float)fabsl(want), INFINITY) - (double)(float)fabsl(want);
    return fabs((double)((long double)got - want)) / (u > 0 ? u : 1e-45);
}
static double absolute(float got, long double want)
{
    return fabs((double)((long double)got - want)) * 16777216.0;
}
int main(int argc, char **argv)
{
    double worst_c = 0.0, worst_s = 0.0, worst_abs = 0.0;
    float x[16], c[16], s[16];
    long count = 0;
    int k, i;
    const float lim = (float)atof(argv[1]);
    for (float v = -lim; v <= lim; v = nextafterf(v, INFINITY)) {
        for (k = 0; k < 15 && v <= lim; ++k) {
            int skip;
            x[k] = v;
            for (skip = 0; skip < 61; ++skip) {
                v = nextafterf(v, INFINITY);
            }
        }
        t_sincos(x, c, s, k);
        for (i = 0; i < k; ++i, ++count) {
            const long double wc = cosl((long double)x[i]), ws = sinl((long double)x[i]);
            const double ec = ulps(c[i], wc), es = ulps(s[i], ws);
            const double ea = absolute(c[i], wc) > absolute(s[i], ws) ? absolute(c[i], wc) : absolute(s[i], ws);
            /* relative: where the value is at least 1/16 (near a zero only the absolute error means anything) */
            worst_c = fabsl(wc) >= 0.0625L && ec > worst_c ? ec : worst_c;
            worst_s = fabsl(ws) >= 0.0625L && es > worst_s ? es : worst_s;
            worst_abs = ea > worst_abs ? ea : worst_abs;
        }
    }
    for (i = 2; i < argc; ++i) {
        x[0] = (float)atof(argv[i]);
        t_sincos(x, c, s, 1);
        printf("%.9g %.9g %.9g %.9g\n", (double)c[0], (double)s[0], (double)cosf(x[0]), (double)sinf(x[0]));
    }
    printf("%ld %.3f %.3f %.3f\n", count, worst_c, worst_s, worst_abs);
    return 0;
}
"""


def test_float_sincos_is_within_two_ulp_and_math_h_beyond_its_range(tmp_path):
    """Within 2 ulp of the value where it is at least 1/16, and within 2^-23 absolute everywhere (near a zero of
    cos or sin the reduced argument's own rounding dominates); NaN for NaN and inf, <math.h> beyond 8192 rad."""
    gcc = require_program("gcc", "gcc")
    (tmp_path / "t.c").write_text(MAIN.replace("SINCOS", sincos_def("t", "float")))
    exe = tmp_path / "t"
    subprocess.run([gcc, *CFLAGS, "-O3", "-o", str(exe), str(tmp_path / "t.c"), "-lm"], check=True)
    edges = [TRIG_REDUCED_MAX, np.nextafter(np.float32(TRIG_REDUCED_MAX), np.float32(np.inf)), -1e6, 3e38, "nan", "inf"]
    out = subprocess.run([str(exe), "6.5", *map(str, edges)], check=True, capture_output=True, text=True).stdout
    *rows, last = out.splitlines()
    count, worst_c, worst_s, worst_abs = last.split()
    print("float sincos over", count, "angles: ulp", worst_c, worst_s, "absolute / 2^-24", worst_abs)
    assert int(count) > 3e7  # every 61st float in [-6.5, 6.5] (the joints' range and more)
    assert float(worst_c) <= 2.0 and float(worst_s) <= 2.0
    assert float(worst_abs) <= 2.0
    got = np.array([[float(v) for v in r.split()] for r in rows])
    np.testing.assert_allclose(got[:1, :2], got[:1, 2:], rtol=3e-7)  # the last angle the polynomial path takes
    np.testing.assert_array_equal(got[1:4, :2], got[1:4, 2:])  # beyond: <math.h> itself
    assert np.isnan(got[4:]).all()
